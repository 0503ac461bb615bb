//! Shared library of the IMAGINE roles: the Playground, the social partner, the grammar and
//! goal sets, goal imagination, exploration counting, the networks (`nets`), and (later) the
//! wire types and configuration.

pub mod exploration;
pub mod grammar;
pub mod nets;
pub mod paths;
pub mod playground;
pub mod rng;
pub mod scenario;
pub mod social_partner;

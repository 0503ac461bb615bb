//! Shared library of the IMAGINE roles: the Playground, the social partner, the grammar and
//! goal sets, goal imagination, exploration counting, and (later) the networks, wire types and
//! configuration.

pub mod authors_checkpoint;
pub mod config;
pub mod evaluation;
pub mod exploration;
pub mod grammar;
pub mod imagination;
pub mod paths;
pub mod playground;
pub mod render;
pub mod rng;
pub mod scenario;
pub mod social_partner;
pub mod wire;

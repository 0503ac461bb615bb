//! The IMAGINE world and its language, with no deep learning in its dependency tree: the
//! Playground (`playground`: physics as named rules), the social partner (`social_partner`:
//! organise, describe, presence, feedback), the grammar and goal sets (`grammar`), goal
//! imagination (`imagination`), exploration counting (`exploration`), the authors' reference
//! scenarios (`scenario`), batched rollouts with the code's exploration noise (`rollout`), the
//! evaluation of a policy and the success rates it adds up to (`evaluation`), the
//! state builder `[o, o − o₀]` (`state`), the RNG streams (`rng`) and where the shared
//! reference data lives (`reference_data`).

pub mod evaluation;
pub mod exploration;
pub mod grammar;
pub mod imagination;
pub mod playground;
pub mod reference_data;
pub mod rng;
pub mod rollout;
pub mod scenario;
pub mod social_partner;
pub mod state;

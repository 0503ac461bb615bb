//! Shared library of the IMAGINE roles: the Playground, the social partner, the grammar and
//! goal sets, goal imagination, exploration counting, the networks (`nets`), the wire types,
//! the run configuration, evaluation, metrics (reward F1, TensorBoard events) and rendering.

pub mod authors_checkpoint;
pub mod config;
pub mod evaluation;
pub mod exploration;
pub mod grammar;
pub mod imagination;
pub mod ipc;
pub mod logging;
pub mod metrics;
pub mod nets;
pub mod paths;
pub mod playground;
pub mod render;
pub mod rng;
pub mod rollout;
pub mod scenario;
pub mod social_partner;
pub mod tensorboard;
pub mod wire;

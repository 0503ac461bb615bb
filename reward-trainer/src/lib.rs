//! The reward-function trainer role: reward memory, batch building, F1 early stopping, goal
//! imagination onset, the metrics files of a run, and the offline reward-function benchmark.

pub mod memory;
pub mod metrics;
pub mod offline;
pub mod scripted;
pub mod serve;
pub mod trainer;

//! The reward-function trainer role: reward memory, batch building, F1 early stopping, goal
//! imagination onset, and the offline reward-function benchmark.

pub mod memory;
pub mod offline;
pub mod scripted;
pub mod serve;
pub mod trainer;

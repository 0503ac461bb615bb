//! The learner: replay shards with the modular buffer and batch sampling (`replay`), and
//! reward-guided goal substitution with the s_T acceptance tests (`hindsight`).

pub mod hindsight;
pub mod replay;

#[cfg(test)]
mod replay_tests;

//! The reward-function trainer role: the process of a run (`serve`: its loop; `state`: what it
//! does with each cycle; `checkpoint`: its checkpoint and journal), the reward memory and batch
//! building (`memory`), training with F1 early stopping (`trainer`), its metrics files
//! (`metrics`), and the offline reward-function benchmark (`offline`, `scripted`).

pub mod checkpoint;
pub mod memory;
pub mod metrics;
pub mod offline;
pub mod scripted;
pub mod serve;
pub mod state;
pub mod trainer;

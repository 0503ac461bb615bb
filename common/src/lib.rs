//! The system core shared by the IMAGINE roles: the networks (`nets`), the run configuration
//! (`config`), the messages between processes (`wire`) and their iceoryx2 ports (`ipc`), logging,
//! the metric definitions (`metrics`: the F1 rule, CSV files) and the TensorBoard writer. The
//! world itself lives in `imagine-env`; user tools in `imagine-tools`. What crosses process
//! boundaries is `imagine-contract`'s, re-exported where the roles use it (`durable`,
//! `run_dir`, `metrics::rows`, `exit`).

pub use imagine_contract as contract;
pub use imagine_contract::durable;

pub mod alloc_count;
pub mod compute;
pub mod config;
pub mod exit;
pub mod fault;
pub mod ipc;
pub mod logging;
pub mod metrics;
pub mod nets;
pub mod role;
pub mod run_dir;
pub mod wire;

//! `imagine-sweep`: many seeds and conditions of IMAGINE runs, on this machine or as one Slurm
//! job array, with one report at the end.
//!
//! A sweep is a set of conditions (a preset plus overrides) crossed with a set of seeds; each
//! (condition, seed) is one run of `deploy/run_local.sh` with run id
//! `<sweep>-<condition>-s<seed>`. Everything the sweeper keeps lives in `<runs_dir>/<sweep>/`
//! (see [`layout::Layout`]); the runs themselves are ordinary run directories
//! `<runs_dir>/<run id>/`, so `deploy/report`, TensorBoard and `--resume` work on them as on any
//! other run. The crate depends on no other project crate: it reads TOML and CSV files and
//! starts processes.

#![warn(missing_docs)]

pub mod cores;
pub mod error;
pub mod layout;
pub mod local;
pub mod merge;
pub mod prepare;
pub mod report;
pub mod slurm;
pub mod spec;
pub mod status;

pub use error::Error;

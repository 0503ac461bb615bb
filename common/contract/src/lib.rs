//! The contract between the IMAGINE processes (the launcher, the roles, the sweeper, the
//! reporter), stated once: how each process ends ([`status`]), the roles and their arguments
//! ([`roles`]), the run-id rule ([`run_id`]), the run directory and its checkpoint manifest
//! ([`layout`]), the lock of a run or a sweep ([`lock`]), the metrics rows and their TensorBoard
//! tags ([`metrics`]), the config overrides of a launch ([`overrides`]), the bad-message rule
//! ([`streak`]) and atomic writes ([`durable`]). docs/processes.md is its page.
//!
//! No burn and no iceoryx2: the tools that only read run directories and start processes link
//! this and stay quick to build.

pub mod durable;
pub mod layout;
pub mod lock;
pub mod metrics;
pub mod overrides;
pub mod roles;
pub mod run_id;
pub mod status;
pub mod streak;

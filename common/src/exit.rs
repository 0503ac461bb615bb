//! How a role process ends, as its exit status (the contract with the launcher,
//! docs/processes.md): 0 finished, 1 crash, 2 refused, 3 stopped, 4 deadline, 5 disk.

use std::path::Path;
use std::process::ExitCode;

use crate::config::Config;
use crate::durable::WriteError;
use crate::ipc::{IpcError, WaitError};

/// Everything the launcher needs to know about why a role stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RoleError {
    /// Stopped by SIGTERM/SIGINT before the end (the learner checkpointed first): status 3.
    #[error("stopped by a signal")]
    Stopped,
    /// A peer did not answer in time: status 4 (the launcher restarts from the checkpoint).
    #[error("deadline passed: {0}")]
    Deadline(String),
    /// Bad input that a restart would meet again (config, checkpoint, a peer from another
    /// build): status 2.
    #[error("{0}")]
    Refused(String),
    /// Writing under the run directory failed for good (disk full, read-only): status 5.
    #[error("{0} (disk full or read-only: free space and resume)")]
    Disk(WriteError),
    /// Anything else: status 1 (the launcher restarts it within its budget).
    #[error("{0}")]
    Crash(String),
}

impl RoleError {
    /// The process exit status of this outcome.
    pub fn status(&self) -> u8 {
        match self {
            RoleError::Crash(_) => 1,
            RoleError::Refused(_) => 2,
            RoleError::Stopped => 3,
            RoleError::Deadline(_) => 4,
            RoleError::Disk(_) => 5,
        }
    }

    /// As an [`ExitCode`].
    pub fn exit_code(&self) -> ExitCode {
        ExitCode::from(self.status())
    }

    /// A crash with a message.
    pub fn crash(e: impl std::fmt::Display) -> RoleError {
        RoleError::Crash(e.to_string())
    }
}

/// What every role process's `main` does around its work: log to `<run_dir>/logs/<name>.log`,
/// load the run's resolved config, run `work` on it, and end with the contract's status. An
/// early end is logged; unless a stop signal caused it, it is also printed on stderr as
/// `<binary>: <why>`, the line the launcher reports.
pub fn role_main(
    binary: &str,
    name: &str,
    run_dir: &Path,
    config: &Path,
    work: impl FnOnce(Config) -> Result<(), RoleError>,
) -> ExitCode {
    // Kept to the end: dropping it flushes the log.
    let _log = match crate::logging::init(run_dir, name) {
        Ok(g) => g,
        Err(e) => {
            let why = RoleError::Refused(format!("{}: {e}", run_dir.display()));
            return end_early(binary, name, why);
        }
    };
    let result = Config::load(config)
        .map_err(|e| RoleError::Refused(e.to_string()))
        .and_then(work);
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => end_early(binary, name, e),
    }
}

/// Log why the role ends early, print it on stderr unless it was stopped, give its status.
fn end_early(binary: &str, name: &str, e: RoleError) -> ExitCode {
    match &e {
        RoleError::Stopped => tracing::info!("{name} stopped by a signal"),
        e => {
            tracing::error!("{name} failed: {e}");
            eprintln!("{binary}: {e}");
        }
    }
    e.exit_code()
}

impl From<WaitError> for RoleError {
    fn from(e: WaitError) -> RoleError {
        match e {
            WaitError::Stopped => RoleError::Stopped,
            WaitError::Deadline { .. } => RoleError::Deadline(e.to_string()),
            WaitError::Ipc(e) => RoleError::Crash(e.to_string()),
            WaitError::Other(m) => RoleError::Crash(m),
        }
    }
}

impl From<WriteError> for RoleError {
    fn from(e: WriteError) -> RoleError {
        if e.is_disk_full() {
            RoleError::Disk(e)
        } else {
            RoleError::Crash(e.to_string())
        }
    }
}

impl From<IpcError> for RoleError {
    fn from(e: IpcError) -> RoleError {
        RoleError::Crash(e.to_string())
    }
}

//! How a role process ends, as its exit status: the contract's [`RoleStatus`]
//! (docs/processes.md).

use std::process::ExitCode;

pub use imagine_contract::status::{RoleStatus, ToolStatus};

use crate::durable::WriteError;
use crate::ipc::{IpcError, OpenError, WaitError};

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
    pub fn status(&self) -> RoleStatus {
        match self {
            RoleError::Crash(_) => RoleStatus::Crash,
            RoleError::Refused(_) => RoleStatus::Refused,
            RoleError::Stopped => RoleStatus::Stopped,
            RoleError::Deadline(_) => RoleStatus::Deadline,
            RoleError::Disk(_) => RoleStatus::Disk,
        }
    }

    /// As an [`ExitCode`].
    pub fn exit_code(&self) -> ExitCode {
        self.status().into()
    }

    /// A crash with a message.
    pub fn crash(e: impl std::fmt::Display) -> RoleError {
        RoleError::Crash(e.to_string())
    }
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

impl From<OpenError> for RoleError {
    fn from(e: OpenError) -> RoleError {
        match e {
            OpenError::Refused(m) => RoleError::Refused(m),
            OpenError::Ipc(e) => RoleError::Crash(e.to_string()),
        }
    }
}

//! The sweeper's errors and the exit status each one gives.

use std::path::PathBuf;

use imagine_contract::status::ToolStatus;

/// Why a subcommand could not do its job.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A bad sweep file, option or state on disk: nothing was started (exit status 2).
    #[error("{0}")]
    Input(String),
    /// Something failed while working (exit status 1).
    #[error("{0}")]
    Failed(String),
    /// A file could not be read or written (exit status 1).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
}

impl Error {
    /// The process exit status for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Input(_) => ToolStatus::Refused.code(),
            Error::Failed(_) | Error::Io { .. } => ToolStatus::Failed.code(),
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// Attach the path to an I/O result.
pub trait IoContext<T> {
    /// Map an I/O error to [`Error::Io`] on `path`.
    fn at(self, path: impl Into<PathBuf>) -> Result<T, Error>;
}

impl<T> IoContext<T> for std::io::Result<T> {
    fn at(self, path: impl Into<PathBuf>) -> Result<T, Error> {
        self.map_err(|e| Error::io(path, e))
    }
}

/// Write `bytes` to `path` through a temporary file and a rename, so a reader never sees half
/// a file (state records are read while the runs write them).
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), Error> {
    let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
    std::fs::write(&tmp, bytes).at(&tmp)?;
    std::fs::rename(&tmp, path).at(path)
}

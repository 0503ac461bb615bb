//! Writing files so that a kill at any instant leaves either the old or the new content, never a
//! torn file: every rewrite of a checkpoint, a metrics file or a marker goes through
//! [`write_atomic`] (temporary file in the same directory, fsync, rename, fsync of the
//! directory). Errors name the path; a full disk is told apart ([`is_disk_full`]) so a process
//! can stop with a clear message instead of failing the same way after every restart.

use std::io::Write;
use std::path::{Path, PathBuf};

/// A write under the run directory failed.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct WriteError {
    /// The file (or directory) that could not be written.
    pub path: PathBuf,
    /// The system's reason.
    #[source]
    pub source: std::io::Error,
}

impl WriteError {
    /// Wrap `source` with the `path` it concerns.
    pub fn at(path: &Path, source: std::io::Error) -> WriteError {
        WriteError {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The disk (or the user's quota) is full, or the file system is read-only: retrying will
    /// not help.
    pub fn is_disk_full(&self) -> bool {
        is_disk_full(&self.source)
    }
}

/// Whether `e` is "no space left", "quota exceeded" or "read-only file system".
pub fn is_disk_full(e: &std::io::Error) -> bool {
    matches!(
        e.raw_os_error(),
        Some(libc::ENOSPC) | Some(libc::EDQUOT) | Some(libc::EROFS)
    )
}

/// fsync a directory, so a rename or a new file in it is durable.
pub fn sync_dir(dir: &Path) -> Result<(), WriteError> {
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| WriteError::at(dir, e))
}

/// Replace `path` with `bytes` atomically and durably: write `<path>.tmp`, fsync it, rename it
/// over `path`, fsync the directory. On failure the temporary file is removed and `path` is
/// untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(WriteError::at(path, e));
    }
    sync_dir(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_atomically_and_names_the_path_on_failure() {
        let dir = std::env::temp_dir().join(format!("imagine-durable-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.bin");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert!(!dir.join("a.bin.tmp").exists(), "no temporary file left");
        let e = write_atomic(&dir.join("missing/b.bin"), b"x").unwrap_err();
        assert!(e.to_string().contains("missing/b.bin"), "{e}");
        assert!(!e.is_disk_full());
        assert!(is_disk_full(&std::io::Error::from_raw_os_error(
            libc::ENOSPC
        )));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

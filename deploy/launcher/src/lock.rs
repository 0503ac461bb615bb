//! Run ownership: `<run>/run.lock`, held with `flock` for the launcher's lifetime and holding
//! its pid, so a second launch of a live run is refused at once and can name the live launcher.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = "run.lock";

/// Why the lock was not taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another launcher holds it (its pid, when it has written it yet).
    #[error("{path} is held by a live launcher{}", pid.map(|p| format!(" (pid {p})")).unwrap_or_default())]
    Held {
        /// The lock file.
        path: PathBuf,
        /// The holder's pid as it wrote it.
        pid: Option<u32>,
    },
    /// The file could not be opened, locked or written.
    #[error("{path}: {source}")]
    Io {
        /// The lock file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
}

/// The held lock of one run directory; released when dropped (or when the process dies, which
/// is what makes a crashed launcher's run launchable again without any clean-up).
#[derive(Debug)]
pub struct RunLock {
    // Kept open: the flock lives as long as this open file description. std opens files with
    // O_CLOEXEC, so the roles never inherit (and never extend) the lock.
    _file: File,
}

impl RunLock {
    /// Take the lock of `run_dir` without waiting and write this process's pid into it.
    pub fn acquire(run_dir: &Path) -> Result<RunLock, LockError> {
        let path = run_dir.join(LOCK_FILE);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        // Never truncated before the lock is ours: the holder's pid must stay readable.
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        // SAFETY: flock on a file descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                return Err(LockError::Held {
                    path: path.clone(),
                    pid: text.trim().parse().ok(),
                });
            }
            return Err(io(err));
        }
        file.set_len(0).map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        Ok(RunLock { _file: file })
    }
}

/// Whether a live launcher holds the lock of `run_dir`, and its pid as it wrote it: `None`
/// when nobody does (no lock file, or an unlocked one). Probed with a shared lock, taken and
/// dropped at once, so the file is neither created nor written.
pub fn holder(run_dir: &Path) -> Option<Option<u32>> {
    let mut file = File::open(run_dir.join(LOCK_FILE)).ok()?;
    // SAFETY: flock on a file descriptor we own; dropping `file` releases a lock we got.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_SH | libc::LOCK_NB) } == 0 {
        return None;
    }
    let mut text = String::new();
    let _ = file.read_to_string(&mut text);
    Some(text.trim().parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_is_refused_naming_the_holder_and_freed_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let held = RunLock::acquire(dir.path()).unwrap();
        let text = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(text, format!("{}\n", std::process::id()));
        // flock belongs to the open file description, so a second open in this same process
        // conflicts exactly as another launcher's would.
        match RunLock::acquire(dir.path()) {
            Err(LockError::Held { pid, path }) => {
                assert_eq!(pid, Some(std::process::id()));
                assert_eq!(path, dir.path().join(LOCK_FILE));
            }
            other => panic!("second lock: {other:?}"),
        }
        // The refused attempt did not wipe the holder's pid.
        let after = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(after, text);
        drop(held);
        acquire_within(dir.path(), std::time::Duration::from_secs(10))
            .expect("free again after the holder is gone");
    }

    /// Take the lock, retrying while it is held, up to `deadline`. The other tests of this
    /// binary spawn processes from their own threads: a child between its fork and its exec
    /// still shares this test's lock fd (O_CLOEXEC closes it only at the exec), so for that
    /// instant a dropped lock is still held. CI met exactly that once; a lock that is never
    /// freed still fails here, after the deadline.
    fn acquire_within(dir: &Path, deadline: std::time::Duration) -> Result<RunLock, LockError> {
        let start = std::time::Instant::now();
        loop {
            match RunLock::acquire(dir) {
                Err(LockError::Held { .. }) if start.elapsed() < deadline => {
                    std::thread::sleep(std::time::Duration::from_millis(5))
                }
                other => return other,
            }
        }
    }

    #[test]
    fn the_holder_of_a_lock_is_seen_without_touching_it() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(holder(dir.path()), None, "no lock file");
        assert!(
            !dir.path().join(LOCK_FILE).exists(),
            "the probe made no file"
        );
        let held = RunLock::acquire(dir.path()).unwrap();
        assert_eq!(holder(dir.path()), Some(Some(std::process::id())));
        drop(held);
        std::fs::write(dir.path().join(LOCK_FILE), "999999999\n").unwrap();
        // An unlocked file with a stale pid is nobody's. (Retried: see `acquire_within`.)
        let start = std::time::Instant::now();
        while holder(dir.path()).is_some() && start.elapsed().as_secs() < 10 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(holder(dir.path()), None);
    }

    #[test]
    fn a_stale_pid_in_an_unlocked_file_does_not_block() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(LOCK_FILE), "999999999\n").unwrap();
        let _l = RunLock::acquire(dir.path()).unwrap();
        let text = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
    }

    #[test]
    fn a_missing_directory_is_an_io_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let e = RunLock::acquire(&dir.path().join("nope")).unwrap_err();
        assert!(matches!(e, LockError::Io { .. }), "{e:?}");
        assert!(e.to_string().contains("nope/run.lock"), "{e}");
    }
}

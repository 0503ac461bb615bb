//! Ownership of a directory: a lock file held with `flock` for the owner's lifetime and holding
//! its pid, so a second owner is refused at once and can name the live one. The run's
//! `<run>/run.lock` (the launcher) and the sweep's `<sweep>/sweep.lock` (`deploy/sweep run`)
//! are both this [`Lock`].

use std::fs::{File, OpenOptions};
use std::io::Read;
use std::os::fd::AsRawFd;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// Width of the pid in the lock file: every holder writes the same `PID_WIDTH + 1` bytes (the
/// pid right-aligned, a newline) at offset 0. 10 digits hold any u32.
const PID_WIDTH: usize = 10;

/// Why the lock was not taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds it (its pid, when it has written it yet).
    #[error("{} is held by a live process{}", path.display(), pid.map(|p| format!(" (pid {p})")).unwrap_or_default())]
    Held {
        /// The lock file.
        path: PathBuf,
        /// The holder's pid as it wrote it.
        pid: Option<u32>,
    },
    /// The file could not be opened, locked or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
}

/// A held lock; released when dropped (or when the process dies, which is what makes a crashed
/// launcher's run launchable again without any clean-up).
#[derive(Debug)]
pub struct Lock {
    // Kept open: the flock lives as long as this open file description. std opens files with
    // O_CLOEXEC, so the roles never inherit (and never extend) the lock.
    _file: File,
}

impl Lock {
    /// Take the lock of run directory `run_dir` (its `run.lock`).
    pub fn run(run_dir: &Path) -> Result<Lock, LockError> {
        Lock::acquire(&run_dir.join(crate::layout::LOCK))
    }

    /// Take the lock file `path` without waiting and write this process's pid into it.
    pub fn acquire(path: &Path) -> Result<Lock, LockError> {
        let path = path.to_path_buf();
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
                return Err(LockError::Held {
                    path: path.clone(),
                    pid: read_pid(&mut file),
                });
            }
            return Err(io(err));
        }
        // How the pid gets in without a reader ever seeing a torn one. The lock belongs to
        // this inode, so the file is never replaced: a pid written to a temporary file and
        // renamed over run.lock would be a new inode with a lock of its own (a second launcher
        // would take that one while the first holds the old), before our flock as well as
        // after it. Nor truncated and rewritten: a reader between the two sees no pid. So one
        // pwrite of a fixed-width record at offset 0 replaces the previous holder's record in
        // place, and a reader sees that one or ours. (In the instant between our flock and
        // this write a reader sees the previous holder's pid: the lock, not the pid, says who
        // holds the run.) A longer tail (an older launcher's format) is cut after the write.
        let record = format!("{:>width$}\n", std::process::id(), width = PID_WIDTH);
        file.write_all_at(record.as_bytes(), 0).map_err(io)?;
        file.set_len(record.len() as u64).map_err(io)?;
        Ok(Lock { _file: file })
    }
}

/// The pid in a lock file: its first line, `None` when that is no pid.
fn read_pid(file: &mut File) -> Option<u32> {
    let mut text = String::new();
    file.read_to_string(&mut text).ok()?;
    text.lines().next()?.trim().parse().ok()
}

/// Whether a live launcher holds the lock of run directory `run_dir`, and its pid as it wrote
/// it: `None` when nobody does (no lock file, or an unlocked one).
pub fn run_holder(run_dir: &Path) -> Option<Option<u32>> {
    holder(&run_dir.join(crate::layout::LOCK))
}

/// Whether a live process holds lock file `path`, and its pid as it wrote it: `None` when nobody
/// does (no file, or an unlocked one). Probed with a shared lock, taken and dropped at once, so
/// the file is neither created nor written.
pub fn holder(path: &Path) -> Option<Option<u32>> {
    let mut file = File::open(path).ok()?;
    // SAFETY: flock on a file descriptor we own; dropping `file` releases a lock we got.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_SH | libc::LOCK_NB) } == 0 {
        return None;
    }
    Some(read_pid(&mut file))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::LOCK;

    #[test]
    fn a_held_lock_is_refused_naming_the_holder_and_freed_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let held = Lock::run(dir.path()).unwrap();
        let text = std::fs::read_to_string(dir.path().join(LOCK)).unwrap();
        assert_eq!(text, format!("{:>10}\n", std::process::id()));
        // flock belongs to the open file description, so a second open in this same process
        // conflicts exactly as another launcher's would.
        match Lock::run(dir.path()) {
            Err(LockError::Held { pid, path }) => {
                assert_eq!(pid, Some(std::process::id()));
                assert_eq!(path, dir.path().join(LOCK));
            }
            other => panic!("second lock: {other:?}"),
        }
        // The refused attempt did not wipe the holder's pid.
        let after = std::fs::read_to_string(dir.path().join(LOCK)).unwrap();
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
    fn acquire_within(dir: &Path, deadline: std::time::Duration) -> Result<Lock, LockError> {
        let start = std::time::Instant::now();
        loop {
            match Lock::run(dir) {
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
        assert_eq!(run_holder(dir.path()), None, "no lock file");
        assert!(!dir.path().join(LOCK).exists(), "the probe made no file");
        let held = Lock::run(dir.path()).unwrap();
        assert_eq!(run_holder(dir.path()), Some(Some(std::process::id())));
        drop(held);
        std::fs::write(dir.path().join(LOCK), "999999999\n").unwrap();
        // An unlocked file with a stale pid is nobody's. (Retried: see `acquire_within`.)
        let start = std::time::Instant::now();
        while run_holder(dir.path()).is_some() && start.elapsed().as_secs() < 10 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(run_holder(dir.path()), None);
    }

    #[test]
    fn a_stale_pid_in_an_unlocked_file_does_not_block() {
        let dir = tempfile::tempdir().unwrap();
        // An older launcher's record, and a longer tail: replaced by exactly one record.
        for old in ["999999999\n", "7\n", "12345678901234567890 junk\nmore\n"] {
            std::fs::write(dir.path().join(LOCK), old).unwrap();
            let l = Lock::run(dir.path()).unwrap();
            let text = std::fs::read_to_string(dir.path().join(LOCK)).unwrap();
            assert_eq!(
                text,
                format!("{:>10}\n", std::process::id()),
                "over {old:?}"
            );
            drop(l);
        }
    }

    #[test]
    fn a_reader_never_sees_a_torn_pid_while_launchers_take_the_lock_in_turn() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(LOCK);
        std::fs::write(&path, format!("{:>10}\n", 1)).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let reader = {
            let (path, stop) = (path.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut reads = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let mut f = File::open(&path).unwrap();
                    let pid = read_pid(&mut f);
                    assert!(
                        pid == Some(1) || pid == Some(std::process::id()),
                        "read {pid:?}"
                    );
                    reads += 1;
                }
                reads
            })
        };
        let start = std::time::Instant::now();
        let mut takes = 0;
        while takes < 2000 && start.elapsed().as_secs() < 10 {
            if let Ok(l) = Lock::run(dir.path()) {
                drop(l);
                takes += 1;
            }
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let reads = reader.join().unwrap();
        assert!(takes > 100 && reads > 100, "{takes} takes, {reads} reads");
    }

    #[test]
    fn a_missing_directory_is_an_io_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let e = Lock::run(&dir.path().join("nope")).unwrap_err();
        assert!(matches!(e, LockError::Io { .. }), "{e:?}");
        assert!(e.to_string().contains("nope/run.lock"), "{e}");
    }
}

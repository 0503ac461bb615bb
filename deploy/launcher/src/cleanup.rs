//! What an earlier launch of the same run may have left: processes whose command line names
//! the run directory, and the run's shared-memory files and iceoryx2 root. Removal never goes
//! through a symbolic link (a link is removed itself, never its target) and never touches a
//! file of another user.

use std::ffi::OsStr;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// This process's real user id.
pub fn uid() -> u32 {
    // SAFETY: getuid cannot fail.
    unsafe { libc::getuid() }
}

/// The file in a run's iceoryx2 root that names the run directory owning it.
pub const IPC_OWNER_FILE: &str = "run-dir";

/// The run's shared-memory prefix and iceoryx2 root, as `imagine-config --ipc-paths` prints them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcPaths {
    /// Files `/dev/shm/<prefix>*` belong to the run.
    pub shm_prefix: String,
    /// The run's iceoryx2 root directory.
    pub root: PathBuf,
}

impl IpcPaths {
    /// Ask `imagine-config --ipc-paths RUN_DIR`.
    pub fn query(tool: &Path, run_dir: &Path) -> Result<IpcPaths, String> {
        let out = Command::new(tool)
            .arg("--ipc-paths")
            .arg(run_dir)
            .output()
            .map_err(|e| format!("cannot run {}: {e}", tool.display()))?;
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            return Err(err.lines().last().unwrap_or("failed").to_string());
        }
        IpcPaths::parse(&String::from_utf8_lossy(&out.stdout))
            .map_err(|e| format!("{} --ipc-paths {}: {e}", tool.display(), run_dir.display()))
    }

    /// Parse `<shm prefix> <root>`.
    pub fn parse(text: &str) -> Result<IpcPaths, String> {
        let mut w = text.split_whitespace();
        match (w.next(), w.next(), w.next()) {
            (Some(prefix), Some(root), None)
                if !prefix.contains('/') && prefix.len() >= 3 && root.starts_with('/') =>
            {
                Ok(IpcPaths {
                    shm_prefix: prefix.to_string(),
                    // A trailing '/' would make lstat follow a symlink at the root itself.
                    root: PathBuf::from(root.trim_end_matches('/')),
                })
            }
            _ => Err(format!(
                "expected \"<shm prefix> <absolute root>\", got {:?}",
                text.trim()
            )),
        }
    }

    /// The run directory named in the root's owner file (`run-dir`, written by the first role
    /// that joins: `imagine_common::wire::IPC_OWNER_FILE`), if there is one.
    pub fn owner(&self) -> Option<PathBuf> {
        let text = std::fs::read(self.root.join(IPC_OWNER_FILE)).ok()?;
        (!text.is_empty()).then(|| PathBuf::from(std::ffi::OsStr::from_bytes(&text)))
    }

    /// Remove the run's shared-memory files and its iceoryx2 root; returns how many entries
    /// went. The error names the path and why it was left.
    pub fn remove(&self) -> Result<usize, String> {
        let uid = uid();
        let n = remove_prefixed(Path::new(SHM_DIR), &self.shm_prefix, uid)
            .map_err(|e| format!("{SHM_DIR}/{}*: {e}", self.shm_prefix))?;
        let root = remove_root(&self.root, uid)?;
        Ok(n + usize::from(root))
    }
}

/// Remove the entries of `dir` whose names start with `prefix` and that `uid` owns (links
/// themselves, never their targets; directories are left alone).
pub fn remove_prefixed(dir: &Path, prefix: &str, uid: u32) -> std::io::Result<usize> {
    let mut n = 0;
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    for e in entries.flatten() {
        if !e.file_name().as_bytes().starts_with(prefix.as_bytes()) {
            continue;
        }
        let path = e.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        if meta.uid() != uid || meta.is_dir() {
            continue;
        }
        match std::fs::remove_file(&path) {
            Ok(()) => n += 1,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Remove a run's iceoryx2 root: only a real directory owned by `uid`, reached without a
/// symlink in its last two components. Returns whether it existed.
pub fn remove_root(root: &Path, uid: u32) -> Result<bool, String> {
    let shown = root.display();
    let meta = match std::fs::symlink_metadata(root) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(format!("{shown}: {e}")),
    };
    if meta.file_type().is_symlink() {
        return Err(format!(
            "{shown} is a symbolic link, not the run's directory: left alone; remove it by hand"
        ));
    }
    if !meta.is_dir() {
        return Err(format!("{shown} is not a directory: left alone"));
    }
    if meta.uid() != uid {
        return Err(format!(
            "{shown} belongs to uid {}, not to this user ({uid}): left alone",
            meta.uid()
        ));
    }
    // A linked parent would make the checks above look at another place than the name says.
    if let Some(parent) = root.parent()
        && std::fs::symlink_metadata(parent).is_ok_and(|m| m.file_type().is_symlink())
    {
        return Err(format!(
            "{} is a symbolic link: {shown} left alone",
            parent.display()
        ));
    }
    // remove_dir_all never follows links inside the tree (it unlinks them).
    match std::fs::remove_dir_all(root) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(true),
        Err(e) => Err(format!("{shown}: {e}")),
    }
}

/// True when the NUL-separated `cmdline` passes `--run-dir <run_dir>` (or `--run-dir=…`).
pub fn cmdline_names_run_dir(cmdline: &[u8], run_dir: &OsStr) -> bool {
    let dir = run_dir.as_bytes();
    let flag = format!("--{}", imagine_contract::roles::arg::RUN_DIR);
    let with_value = format!("{flag}=");
    let mut args = cmdline.split(|&b| b == 0);
    while let Some(a) = args.next() {
        if a == flag.as_bytes() {
            if args.next() == Some(dir) {
                return true;
            }
        } else if let Some(v) = a.strip_prefix(with_value.as_bytes())
            && v == dir
        {
            return true;
        }
    }
    false
}

/// Pids of this user's processes (other than this one) whose command line names `run_dir`.
pub fn run_processes(run_dir: &Path) -> Vec<i32> {
    let me = std::process::id() as i32;
    let uid = uid();
    let Ok(proc_) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut pids: Vec<i32> = proc_
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<i32>().ok())
        .filter(|&pid| pid != me)
        .filter(|&pid| {
            let dir = PathBuf::from(format!("/proc/{pid}"));
            std::fs::metadata(&dir).is_ok_and(|m| m.uid() == uid)
                && std::fs::read(dir.join("cmdline"))
                    .is_ok_and(|c| cmdline_names_run_dir(&c, run_dir.as_os_str()))
        })
        .collect();
    pids.sort_unstable();
    pids
}

/// A process handle that survives pid reuse (Linux ≥ 5.3).
struct PidFd {
    pid: i32,
    fd: OwnedFd,
}

impl PidFd {
    fn open(pid: i32) -> std::io::Result<PidFd> {
        // SAFETY: pidfd_open(2) takes a pid and flags and returns a new descriptor or -1.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: the descriptor was just created and is owned by nobody else.
        let fd = unsafe { OwnedFd::from_raw_fd(fd as i32) };
        Ok(PidFd { pid, fd })
    }

    fn signal(&self, sig: i32) {
        // SAFETY: pidfd_send_signal(2) with no siginfo; failure (already gone) is fine.
        unsafe {
            libc::syscall(
                libc::SYS_pidfd_send_signal,
                self.fd.as_raw_fd(),
                sig,
                std::ptr::null::<libc::siginfo_t>(),
                0,
            );
        }
    }
}

/// Wait until every process of `fds` has exited or `deadline` passes; returns those still
/// running. A pidfd becomes readable when its process exits, so this sleeps in poll(2).
fn wait_gone(mut fds: Vec<PidFd>, deadline: Instant) -> Vec<PidFd> {
    while !fds.is_empty() {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        let mut polls: Vec<libc::pollfd> = fds
            .iter()
            .map(|p| libc::pollfd {
                fd: p.fd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        let ms = left.as_millis().clamp(1, i32::MAX as u128) as i32;
        // SAFETY: polls is a valid array of pollfd of the given length.
        let r = unsafe { libc::poll(polls.as_mut_ptr(), polls.len() as libc::nfds_t, ms) };
        if r < 0 && std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
            break;
        }
        let mut i = 0;
        fds.retain(|_| {
            let done = polls[i].revents != 0;
            i += 1;
            !done
        });
    }
    fds
}

/// Stop the leftovers of an earlier launch of `run_dir`: SIGTERM, then SIGKILL after `grace`.
/// Returns the pids stopped; the error names those that survived SIGKILL too.
pub fn stop_leftovers(run_dir: &Path, grace: Duration) -> Result<Vec<i32>, String> {
    let mut fds = Vec::new();
    for pid in run_processes(run_dir) {
        match PidFd::open(pid) {
            Ok(fd) => {
                // The pid may have been reused between the scan and the open: check again
                // through the pidfd's process before signalling it.
                let still = std::fs::read(format!("/proc/{pid}/cmdline"))
                    .is_ok_and(|c| cmdline_names_run_dir(&c, run_dir.as_os_str()));
                if still {
                    fds.push(fd);
                }
            }
            Err(e) if e.raw_os_error() == Some(libc::ESRCH) => {}
            Err(e) => return Err(format!("pidfd_open({pid}): {e}")),
        }
    }
    let pids: Vec<i32> = fds.iter().map(|f| f.pid).collect();
    for f in &fds {
        f.signal(libc::SIGTERM);
    }
    let left = wait_gone(fds, Instant::now() + grace);
    for f in &left {
        f.signal(libc::SIGKILL);
    }
    let left = wait_gone(left, Instant::now() + Duration::from_secs(5));
    if left.is_empty() {
        Ok(pids)
    } else {
        let survivors: Vec<String> = left.iter().map(|f| f.pid.to_string()).collect();
        Err(format!(
            "process {} of an earlier launch of {} did not exit after SIGKILL",
            survivors.join(", "),
            run_dir.display()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    #[test]
    fn ipc_paths_parse_and_lose_the_trailing_slash() {
        let p = IpcPaths::parse("imab12_ /tmp/iox2im/ab12/\n").unwrap();
        assert_eq!(p.shm_prefix, "imab12_");
        assert_eq!(p.root, PathBuf::from("/tmp/iox2im/ab12"));
        for bad in ["", "imab12_", "im/x_ /tmp/x", "imab12_ relative/x", "a b c"] {
            assert!(IpcPaths::parse(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn only_prefixed_files_go_and_links_go_without_their_targets() {
        let d = tempfile::tempdir().unwrap();
        let shm = d.path().join("shm");
        std::fs::create_dir(&shm).unwrap();
        let victim = d.path().join("victim");
        std::fs::write(&victim, b"keep me").unwrap();
        std::fs::write(shm.join("imab_node"), b"x").unwrap();
        std::fs::write(shm.join("imab_service"), b"x").unwrap();
        symlink(&victim, shm.join("imab_link")).unwrap();
        std::fs::create_dir(shm.join("imab_dir")).unwrap();
        std::fs::write(shm.join("imcd_other_run"), b"x").unwrap();
        assert_eq!(remove_prefixed(&shm, "imab_", uid()).unwrap(), 3);
        let mut left: Vec<String> = std::fs::read_dir(&shm)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["imab_dir", "imcd_other_run"]);
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep me");
        // Files of another user are not ours to remove.
        std::fs::write(shm.join("imab_x"), b"x").unwrap();
        assert_eq!(remove_prefixed(&shm, "imab_", uid() + 1).unwrap(), 0);
        assert_eq!(
            remove_prefixed(&d.path().join("absent"), "imab_", uid()).unwrap(),
            0
        );
    }

    #[test]
    fn a_root_is_removed_without_following_links_inside_it() {
        let d = tempfile::tempdir().unwrap();
        let outside = d.path().join("outside");
        std::fs::create_dir(&outside).unwrap();
        std::fs::write(outside.join("precious"), b"keep").unwrap();
        let root = d.path().join("iox2im").join("tag");
        std::fs::create_dir_all(root.join("nodes")).unwrap();
        std::fs::write(root.join("nodes/n1"), b"x").unwrap();
        symlink(&outside, root.join("nodes/escape")).unwrap();
        assert_eq!(remove_root(&root, uid()), Ok(true));
        assert!(!root.exists());
        assert_eq!(std::fs::read(outside.join("precious")).unwrap(), b"keep");
        assert_eq!(remove_root(&root, uid()), Ok(false), "absent is fine");
    }

    #[test]
    fn a_root_that_is_a_link_or_not_ours_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let target = d.path().join("target");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("precious"), b"keep").unwrap();
        let root = d.path().join("root");
        symlink(&target, &root).unwrap();
        let e = remove_root(&root, uid()).unwrap_err();
        assert!(e.contains("is a symbolic link"), "{e}");
        assert!(target.join("precious").exists() && root.exists());
        // The same through a linked parent.
        let real = d.path().join("real");
        std::fs::create_dir_all(real.join("tag")).unwrap();
        symlink(&real, d.path().join("linked")).unwrap();
        let e = remove_root(&d.path().join("linked/tag"), uid()).unwrap_err();
        assert!(e.contains("linked is a symbolic link"), "{e}");
        assert!(real.join("tag").exists());
        let file = d.path().join("file");
        std::fs::write(&file, b"x").unwrap();
        assert!(
            remove_root(&file, uid())
                .unwrap_err()
                .contains("not a directory")
        );
        let e = remove_root(&real.join("tag"), uid() + 1).unwrap_err();
        assert!(e.contains("belongs to uid"), "{e}");
        assert!(real.join("tag").exists());
    }

    #[test]
    fn the_run_dir_must_be_the_value_of_run_dir() {
        let dir = OsStr::new("/r/runs/x");
        let cmd = |args: &[&str]| args.join("\0").into_bytes();
        assert!(cmdline_names_run_dir(
            &cmd(&[
                "imagine-actor",
                "--run-id",
                "x",
                "--run-dir",
                "/r/runs/x",
                "--actor",
                "0"
            ]),
            dir
        ));
        assert!(cmdline_names_run_dir(
            &cmd(&["a", "--run-dir=/r/runs/x"]),
            dir
        ));
        assert!(!cmdline_names_run_dir(
            &cmd(&["a", "--run-dir", "/r/runs/x2"]),
            dir
        ));
        assert!(!cmdline_names_run_dir(
            &cmd(&["a", "--runs-dir", "/r/runs/x"]),
            dir
        ));
        assert!(!cmdline_names_run_dir(
            &cmd(&["a", "/r/runs/x", "--run-dir"]),
            dir
        ));
    }

    #[test]
    fn leftovers_are_found_by_their_command_line_and_stopped() {
        let d = tempfile::tempdir().unwrap();
        let run_dir = d.path().join("run");
        // A process that ignores SIGTERM, so only the SIGKILL after the grace stops it. It
        // blocks in a builtin `read` on a fifo: a forked helper would share its command line.
        let fifo = d.path().join("fifo");
        let ready = d.path().join("ready");
        assert!(
            Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .unwrap()
                .success()
        );
        let mut child = Command::new("bash")
            .args([
                "-c",
                "trap '' TERM; : > \"$1\"; while :; do read -r _ <> \"$2\"; done",
                "fake",
            ])
            .arg(&ready)
            .arg(&fifo)
            .arg("--run-dir")
            .arg(&run_dir)
            .spawn()
            .unwrap();
        let pid = child.id() as i32;
        assert!(
            wait_for(|| ready.exists()),
            "the fake leftover did not start"
        );
        assert_eq!(run_processes(&run_dir), [pid]);
        let t = Instant::now();
        let stopped = stop_leftovers(&run_dir, Duration::from_millis(300)).unwrap();
        assert_eq!(stopped, [pid]);
        assert!(
            t.elapsed() >= Duration::from_millis(300),
            "SIGKILL came before the grace"
        );
        let status = child.wait().unwrap();
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(status.signal(), Some(libc::SIGKILL));
        assert!(run_processes(&run_dir).is_empty());
    }

    /// Bash needs a moment to set its trap; wait for its sign with a deadline.
    fn wait_for(mut f: impl FnMut() -> bool) -> bool {
        let end = Instant::now() + Duration::from_secs(10);
        while Instant::now() < end {
            if f() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }
}

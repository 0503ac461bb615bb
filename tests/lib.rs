//! Helpers for the end-to-end tests: build the role binaries, launch a run through
//! `deploy/run_local.sh`, and inspect what it left behind.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Once;
use std::time::{Duration, Instant};

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Make sure the release binaries exist and are up to date (`cargo build --release --bins`);
/// called once per test process.
pub fn build_binaries() {
    static BUILD: Once = Once::new();
    BUILD.call_once(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let st = Command::new(cargo)
            .current_dir(repo_root())
            .args(["build", "--release", "--workspace", "--bins", "-q"])
            .status()
            .expect("cargo runs");
        assert!(st.success(), "building the role binaries failed");
    });
}

/// The outcome of a launched run.
pub struct RunOutcome {
    /// Exit status of run_local.sh.
    pub status: std::process::ExitStatus,
    /// The run directory.
    pub dir: PathBuf,
    /// What the launcher printed on stderr.
    pub stderr: String,
}

/// Run `deploy/run_local.sh --no-build` with `args` and run id `run_id` (fresh directory).
pub fn launch(run_id: &str, args: &[&str]) -> RunOutcome {
    build_binaries();
    let dir = repo_root().join("runs").join(run_id);
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(repo_root().join("deploy/run_local.sh"))
        .args(["--no-build", "--run-id", run_id])
        .args(args)
        .output()
        .expect("run_local.sh starts");
    RunOutcome {
        status: out.status,
        dir,
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Run `deploy/run_local.sh --no-build --run-id RUN_ID ARGS` on the run directory as it is
/// (not removed first): for `--resume` and for launches that must be refused.
pub fn relaunch(run_id: &str, args: &[&str]) -> RunOutcome {
    build_binaries();
    let out = Command::new(repo_root().join("deploy/run_local.sh"))
        .args(["--no-build", "--run-id", run_id])
        .args(args)
        .output()
        .expect("run_local.sh starts");
    RunOutcome {
        status: out.status,
        dir: repo_root().join("runs").join(run_id),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Start a fresh run (its directory removed first) in the background, stderr piped.
pub fn launch_background(run_id: &str, args: &[&str]) -> Child {
    build_binaries();
    let _ = std::fs::remove_dir_all(repo_root().join("runs").join(run_id));
    Command::new(repo_root().join("deploy/run_local.sh"))
        .args(["--no-build", "--run-id", run_id])
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run_local.sh starts")
}

/// Wait until `done` holds (checked every 50 ms); fails the test after `timeout`.
pub fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Data rows of `metrics/epochs.csv` written so far (0 before the file exists).
pub fn epochs_written(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics/epochs.csv"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// Launch `run_id` with `args` in the background, send its launcher SIGTERM once `epochs` epoch
/// rows are written, and return the launcher's output (it must exit 3, "stopped").
pub fn stop_after_epochs(run_id: &str, args: &[&str], epochs: usize) -> std::process::Output {
    let dir = repo_root().join("runs").join(run_id);
    let child = launch_background(run_id, args);
    wait_for(
        &format!("{epochs} epochs"),
        Duration::from_secs(180),
        || epochs_written(&dir) >= epochs,
    );
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "a stopped run exits 3: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Files in /dev/shm that belong to `run_id` (in the tests' runs directory).
pub fn shm_files(run_id: &str) -> Vec<String> {
    let dir = repo_root().join("runs").join(run_id);
    let prefix = imagine_common::wire::Services::new(run_id, &dir)
        .expect("valid run id")
        .shm_prefix();
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// The pid of the process of run `run` whose command line contains `role` (e.g.
/// `"imagine-learner"`, `"--actor 1"`), the launcher and run_local.sh aside.
pub fn pid_of(run: &str, role: &str) -> Option<u32> {
    let d = std::fs::read_dir("/proc").ok()?;
    for e in d.flatten() {
        let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains(role)
            && cmd.contains(run)
            && !cmd.contains("run_local")
            && !cmd.contains("imagine-launch")
        {
            return e.file_name().to_string_lossy().parse().ok();
        }
    }
    None
}

/// The launch token the launcher gave the roles of run `run` (`--launch`), read from the
/// learner's command line once it runs (waits up to 60 s).
pub fn launch_token_of(run: &str) -> u64 {
    let mut token = None;
    wait_for(
        "the learner's launch token",
        Duration::from_secs(60),
        || {
            token = pid_of(run, "imagine-learner").and_then(|pid| {
                let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
                let args: Vec<String> = cmd
                    .split(|&b| b == 0)
                    .map(|a| String::from_utf8_lossy(a).into_owned())
                    .collect();
                let at = args.iter().position(|a| a == "--launch")?;
                u64::from_str_radix(args.get(at + 1)?, 16).ok()
            });
            token.is_some()
        },
    );
    token.expect("waited")
}

/// Processes whose command line mentions `run_id` (left-overs of a run).
pub fn processes_of(run_id: &str) -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(d) = std::fs::read_dir("/proc") {
        for e in d.flatten() {
            let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            if cmd.contains("imagine-") && cmd.contains(run_id) {
                out.push(cmd);
            }
        }
    }
    out
}

/// The metrics CSV as rows of fields (header first).
pub fn metrics(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("metrics/epochs.csv")).expect("metrics written");
    text.lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

/// Metrics without the wall-clock columns (for determinism comparisons).
pub fn metrics_without_timing(dir: &Path) -> Vec<Vec<String>> {
    metrics_file_without_timing(dir, "epochs.csv")
}

/// A metrics file of the run (`epochs.csv`, `reward.csv`, `reward_goals.csv`) as rows of
/// fields, header first, without the wall-clock and memory columns.
pub fn metrics_file_without_timing(dir: &Path, file: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("metrics").join(file))
        .unwrap_or_else(|e| panic!("metrics/{file}: {e}"));
    let rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let keep: Vec<usize> = rows[0]
        .iter()
        .enumerate()
        .filter(|(_, h)| {
            // Timing and memory differ between identical runs.
            !(h.starts_with("seconds")
                || h.ends_with("per_s")
                || h.ends_with("_seconds")
                || h.ends_with("_mib"))
        })
        .map(|(i, _)| i)
        .collect();
    rows.iter()
        .map(|r| keep.iter().map(|&i| r[i].clone()).collect())
        .collect()
}

/// The number after `key` (e.g. `"published="`) in the last place of `text` that has it.
pub fn last_number(text: &str, key: &str) -> Option<f64> {
    text.rsplit(key)
        .next()
        .filter(|_| text.contains(key))
        .and_then(|t| t.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

/// After a run stopped: no process and no shared-memory file of `run_id` is left.
pub fn assert_nothing_left(run_id: &str) {
    let shm = shm_files(run_id);
    assert!(shm.is_empty(), "shared memory left: {shm:?}");
    let procs = processes_of(run_id);
    assert!(procs.is_empty(), "processes left: {procs:?}");
}

//! Frozen processes (SIGSTOP: a debugger, a paused container, a process stuck in the kernel):
//! nobody exits, so only the waits' deadlines can find them. A frozen actor is named by the
//! learner that waits for its episodes, killed and restarted by the launcher; a frozen learner
//! or reward-trainer makes its peers' waits end (exit 4) and both restart from the checkpoint.
//! Each run ends with the metrics of a run that was never interrupted. The deadlines are
//! `run.peer_timeout_seconds = 8` here (300 s by default).

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use imagine_e2e::{
    assert_nothing_left, epochs_written, launch, launch_background, metrics_without_timing, pid_of,
    repo_root, wait_for,
};

const EPOCHS: &str = "5";

/// The smoke preset with a short peer timeout, as a config file of its own.
fn config() -> &'static PathBuf {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    FILE.get_or_init(|| {
        let smoke = std::fs::read_to_string(repo_root().join("deploy/presets/smoke.toml"))
            .expect("the smoke preset");
        let text = smoke.replacen("[run]\n", "[run]\npeer_timeout_seconds = 8\n", 1);
        assert_ne!(text, smoke, "the smoke preset has a [run] table");
        let path = std::env::temp_dir().join(format!("imagine-freeze-{}.toml", std::process::id()));
        std::fs::write(&path, text).unwrap();
        path
    })
}

/// The metrics of an uninterrupted run of the same config (made once for all the tests).
fn reference() -> &'static Vec<Vec<String>> {
    static ROWS: OnceLock<Vec<Vec<String>>> = OnceLock::new();
    ROWS.get_or_init(|| {
        let run = format!("e2e-freeze-ref-{}", std::process::id());
        let cfg = config().display().to_string();
        let out = launch(&run, &["--config", &cfg, "--epochs", EPOCHS]);
        assert!(out.status.success(), "reference run: {}", out.stderr);
        let rows = metrics_without_timing(&out.dir);
        let _ = std::fs::remove_dir_all(&out.dir);
        rows
    })
}

/// Freeze the process of `role` once an epoch is written and let the run go on; returns the
/// run directory after the run has finished with exit 0.
fn freeze_during_run(run: &str, role: &str) -> PathBuf {
    let cfg = config().display().to_string();
    let child = launch_background(run, &["--config", &cfg, "--epochs", EPOCHS]);
    let dir = repo_root().join("runs").join(run);
    wait_for("the first epoch", Duration::from_secs(120), || {
        epochs_written(&dir) >= 1
    });
    let pid = pid_of(run, role).unwrap_or_else(|| panic!("{role} running"));
    let st = Command::new("kill")
        .args(["-STOP", &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the run did not finish after {role} was frozen: {stderr}"
    );
    // The frozen process is gone (killed, not continued).
    assert!(
        !std::path::Path::new(&format!("/proc/{pid}")).exists()
            || std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .is_ok_and(|s| s.contains(" Z ")),
        "the frozen {role} (pid {pid}) is still there"
    );
    assert_nothing_left(run);
    dir
}

fn log(dir: &std::path::Path, name: &str) -> String {
    std::fs::read_to_string(dir.join("logs").join(name)).unwrap_or_default()
}

#[test]
fn a_frozen_actor_is_named_killed_and_replaced_and_changes_nothing() {
    let expected = reference();
    let run = format!("e2e-freeze-actor-{}", std::process::id());
    let dir = freeze_during_run(&run, "--actor 1");
    let learner = log(&dir, "learner-0.log");
    assert!(
        learner.contains("actor 1 (pid") && learner.contains("killing it"),
        "the learner did not name the frozen actor: {learner}"
    );
    let launcher = log(&dir, "launcher.log");
    assert!(
        launcher.contains("actor 1 exited (killed by SIGKILL); restart 1/"),
        "{launcher}"
    );
    // Only the actor was replaced: the learner and the reward-trainer ran throughout.
    assert!(
        !launcher.contains("of the learner and the reward-trainer from their checkpoints"),
        "{launcher}"
    );
    assert_eq!(&metrics_without_timing(&dir), expected);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_frozen_learner_or_reward_trainer_is_replaced_with_its_partner_and_changes_nothing() {
    let expected = reference();
    for (role, name) in [
        ("imagine-learner", "learner"),
        ("imagine-reward-trainer", "reward-trainer"),
    ] {
        let run = format!("e2e-freeze-{name}-{}", std::process::id());
        let dir = freeze_during_run(&run, role);
        let launcher = log(&dir, "launcher.log");
        assert!(
            launcher.contains("of the learner and the reward-trainer from their checkpoints"),
            "{name}: {launcher}"
        );
        assert_eq!(&metrics_without_timing(&dir), expected, "{name}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

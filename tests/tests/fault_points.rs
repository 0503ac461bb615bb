//! Fault injection at named points of the roles (`imagine_common::fault`): a process killed
//! (SIGKILL) or stopped from outside (SIGTERM) at any of them — before the first checkpoint,
//! mid-epoch, during an evaluation, between the learner's checkpoint file and its manifest,
//! after a journalled cycle, during a reward update, after a reward-trainer checkpoint, in the
//! middle of an actor's cycle, and twice in one run — is restarted by the launcher, and the
//! lock-step run ends with exactly the metrics of an uninterrupted run (timing and memory
//! columns aside). Every case checks that its fault really fired.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use imagine_e2e::{assert_nothing_left, build_binaries, metrics_without_timing, repo_root};

const ARGS: [&str; 6] = ["--preset", "smoke", "--actors", "2", "--epochs", "6"];

/// Run the smoke run with `faults` armed (`point@n:SIGNAL`, marker files added here); returns
/// its directory and the markers.
fn run_with(run: &str, faults: &[&str]) -> (PathBuf, Vec<PathBuf>, String) {
    build_binaries();
    let dir = repo_root().join("runs").join(run);
    let _ = std::fs::remove_dir_all(&dir);
    let marks = std::env::temp_dir().join(format!("imagine-faults-{run}"));
    let _ = std::fs::remove_dir_all(&marks);
    std::fs::create_dir_all(&marks).unwrap();
    let markers: Vec<PathBuf> = (0..faults.len())
        .map(|k| marks.join(format!("fired-{k}")))
        .collect();
    let spec: Vec<String> = faults
        .iter()
        .zip(&markers)
        .map(|(f, m)| format!("{f}:{}", m.display()))
        .collect();
    let mut cmd = Command::new(repo_root().join("deploy/run_local.sh"));
    cmd.args(["--no-build", "--run-id", run])
        .args(ARGS)
        .stdout(Stdio::null());
    if !faults.is_empty() {
        cmd.env("IMAGINE_FAULT", spec.join(";"));
    }
    let out = cmd.output().expect("run_local.sh starts");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{run} did not finish: {stderr}");
    (dir, markers, stderr)
}

fn reference() -> &'static Vec<Vec<String>> {
    static REF: OnceLock<Vec<Vec<String>>> = OnceLock::new();
    REF.get_or_init(|| {
        let (dir, _, _) = run_with(&format!("e2e-fault-ref-{}", std::process::id()), &[]);
        let m = metrics_without_timing(&dir);
        assert_eq!(m.len(), 7, "header + 6 epochs");
        let _ = std::fs::remove_dir_all(&dir);
        m
    })
}

/// Arm `faults`, run, and check: every fault fired, the launcher restarted what died, and the
/// metrics are the uninterrupted run's.
fn survives(name: &str, faults: &[&str], launcher_says: &str) {
    let run = format!("e2e-fault-{name}-{}", std::process::id());
    let (dir, markers, stderr) = run_with(&run, faults);
    for (f, m) in faults.iter().zip(&markers) {
        assert!(m.exists(), "the fault {f} never fired");
    }
    let log = std::fs::read_to_string(dir.join("logs/launcher.log")).unwrap_or_default();
    assert!(
        log.contains(launcher_says),
        "{launcher_says:?} not in launcher.log:\n{log}\n{stderr}"
    );
    assert_eq!(
        &metrics_without_timing(&dir),
        reference(),
        "{name}: metrics differ"
    );
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The launcher's words for a joint restart of the learner and the reward-trainer.
const JOINT: &str = "of the learner and the reward-trainer from their checkpoints";

#[test]
fn learner_killed_in_epoch_0_before_any_checkpoint() {
    survives("l-epoch0", &["learner.cycle@1:KILL"], JOINT);
}

#[test]
fn learner_killed_mid_epoch() {
    survives("l-mid", &["learner.cycle@5:KILL"], JOINT);
}

#[test]
fn learner_sent_sigterm_from_outside_checkpoints_and_is_restarted() {
    survives(
        "l-term",
        &["learner.cycle@4:TERM"],
        "learner exited (status 3, stopped); restart 1/",
    );
}

#[test]
fn learner_killed_during_an_evaluation() {
    survives("l-eval", &["learner.evaluation@2:KILL"], JOINT);
}

#[test]
fn learner_killed_between_its_checkpoint_file_and_the_manifest() {
    survives("l-ckpt", &["learner.checkpoint@3:KILL"], JOINT);
}

#[test]
fn reward_trainer_killed_after_journalling_a_cycle() {
    survives("t-journal", &["trainer.journal@3:KILL"], JOINT);
}

#[test]
fn reward_trainer_killed_during_a_reward_update() {
    survives("t-update", &["trainer.reward-update@2:KILL"], JOINT);
}

#[test]
fn reward_trainer_killed_after_writing_its_checkpoint() {
    survives("t-ckpt", &["trainer.checkpoint@2:KILL"], JOINT);
}

#[test]
fn actor_killed_in_the_middle_of_a_cycle() {
    survives("a-mid", &["actor.episode@7:KILL"], "actor");
}

#[test]
fn repeated_kills_of_every_kind_in_one_run() {
    survives(
        "repeat",
        &[
            "learner.cycle@2:KILL",
            "trainer.journal@6:KILL",
            "actor.episode@9:KILL",
            "learner.checkpoint@4:KILL",
        ],
        JOINT,
    );
}

//! Reliability: a killed actor is restarted and the run finishes with the same metrics (episodes
//! depend only on the cycle and slot, so a restart changes nothing); a killed learner or
//! reward-trainer restarts with the other from their checkpoints and changes nothing either;
//! stale shared memory of a crashed run does not block a restart.

use std::process::Command;
use std::time::{Duration, Instant};

use imagine_e2e::{
    assert_nothing_left, build_binaries, metrics, metrics_without_timing, pid_of, repo_root,
    shm_files,
};

fn launch_bg(run: &str, epochs: &str) -> std::process::Child {
    build_binaries();
    let _ = std::fs::remove_dir_all(repo_root().join("runs").join(run));
    Command::new(repo_root().join("deploy/run_local.sh"))
        .args([
            "--no-build",
            "--preset",
            "smoke",
            "--actors",
            "2",
            "--epochs",
            epochs,
            "--run-id",
            run,
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("launcher starts")
}

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(t.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn killed_actor_is_restarted_and_changes_nothing() {
    let run = format!("e2e-kill-actor-{}", std::process::id());
    let reference = format!("e2e-kill-ref-{}", std::process::id());
    // Kill actor 1 once the first epoch is done.
    let dir = kill_during_run(&run, "--actor 1", 1, "restart 1/");
    assert_eq!(metrics(&dir).len(), 7, "all 6 epochs written");
    // The same run without a kill gives the same metrics.
    let mut r = launch_bg(&reference, "6");
    assert!(r.wait().unwrap().success());
    let rdir = repo_root().join("runs").join(&reference);
    assert_eq!(metrics_without_timing(&dir), metrics_without_timing(&rdir));
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&rdir);
}

/// Kill the process whose command line has `role` in a 6-epoch smoke run once `epochs_done`
/// epochs are written; the run must finish, and the launcher log must say `launcher_says`.
/// Returns the run directory.
fn kill_during_run(
    run: &str,
    role: &str,
    epochs_done: usize,
    launcher_says: &str,
) -> std::path::PathBuf {
    let child = launch_bg(run, "6");
    let dir = repo_root().join("runs").join(run);
    wait_for("a checkpoint", Duration::from_secs(120), || {
        dir.join("checkpoints/manifest.json").exists()
            && std::fs::read_to_string(dir.join("metrics/epochs.csv"))
                .is_ok_and(|t| t.lines().count() > epochs_done)
    });
    let pid = pid_of(run, role).unwrap_or_else(|| panic!("{role} running"));
    Command::new("kill")
        .args(["-KILL", &pid.to_string()])
        .status()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "run did not finish after {role} was killed: {stderr}"
    );
    let launcher = std::fs::read_to_string(dir.join("logs/launcher.log")).unwrap_or_default();
    assert!(
        launcher.contains(launcher_says),
        "{launcher_says:?} not in the launcher log: {launcher}"
    );
    assert_nothing_left(run);
    dir
}

/// What the launcher logs when it restarts the learner and the reward-trainer together.
const JOINT: &str = "of the learner and the reward-trainer from their checkpoints";

/// A killed learner or reward-trainer: both restart from their checkpoints of the same epoch,
/// and the lock-step run ends with exactly the metrics of a run that was never interrupted.
#[test]
fn killed_learner_or_reward_trainer_resumes_and_changes_nothing() {
    let pid = std::process::id();
    let reference = format!("e2e-resume-ref-{pid}");
    let mut r = launch_bg(&reference, "6");
    assert!(r.wait().unwrap().success());
    let rdir = repo_root().join("runs").join(&reference);
    let expected = metrics_without_timing(&rdir);
    assert_eq!(expected.len(), 7);

    let dir = kill_during_run(
        &format!("e2e-kill-learner-{pid}"),
        "imagine-learner",
        2,
        JOINT,
    );
    let learner = std::fs::read_to_string(dir.join("logs/learner-0.log")).unwrap();
    assert!(
        learner.contains("resumed from checkpoint"),
        "the learner did not resume"
    );
    let trainer = std::fs::read_to_string(dir.join("logs/reward-trainer-0.log")).unwrap();
    assert!(
        trainer.contains("resumed from"),
        "the reward-trainer did not resume"
    );
    assert_eq!(metrics_without_timing(&dir), expected, "killed learner");
    let _ = std::fs::remove_dir_all(&dir);

    let dir = kill_during_run(
        &format!("e2e-kill-trainer-{pid}"),
        "imagine-reward-trainer",
        3,
        JOINT,
    );
    let trainer = std::fs::read_to_string(dir.join("logs/reward-trainer-0.log")).unwrap();
    assert!(
        trainer.contains("resumed from"),
        "the reward-trainer did not resume"
    );
    assert_eq!(
        metrics_without_timing(&dir),
        expected,
        "killed reward-trainer"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&rdir);
}

#[test]
fn stale_shared_memory_does_not_block_a_restart() {
    let run = format!("e2e-stale-{}", std::process::id());
    // Fake a crashed run: files under the run's prefix and root.
    let dir = imagine_e2e::repo_root().join("runs").join(&run);
    std::fs::create_dir_all(&dir).unwrap();
    let s = imagine_common::wire::Services::new(&run, &dir).unwrap();
    std::fs::write(format!("/dev/shm/{}stale_node", s.shm_prefix()), b"x").unwrap();
    std::fs::create_dir_all(format!("{}nodes", s.ipc_root())).unwrap();
    let out = imagine_e2e::launch(&run, &["--preset", "smoke", "--actors", "1"]);
    assert!(out.status.success(), "{}", out.stderr);
    assert!(shm_files(&run).is_empty());
    let _ = std::fs::remove_dir_all(&out.dir);
}

/// Two runs of one id in two runs directories (two checkouts, a sweep next to a manual run) at
/// the same time: each has shared-memory names of its own, so neither removes, joins or stops
/// the other, and both end with the metrics of the same seed.
#[test]
fn one_run_id_in_two_runs_directories_runs_twice_side_by_side() {
    build_binaries();
    let run = format!("e2e-twin-{}", std::process::id());
    let base = repo_root().join("runs").join(format!("{run}-dirs"));
    let _ = std::fs::remove_dir_all(&base);
    let start = |side: &str| {
        Command::new(repo_root().join("deploy/run_local.sh"))
            .args([
                "--no-build",
                "--preset",
                "smoke",
                "--epochs",
                "4",
                "--run-id",
                &run,
            ])
            .arg("--runs-dir")
            .arg(base.join(side))
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("launcher starts")
    };
    let a = start("a");
    // The second starts while the first runs.
    wait_for("the first run's learner", Duration::from_secs(60), || {
        base.join("a")
            .join(&run)
            .join("logs/learner-0.log")
            .exists()
    });
    let b = start("b");
    for (side, child) in [("a", a), ("b", b)] {
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "run {side}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let log =
            std::fs::read_to_string(base.join(side).join(&run).join("logs/launcher.log")).unwrap();
        assert!(
            !log.contains("shared-memory entries of an earlier launch") && !log.contains("restart"),
            "run {side}: {log}"
        );
    }
    let (ma, mb) = (
        metrics_without_timing(&base.join("a").join(&run)),
        metrics_without_timing(&base.join("b").join(&run)),
    );
    assert_eq!(ma.len(), 5, "4 epochs and the header");
    assert_eq!(ma, mb);
    let _ = std::fs::remove_dir_all(&base);
}

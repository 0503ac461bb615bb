//! Learning check: the policy, trained by the full system (actors, learner, reward-trainer over
//! iceoryx2, with the learned reward function), reaches SR ≥ 0.8 on the 9 Go goals. The run uses
//! the `learn-go` preset and stops as soon as an epoch's evaluation (3 episodes per train goal)
//! gets there; it fails if the preset's 60 epochs or 15 minutes run out first. The run is
//! deterministic for a given seed, build and CPU, so the curve repeats there; over 15–20 seeds
//! per update path the epoch ranged from 11 to 39, so the epoch budget is the margin (the
//! measured epochs and seconds: docs/results.md#learning-2026-12-15 and #learning-2026-12-16).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use imagine_e2e::{build_binaries, metrics, repo_root};

#[test]
fn policy_masters_the_go_goals() {
    build_binaries();
    let run = format!("e2e-learn-go-{}", std::process::id());
    let dir = repo_root().join("runs").join(&run);
    let _ = std::fs::remove_dir_all(&dir);
    let mut child = Command::new(repo_root().join("deploy/run_local.sh"))
        .args([
            "--no-build",
            "--preset",
            "learn-go",
            "--seed",
            "1",
            "--run-id",
            &run,
        ])
        .stderr(Stdio::null())
        .spawn()
        .expect("launcher starts");
    let start = Instant::now();
    let mut curve = Vec::new();
    let mut reached = None;
    while start.elapsed() < Duration::from_secs(15 * 60) {
        std::thread::sleep(Duration::from_secs(2));
        if let Ok(text) = std::fs::read_to_string(dir.join("metrics/epochs.csv"))
            && !text.is_empty()
        {
            let m = metrics(&dir);
            let col = m[0].iter().position(|h| h == "sr_train_go").unwrap();
            curve = m[1..].iter().map(|r| r[col].clone()).collect();
            if let Some(e) = curve
                .iter()
                .position(|v| v.parse::<f64>().unwrap_or(0.0) >= 0.8)
            {
                reached = Some(e);
                break;
            }
        }
        if child.try_wait().unwrap().is_some() {
            break;
        }
    }
    // Stop the run (the launcher cleans up on SIGTERM) and wait for it.
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let _ = child.wait();
    eprintln!(
        "SR on Go goals per epoch: {curve:?} ({:.0} s)",
        start.elapsed().as_secs_f64()
    );
    assert!(
        reached.is_some(),
        "SR on the Go goals never reached 0.8: {curve:?} after {:.0} s",
        start.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

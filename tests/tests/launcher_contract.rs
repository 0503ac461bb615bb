//! The role side of docs/processes.md as the launcher sees it end to end. NOT in the default
//! test run (`test = false` in tests/Cargo.toml) until the roles implement it; run it with
//! `cargo test --release -p imagine-e2e --test launcher_contract`.
//!
//! - On SIGTERM the learner checkpoints at its next cycle boundary and exits 3 (STOPPED); the
//!   other roles stop without needing SIGKILL.
//! - `checkpoints/manifest.json` names the checkpoint, and its `epoch` is the epoch the
//!   launcher reports ("stopped at epoch E of N").
//! - The resumed run ends with the metrics of an uninterrupted one.

use imagine_e2e::{
    assert_nothing_left, launch_background, metrics_without_timing, relaunch, repo_root,
    stop_after_epochs,
};

const ARGS: [&str; 6] = ["--preset", "smoke", "--actors", "2", "--epochs", "12"];

#[test]
fn sigterm_makes_the_learner_checkpoint_and_exit_3_and_the_manifest_names_the_epoch() {
    let pid = std::process::id();
    let reference = format!("e2e-contract-ref-{pid}");
    let out = launch_background(&reference, &ARGS)
        .wait_with_output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rdir = repo_root().join("runs").join(&reference);
    let expected = metrics_without_timing(&rdir);

    let run = format!("e2e-contract-term-{pid}");
    let dir = repo_root().join("runs").join(&run);
    let out = stop_after_epochs(&run, &ARGS, 2);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let log = std::fs::read_to_string(dir.join("logs/launcher.log")).unwrap();
    assert!(
        log.contains("learner exited (status 3, stopped) after the stop request"),
        "the learner did not exit STOPPED: {log}"
    );
    assert!(!log.contains("SIGKILL"), "a role needed SIGKILL: {log}");
    let manifest: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("checkpoints/manifest.json")).expect("manifest.json written"),
    )
    .expect("manifest.json is JSON");
    let epoch = manifest["epoch"].as_u64().expect("manifest epoch");
    let learner = manifest["learner"].as_str().expect("manifest learner");
    assert!(
        dir.join("checkpoints").join(learner).exists(),
        "{learner} missing"
    );
    let last = stderr.lines().last().unwrap();
    assert!(
        last.starts_with(&format!("stopped at epoch {epoch} of 12; resume with ")),
        "{last}"
    );

    let resumed = relaunch(&run, &["--resume"]);
    assert!(resumed.status.success(), "{}", resumed.stderr);
    assert_eq!(metrics_without_timing(&dir), expected);
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&rdir);
}

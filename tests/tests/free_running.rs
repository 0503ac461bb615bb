//! End to end: the free-running schedule on the `smoke` preset with 2 actors. Actors run
//! without waiting for the learner, the learner takes cycles of received episodes and keeps
//! the update-to-episode ratio, the reward-trainer retrains in a background thread.

use imagine_e2e::{launch, metrics, processes_of, shm_files};

/// The number after `key=` in the last line of `text` that has it.
fn last_number(text: &str, key: &str) -> Option<f64> {
    text.rsplit(key)
        .next()
        .and_then(|t| t.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

#[test]
fn free_running_smoke_run_trains_and_stops_cleanly() {
    let run = format!("e2e-free-{}", std::process::id());
    let out = launch(
        &run,
        &["--preset", "smoke", "--actors", "2", "--free-running"],
    );
    assert!(out.status.success(), "run failed: {}", out.stderr);
    let d = &out.dir;
    let config = std::fs::read_to_string(d.join("config.toml")).unwrap();
    assert!(config.contains("schedule = \"free_running\""), "{config}");
    let m = metrics(d);
    assert_eq!(m.len(), 1 + 3, "header + 3 epochs");
    let col = |name: &str| m[0].iter().position(|h| h == name).unwrap();
    // The learner stores whole cycles of 12: 2 cycles per epoch.
    assert_eq!(m[3][col("episodes")], "72");
    // 4 updates per cycle from epoch 1 (first_update_epoch), as in lock-step: the ratio holds.
    assert_eq!(m[3][col("updates")], "16");
    let log = |f: &str| std::fs::read_to_string(d.join("logs").join(f)).unwrap();
    let mut published = 0.0;
    for a in ["actor-0.log", "actor-1.log"] {
        let text = log(a);
        let n = last_number(&text, "published=")
            .unwrap_or_else(|| panic!("{a} did not report its episode count"));
        assert!(n > 0.0, "{a} published nothing");
        assert!(text.contains("evaluation done"), "{a} ran no evaluation");
        published += n;
    }
    let learner = log("learner-0.log");
    let skipped = last_number(&learner, "episodes_skipped=").expect("skipped count logged");
    // Everything the actors published was either stored, skipped or still in flight at the end.
    assert!(
        published >= 72.0 + skipped,
        "{published} published, {skipped} skipped"
    );
    assert!(learner.contains("training finished epochs=3"));
    assert!(learner.contains("reward model loaded version=1"));
    let trainer = log("reward-trainer-0.log");
    assert!(trainer.contains("reward update started in the background"));
    assert!(trainer.contains("reward function updated"));
    // The checkpoint directory doubles as a `playground --checkpoint` directory: the policy of
    // the last epoch can be watched.
    let gif_dir = d.join("watch");
    let render =
        std::process::Command::new(imagine_e2e::repo_root().join("target/release/playground"))
            .args(["render", "--checkpoint"])
            .arg(d.join("checkpoints"))
            .args(["--goal", "Grow any tree", "--out"])
            .arg(&gif_dir)
            .output()
            .unwrap();
    assert!(
        render.status.success(),
        "{}",
        String::from_utf8_lossy(&render.stderr)
    );
    let gif = std::fs::read(gif_dir.join("episode.gif")).unwrap();
    assert_eq!(&gif[..3], b"GIF");
    assert!(gif_dir.join("frame_050.png").exists());
    assert!(
        shm_files(&run).is_empty(),
        "shared memory left: {:?}",
        shm_files(&run)
    );
    assert!(
        processes_of(&run).is_empty(),
        "processes left: {:?}",
        processes_of(&run)
    );
    let _ = std::fs::remove_dir_all(d);
}

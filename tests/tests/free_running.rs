//! End to end: the free-running schedule on the `smoke` preset with 2 actors. Actors run
//! without waiting for the learner, the learner takes cycles of received episodes and keeps
//! the update-to-episode ratio, the reward-trainer retrains in a background thread.

use imagine_e2e::{assert_nothing_left, last_number, launch, metrics};

#[test]
fn free_running_smoke_run_trains_and_stops_cleanly() {
    let run = format!("e2e-free-{}", std::process::id());
    let out = launch(
        &run,
        &[
            "--preset",
            "smoke",
            "--actors",
            "2",
            "--epochs",
            "8",
            "--free-running",
        ],
    );
    assert!(out.status.success(), "run failed: {}", out.stderr);
    let d = &out.dir;
    let config = std::fs::read_to_string(d.join("config.toml")).unwrap();
    assert!(config.contains("schedule = \"free_running\""), "{config}");
    let m = metrics(d);
    assert_eq!(m.len(), 1 + 8, "header + 8 epochs");
    let col = |name: &str| m[0].iter().position(|h| h == name).unwrap();
    // The learner stores whole cycles of 12: 2 cycles per epoch.
    assert_eq!(m[8][col("episodes")], "192");
    // 4 updates per cycle from epoch 1 (first_update_epoch), as in lock-step: the ratio holds.
    assert_eq!(m[8][col("updates")], "56");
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
        published >= 192.0 + skipped,
        "{published} published, {skipped} skipped"
    );
    assert!(learner.contains("training finished epochs=8"));
    // Before its last evaluation the learner waits for the reward updates of the run's epochs
    // (due at epochs 0, 2, 4, 6; one falling due while another runs is skipped), so however the
    // timing went, the run ends with the trainer's newest reward function.
    let trainer = log("reward-trainer-0.log");
    assert!(trainer.contains("reward update started in the background"));
    let updated = trainer.matches("reward function updated").count();
    assert!(updated >= 1, "no background reward update finished");
    let settled = learner
        .lines()
        .find(|l| l.contains("reward function settled"))
        .expect("the learner did not wait for the reward updates");
    let loaded = last_number(settled, "version=").unwrap();
    assert_eq!(loaded, updated as f64, "{settled}");
    assert_eq!(last_number(settled, "updates=").unwrap(), updated as f64);
    // Updates for epochs beyond the run's last would reach no one: none is started.
    for l in trainer
        .lines()
        .filter(|l| l.contains("started in the background"))
    {
        let e = last_number(l, "epoch=").unwrap();
        assert!(e < 8.0, "{l}");
    }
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
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(d);
}

//! End to end: 2 actors + learner + reward-trainer on the `smoke` preset, launched by
//! `deploy/run_local.sh` exactly as a user would.

use imagine_e2e::{launch, metrics, processes_of, shm_files};

#[test]
fn smoke_run_with_two_actors_learns_nothing_but_does_everything() {
    let run = format!("e2e-smoke-{}", std::process::id());
    let out = launch(&run, &["--preset", "smoke", "--actors", "2"]);
    assert!(out.status.success(), "run failed: {}", out.stderr);
    let d = &out.dir;
    // One log file per process.
    for f in [
        "learner-0.log",
        "reward-trainer-0.log",
        "actor-0.log",
        "actor-1.log",
    ] {
        let p = d.join("logs").join(f);
        assert!(
            p.exists() && std::fs::metadata(&p).unwrap().len() > 0,
            "{f} missing or empty"
        );
    }
    assert!(d.join("config.toml").exists());
    assert!(d.join("checkpoints/learner.bin").exists());
    // Metrics: one row per epoch, policy updates happened from epoch 1.
    let m = metrics(d);
    assert_eq!(m.len(), 1 + 3, "header + 3 epochs");
    let col = |name: &str| m[0].iter().position(|h| h == name).unwrap();
    assert_eq!(m[3][col("episodes")], "72");
    assert!(m[3][col("updates")].parse::<u64>().unwrap() > 0);
    assert!(
        m[3][col("reward_updates")].parse::<u64>().unwrap() >= 2,
        "reward updated twice"
    );
    assert!(m[3][col("known_goals")].parse::<u64>().unwrap() > 0);
    // Episodes came from both actors, the policy version advanced, the reward update reached
    // the learner.
    let log = |f: &str| std::fs::read_to_string(d.join("logs").join(f)).unwrap();
    for a in ["actor-0.log", "actor-1.log"] {
        let text = log(a);
        let published: u64 = text
            .rsplit("published=")
            .next()
            .and_then(|t| t.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{a} did not report its episode count"));
        // 72 episodes in 6 cycles, slot k to actor k mod 2: 36 each.
        assert_eq!(published, 36, "{a}");
        assert!(text.contains("evaluation done"), "{a} ran no evaluation");
    }
    let learner = log("learner-0.log");
    assert!(
        learner.contains("reward model loaded version=1"),
        "learner saw reward update 1"
    );
    assert!(learner.contains("training finished epochs=3"));
    // Nothing left behind.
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

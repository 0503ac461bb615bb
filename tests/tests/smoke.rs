//! End to end: 2 actors + learner + reward-trainer on the `smoke` preset, launched by
//! `deploy/run_local.sh` exactly as a user would.

use imagine_e2e::{assert_nothing_left, last_number, launch, metrics};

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
    // The checkpoint: the manifest names the learner's file of the last cycle.
    let manifest = std::fs::read_to_string(d.join("checkpoints/manifest.json")).unwrap();
    assert!(
        manifest.contains("\"epoch\": 3") && manifest.contains("learner-6.bin"),
        "{manifest}"
    );
    assert!(d.join("checkpoints/learner-6.bin").exists());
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
    // The appended columns, in the order the report tool reads them.
    let header = std::fs::read_to_string(d.join("metrics/epochs.csv")).unwrap();
    let header = header.lines().next().unwrap();
    assert!(
        header.ends_with(
            ",epoch_seconds,wall_seconds,imagination_active,known_train,known_test,known_other,\
imagined_train,imagined_test,imagined_other,imagined_coverage,imagined_precision,\
reward_f1_zs_test,reward_f1_zs_type1,reward_f1_zs_type2,reward_f1_zs_type3,reward_f1_zs_type4,\
reward_f1_zs_type5,adapt_water,adapt_food,policy_lag_mean,episodes_skipped,learner_peak_rss_mib"
        ),
        "{header}"
    );
    assert!(m.iter().all(|r| r.len() == m[0].len()), "ragged rows");
    // Imagination starts from epoch 0, which the code shifts to epoch 2 (spec §7.8); the test
    // goals are evaluated at epoch 0 (test_every 2: epochs 0, 2, …, as the authors' periodic
    // checkpoints) and at the last epoch (2), so the test-set measures are in those rows only.
    assert_eq!(m[1][col("imagination_active")], "0");
    assert_eq!(m[3][col("imagination_active")], "1");
    assert!(
        !m[1][col("adapt_water")].is_empty(),
        "epoch 0 evaluates the test goals"
    );
    assert!(m[2][col("reward_f1_zs_test")].is_empty());
    assert!(m[2][col("adapt_water")].is_empty());
    assert!(m[2][col("sr_test")].is_empty());
    assert!(
        !m[3][col("adapt_water")].is_empty(),
        "the last epoch evaluates the test goals"
    );
    // The zero-shot F1 needs a test goal with a positive final state, which an untrained agent
    // may not produce; the learner logs it either way.
    assert!(
        std::fs::read_to_string(d.join("logs/learner-0.log"))
            .unwrap()
            .contains("zero-shot reward F1 states=255 "),
        "no zero-shot F1 on the 191 + 64 final states"
    );
    let wall: Vec<f64> = m[1..]
        .iter()
        .map(|r| r[col("wall_seconds")].parse().unwrap())
        .collect();
    assert!(wall.windows(2).all(|w| w[1] > w[0]), "{wall:?}");
    // The reward-trainer's files: the smoke preset updates the reward after epochs 0 and 2.
    let read = |f: &str| std::fs::read_to_string(d.join("metrics").join(f)).unwrap();
    let reward = read("reward.csv");
    let mut lines = reward.lines();
    assert_eq!(
        lines.next(),
        Some(
            "update,epoch,episodes,memory_states,f1_train,f1_test,f1_type1,f1_type2,f1_type3,\
f1_type4,f1_type5,epochs_trained,best_epoch,seconds"
        )
    );
    assert!(lines.count() >= 1, "no reward update row");
    let goals = read("reward_goals.csv");
    assert!(goals.starts_with("update,episodes,goal,split,type,f1,positives,negatives\n"));
    assert!(goals.lines().count() > 255, "one row per goal and update");
    // TensorBoard: one non-empty event file per role.
    for role in ["learner", "reward-trainer"] {
        let dir = d.join("tensorboard").join(role);
        let files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .flatten()
            .filter(|e| {
                e.file_name()
                    .to_string_lossy()
                    .starts_with("events.out.tfevents.")
                    && e.metadata().is_ok_and(|m| m.len() > 100)
            })
            .collect();
        assert_eq!(files.len(), 1, "{role}: {files:?}");
    }
    // Episodes came from both actors, the policy version advanced, the reward update reached
    // the learner.
    let log = |f: &str| std::fs::read_to_string(d.join("logs").join(f)).unwrap();
    for a in ["actor-0.log", "actor-1.log"] {
        let text = log(a);
        let published = last_number(&text, "published=")
            .unwrap_or_else(|| panic!("{a} did not report its episode count"));
        // 72 episodes in 6 cycles, slot k to actor k mod 2: 36 each.
        assert_eq!(published, 36.0, "{a}");
        assert!(text.contains("evaluation done"), "{a} ran no evaluation");
    }
    let learner = log("learner-0.log");
    assert!(
        learner.contains("reward model loaded version=1"),
        "learner saw reward update 1"
    );
    assert!(learner.contains("training finished epochs=3"));
    // The host kernels are the CPU default (learner.host_kernels, docs/networks.md).
    assert!(
        learner.contains("host_kernels=true"),
        "the default DDPG path on the CPU is the host kernels"
    );
    // … in one pass, as the smoke preset asks (learner.grad_shards, default 6: docs/networks.md,
    // "The DDPG update").
    assert!(
        learner.contains("grad_shards=1"),
        "the host kernels run the preset's one pass over each update's batch"
    );
    // The last lines: the final rates and wall time of epochs.csv, then the commands to run
    // next, which must work as printed.
    let tail: Vec<&str> = out.stderr.lines().rev().take(4).collect();
    let [render, report, rates, finished] = tail[..] else {
        panic!("fewer than 4 lines: {}", out.stderr)
    };
    assert!(
        finished.starts_with(&format!("run {run} finished: metrics in ")),
        "{}",
        out.stderr
    );
    let num = |c: &str| m[3][col(c)].parse::<f64>().unwrap();
    let (sr_train, sr_test) = (num("sr_train"), num("sr_test"));
    assert!(
        rates.starts_with(&format!(
            "  epoch 2: SR_train {sr_train:.3}, SR_test {sr_test:.3}; wall time "
        )),
        "{rates}"
    );
    if wall[2] < 59.9 {
        assert!(rates.ends_with(&format!(" {:.1} s", wall[2])), "{rates}");
    }
    let words: Vec<&str> = report.split_whitespace().collect();
    assert_eq!(words.len(), 3, "{report}");
    assert_eq!(words[0], "next:", "{report}");
    assert!(words[1].ends_with("deploy/report"), "{report}");
    let st = std::process::Command::new(words[1])
        .arg(words[2])
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "{report}");
    assert!(d.join("report.md").exists(), "{report}");
    let (bin, rest) = render.trim().split_once(" render --checkpoint ").unwrap();
    let (ckpt, rest) = rest.split_once(" --goal \"").unwrap();
    let (goal, watch) = rest.split_once("\" --out ").unwrap();
    let st = std::process::Command::new(bin)
        .args([
            "render",
            "--checkpoint",
            ckpt,
            "--goal",
            goal,
            "--out",
            watch,
        ])
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "{render}");
    assert!(
        std::path::Path::new(watch).join("episode.gif").exists(),
        "{render}"
    );
    // Nothing left behind.
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(d);
}

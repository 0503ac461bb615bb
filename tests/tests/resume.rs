//! End to end, `--resume` trusts nothing it reads: a run stopped by SIGTERM whose `epochs.csv`
//! lost a row, or whose `reward.csv` was deleted, is refused (exit 2) with one line naming the
//! file and the first bad row, and leaves the file as it was; put back, the same run resumes
//! to exactly the metrics files of an uninterrupted run, and every row's timing columns count
//! one span.

use std::path::Path;

use imagine_e2e::{
    assert_nothing_left, launch, metrics, metrics_file_without_timing, relaunch, repo_root,
    stop_after_epochs,
};

const ARGS: [&str; 6] = ["--preset", "smoke", "--actors", "2", "--epochs", "12"];

/// The metrics files a resumed run must end with exactly as an uninterrupted one.
const FILES: [&str; 3] = ["epochs.csv", "reward.csv", "reward_goals.csv"];

/// `--resume` of `run` is refused (exit 2) and the launcher's last line holds `want`.
fn refused(run: &str, want: &str) {
    let out = relaunch(run, &["--resume"]);
    assert_eq!(out.status.code(), Some(2), "{}", out.stderr);
    let last = out.stderr.lines().last().unwrap_or_default();
    assert!(
        last.contains(want),
        "{want:?} not in the last line: {}",
        out.stderr
    );
    assert_nothing_left(run);
}

/// Column `name` of every row of `epochs.csv`, as numbers.
fn column(rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let k = rows[0].iter().position(|h| h == name).expect(name);
    rows[1..]
        .iter()
        .map(|r| r[k].parse().expect(name))
        .collect()
}

#[test]
fn resume_refuses_damaged_metrics_and_an_intact_one_ends_as_an_uninterrupted_run() {
    let pid = std::process::id();
    let reference = launch(&format!("e2e-resume-ref-{pid}"), &ARGS);
    assert!(reference.status.success(), "{}", reference.stderr);
    let expected: Vec<_> = FILES
        .iter()
        .map(|f| metrics_file_without_timing(&reference.dir, f))
        .collect();
    assert_eq!(expected[0].len(), 13, "12 epochs");
    assert!(expected[1].len() > 2, "more than one reward update");

    let run = format!("e2e-resume-damaged-{pid}");
    stop_after_epochs(&run, &ARGS, 3);
    let dir = repo_root().join("runs").join(&run);
    // As the launcher names the run directory.
    let shown = dir.canonicalize().unwrap();
    let file = |name: &str| dir.join("metrics").join(name);

    // Epoch 1's row lost: [0 2 …].
    let epochs = std::fs::read_to_string(file("epochs.csv")).unwrap();
    let mut lines: Vec<&str> = epochs.lines().collect();
    assert!(lines.len() >= 4, "{epochs}");
    lines.remove(2);
    let damaged = lines.join("\n") + "\n";
    std::fs::write(file("epochs.csv"), &damaged).unwrap();
    refused(
        &run,
        &format!(
            "{}/metrics/epochs.csv (row 2): expected epoch 1, found epoch 2",
            shown.display()
        ),
    );
    assert_eq!(
        std::fs::read_to_string(file("epochs.csv")).unwrap(),
        damaged,
        "a refused file is left as it was"
    );
    std::fs::write(file("epochs.csv"), &epochs).unwrap();

    // reward.csv deleted: the checkpoint has reward update 1 (after epoch 0).
    let reward = std::fs::read(file("reward.csv")).unwrap();
    std::fs::remove_file(file("reward.csv")).unwrap();
    refused(
        &run,
        &format!(
            "{}/metrics/reward.csv (row 1): expected update 1, found no file",
            shown.display()
        ),
    );
    std::fs::write(file("reward.csv"), &reward).unwrap();

    let resumed = relaunch(&run, &["--resume"]);
    assert!(resumed.status.success(), "{}", resumed.stderr);
    for (f, want) in FILES.iter().zip(&expected) {
        assert_eq!(&metrics_file_without_timing(&dir, f), want, "{f}");
    }
    // Every row's timing columns count one span: the phases fit in the epoch's seconds (6
    // decimals each), the interrupted epoch's too.
    let rows = metrics(&dir);
    let epoch_seconds = column(&rows, "epoch_seconds");
    let phases = ["rollout", "trainer", "store", "update", "eval"];
    for (e, total) in epoch_seconds.iter().enumerate() {
        let sum: f64 = phases
            .iter()
            .map(|p| column(&rows, &format!("seconds_{p}"))[e])
            .sum();
        assert!(
            sum <= total + 1e-4,
            "epoch {e}: phases {sum} s, epoch {total} s"
        );
    }
    assert_nothing_left(&run);
    for d in [&dir, &reference.dir] {
        remove(d);
    }
}

fn remove(dir: &Path) {
    let _ = std::fs::remove_dir_all(dir);
}

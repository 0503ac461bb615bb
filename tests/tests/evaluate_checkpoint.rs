//! `playground evaluate --checkpoint runs/<id>/checkpoints` is the learner's evaluation: on a
//! real run (smoke preset, 2 actors, launched by `deploy/run_local.sh`) it prints the success
//! rates and the behavioural adaptation of the epoch row its checkpoint closes, cell for cell
//! as `metrics/epochs.csv` has them; a checkpoint inside an epoch is refused.

use std::path::Path;
use std::process::{Command, Output};

use imagine_e2e::{assert_nothing_left, launch, metrics, repo_root};

/// The evaluation's columns of an epoch row.
const COLUMNS: [&str; 12] = [
    "sr_train",
    "sr_test",
    "sr_test_type1",
    "sr_test_type2",
    "sr_test_type3",
    "sr_test_type4",
    "sr_test_type5",
    "sr_train_go",
    "sr_train_grasp",
    "sr_train_grow",
    "adapt_water",
    "adapt_food",
];

fn playground(args: &[&str], checkpoint: &Path) -> Output {
    Command::new(repo_root().join("target/release/playground"))
        .args(["evaluate", "--quiet", "--checkpoint"])
        .arg(checkpoint)
        .args(args)
        .output()
        .expect("playground runs")
}

/// Launch a run, evaluate its checkpoint with `playground evaluate`, and check that the
/// checkpoint closes epoch `last` and that the 12 cells equal that row's, in the JSON report
/// and on stdout. Returns the run directory.
fn reproduces_the_last_row(run: &str, args: &[&str], last: usize) -> std::path::PathBuf {
    let out = launch(run, args);
    assert!(out.status.success(), "run failed: {}", out.stderr);
    let d = out.dir;
    let ck = d.join("checkpoints");
    let json = d.join("eval.json");
    let o = playground(&["--json", json.to_str().unwrap()], &ck);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    // The last epoch evaluates the train and the test goals once each (smoke: 1 episode per
    // goal).
    assert_eq!(report["epoch"], last, "{report}");
    assert_eq!(report["episodes"], 191 + 64);
    let m = metrics(&d);
    assert_eq!(m.len(), last + 2, "header + {} epochs", last + 1);
    let col = |name: &str| m[0].iter().position(|h| h == name).unwrap();
    let row = &m[last + 1];
    assert_eq!(row[col("epoch")], last.to_string());
    for c in COLUMNS {
        let printed = report["row"][c]
            .as_str()
            .unwrap_or_else(|| panic!("{c} missing in {report}"));
        assert_eq!(printed, row[col(c)], "{c}: playground vs epochs.csv");
    }
    // The same cells on stdout, under the epochs.csv names.
    let lines: Vec<&str> = stdout.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with("epoch,sr_train,"))
        .unwrap_or_else(|| panic!("no row header in {stdout}"));
    let names: Vec<&str> = lines[at].split(',').collect();
    let cells: Vec<&str> = lines[at + 1].split(',').collect();
    assert_eq!(names.len(), 1 + COLUMNS.len(), "{}", lines[at]);
    for (n, v) in names.iter().zip(&cells) {
        assert_eq!(*v, row[col(n)], "{n} on stdout");
    }
    // The compared cells are numbers, not empty cells that would match trivially.
    for c in ["sr_train", "sr_test", "adapt_water"] {
        assert!(!row[col(c)].is_empty(), "{c} empty in the row");
    }
    d
}

#[test]
fn playground_evaluate_reproduces_the_checkpoints_epoch_row() {
    let run = format!("e2e-eval-{}", std::process::id());
    let d = reproduces_the_last_row(&run, &["--preset", "smoke", "--actors", "2"], 2);
    let ck = d.join("checkpoints");

    // The run's config fixes the evaluation: overriding it is refused.
    let o = playground(&["--seed", "3"], &ck);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--seed: a run's checkpoint is evaluated with its config"),
        "{err}"
    );

    // A checkpoint inside an epoch (what a stopped run leaves) holds networks no row
    // evaluated: refused with one line naming the manifest.
    let copy = d.join("mid-epoch");
    std::fs::create_dir_all(copy.join("checkpoints")).unwrap();
    std::fs::copy(d.join("config.toml"), copy.join("config.toml")).unwrap();
    for f in ["actor.bpk", "encoder.bpk"] {
        std::fs::copy(ck.join(f), copy.join("checkpoints").join(f)).unwrap();
    }
    let manifest = std::fs::read_to_string(ck.join("manifest.json")).unwrap();
    let mut mf: serde_json::Value = serde_json::from_str(&manifest).unwrap();
    mf["cycle"] = serde_json::json!(mf["cycle"].as_u64().unwrap() - 1);
    std::fs::write(copy.join("checkpoints/manifest.json"), mf.to_string()).unwrap();
    let o = playground(&[], &copy.join("checkpoints"));
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("manifest.json: the checkpoint is at cycle 5 of epoch 3"),
        "{err}"
    );
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(d);
}

/// Free-running with 3 actors (other shares of the jobs, other batches): the same holds.
#[test]
fn playground_evaluate_reproduces_a_free_running_row() {
    let run = format!("e2e-eval-free-{}", std::process::id());
    let args = [
        "--preset",
        "smoke",
        "--actors",
        "3",
        "--epochs",
        "4",
        "--free-running",
    ];
    let d = reproduces_the_last_row(&run, &args, 3);
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(d);
}

//! End-to-end tests of the `imagine-report` binary on copies of the committed fixture runs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

const PLOTS: [&str; 6] = [
    "sr",
    "sr_test_types",
    "i2c",
    "goals",
    "reward_f1",
    "adaptation",
];

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("fixtures")
}

/// A scratch directory, removed when the test is done with it.
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        // Leave the files of a failed test for inspection.
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh scratch directory under the system temp dir.
fn scratch(tag: &str) -> Scratch {
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "imagine-report-{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// Copies of the named fixtures in a scratch directory.
fn fixture_copy(tag: &str, names: &[&str]) -> Scratch {
    let d = scratch(tag);
    for n in names {
        copy_dir(&fixtures().join(n), &d.join(n));
    }
    d
}

fn run(cwd: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imagine-report"))
        .current_dir(cwd)
        .args(args)
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn assert_plot_files(dir: &Path, name: &str) {
    let png = std::fs::read(dir.join(format!("{name}.png")))
        .unwrap_or_else(|e| panic!("{name}.png: {e}"));
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}.png is not a PNG");
    assert!(png.len() > 1024, "{name}.png has only {} bytes", png.len());
    let svg = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
    assert!(svg.contains("<svg"), "{name}.svg is not an SVG");
    assert!(svg.len() > 1024, "{name}.svg has only {} bytes", svg.len());
}

#[test]
fn single_run_plots_and_report() {
    let d = fixture_copy("single", &["run_small"]);
    let out = run(&d, &["run_small"]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let stdout = text(&out.stdout);
    // One line per file: 6 plots × 2 formats + report.md.
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("wrote ")).count(),
        13,
        "{stdout}"
    );
    assert!(
        stdout.contains("wrote run_small/plots/sr.png\n"),
        "{stdout}"
    );
    assert!(stdout.contains("wrote run_small/report.md\n"), "{stdout}");
    for p in PLOTS {
        assert_plot_files(&d.join("run_small/plots"), p);
    }
    let md = std::fs::read_to_string(d.join("run_small/report.md")).unwrap();
    // The fixture's last row is epoch 11; SR test was measured at epochs 0, 5 and 10.
    for want in [
        "epochs 0–11 (12 rows of metrics/epochs.csv), 1440 episodes, 6 reward-function updates",
        "| SR train, last epoch | 0.820 (epoch 11) | 0.95 ± 0.05",
        "| SR test, last measured | 0.400 (epoch 10) | 0.76 ± 0.10 with early imagination; 0.51 ± 0.10 without (p = 4.8e-5)",
        "| SR test Type 1 (attribute-object) | 0.750 (epoch 10) |",
        "| SR test Type 2 (object identification) | 0.000 (epoch 10) |",
        "| SR test Type 3 (predicate-category) | 0.500 (epoch 10) |",
        "| SR test Type 4 (predicate-object) | 0.750 (epoch 10) |",
        "| SR test Type 5 (predicate dynamics) | 0.375 (epoch 10) |",
        "| I2C train, last epoch | 260 (epoch 11) |",
        "| I2C test, last epoch | 70 (epoch 11) |",
        "| I2C extra, last epoch | 21 (epoch 11) |",
        "| known goals | 187 (epoch 11) |",
        "| imagined goals | 118 (epoch 11) | 136 (CGH run on all of G_train) |",
        "| imagined goals in the test set | 55 (epoch 11) | 56 of the 136 |",
        "| coverage of the test set | 0.859 (epoch 11) | 0.875",
        "| precision of imagined goals | 0.466 (epoch 11) | 0.45 |",
        "| reward F1 train, last update | 0.951 (update 6, 1440 episodes) | 0.98 ± 0.02",
        "| reward F1 test, last update | 0.583 (update 6, 1440 episodes) | 0.64 ± 0.22",
        "| reward F1 Type 5, last update | 0.520 (update 6, 1440 episodes) |",
        "| zero-shot reward F1 test (epochs.csv) | 0.620 (epoch 10) |",
        "| adaptation: water touched target | 0.810 (epoch 10) |",
        "| adaptation: food touched target | 0.125 (epoch 10) |",
        "| imagination onset | epoch 6 (after 720 episodes) |",
        // Medians by hand: episodes/s (12.3 + 12.5) / 2, epoch seconds (10.6 + 10.8) / 2.
        "| throughput, episodes/s | 12.40 (median of 12 epochs) |",
        "| epoch duration, s | 10.7 (median of 12 epochs) |",
        "seed `7`",
        "![sr](plots/sr.png)",
    ] {
        assert!(md.contains(want), "report.md lacks {want:?}:\n{md}");
    }
    assert!(!md.contains("Skipped plots"), "{md}");
    assert!(!md.contains("NaN"), "{md}");
}

#[test]
fn old_run_gets_the_plots_it_can_have() {
    // run_c has the original 36 columns only and no reward.csv or config.toml.
    let d = fixture_copy("old", &["run_c"]);
    let out = run(&d, &["run_c"]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    for p in ["sr", "sr_test_types", "i2c", "goals", "reward_f1"] {
        assert_plot_files(&d.join("run_c/plots"), p);
    }
    assert!(!d.join("run_c/plots/adaptation.png").exists());
    let md = std::fs::read_to_string(d.join("run_c/report.md")).unwrap();
    for want in [
        "- `adaptation`: columns adapt_water, adapt_food absent from metrics/epochs.csv",
        "| SR test, last measured | 0.300 (epoch 10) |",
        "| coverage of the test set | — (no column imagined_coverage) |",
        "| reward F1 train, last update | — (no reward.csv) |",
        "| imagination onset | — (no column imagination_active) |",
        "metrics/reward.csv is absent",
    ] {
        assert!(md.contains(want), "report.md lacks {want:?}:\n{md}");
    }
}

#[test]
fn groups_mean_sem_and_welch() {
    let d = fixture_copy("group", &["run_small", "run_b", "run_c", "run_d"]);
    let out = run(
        &d,
        &[
            "--group",
            "imagination=run_small,run_b",
            "--group",
            "none=run_c,run_d",
            "--out",
            "cmp",
        ],
    );
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    for p in [
        "sr_train",
        "sr_test",
        "i2c_train",
        "i2c_test",
        "i2c_extra",
        "imagined_goals",
    ] {
        assert_plot_files(&d.join("cmp/plots"), p);
    }
    let md = std::fs::read_to_string(d.join("cmp/report.md")).unwrap();
    // Final SR_test: {0.40, 0.50} and {0.30, 0.26}; I2C_test: {70, 80} and {30, 34}.
    // SR: sem 0.05 and 0.02, t = 0.17 / √0.0029 = 3.157, df = 0.0029² / (0.05⁴ + 0.02⁴) = 1.31;
    // I2C: sem 5 and 2, t = 43 / √29 = 7.985, same df. p by numerical integration of the
    // t density: 0.1456 and 0.0452.
    for want in [
        "| imagination | 2 | 0.830 ± 0.010 (n = 2) | 0.450 ± 0.050 (n = 2) | 75.0 ± 5.0 (n = 2) | 11–11 |",
        "| none | 2 | 0.800 ± 0.000 (n = 2) | 0.280 ± 0.020 (n = 2) | 32.0 ± 2.0 (n = 2) | 11–11 |",
        "| final SR_test | imagination | none | 0.450 ± 0.050 (n = 2) | 0.280 ± 0.020 (n = 2) | 3.157 | 1.31 | 0.1456 | no |",
        "| final I2C_test | imagination | none | 75.0 ± 5.0 (n = 2) | 32.0 ± 2.0 (n = 2) | 7.985 | 1.31 | 0.0452 | yes |",
        "| imagination | `run_small` | 11 | 0.820 | 0.400 (10) | 70 |",
    ] {
        assert!(md.contains(want), "report.md lacks {want:?}:\n{md}");
    }
}

#[test]
fn group_of_one_says_the_test_is_not_possible() {
    let d = fixture_copy("group1", &["run_small", "run_b", "run_c"]);
    let out = run(&d, &["--group", "a=run_small,run_b", "--group", "b=run_c"]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    // Default output directory.
    let md = std::fs::read_to_string(d.join("runs/report/report.md")).unwrap();
    assert!(
        md.contains("| final SR_test | a | b | 0.450 ± 0.050 (n = 2) | 0.300 (n = 1, no sem) | — | — | — | test not possible: needs at least 2 runs in each group (n = 2 and 1) |"),
        "{md}"
    );
    assert!(!md.contains("NaN"), "{md}");
}

fn assert_user_error(out: &Output, want: &str) {
    assert_eq!(out.status.code(), Some(2), "stderr: {}", text(&out.stderr));
    let err = text(&out.stderr);
    assert!(err.contains(want), "stderr {err:?} lacks {want:?}");
    assert_eq!(err.lines().count(), 1, "one line expected: {err:?}");
}

#[test]
fn missing_directory() {
    let d = scratch("missing");
    let out = run(&d, &["runs/nope"]);
    assert_user_error(&out, "imagine-report: runs/nope: no such run directory");
}

#[test]
fn missing_epochs_csv() {
    let d = scratch("noepochs");
    std::fs::create_dir_all(d.join("r/metrics")).unwrap();
    let out = run(&d, &["r"]);
    assert_user_error(
        &out,
        "r/metrics/epochs.csv: missing (a run directory must contain metrics/epochs.csv)",
    );
}

#[test]
fn malformed_value_names_file_line_and_column() {
    let d = fixture_copy("bad", &["run_small"]);
    std::fs::write(
        d.join("run_small/metrics/epochs.csv"),
        "epoch,episodes,sr_train,sr_test\n0,120,0.1,0.0\n1,240,0.2x,\n",
    )
    .unwrap();
    let out = run(&d, &["run_small"]);
    assert_user_error(
        &out,
        "run_small/metrics/epochs.csv:3:7: column \"sr_train\": expected a finite number or an empty cell, found \"0.2x\"",
    );
    // Nothing is written for a bad run.
    assert!(!d.join("run_small/plots").exists());
    assert!(!d.join("run_small/report.md").exists());
}

#[test]
fn malformed_reward_csv() {
    let d = fixture_copy("badreward", &["run_small"]);
    std::fs::write(
        d.join("run_small/metrics/reward.csv"),
        "update,epoch,episodes,f1_train\n1,1,240,0.5\n2,3,480\n",
    )
    .unwrap();
    let out = run(&d, &["run_small"]);
    assert_user_error(
        &out,
        "run_small/metrics/reward.csv:3: 3 fields, but the header has 4 columns",
    );
}

#[test]
fn missing_required_column() {
    let d = scratch("nocol");
    std::fs::create_dir_all(d.join("r/metrics")).unwrap();
    std::fs::write(
        d.join("r/metrics/epochs.csv"),
        "epoch,episodes,sr_test\n0,120,0.1\n",
    )
    .unwrap();
    let out = run(&d, &["r"]);
    assert_user_error(
        &out,
        "r/metrics/epochs.csv:1: missing required column \"sr_train\"",
    );
}

#[test]
fn bad_arguments() {
    let d = scratch("args");
    assert_user_error(&run(&d, &[]), "nothing to do");
    assert_user_error(
        &run(&d, &["--group", "runs/a"]),
        "--group \"runs/a\": no '='",
    );
    assert_eq!(run(&d, &["--bogus"]).status.code(), Some(2));
}

//! `deploy/sweep` on the real system (launcher and roles): a local sweep of two smoke runs on
//! one core each finishes, its learners saw one core, `status` shows both done and `report`
//! writes one report; a stopped local sweep resumes its runs from their checkpoints.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use imagine_e2e::{
    assert_nothing_left, build_binaries, metrics, metrics_without_timing, repo_root,
};

fn sweep_cmd(args: &[&str]) -> Command {
    let mut c = Command::new(repo_root().join("deploy/sweep"));
    c.args(args);
    c
}

/// Wait for `child` at most `limit`; kill it (and fail) past that.
fn wait_bounded(mut child: Child, limit: Duration, what: &str) -> Output {
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed() > limit {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!(
                "{what}: still running after {limit:?}; stderr:\n{}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.wait_with_output().unwrap()
}

fn run_to_end(args: &[&str], limit: Duration) -> Output {
    let child = sweep_cmd(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("deploy/sweep starts");
    wait_bounded(child, limit, &format!("deploy/sweep {}", args.join(" ")))
}

fn wait_for(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed() < limit,
            "timed out after {limit:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn temp_runs(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imagine-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics/epochs.csv"))
        .map_or(0, |t| t.lines().count().saturating_sub(1))
}

#[test]
fn a_local_smoke_sweep_on_one_core_per_run_then_status_and_report() {
    build_binaries();
    let runs = temp_runs("sweep");
    let runs_s = runs.display().to_string();
    let name = format!("e2e-sweep-{}", std::process::id());
    let sweep = [
        "--presets",
        "smoke",
        "--seeds",
        "0-1",
        "--name",
        &name,
        "--cores",
        "1",
        "--runs-dir",
        &runs_s,
    ];
    let t = Instant::now();
    let mut args = vec!["run", "--no-build"];
    args.extend(sweep);
    let o = run_to_end(&args, Duration::from_secs(600));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "deploy/sweep run failed:\n{err}");
    eprintln!("two smoke runs swept in {:.1} s", t.elapsed().as_secs_f64());

    let ids = [format!("{name}-smoke-s0"), format!("{name}-smoke-s1")];
    let mut core_sets = Vec::new();
    for id in &ids {
        let dir = runs.join(id);
        assert_eq!(
            metrics(&dir).len(),
            1 + 3,
            "{id}: a row per configured epoch"
        );
        let learner = std::fs::read_to_string(dir.join("logs/learner-0.log")).unwrap();
        assert!(
            learner.contains("gemm thread pool") && learner.contains("cores=1"),
            "{id}: the learner's available_parallelism follows the core set"
        );
        let launcher =
            std::fs::read_to_string(runs.join(&name).join(format!("logs/{id}.log"))).unwrap();
        let set = launcher
            .lines()
            .find_map(|l| {
                l.rsplit_once("(cores ")
                    .map(|(_, s)| s.trim_end_matches(')').to_string())
            })
            .expect("the launcher log names the core set");
        core_sets.push(set);
        assert_nothing_left(id);
    }
    let cpus = std::thread::available_parallelism().unwrap().get();
    if cpus >= 2 {
        assert!(err.contains("2 at a time"), "{err}");
        assert_ne!(
            core_sets[0], core_sets[1],
            "concurrent runs get different cores"
        );
    }

    let mut args = vec!["status"];
    args.extend(sweep);
    let o = run_to_end(&args, Duration::from_secs(120));
    assert!(o.status.success());
    let table = String::from_utf8_lossy(&o.stdout);
    for id in &ids {
        let line = table
            .lines()
            .find(|l| l.starts_with(id.as_str()))
            .expect("a row per run");
        let cols: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(cols[1..3], ["done", "3/3"], "{table}");
        assert!(
            cols[3].parse::<f64>().is_ok(),
            "sr_train of the last row: {table}"
        );
    }
    assert!(table.contains("2 runs: 2 done"), "{table}");

    let mut args = vec!["report"];
    args.extend(sweep);
    let o = run_to_end(&args, Duration::from_secs(300));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = std::fs::read_to_string(runs.join(&name).join("report/report.md")).unwrap();
    assert!(report.contains("- **smoke**: 2 run(s)"), "{report}");
    assert!(report.contains("Welch"), "{report}");
    let _ = std::fs::remove_dir_all(&runs);
}

#[test]
fn a_stopped_local_sweep_resumes_its_run_from_the_checkpoint() {
    build_binaries();
    let runs = temp_runs("sweep-stop");
    std::fs::create_dir_all(&runs).unwrap();
    let name = format!("e2e-stop-{}", std::process::id());
    let file = runs.join("stop.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"{name}\"\nseeds = [0]\nruns_dir = \"{}\"\n[resources]\ncores = 2\n\
             [[condition]]\nname = \"long\"\npreset = \"smoke\"\noverrides.run.epochs = 24\n",
            runs.display()
        ),
    )
    .unwrap();
    let f = file.display().to_string();
    let id = format!("{name}-long-s0");
    let dir = runs.join(&id);
    let child = sweep_cmd(&["run", &f, "--no-build"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for("the first checkpoint", Duration::from_secs(300), || {
        dir.join("checkpoints/learner.epoch").exists()
            || dir.join("checkpoints/manifest.json").exists()
    });
    let at = rows(&dir);
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let o = wait_bounded(child, Duration::from_secs(300), "the stopped sweep");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "a stopped sweep exits 3:\n{err}");
    assert!(err.contains("continue with:"), "{err}");
    let before = rows(&dir);
    assert!(
        before < 24,
        "stopped before its end (at {at}, then {before} of 24 epochs)"
    );
    assert_nothing_left(&id);
    let o = run_to_end(&["status", &f], Duration::from_secs(60));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table
            .lines()
            .any(|l| l.starts_with(id.as_str()) && l.contains(" stopped ")),
        "{table}"
    );

    let o = run_to_end(&["run", &f, "--no-build"], Duration::from_secs(600));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(rows(&dir), 24);
    let learner = std::fs::read_to_string(dir.join("logs/learner-0.log")).unwrap();
    assert!(
        learner.contains("resumed from checkpoint"),
        "the second launch resumed"
    );
    let launcher =
        std::fs::read_to_string(runs.join(&name).join(format!("logs/{id}.log"))).unwrap();
    assert!(
        launcher
            .lines()
            .filter(|l| l.starts_with("==== "))
            .nth(1)
            .is_some_and(|l| l.contains("--resume")),
        "{launcher}"
    );
    assert_nothing_left(&id);

    // The same condition and seed, never stopped, gives the same metrics.
    let ref_name = format!("{name}-ref");
    let ref_file = runs.join("ref.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(
        &ref_file,
        text.replace(
            &format!("name = \"{name}\""),
            &format!("name = \"{ref_name}\""),
        ),
    )
    .unwrap();
    let o = run_to_end(
        &["run", &ref_file.display().to_string(), "--no-build"],
        Duration::from_secs(600),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ref_dir = runs.join(format!("{ref_name}-long-s0"));
    assert_eq!(
        metrics_without_timing(&dir),
        metrics_without_timing(&ref_dir),
        "a stopped and resumed run ends with the metrics of an uninterrupted one"
    );
    let _ = std::fs::remove_dir_all(&runs);
}

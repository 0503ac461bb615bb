//! The sweeper's command line against a stand-in repository: a fake `deploy/run_local.sh`
//! that writes run directories like the real launcher (a metrics row per epoch, exit 3 on
//! SIGTERM, continuing its rows on a second launch), a fake `imagine-config` and a fake
//! `deploy/report`. Fast and deterministic: scheduling, core sets, failures, stopping and
//! resuming, the lock, the batch script's signal handling, without the real roles (those are
//! in `tests/tests/sweep.rs` and `tests/slurm/run.sh`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const LAUNCHER: &str = r#"#!/usr/bin/env bash
set -u
all="$*"
config= seed= run_id= runs_dir= resume=0
while [ $# -gt 0 ]; do
  case "$1" in
    --config) config=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --run-id) run_id=$2; shift 2 ;;
    --runs-dir) runs_dir=$2; shift 2 ;;
    --resume) resume=1; shift ;;
    --no-build) shift ;;
    *) echo "fake launcher: unknown option $1" >&2; exit 2 ;;
  esac
done
dir=$runs_dir/$run_id
mkdir -p "$dir/metrics"
echo "$all" >>"$dir/launches.txt"
grep Cpus_allowed_list /proc/self/status | awk '{print $2}' >"$dir/cpus.txt"
nproc >"$dir/nproc.txt"
cp "$config" "$dir/config.toml"
total=$(sed -n 's/^epochs = //p' "$config" | head -1)
if [ "${FAKE_FAIL_RUN:-}" = "$run_id" ]; then
  echo "fake launcher: starting $run_id"
  echo "fake launcher: the learner crashed" >&2
  exit 1
fi
csv=$dir/metrics/epochs.csv
[ -f "$csv" ] || echo "epoch,sr_train,epoch_seconds" >"$csv"
e=$(($(wc -l <"$csv") - 1))
trap 'echo "stopped at epoch $e"; exit 3' TERM
while [ "$e" -lt "$total" ]; do
  sleep "${FAKE_EPOCH_SECONDS:-0.02}" &
  wait $!
  echo "$e,0.$e,0.5" >>"$csv"
  e=$((e + 1))
done
echo "run $run_id finished"
"#;

const CONFIG: &str = r#"#!/usr/bin/env bash
file= out=
while [ $# -gt 0 ]; do
  case "$1" in
    --file) file=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    *) shift ;;
  esac
done
if [ -z "$file" ]; then
  printf '[run]\nseed = 0\nepochs = 167\nactors = 6\n\n[imagination]\nonset = "early"\n' >"$out"
  exit 0
fi
if grep -q '^epochs = 0' "$file"; then
  echo "imagine-config: run.epochs: 0 must be positive" >&2
  exit 2
fi
cp "$file" "$out"
"#;

const REPORT: &str = r##"#!/usr/bin/env bash
out=
for ((i = 1; i <= $#; i++)); do [ "${!i}" = --out ] && { j=$((i + 1)); out=${!j}; }; done
mkdir -p "$out"
echo "$*" >"$out/args.txt"
echo "# Group report" >"$out/report.md"
"##;

struct Repo {
    root: PathBuf,
}

impl Drop for Repo {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn write_exec(path: &Path, text: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

fn repo(tag: &str) -> Repo {
    let root = std::env::temp_dir().join(format!("imagine-sweep-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    write_exec(&root.join("deploy/run_local.sh"), LAUNCHER);
    write_exec(&root.join("target/release/imagine-config"), CONFIG);
    write_exec(&root.join("deploy/report"), REPORT);
    std::fs::create_dir_all(root.join("deploy/presets")).unwrap();
    std::fs::write(
        root.join("deploy/presets/smoke.toml"),
        "[run]\nepochs = 3\nactors = 2\n",
    )
    .unwrap();
    std::fs::write(
        root.join("deploy/presets/paper.toml"),
        "[run]\nepochs = 167\n",
    )
    .unwrap();
    Repo { root }
}

impl Repo {
    fn sweep_file(&self, text: &str) -> PathBuf {
        let p = self.root.join("s.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    fn runs(&self) -> PathBuf {
        self.root.join("runs")
    }

    fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_imagine-sweep"));
        c.arg("--repo")
            .arg(&self.root)
            .args(args)
            .current_dir(&self.root);
        c
    }

    fn run(&self, args: &[&str], env: &[(&str, &str)]) -> Output {
        let mut c = self.cmd(args);
        for (k, v) in env {
            c.env(k, v);
        }
        let mut child = c
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_for("the sweeper to exit", Duration::from_secs(120), || {
            child.try_wait().unwrap().is_some()
        });
        child.wait_with_output().unwrap()
    }

    fn rows(&self, run: &str) -> usize {
        std::fs::read_to_string(self.runs().join(run).join("metrics/epochs.csv"))
            .map_or(0, |t| t.lines().count().saturating_sub(1))
    }

    fn read(&self, run: &str, file: &str) -> String {
        std::fs::read_to_string(self.runs().join(run).join(file)).unwrap_or_default()
    }
}

fn wait_for(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed() < limit,
            "timed out after {limit:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const TWO_BY_TWO: &str = r#"
name = "t"
seeds = "0-1"
runs_dir = "runs"
[resources]
cores = 1
[[condition]]
name = "a"
preset = "smoke"
[[condition]]
name = "b"
preset = "smoke"
overrides.run.epochs = 5
"#;

fn cpus() -> usize {
    std::thread::available_parallelism().unwrap().get()
}

#[test]
fn a_local_sweep_runs_each_run_on_its_own_cores_and_skips_done_runs() {
    let r = repo("local");
    let f = r.sweep_file(TWO_BY_TWO);
    let o = r.run(&["run", f.to_str().unwrap(), "--no-build"], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ids = ["t-a-s0", "t-b-s0", "t-a-s1", "t-b-s1"];
    for id in ids {
        let want = if id.starts_with("t-b") { 5 } else { 3 };
        assert_eq!(r.rows(id), want, "{id}");
        assert_eq!(r.read(id, "nproc.txt").trim(), "1", "{id} sees one core");
        let args = r.read(id, "launches.txt");
        assert_eq!(args.lines().count(), 1);
        let cond = &id[2..3];
        let seed = &id[5..];
        assert_eq!(
            args.trim(),
            format!(
                "--no-build --config {} --seed {seed} --run-id {id} --runs-dir {}",
                r.runs()
                    .join("t/conditions")
                    .join(format!("{cond}.toml"))
                    .display(),
                r.runs().display()
            )
        );
    }
    // The first two runs start together, on different cores (with 2 or more here).
    if cpus() >= 2 {
        assert_ne!(r.read("t-a-s0", "cpus.txt"), r.read("t-b-s0", "cpus.txt"));
        assert!(stderr(&o).contains("2 at a time"), "{}", stderr(&o));
    }
    // The condition files carry the overrides, resolved by imagine-config.
    let b = std::fs::read_to_string(r.runs().join("t/conditions/b.toml")).unwrap();
    assert!(b.contains("epochs = 5"), "{b}");
    assert!(b.starts_with("# Sweep t, condition b: preset smoke"), "{b}");

    // Again: every run is done, nothing is launched.
    let o = r.run(&["run", f.to_str().unwrap(), "--no-build"], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("every run is done"), "{}", stderr(&o));
    for id in ids {
        assert_eq!(
            r.read(id, "launches.txt").lines().count(),
            1,
            "{id} not relaunched"
        );
    }

    // status, then report: one group per condition over its runs.
    let o = r.run(&["status", f.to_str().unwrap()], &[]);
    assert!(o.status.success());
    let table = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        table.lines().filter(|l| l.contains(" done ")).count(),
        4,
        "{table}"
    );
    assert!(table.contains("4 runs: 4 done"), "{table}");
    let o = r.run(&["report", f.to_str().unwrap()], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let args = std::fs::read_to_string(r.runs().join("t/report/args.txt")).unwrap();
    let d = |id: &str| r.runs().join(id).display().to_string();
    assert_eq!(
        args.trim(),
        format!(
            "--group a={},{} --group b={},{} --out {}",
            d("t-a-s0"),
            d("t-a-s1"),
            d("t-b-s0"),
            d("t-b-s1"),
            r.runs().join("t/report").display()
        )
    );

    // A condition that now resolves differently is refused, naming the key.
    let f2 = r.sweep_file(&TWO_BY_TWO.replace("epochs = 5", "epochs = 6"));
    let o = r.run(&["run", f2.to_str().unwrap(), "--no-build"], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("condition \"b\" now resolves differently")
            && stderr(&o).contains("run.epochs: 5 there, 6 now"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_failed_run_is_reported_with_the_end_of_its_output() {
    let r = repo("fail");
    let f = r.sweep_file(TWO_BY_TWO);
    let o = r.run(
        &["run", f.to_str().unwrap(), "--no-build"],
        &[("FAKE_FAIL_RUN", "t-a-s1")],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("FAILED  t-a-s1: launcher exit 1 (0 of 3 epochs)"),
        "{err}"
    );
    assert!(
        err.contains("    fake launcher: the learner crashed"),
        "{err}"
    );
    assert!(err.contains("1 runs did not finish: t-a-s1"), "{err}");
    // The others finished anyway.
    for id in ["t-a-s0", "t-b-s0", "t-b-s1"] {
        assert!(err.contains(&format!("done    {id}")), "{err}");
    }
    let o = r.run(&["status", f.to_str().unwrap()], &[]);
    let table = String::from_utf8_lossy(&o.stdout);
    let line = table.lines().find(|l| l.starts_with("t-a-s1 ")).unwrap();
    assert!(
        line.contains("failed") && line.contains("launcher exit 1"),
        "{table}"
    );
    // The report uses the finished runs and says what it left out.
    let o = r.run(&["report", f.to_str().unwrap()], &[]);
    assert!(o.status.success());
    assert!(
        stderr(&o).contains("condition a: 1 of 2 runs finished"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn sigterm_stops_every_run_and_a_second_run_resumes_them() {
    let r = repo("stop");
    let f = r.sweep_file(&TWO_BY_TWO.replace("epochs = 5", "epochs = 40"));
    let mut sweeper: Child = r
        .cmd(&["run", f.to_str().unwrap(), "--no-build"])
        .env("FAKE_EPOCH_SECONDS", "0.2")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for("a first epoch", Duration::from_secs(60), || {
        r.rows("t-a-s0") >= 1
    });
    // A second sweeper of the same sweep is refused while this one lives.
    let o = r.run(&["run", f.to_str().unwrap(), "--no-build"], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("another deploy/sweep run of this sweep is live"),
        "{}",
        stderr(&o)
    );

    // SAFETY: our own child.
    unsafe { libc::kill(sweeper.id() as i32, libc::SIGTERM) };
    wait_for("the sweeper to stop", Duration::from_secs(60), || {
        sweeper.try_wait().unwrap().is_some()
    });
    let o = sweeper.wait_with_output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("stopping 2 runs"), "{err}");
    assert!(
        err.contains(
            "sweep t stopped: 4 runs not finished yet; continue with:\n  deploy/sweep --repo "
        ),
        "{err}"
    );
    assert!(
        err.contains(&format!(" run {} --no-build\n", f.display())),
        "{err}"
    );
    let stopped = r.rows("t-b-s0");
    assert!(
        stopped < 40,
        "t-b-s0 was stopped before its end ({stopped} rows)"
    );
    let o = r.run(&["status", f.to_str().unwrap()], &[]);
    let table = String::from_utf8_lossy(&o.stdout);
    let line = table.lines().find(|l| l.starts_with("t-b-s0 ")).unwrap();
    assert!(
        line.contains("stopped") && line.contains("exit 3"),
        "{table}"
    );
    assert!(
        table
            .lines()
            .find(|l| l.starts_with("t-b-s1 "))
            .unwrap()
            .contains("queued"),
        "{table}"
    );
    // No launcher is left behind (other tests use the same run ids in their own repos).
    let root = r.root.display().to_string();
    for id in ["t-a-s0", "t-b-s0"] {
        let live = std::fs::read_dir("/proc").unwrap().flatten().any(|e| {
            let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
            let cmd = String::from_utf8_lossy(&cmd);
            cmd.split('\0').any(|a| a == id) && cmd.contains(&root)
        });
        assert!(!live, "a process of {id} is still running");
    }

    let o = r.run(
        &["run", f.to_str().unwrap(), "--no-build"],
        &[("FAKE_EPOCH_SECONDS", "0.005")],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let launches = r.read("t-b-s0", "launches.txt");
    let lines: Vec<&str> = launches.lines().collect();
    assert_eq!(lines.len(), 2, "{launches}");
    assert!(
        !lines[0].ends_with("--resume") && lines[1].ends_with("--resume"),
        "{launches}"
    );
    assert_eq!(r.rows("t-b-s0"), 40);
    assert_eq!(r.rows("t-b-s1"), 40);
}

#[test]
fn bad_input_exits_2_and_starts_nothing() {
    let r = repo("bad");
    let f = r.sweep_file(&TWO_BY_TWO.replace("cores = 1", "cores = 1\ncpus = 2"));
    let o = r.run(&["run", f.to_str().unwrap(), "--no-build"], &[]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with(&format!(
            "deploy/sweep: {}: resources.cpus: unknown field `cpus`",
            f.display()
        )),
        "{err}"
    );
    let f = r.sweep_file(&TWO_BY_TWO.replace("epochs = 5", "epoch = 5"));
    let o = r.run(&["run", f.to_str().unwrap(), "--no-build"], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("condition[1].overrides.run.epoch: unknown key (the run section has: actors, epochs, seed)"),
        "{}",
        stderr(&o)
    );
    let f = r.sweep_file(&TWO_BY_TWO.replace("epochs = 5", "epochs = 0"));
    let o = r.run(&["run", f.to_str().unwrap(), "--no-build"], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("condition[1].overrides.run.epochs: 0 must be positive"),
        "{}",
        stderr(&o)
    );
    let o = r.run(
        &[
            "run",
            "--presets",
            "smoke,nope",
            "--seeds",
            "0",
            "--name",
            "x",
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o)
            .contains("command line: --presets: unknown preset \"nope\" (known: paper, smoke)"),
        "{}",
        stderr(&o)
    );
    let o = r.run(&["run", "missing.toml", "--no-build"], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("missing.toml: No such file"),
        "{}",
        stderr(&o)
    );
    assert!(!r.runs().join("t-a-s0").exists(), "nothing was started");
}

#[test]
fn the_batch_script_forwards_sigterm_and_a_requeued_task_resumes() {
    let r = repo("sbatch");
    let f = r.sweep_file(&format!(
        "{}\n[slurm]\npartition = \"debug\"\nextra = [\"--mem=1G\"]\n",
        TWO_BY_TWO
            .replace("epochs = 5", "epochs = 30")
            .replace("cores = 1", "cores = 1\ntime_limit = \"00:30:00\"")
    ));
    let o = r.run(
        &["submit", f.to_str().unwrap(), "--dry-run", "--no-build"],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let script_path = r.runs().join("t/slurm/sweep.sbatch");
    let script = std::fs::read_to_string(&script_path).unwrap();
    for d in [
        "#SBATCH --array=0-3\n",
        "#SBATCH --cpus-per-task=1\n",
        "#SBATCH --time=00:30:00\n",
        "#SBATCH --signal=B:TERM@180\n",
        "#SBATCH --requeue\n",
        "#SBATCH --partition=debug\n",
        "#SBATCH --mem=1G\n",
    ] {
        assert!(script.contains(d), "{d} missing from\n{script}");
    }
    // Task 1 is t-b-s0 (seed 0, condition b): run it as Slurm would, then signal it.
    let task = |epoch_seconds: &str| {
        Command::new("bash")
            .arg(&script_path)
            .env("SLURM_ARRAY_TASK_ID", "1")
            .env("SLURM_ARRAY_JOB_ID", "77")
            .env("FAKE_EPOCH_SECONDS", epoch_seconds)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut t = task("0.2");
    wait_for("a first epoch", Duration::from_secs(60), || {
        r.rows("t-b-s0") >= 1
    });
    // SAFETY: our own child (the batch shell).
    unsafe { libc::kill(t.id() as i32, libc::SIGTERM) };
    wait_for("the task to stop", Duration::from_secs(60), || {
        t.try_wait().unwrap().is_some()
    });
    let o = t.wait_with_output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(3),
        "the launcher's status 3 is the task's: {out}"
    );
    assert!(out.contains("SIGTERM: stopping the launcher"), "{out}");
    assert!(out.contains("launcher exited 3"), "{out}");
    let state = std::fs::read_to_string(r.runs().join("t/state/t-b-s0")).unwrap();
    assert!(
        state.starts_with("exited code=3 ") && state.contains("job=77_1"),
        "{state}"
    );
    assert!(r.rows("t-b-s0") < 30);
    let o = r.run(&["status", f.to_str().unwrap()], &[]);
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table
            .lines()
            .find(|l| l.starts_with("t-b-s0 "))
            .unwrap()
            .contains("stopped"),
        "exit 3 is not done: {table}"
    );
    // The requeued task starts again from the top of the script and resumes.
    let t = task("0.001");
    let o = t.wait_with_output().unwrap();
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("--resume"), "{out}");
    assert_eq!(r.rows("t-b-s0"), 30);
    let state = std::fs::read_to_string(r.runs().join("t/state/t-b-s0")).unwrap();
    assert!(state.starts_with("exited code=0 "), "{state}");
    // A task id outside the sweep's array is refused.
    let o = Command::new("bash")
        .arg(&script_path)
        .env("SLURM_ARRAY_TASK_ID", "9")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

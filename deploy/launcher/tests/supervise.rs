//! The launcher against fake roles (`tests/fake/`): shell scripts that start, block, exit with
//! a chosen status or ignore SIGTERM as a per-test plan says, and write what happened to an
//! event file. Deterministic: every wait is for an event or a file, with a deadline.

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const LAUNCHER: &str = env!("CARGO_BIN_EXE_imagine-launch");
const DEADLINE: Duration = Duration::from_secs(30);

/// A test's own bin directory (fake roles), repository (presets) and runs directory.
struct Fake {
    _tmp: tempfile::TempDir,
    root: PathBuf,
    bin: PathBuf,
    runs: PathBuf,
    id: String,
}

impl Fake {
    fn new(tag: &str) -> Fake {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().to_path_buf();
        let bin = root.join("bin");
        std::fs::create_dir_all(&bin).unwrap();
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fake");
        for name in ["imagine-learner", "imagine-reward-trainer", "imagine-actor"] {
            std::fs::copy(src.join("role.sh"), bin.join(name)).unwrap();
        }
        std::fs::copy(src.join("imagine-config"), bin.join("imagine-config")).unwrap();
        assert!(
            Command::new("mkfifo")
                .arg(bin.join("fifo"))
                .status()
                .unwrap()
                .success()
        );
        std::fs::create_dir_all(root.join("repo/deploy/presets")).unwrap();
        std::fs::write(
            root.join("repo/deploy/presets/smoke.toml"),
            "actors = 2\nepochs = 3\nseed = 1\n",
        )
        .unwrap();
        std::fs::write(root.join("two.toml"), "actors = 2\nepochs = 3\nseed = 1\n").unwrap();
        let runs = root.join("runs");
        Fake {
            _tmp: tmp,
            root,
            bin,
            runs,
            id: format!("sv-{tag}-{}", std::process::id()),
        }
    }

    /// What the n-th start of `stem` does (see tests/fake/role.sh).
    fn plan(&self, stem: &str, steps: &[&str]) {
        std::fs::write(
            self.bin.join(format!("plan-{stem}")),
            steps.join("\n") + "\n",
        )
        .unwrap();
    }

    /// The launcher with `args`, in this test's runs directory unless `args` name another.
    fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(LAUNCHER);
        c.env("IMAGINE_BIN_DIR", &self.bin)
            .env("IMAGINE_REPO", self.root.join("repo"))
            .current_dir(&self.root);
        if !args.contains(&"--runs-dir") {
            c.arg("--runs-dir").arg(&self.runs);
        }
        c.args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        c
    }

    /// The usual launch: this test's run id and the two-actor config.
    fn args<'a>(&'a self, extra: &[&'a str]) -> Vec<&'a str> {
        let mut a = vec!["--run-id", self.id.as_str(), "--config", "two.toml"];
        a.extend_from_slice(extra);
        a
    }

    fn run(&self, args: &[&str]) -> Output {
        self.command(args).output().unwrap()
    }

    fn spawn(&self, args: &[&str]) -> Child {
        self.command(args).spawn().unwrap()
    }

    fn dir(&self) -> PathBuf {
        self.runs.join(&self.id)
    }

    fn events(&self) -> String {
        std::fs::read_to_string(self.bin.join("events")).unwrap_or_default()
    }

    fn launcher_log(&self) -> String {
        std::fs::read_to_string(self.dir().join("logs/launcher.log")).unwrap_or_default()
    }

    /// How many times the fake `stem` was started.
    fn starts(&self, stem: &str) -> usize {
        let needle = format!(" {stem} start ");
        self.events()
            .lines()
            .filter(|l| l.contains(&needle))
            .count()
    }

    /// How many times the launcher started `role` ("learner", "actor 0", …): unlike
    /// [`Fake::starts`] this counts a process stopped before its script got going.
    fn launched(&self, role: &str) -> usize {
        self.launcher_log()
            .matches(&format!("started {role} (pid "))
            .count()
    }

    /// Wait until the event file has a line ending in `what` for `stem`, `count` times.
    fn wait_event(&self, stem: &str, what: &str, count: usize) {
        let needle = format!(" {stem} {what}");
        wait_for(&format!("{count} × {needle:?}"), || {
            self.events()
                .lines()
                .filter(|l| l.contains(&needle))
                .count()
                >= count
        });
    }

    /// The pid the fake `stem` reported at its `n`-th start.
    fn pid(&self, stem: &str, n: u32) -> i32 {
        let needle = format!(" {stem} start {n} ");
        let ev = self.events();
        let line = ev
            .lines()
            .find(|l| l.contains(&needle))
            .unwrap_or_else(|| panic!("no {needle:?} in {ev}"));
        line.split(' ').next().unwrap().parse().unwrap()
    }
}

impl Drop for Fake {
    // A failed test must not leave fake roles behind (the deaf ones outlive their launcher).
    fn drop(&mut self) {
        for line in self.events().lines() {
            if let Some(pid) = line.split(' ').next().and_then(|p| p.parse::<i32>().ok()) {
                unsafe {
                    libc::kill(pid, libc::SIGKILL);
                }
            }
        }
    }
}

fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let end = Instant::now() + DEADLINE;
    while !done() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn last_line(o: &Output) -> String {
    stderr(o).lines().last().unwrap_or_default().to_string()
}

fn alive(pid: i32) -> bool {
    // Alive and not a zombie waiting for an absent parent.
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        s.rsplit(')')
            .next()
            .is_some_and(|r| !r.trim_start().starts_with('Z'))
    })
}

fn kill(child: &Child, sig: i32) {
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

/// All four fake roles of a two-actor run have set their traps.
fn wait_ready(f: &Fake, n: usize) {
    for stem in ["learner-0", "reward-trainer-0", "actor-0", "actor-1"] {
        f.wait_event(stem, "ready", n);
    }
}

#[test]
fn a_role_that_refuses_stops_the_run_with_status_2_naming_it_and_its_error() {
    let f = Fake::new("refused");
    f.plan("learner-0", &["exit:2"]);
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let line = last_line(&out);
    assert!(
        line.starts_with(
            "learner exited with status 2, refused: fake learner-0: failing with status 2 (see "
        ),
        "{line}"
    );
    assert!(line.ends_with("logs/learner-0.stderr)"), "{line}");
    assert_eq!(f.starts("learner-0"), 1, "a refusal is not restarted");
    let log = f.launcher_log();
    for role in ["reward-trainer", "actor 0", "actor 1"] {
        assert!(
            log.contains(&format!("{role} stopped (")),
            "{role} not stopped: {log}"
        );
    }
}

#[test]
fn a_binary_rebuilt_during_the_run_is_not_restarted_and_the_run_ends_with_status_2() {
    let f = Fake::new("rebuilt");
    // Actor 0's binary answers another wire schema once its first start has crashed.
    f.plan("actor-0", &["rebuilt:1"]);
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let line = last_line(&out);
    assert!(
        line.contains(
            "bin/imagine-actor changed during the run (now wire schema fedcba9876543210; the \
             run's is 0123456789abcdef)"
        ),
        "{line}"
    );
    assert_eq!(f.starts("actor-0"), 1, "the other build is not started");
    let log = f.launcher_log();
    for role in ["learner", "reward-trainer", "actor 1"] {
        assert!(
            log.contains(&format!("{role} stopped (")),
            "{role} not stopped: {log}"
        );
    }
}

#[test]
fn a_role_that_cannot_write_the_run_directory_stops_the_run_with_status_2() {
    let f = Fake::new("disk");
    f.plan("actor-1", &["exit:5"]);
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let line = last_line(&out);
    assert!(
        line.starts_with("actor 1 exited with status 5, disk: fake actor-1: failing with status 5"),
        "{line}"
    );
    assert_eq!(f.starts("actor-1"), 1);
}

#[test]
fn a_role_whose_last_words_were_lost_on_a_full_disk_is_reported_naming_the_run_directory() {
    let f = Fake::new("quiet");
    f.plan("learner-0", &["quiet:5"]);
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert_eq!(
        last_line(&out),
        format!(
            "learner exited with status 5, disk: writing under runs/{} failed (disk full or \
             read-only: free space and resume), and its error could not be written either",
            f.id
        )
    );
    assert_eq!(f.starts("learner-0"), 1, "a full disk is not restarted");
}

#[test]
fn repeated_actor_crashes_exhaust_the_budget_with_a_growing_back_off() {
    let f = Fake::new("budget");
    f.plan("actor-0", &["exit:1"]);
    let t = Instant::now();
    let out = f.run(&f.args(&["--max-restarts", "2"]));
    let took = t.elapsed();
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let log = f.launcher_log();
    assert!(
        log.contains("actor 0 exited (status 1); restart 1/2 in 1 s"),
        "{log}"
    );
    assert!(
        log.contains("actor 0 exited (status 1); restart 2/2 in 2 s"),
        "{log}"
    );
    assert!(
        last_line(&out).contains(
            "actor 0 exited (status 1) after 2 restarts of the actors in the last hour: giving up"
        ),
        "{}",
        last_line(&out)
    );
    assert!(last_line(&out).starts_with(&format!("run {} failed: ", f.id)));
    assert_eq!(f.starts("actor-0"), 3, "the first start and two restarts");
    // The back-offs (1 s, then 2 s) were waited for.
    assert!(took >= Duration::from_secs(3), "{took:?}");
    assert_eq!(f.launched("actor 1"), 1, "an actor restarts alone");
}

#[test]
fn the_learner_and_the_reward_trainer_restart_together_within_their_budget() {
    let f = Fake::new("pair");
    f.plan("learner-0", &["exit:1"]);
    let out = f.run(&f.args(&["--max-restarts", "1"]));
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let log = f.launcher_log();
    assert!(
        log.contains(
            "learner exited (status 1); restart 1/1 of the learner and the reward-trainer from \
their checkpoints in 1 s"
        ),
        "{log}"
    );
    assert!(
        last_line(&out).contains(
            "learner exited (status 1) after 1 restarts of the learner and the reward-trainer in \
the last hour: giving up"
        ),
        "{}",
        last_line(&out)
    );
    assert_eq!(f.starts("learner-0"), 2);
    assert_eq!(
        f.launched("reward-trainer"),
        2,
        "restarted with the learner"
    );
    assert_eq!(
        f.launched("actor 0"),
        1,
        "actors are not restarted with them"
    );
    // Stopped for the joint restart, and at the end.
    assert_eq!(log.matches("reward-trainer stopped (").count(), 2, "{log}");
}

#[test]
fn a_stop_nobody_asked_for_or_an_early_status_0_is_a_crash() {
    let f = Fake::new("stop3");
    f.plan("learner-0", &["exit:3", "exit:0", "finish"]);
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let log = f.launcher_log();
    assert!(
        log.contains(
            "learner exited (status 3, stopped); restart 1/5 of the learner and the \
reward-trainer from their checkpoints in 1 s"
        ),
        "{log}"
    );
    assert!(
        log.contains(
            "learner exited (status 0 after epoch 0 of 3, before the end); restart 2/5 of the \
learner and the reward-trainer from their checkpoints in 2 s"
        ),
        "{log}"
    );
    assert!(
        log.contains("learner finished (status 0): 3 of 3 epochs done"),
        "{log}"
    );
    assert_eq!(f.starts("learner-0"), 3);
    assert_eq!(f.launched("reward-trainer"), 3);
    // The finished line, then the indented lines of the final figures and the next commands.
    let err = stderr(&out);
    let line = err.lines().rev().find(|l| !l.starts_with("  ")).unwrap();
    assert!(
        line.starts_with(&format!("run {} finished: metrics in ", f.id)),
        "{err}"
    );
    assert!(last_line(&out).contains(" render --checkpoint "), "{err}");
    // At the end the others got SIGTERM (the actors had long set their traps; the last
    // reward-trainer may not have, so only its stop is checked).
    let ev = f.events();
    for stem in ["actor-0", "actor-1"] {
        assert!(
            ev.contains(&format!(" {stem} term learner-gone=yes")),
            "{stem}: {ev}"
        );
    }
    assert!(log.contains("reward-trainer stopped ("), "{log}");
}

#[test]
fn sigterm_stops_the_learner_first_then_the_others_and_exits_3_naming_the_epoch() {
    let f = Fake::new("term");
    f.plan("learner-0", &["manifest:2"]);
    let child = f.spawn(&f.args(&["--epochs", "5"]));
    wait_ready(&f, 1);
    kill(&child, libc::SIGTERM);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let runs = f.runs.canonicalize().unwrap();
    assert_eq!(
        last_line(&out),
        format!(
            "stopped at epoch 2 of 5; resume with deploy/run_local.sh --resume --run-id {} \
--runs-dir {}",
            f.id,
            runs.display()
        )
    );
    let ev = f.events();
    assert!(ev.contains(" learner-0 term learner-gone=no"), "{ev}");
    for stem in ["actor-0", "actor-1", "reward-trainer-0"] {
        assert!(
            ev.contains(&format!(" {stem} term learner-gone=yes")),
            "{stem} was stopped before the learner had exited: {ev}"
        );
    }
    let log = f.launcher_log();
    assert!(
        log.contains(
            "SIGTERM received: stopping the run; the learner checkpoints first (at most 120 s)"
        ),
        "{log}"
    );
    assert!(
        log.contains("learner exited (status 3, stopped) after the stop request"),
        "{log}"
    );
    assert!(
        !log.contains("restart"),
        "nothing is restarted while stopping: {log}"
    );
}

#[test]
fn sighup_and_sigquit_stop_the_run_like_sigterm() {
    for (sig, name) in [(libc::SIGHUP, "SIGHUP"), (libc::SIGQUIT, "SIGQUIT")] {
        let f = Fake::new(&name.to_lowercase());
        f.plan("learner-0", &["rows:1", "finish"]);
        let child = f.spawn(&f.args(&[]));
        wait_ready(&f, 1);
        kill(&child, sig);
        let out = child.wait_with_output().unwrap();
        assert_eq!(out.status.code(), Some(3), "{name}: {}", stderr(&out));
        assert!(
            last_line(&out).starts_with(&format!(
                "stopped at epoch 1 of 3; resume with deploy/run_local.sh --resume --run-id {}",
                f.id
            )),
            "{name}: {}",
            last_line(&out)
        );
        let ev = f.events();
        assert!(
            ev.contains(" learner-0 term learner-gone=no"),
            "{name}: {ev}"
        );
        for stem in ["actor-0", "actor-1", "reward-trainer-0"] {
            assert!(
                ev.contains(&format!(" {stem} term learner-gone=yes")),
                "{name}: {stem} was stopped before the learner had exited: {ev}"
            );
        }
        let log = f.launcher_log();
        assert!(
            log.contains(&format!(
                "{name} received: stopping the run; the learner checkpoints"
            )),
            "{log}"
        );
        // Every role was stopped and reaped, so the next launch finds nothing to clean.
        let out = f.run(&f.args(&["--resume"]));
        assert_eq!(out.status.code(), Some(0), "{name}: {}", stderr(&out));
        assert!(
            !f.launcher_log().contains("leftover"),
            "{}",
            f.launcher_log()
        );
    }
}

#[test]
fn sigint_without_a_manifest_counts_the_metrics_rows() {
    let f = Fake::new("int");
    f.plan("learner-0", &["rows:1"]);
    let child = f.spawn(&f.args(&[]));
    wait_ready(&f, 1);
    kill(&child, libc::SIGINT);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        last_line(&out).starts_with("stopped at epoch 1 of 3; resume with "),
        "{}",
        last_line(&out)
    );
}

#[test]
fn a_learner_that_ignores_sigterm_gets_the_grace_then_everything_is_stopped() {
    let f = Fake::new("grace");
    f.plan("learner-0", &["deaf"]);
    let child = f.spawn(&f.args(&["--stop-grace", "1"]));
    wait_ready(&f, 1);
    let learner = f.pid("learner-0", 1);
    let t = Instant::now();
    kill(&child, libc::SIGTERM);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        t.elapsed() >= Duration::from_secs(1),
        "the grace was not given"
    );
    let log = f.launcher_log();
    assert!(log.contains("the learner did not stop within 1 s"), "{log}");
    assert!(log.contains("SIGKILL to learner (pid"), "{log}");
    assert!(log.contains("learner stopped (killed by SIGKILL)"), "{log}");
    assert!(f.events().contains(" actor-0 term learner-gone=no"));
    assert!(!alive(learner));
}

#[test]
fn a_second_sigint_stops_everything_at_once() {
    let f = Fake::new("int2");
    f.plan("learner-0", &["deaf"]);
    f.plan("actor-0", &["deaf"]);
    let child = f.spawn(&f.args(&["--stop-grace", "100"]));
    wait_ready(&f, 1);
    kill(&child, libc::SIGINT);
    f.wait_event("learner-0", "term ignored", 1);
    let t = Instant::now();
    kill(&child, libc::SIGINT);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    // Neither the 100 s grace nor the 5 s between SIGTERM and SIGKILL was waited for.
    assert!(t.elapsed() < Duration::from_secs(4), "{:?}", t.elapsed());
    assert!(
        f.launcher_log()
            .contains("second SIGINT: stopping every process now")
    );
    for stem in ["learner-0", "actor-0"] {
        assert!(!alive(f.pid(stem, 1)), "{stem} still alive");
    }
}

#[test]
fn a_killed_launcher_takes_its_roles_along_and_the_next_launch_cleans_up() {
    let f = Fake::new("kill9");
    // actor-0 ignores SIGTERM, so it outlives its launcher and the next launch must stop it.
    f.plan("actor-0", &["deaf", "run"]);
    f.plan("learner-0", &["run", "finish"]);
    let child = f.spawn(&f.args(&[]));
    wait_ready(&f, 1);
    // Stale shared memory and an iceoryx2 root with a link to something precious inside.
    let shm = PathBuf::from(format!("/dev/shm/imfake{}_stale_node", f.id));
    std::fs::write(&shm, b"x").unwrap();
    let root = f.bin.join("ipc").join(&f.id);
    std::fs::create_dir_all(root.join("nodes")).unwrap();
    let precious = f.root.join("precious");
    std::fs::write(&precious, b"keep").unwrap();
    std::os::unix::fs::symlink(&precious, root.join("nodes/link")).unwrap();

    kill(&child, libc::SIGKILL);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.signal(), Some(libc::SIGKILL));
    // PR_SET_PDEATHSIG: each role got SIGTERM when the launcher died.
    for stem in ["learner-0", "reward-trainer-0", "actor-1"] {
        f.wait_event(stem, "exit 3", 1);
        let pid = f.pid(stem, 1);
        wait_for(&format!("{stem} to exit"), || !alive(pid));
    }
    f.wait_event("actor-0", "term ignored", 1);
    let deaf = f.pid("actor-0", 1);
    assert!(alive(deaf), "the deaf actor should still run");

    let out = f.run(&f.args(&["--resume"]));
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let log = f.launcher_log();
    assert!(
        log.contains(&format!(
            "stopped 1 leftover process(es) of an earlier launch of this run (pid {deaf})"
        )),
        "{log}"
    );
    assert!(
        log.contains("shared-memory entries of an earlier launch"),
        "{log}"
    );
    assert!(!alive(deaf));
    assert!(!shm.exists(), "stale shared memory left");
    assert!(!root.exists(), "stale iceoryx2 root left");
    assert_eq!(std::fs::read(&precious).unwrap(), b"keep");
}

#[test]
fn a_live_run_is_refused_at_once_naming_its_launcher() {
    let f = Fake::new("live");
    let first = f.spawn(&f.args(&[]));
    wait_ready(&f, 1);
    let t = Instant::now();
    let out = f.run(&f.args(&["--resume"]));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "not at once: {:?}",
        t.elapsed()
    );
    let line = last_line(&out);
    assert!(
        line.contains(&format!(
            "run {} is live: its launcher (pid {}) holds ",
            f.id,
            first.id()
        )),
        "{line}"
    );
    assert!(line.ends_with("/run.lock"), "{line}");
    // The live run was not disturbed.
    assert_eq!(f.starts("learner-0"), 1);
    kill(&first, libc::SIGTERM);
    assert_eq!(first.wait_with_output().unwrap().status.code(), Some(3));
}

#[test]
fn resume_keeps_the_stored_config_and_refuses_a_changed_one() {
    let f = Fake::new("resume");
    f.plan("learner-0", &["finish"]);
    let stored = f.dir().join("config.toml");
    // Nothing to resume yet.
    let out = f.run(&["--resume"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        last_line(&out).ends_with("--resume needs --run-id"),
        "{}",
        last_line(&out)
    );
    let out = f.run(&f.args(&["--resume"]));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        last_line(&out).contains("--resume: no run directory "),
        "{}",
        last_line(&out)
    );
    assert!(!f.dir().exists(), "a refused resume made the run directory");

    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = std::fs::read_to_string(&stored).unwrap();
    assert!(text.contains("epochs = 3"), "{text}");

    // A fresh launch must not write into it.
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        last_line(&out).ends_with(&format!(
            "runs/{} exists; continue it with --resume or pick another --run-id",
            f.id
        )),
        "{}",
        last_line(&out)
    );
    // A changed value is refused with the key, the stored and the new value.
    let out = f.run(&f.args(&["--resume", "--epochs", "8"]));
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(
        last_line(&out),
        format!(
            "imagine-launch: --resume: run.epochs is 3 in runs/{}/config.toml, 8 now",
            f.id
        )
    );
    std::fs::write(
        f.root.join("seed5.toml"),
        "actors = 2\nepochs = 3\nseed = 5\n",
    )
    .unwrap();
    let out = f.run(&["--run-id", &f.id, "--config", "seed5.toml", "--resume"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        last_line(&out).contains("--resume: run.seed is 1 in "),
        "{}",
        last_line(&out)
    );
    assert!(
        f.launcher_log().contains("run.seed is 1 in "),
        "refusals are in the run's log"
    );
    assert_eq!(
        std::fs::read_to_string(&stored).unwrap(),
        text,
        "config.toml changed"
    );
    assert!(
        !std::fs::read_dir(f.dir()).unwrap().flatten().any(|e| e
            .file_name()
            .to_string_lossy()
            .starts_with(".config-resume")),
        "the temporary config was left"
    );

    // No config option: the stored one as it is. The same config again: accepted.
    let out = f.run(&["--run-id", &f.id, "--resume"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(f.launcher_log().contains("resuming with the stored config"));
    let out = f.run(&f.args(&["--resume"]));
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        f.launcher_log()
            .contains("resuming: the config asked for equals the stored one")
    );
    assert_eq!(std::fs::read_to_string(&stored).unwrap(), text);
    assert_eq!(f.starts("learner-0"), 3);
}

#[test]
fn config_paths_are_the_callers_and_bad_input_is_one_line_with_status_2() {
    let f = Fake::new("paths");
    f.plan("learner-0", &["finish"]);
    let elsewhere = f.root.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    std::fs::write(elsewhere.join("mine.toml"), "actors = 1\nepochs = 7\n").unwrap();
    let run = |cwd: &Path, args: &[&str]| {
        let mut c = f.command(args);
        c.current_dir(cwd);
        c.output().unwrap()
    };
    let out = run(&elsewhere, &["--run-id", &f.id, "--config", "mine.toml"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let cfg = std::fs::read_to_string(f.dir().join("config.toml")).unwrap();
    assert!(
        cfg.contains("epochs = 7") && cfg.contains("actors = 1"),
        "{cfg}"
    );

    // The default preset, and the default run id <preset>-<date>-<time>.
    let out = run(&f.root, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let ids: Vec<String> = std::fs::read_dir(&f.runs)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("smoke-"))
        .collect();
    assert_eq!(ids.len(), 1, "{ids:?}");
    assert_eq!(ids[0].len(), "smoke-20260101-120000".len(), "{ids:?}");

    for (args, says) in [
        (
            vec!["--config", "nope.toml"],
            "imagine-launch: config file nope.toml not found",
        ),
        (
            vec!["--preset", "nope"],
            "imagine-launch: no preset 'nope' in ",
        ),
        (
            vec!["--run-id", "sv-bad-device", "--device", "tpu"],
            "imagine-launch: imagine-config: learner.device: \"tpu\" is not a device",
        ),
        (
            vec!["--epoch", "3"],
            "imagine-launch: unexpected argument '--epoch'",
        ),
    ] {
        let out = run(&f.root, &args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(
            last_line(&out).starts_with(says),
            "{args:?}: {}",
            last_line(&out)
        );
        assert_eq!(
            stderr(&out).lines().count(),
            1,
            "{args:?}: {}",
            stderr(&out)
        );
    }
    std::fs::write(f.root.join("bad.toml"), "bad = 1\n").unwrap();
    let out = run(
        &f.root,
        &["--run-id", "sv-bad-config", "--config", "bad.toml"],
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        last_line(&out).contains("bad.toml (line 1): unknown field `bad`"),
        "{}",
        last_line(&out)
    );
    // A refused fresh launch leaves nothing: its run directory is never made.
    assert!(!f.runs.join("sv-bad-config").exists());
}

#[test]
fn bad_ids_seeds_runs_directories_and_runs_too_big_are_refused_before_anything_is_made() {
    let f = Fake::new("early");
    f.plan("learner-0", &["finish"]);
    std::fs::write(f.root.join("huge.toml"), "actors = 2\nmemory = huge\n").unwrap();
    let file = f.root.join("a-file");
    std::fs::write(&file, "not a directory").unwrap();
    let file_arg = file.display().to_string();
    let nested = format!("{file_arg}/runs");
    let cases: [(Vec<&str>, &str); 7] = [
        (
            vec!["--run-id=-x"],
            "imagine-launch: invalid value '-x' for '--run-id <ID>': \"-x\": must not start with '-'",
        ),
        (
            vec!["--run-id=--help"],
            "imagine-launch: invalid value '--help' for '--run-id <ID>': \"--help\": must not start",
        ),
        (
            vec!["--run-id", "sv-seed", "--seed", "18446744073709551616"],
            "imagine-launch: invalid value '18446744073709551616' for '--seed <S>'",
        ),
        (
            vec!["--run-id", "sv-huge", "--config", "huge.toml"],
            "imagine-launch: imagine-config: policy.buffer_episodes = 10000000 needs 636.4 GB of \
             replay",
        ),
        (
            vec!["--run-id", "sv-file", "--runs-dir", &file_arg],
            "imagine-launch: runs directory ",
        ),
        (
            vec!["--run-id", "sv-nested", "--runs-dir", &nested],
            "imagine-launch: runs directory ",
        ),
        (
            vec!["--run-id", "sv-nested", "--runs-dir", &nested, "--resume"],
            "imagine-launch: runs directory ",
        ),
    ];
    for (args, says) in cases {
        let out = f.run(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        let err = stderr(&out);
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with(says), "{args:?}: {err}");
        if args.contains(&"--runs-dir") {
            // Named as the user sees it: relative to where they launched from.
            let want = if args.contains(&nested.as_str()) {
                "runs directory a-file/runs: a-file is a file, not a directory"
            } else {
                "runs directory a-file is a file, not a directory"
            };
            assert!(err.trim_end().ends_with(want), "{err}");
        }
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"not a directory");
    // Nothing was made, and no role ever started.
    assert!(!f.runs.exists(), "{:?}", std::fs::read_dir(&f.runs).ok());
    assert_eq!(f.events(), "");
    // The configs were checked (the memory too) without writing one.
    let resolves = std::fs::read_to_string(f.bin.join("resolves")).unwrap();
    assert!(resolves.lines().all(|l| l == "out=none"), "{resolves}");
}

#[test]
fn every_launch_checks_the_config_and_its_memory_before_it_starts() {
    let f = Fake::new("checks");
    f.plan("learner-0", &["finish"]);
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let resolves = || std::fs::read_to_string(f.bin.join("resolves")).unwrap();
    // Fresh: checked before the run directory is made, then written into it.
    let stored = f.dir().canonicalize().unwrap().join("config.toml");
    assert_eq!(resolves(), format!("out=none\nout={}\n", stored.display()));
    // Resumed as stored: resolved again (memory, a broken file) into a temporary file.
    let out = f.run(&["--run-id", &f.id, "--resume"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let last = resolves().lines().last().unwrap().to_string();
    assert!(last.contains("/.config-resume-"), "{last}");
    // A stored config that lost its end is refused, naming the file and the missing key.
    std::fs::write(&stored, "[run]\nseed = 1\nepochs = 3\n").unwrap();
    let out = f.run(&["--run-id", &f.id, "--resume"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert_eq!(
        last_line(&out),
        format!(
            "imagine-launch: runs/{}/config.toml: run.actors missing: the file is incomplete \
             (truncated?), a run's config holds every key",
            f.id
        )
    );
    // And one cut inside a line, naming the file and the line.
    std::fs::write(
        &stored,
        "[run]\nseed = 1\nepochs = 3\nactors = 2\nschedule = \"lock",
    )
    .unwrap();
    let out = f.run(&["--run-id", &f.id, "--resume", "--epochs", "3"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        last_line(&out).starts_with(&format!(
            "imagine-launch: runs/{}/config.toml (line 5): ",
            f.id
        )),
        "{}",
        last_line(&out)
    );
    assert_eq!(stderr(&out).lines().count(), 1, "{}", stderr(&out));
}

/// A stderr nobody takes lines from: a pipe filled to the brim that nobody reads, or a
/// terminal whose output is suspended (what Ctrl-S does).
enum Stuck {
    Pipe,
    PausedTerminal,
}

/// The launcher's stderr for `stuck`, and the other end (kept open, never read, so writes
/// block instead of failing).
fn stuck_stderr(stuck: &Stuck) -> (std::os::fd::OwnedFd, std::os::fd::OwnedFd) {
    use std::os::fd::FromRawFd;
    let mut fds = [0; 2];
    // SAFETY: plain system calls on descriptors this test owns.
    unsafe {
        match stuck {
            Stuck::Pipe => {
                assert_eq!(libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC), 0);
                let (r, w) = (fds[0], fds[1]);
                // Fill it (non-blocking for the filling only: the launcher gets it blocking).
                let flags = libc::fcntl(w, libc::F_GETFL);
                assert_eq!(libc::fcntl(w, libc::F_SETFL, flags | libc::O_NONBLOCK), 0);
                let chunk = [b'x'; 4096];
                let mut filled = 0;
                while libc::write(w, chunk.as_ptr().cast(), chunk.len()) > 0 {
                    filled += 1;
                }
                assert!(filled > 0);
                assert_eq!(libc::fcntl(w, libc::F_SETFL, flags), 0);
                (OwnedFd::from_raw_fd(w), OwnedFd::from_raw_fd(r))
            }
            Stuck::PausedTerminal => {
                let (mut master, mut slave) = (0, 0);
                let r = libc::openpty(
                    &mut master,
                    &mut slave,
                    std::ptr::null_mut(),
                    std::ptr::null(),
                    std::ptr::null(),
                );
                assert_eq!(r, 0, "openpty");
                libc::fcntl(master, libc::F_SETFD, libc::FD_CLOEXEC);
                libc::fcntl(slave, libc::F_SETFD, libc::FD_CLOEXEC);
                // Output suspended: every write to the terminal blocks.
                assert_eq!(libc::tcflow(slave, libc::TCOOFF), 0);
                assert_eq!(libc::isatty(slave), 1);
                (OwnedFd::from_raw_fd(slave), OwnedFd::from_raw_fd(master))
            }
        }
    }
}

use std::os::fd::OwnedFd;

/// Wait for `child` at most `within`; kill it and fail if it takes longer.
fn exit_within(child: &mut Child, within: Duration, what: &str) -> std::process::ExitStatus {
    let end = Instant::now() + within;
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if Instant::now() > end {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: the launcher did not end within {within:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_stderr_that_cannot_be_written_never_holds_the_supervision() {
    for stuck in [Stuck::Pipe, Stuck::PausedTerminal] {
        let what = match stuck {
            Stuck::Pipe => "a full pipe",
            Stuck::PausedTerminal => "a paused terminal",
        };
        let f = Fake::new(if matches!(stuck, Stuck::Pipe) {
            "pipe"
        } else {
            "tty"
        });
        f.plan("learner-0", &["run", "finish"]);
        // A stop: every role stopped in order, exit 3, on time (the grace is not needed).
        let (err, _other) = stuck_stderr(&stuck);
        let mut child = f.command(&f.args(&[])).stderr(err).spawn().unwrap();
        wait_ready(&f, 1);
        // On a terminal the status line is redrawn every second meanwhile: let a few go.
        std::thread::sleep(Duration::from_millis(2500));
        let t = Instant::now();
        kill(&child, libc::SIGTERM);
        let st = exit_within(&mut child, Duration::from_secs(10), what);
        assert_eq!(st.code(), Some(3), "{what}");
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "{what}: {:?}",
            t.elapsed()
        );
        let log = f.launcher_log();
        assert!(
            log.contains("learner exited (status 3, stopped) after the stop request"),
            "{what}: {log}"
        );
        assert!(
            log.contains("stopped at epoch 0 of 3; resume with "),
            "{what}: {log}"
        );
        // A run to its end, restarts and all.
        let (err, _other) = stuck_stderr(&stuck);
        let mut child = f
            .command(&f.args(&["--resume"]))
            .stderr(err)
            .spawn()
            .unwrap();
        let st = exit_within(&mut child, Duration::from_secs(20), what);
        assert_eq!(st.code(), Some(0), "{what}: {}", f.launcher_log());
        assert!(
            f.launcher_log()
                .contains(&format!("run {} finished: ", f.id)),
            "{what}: {}",
            f.launcher_log()
        );
    }
}

/// Whether `lock` is held by someone (flock(1) fails to take it at once).
fn held(lock: &Path) -> bool {
    !Command::new("flock")
        .args(["-n", "-s"])
        .arg(lock)
        .arg("true")
        .status()
        .unwrap()
        .success()
}

#[test]
fn shared_memory_names_of_another_live_run_are_refused_and_a_dead_ones_taken_over() {
    let f = Fake::new("collide");
    f.plan("learner-0", &["finish"]);
    // What a run in another directory whose names hash like ours would have left: the root
    // of the names (the fake imagine-config's) naming that directory.
    let other = f.root.join("elsewhere/runs").join(&f.id);
    std::fs::create_dir_all(&other).unwrap();
    let root = f.bin.join("ipc").join(&f.id);
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(root.join("run-dir"), other.to_str().unwrap()).unwrap();
    // It is live: flock(1) holds its run.lock as its launcher would (itself only, -o: the
    // sleep does not inherit it, so killing flock frees it).
    let lock = other.join("run.lock");
    let mut holder = Command::new("flock")
        .arg("-o")
        .arg(&lock)
        .args(["sleep", "60"])
        .spawn()
        .unwrap();
    wait_for("the other run's lock", || held(&lock));
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let line = last_line(&out);
    assert!(
        line.contains("collide with those of the live run")
            && line.contains(&format!("elsewhere/runs/{}", f.id)),
        "{line}"
    );
    assert!(
        root.join("run-dir").exists(),
        "the live run's files were touched"
    );
    assert_eq!(f.launched("learner"), 0);
    // Nothing but the lock was written: the same launch goes ahead later without --resume.
    let left: Vec<_> = std::fs::read_dir(f.dir())
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left, ["run.lock"], "{left:?}");
    let _ = holder.kill();
    let _ = holder.wait();
    // Dead: its leftovers go with ours, and the run starts.
    let out = f.run(&f.args(&[]));
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        f.launcher_log()
            .contains("which is not running: removing them"),
        "{}",
        f.launcher_log()
    );
    assert!(!root.exists(), "the dead run's names were not removed");
}

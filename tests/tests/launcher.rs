//! End to end, the launcher with the real roles: a run stopped by SIGTERM, and a run whose
//! launcher was killed with SIGKILL, both continue with `--resume` to exactly the metrics of an
//! uninterrupted run; a live run cannot be launched twice; `--resume` refuses a changed config;
//! SIGHUP (a closed terminal) stops a run like SIGTERM; the launcher and the roles agree on
//! which run ids are valid.

use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use imagine_e2e::{
    assert_nothing_left, epochs_written, launch_background, metrics_without_timing, processes_of,
    relaunch, repo_root, wait_for,
};

const ARGS: [&str; 6] = ["--preset", "smoke", "--actors", "2", "--epochs", "12"];

/// The metrics of an uninterrupted 12-epoch smoke run (computed once per test process).
fn reference() -> &'static Vec<Vec<String>> {
    static REF: OnceLock<Vec<Vec<String>>> = OnceLock::new();
    REF.get_or_init(|| {
        let run = format!("e2e-launch-ref-{}", std::process::id());
        let out = launch_background(&run, &ARGS).wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let dir = repo_root().join("runs").join(&run);
        let m = metrics_without_timing(&dir);
        assert_eq!(m.len(), 13);
        let _ = std::fs::remove_dir_all(&dir);
        m
    })
}

fn signal(pid: u32, sig: &str) {
    let st = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success());
}

#[test]
fn a_run_stopped_by_sigterm_resumes_to_the_metrics_of_an_uninterrupted_run() {
    let run = format!("e2e-launch-term-{}", std::process::id());
    let dir = repo_root().join("runs").join(&run);
    let child = launch_background(&run, &ARGS);
    wait_for("2 epochs", Duration::from_secs(180), || {
        epochs_written(&dir) >= 2
    });

    // While it runs, a second launch of the same run is refused at once, naming its launcher.
    let twice = relaunch(&run, &["--resume"]);
    assert_eq!(twice.status.code(), Some(2), "{}", twice.stderr);
    assert!(
        twice.stderr.contains(&format!(
            "run {run} is live: its launcher (pid {}) holds ",
            child.id()
        )),
        "{}",
        twice.stderr
    );

    signal(child.id(), "-TERM");
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    let last = stderr.lines().last().unwrap();
    let epoch: u64 = last
        .strip_prefix("stopped at epoch ")
        .and_then(|r| r.split(' ').next())
        .and_then(|e| e.parse().ok())
        .unwrap_or_else(|| panic!("{last}"));
    assert!((2..12).contains(&epoch), "{last}");
    assert!(
        last.ends_with(&format!(
            " of 12; resume with deploy/run_local.sh --resume --run-id {run}"
        )),
        "{last}"
    );
    assert_nothing_left(&run);
    let log = std::fs::read_to_string(dir.join("logs/launcher.log")).unwrap();
    assert!(log.contains("SIGTERM received: stopping the run"), "{log}");

    // A changed value is refused; a fresh launch of the same id too.
    let changed = relaunch(&run, &["--resume", "--epochs", "8"]);
    assert_eq!(changed.status.code(), Some(2), "{}", changed.stderr);
    // The path is shown relative to the current directory when inside it (here it is not).
    let shown = dir.canonicalize().unwrap();
    let want = format!(
        "--resume: run.epochs is 12 in {}/config.toml, 8 now",
        shown.display()
    );
    assert!(changed.stderr.contains(&want), "{}", changed.stderr);
    let fresh = relaunch(&run, &ARGS);
    assert_eq!(fresh.status.code(), Some(2), "{}", fresh.stderr);
    assert!(
        fresh.stderr.contains("exists; continue it with --resume"),
        "{}",
        fresh.stderr
    );

    let resumed = relaunch(&run, &["--resume"]);
    assert!(resumed.status.success(), "{}", resumed.stderr);
    assert_eq!(
        &metrics_without_timing(&dir),
        reference(),
        "stopped and resumed"
    );
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_launcher_takes_its_roles_along_and_resume_finishes_the_run() {
    let run = format!("e2e-launch-kill9-{}", std::process::id());
    let dir = repo_root().join("runs").join(&run);
    let child = launch_background(&run, &ARGS);
    wait_for("1 epoch", Duration::from_secs(180), || {
        epochs_written(&dir) >= 1
    });
    signal(child.id(), "-KILL");
    let _ = child.wait_with_output();
    // PR_SET_PDEATHSIG: every role got SIGTERM when its launcher died.
    wait_for("the roles to exit", Duration::from_secs(60), || {
        processes_of(&run).is_empty()
    });
    let resumed = relaunch(&run, &["--resume"]);
    assert!(resumed.status.success(), "{}", resumed.stderr);
    assert_eq!(
        &metrics_without_timing(&dir),
        reference(),
        "killed and resumed"
    );
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sighup_stops_a_run_like_sigterm_with_nothing_left() {
    let run = format!("e2e-launch-hup-{}", std::process::id());
    let dir = repo_root().join("runs").join(&run);
    let child = launch_background(&run, &ARGS);
    wait_for("1 epoch", Duration::from_secs(180), || {
        epochs_written(&dir) >= 1
    });
    signal(child.id(), "-HUP");
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    let last = stderr.lines().last().unwrap();
    assert!(
        last.starts_with("stopped at epoch ")
            && last.ends_with(&format!(
                " of 12; resume with deploy/run_local.sh --resume --run-id {run}"
            )),
        "{last}"
    );
    let log = std::fs::read_to_string(dir.join("logs/launcher.log")).unwrap();
    assert!(log.contains("SIGHUP received: stopping the run"), "{log}");
    assert!(
        log.contains("learner exited (status 3, stopped) after the stop request"),
        "{log}"
    );
    // The shared memory and the iceoryx2 root are gone with the processes.
    assert_nothing_left(&run);
    let root = imagine_common::wire::Services::new(&run, &dir.canonicalize().unwrap())
        .unwrap()
        .ipc_root();
    assert!(!std::path::Path::new(&root).exists(), "{root} left");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_launcher_and_the_roles_agree_on_run_ids() {
    // Both sides use the contract's rule (imagine_contract::run_id): the launcher through its
    // --run-id parser, the roles through imagine_common::run_dir.
    let runs = std::env::temp_dir().join(format!("imagine-ids-{}", std::process::id()));
    let long = "x".repeat(64);
    let too_long = "x".repeat(65);
    let ids = [
        "a", "run-1", "a_b", "x-", "_x", "0", &long, "-x", "--help", "-", "", "a/b", "a b", "é",
        "a.b", "..", &too_long,
    ];
    imagine_e2e::build_binaries();
    for id in ids {
        let roles = imagine_common::run_dir::check_run_id(id).is_ok();
        // --resume of a run that does not exist: an accepted id is refused for that, later.
        let out = Command::new(repo_root().join("deploy/run_local.sh"))
            .args([
                "--no-build",
                &format!("--run-id={id}"),
                "--resume",
                "--runs-dir",
            ])
            .arg(&runs)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{id:?}: {stderr}");
        let launcher = stderr.contains("--resume: no run directory ");
        assert!(
            launcher || stderr.contains("for '--run-id <ID>'"),
            "{id:?}: {stderr}"
        );
        assert_eq!(launcher, roles, "{id:?}: the launcher says {stderr}");
    }
    assert!(!runs.exists(), "a refused launch made the runs directory");
}

/// `deploy/run_local.sh --help` describes every option its usage comment names, `--no-build`
/// (which only the script acts on) included.
#[test]
fn the_help_describes_every_option_of_run_local_sh() {
    imagine_e2e::build_binaries();
    let script = repo_root().join("deploy/run_local.sh");
    let text = std::fs::read_to_string(&script).unwrap();
    // The usage block: the comment lines from `#   deploy/run_local.sh` to the next blank one.
    let usage: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("#   deploy/run_local.sh"))
        .take_while(|l| l.trim() != "#")
        .collect();
    let options: Vec<&str> = usage
        .iter()
        .flat_map(|l| l.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-')))
        .filter(|w| w.starts_with("--") && w.len() > 2)
        .collect();
    assert!(options.contains(&"--no-build"), "{usage:?}");
    assert!(options.len() >= 10, "{options:?}");
    let out = Command::new(&script).arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for o in options {
        assert!(
            help.lines().any(|l| l.split_whitespace().next() == Some(o)),
            "{o} is not described by --help:\n{help}"
        );
    }
}

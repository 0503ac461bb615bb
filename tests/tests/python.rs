//! The Python package (`python/`, issue 23): installed into a fresh virtual environment under
//! `target/` exactly as docs/python.md says (`pip install ./python`), then its pytest suite
//! (`python/tests`: gymnasium's checker, the vector env against SyncVectorEnv, seeding within and
//! across processes, the reference scenarios, the authors' agent and a smoke run's checkpoint
//! against `playground evaluate`, every bad input). Needs python3 (3.11+) and PyPI; fails, never
//! skips, when either is missing.

use std::fs::File;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use imagine_e2e::{build_binaries, repo_root};

/// Run `cmd` to completion within `limit`, its output in `log`; panic with that output when it
/// fails or overruns.
fn run(mut cmd: Command, what: &str, log: &Path, limit: Duration) {
    let out = File::create(log).expect("log file");
    let child = cmd
        .stdin(Stdio::null())
        .stdout(out.try_clone().expect("log handle"))
        .stderr(out)
        .spawn();
    let mut child = child.unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().expect("wait on child") {
            break Some(st);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let text = std::fs::read_to_string(log).unwrap_or_default();
    match status {
        Some(st) if st.success() => {
            eprintln!("{what}: ok in {:.1} s", start.elapsed().as_secs_f64())
        }
        Some(st) => panic!("{what} failed ({st}); output ({}):\n{text}", log.display()),
        None => panic!("{what}: still running after {limit:?}; output so far:\n{text}"),
    }
}

#[test]
fn python_package_installs_and_its_tests_pass() {
    build_binaries();
    let root = repo_root();
    let target = root.join("target");
    let venv = target.join("python-venv");
    if venv.exists() {
        std::fs::remove_dir_all(&venv).expect("remove the old virtual environment");
    }
    let logs = target.join("python-test-logs");
    std::fs::create_dir_all(&logs).expect("log folder");
    let mut cmd = Command::new("python3");
    cmd.args(["-m", "venv"]).arg(&venv);
    run(
        cmd,
        "python3 -m venv",
        &logs.join("venv.log"),
        Duration::from_secs(120),
    );
    let python = venv.join("bin/python");
    // The venv's bin/ first, as `activate` would: the build backend runs its `maturin` there.
    let path = std::env::join_paths(std::iter::once(venv.join("bin")).chain(
        std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()),
    ))
    .expect("PATH entries");
    let pip = |args: &[&str], what: &str, log: &str, limit: u64| {
        let mut cmd = Command::new(&python);
        cmd.current_dir(&root)
            .env("PATH", &path)
            .env("PIP_DISABLE_PIP_VERSION_CHECK", "1")
            .args(["-m", "pip"])
            .args(args);
        run(cmd, what, &logs.join(log), Duration::from_secs(limit));
    };
    pip(
        &[
            "install",
            "-q",
            "maturin>=1.9,<2",
            "gymnasium>=1.0",
            "numpy",
            "pytest",
        ],
        "pip install maturin gymnasium numpy pytest",
        "pip-deps.log",
        600,
    );
    // The package's own build (maturin, cargo into this target/); the venv's maturin builds it
    // so that the step needs no second download.
    pip(
        &["install", "--no-build-isolation", "./python"],
        "pip install ./python",
        "pip-package.log",
        1800,
    );
    let mut cmd = Command::new(&python);
    // From the repository root, so that `python/imagine_playground` (the sources, without the
    // native module) does not shadow the installed package.
    cmd.current_dir(&root)
        .env("PLAYGROUND_BIN", target.join("release/playground"))
        .args([
            "-m",
            "pytest",
            "python/tests",
            "-q",
            "-p",
            "no:cacheprovider",
        ]);
    run(
        cmd,
        "pytest python/tests",
        &logs.join("pytest.log"),
        Duration::from_secs(900),
    );
    let text = std::fs::read_to_string(logs.join("pytest.log")).unwrap_or_default();
    eprintln!("{}", text.lines().last().unwrap_or(""));
}

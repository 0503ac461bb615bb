//! What every role process (actor, learner, reward-trainer) shares: the arguments the launcher
//! gives it ([`RoleArgs`]) and its `main` around the role's work ([`role_main`]): logging,
//! the config, and the exit status of the contract with the launcher (docs/processes.md).

use std::path::PathBuf;
use std::process::ExitCode;

use imagine_contract::roles::{Role, arg, parse_launch_token};

use crate::config::Config;
use crate::exit::RoleError;

/// The launcher's arguments to every role (`#[command(flatten)]` them into the role's own).
#[derive(clap::Args, Debug, Clone)]
pub struct RoleArgs {
    /// Run id (namespaces shared memory).
    #[arg(long = arg::RUN_ID)]
    pub run_id: String,
    /// Run directory (logs in <run-dir>/logs/, metrics, checkpoints).
    #[arg(long = arg::RUN_DIR)]
    pub run_dir: PathBuf,
    /// The run's resolved config.toml.
    #[arg(long = arg::CONFIG)]
    pub config: PathBuf,
    /// This launch's token (16 hex digits, drawn by the launcher): every message is stamped
    /// with it, and messages of other launches of the run are dropped (`imagine_common::ipc`).
    #[arg(long = arg::LAUNCH, value_parser = parse_launch_token)]
    pub launch: u64,
}

/// Call first in a role's or tool's `main`: with `--wire-schema` ([`arg::WIRE_SCHEMA`]) as its
/// only argument, print the build's wire schema ([`crate::wire::WIRE_SCHEMA`]) and exit 0,
/// before any argument parsing. The launcher asks every binary before a start and refuses
/// binaries of two builds, which would drop each other's every message.
pub fn answer_wire_schema() {
    let mut args = std::env::args_os().skip(1);
    if let (Some(a), None) = (args.next(), args.next())
        && a.to_str().and_then(|a| a.strip_prefix("--")) == Some(arg::WIRE_SCHEMA)
    {
        println!("{}", crate::wire::WIRE_SCHEMA);
        std::process::exit(0);
    }
}

/// The pid of actor `k` of the run in `run_dir` that the launcher of this process started: a
/// child of this process's parent whose command line is `imagine-actor … --run-dir <run_dir>
/// … --actor <k>` (the launcher's arguments, [`RoleArgs`]). None when this process was not
/// started by a launcher or the actor is not running.
pub fn sibling_actor(run_dir: &std::path::Path, k: u32) -> Option<i32> {
    // SAFETY: getppid cannot fail and has no side effects.
    let parent = unsafe { libc::getppid() };
    if parent <= 1 {
        return None;
    }
    actor_child_of(parent, run_dir, k)
}

/// The child of `parent` that runs actor `k` of the run in `run_dir`, by its command line.
fn actor_child_of(parent: i32, run_dir: &std::path::Path, k: u32) -> Option<i32> {
    use std::os::unix::ffi::OsStrExt;
    let (dir, index) = (run_dir.as_os_str().as_bytes(), k.to_string());
    let (run_dir_flag, actor_flag) = (format!("--{}", arg::RUN_DIR), format!("--{}", arg::ACTOR));
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<i32>().ok()) else {
            continue;
        };
        // Field 4 of stat is the parent; the command name before it may hold spaces.
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<i32>().ok());
        if ppid != Some(parent) {
            continue;
        }
        let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
        let value = |flag: &[u8]| args.windows(2).find(|w| w[0] == flag).map(|w| w[1]);
        let binary = Role::Actor(k).binary().as_bytes();
        let is_actor = args.first().is_some_and(|a| a.ends_with(binary));
        if is_actor
            && value(run_dir_flag.as_bytes()) == Some(dir)
            && value(actor_flag.as_bytes()) == Some(index.as_bytes())
        {
            return Some(pid);
        }
    }
    None
}

/// What every role process's `main` does around its work: log to
/// `<run_dir>/logs/<stem>.log`, load the run's resolved config, run `work` on it, and end with
/// the contract's status. An early end is logged; unless a stop signal caused it, it is also
/// printed on stderr as `<binary>: <why>`, the line the launcher reports.
pub fn role_main(
    role: Role,
    args: &RoleArgs,
    work: impl FnOnce(Config) -> Result<(), RoleError>,
) -> ExitCode {
    let (binary, name) = (role.binary(), &role.stem());
    let (run_dir, config) = (&args.run_dir, &args.config);
    // Kept to the end: dropping it flushes the log.
    let _log = match crate::logging::init(run_dir, role) {
        Ok(g) => g,
        Err(e) => {
            let why = RoleError::Refused(format!("{}: {e}", run_dir.display()));
            return end_early(binary, name, why);
        }
    };
    let result = Config::load(config)
        .map_err(|e| RoleError::Refused(e.to_string()))
        .and_then(work);
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => end_early(binary, name, e),
    }
}

/// Log why the role ends early, print it on stderr unless it was stopped, give its status.
///
/// Never panics: stderr is a file in the run directory, and when that disk is full the last
/// words cannot be written. `eprintln!` would panic then (status 101, which the launcher
/// restarts like a crash, on the same full disk); the status is what the launcher needs, and
/// it names the run directory itself when these words are missing.
fn end_early(binary: &str, name: &str, e: RoleError) -> ExitCode {
    match &e {
        RoleError::Stopped => tracing::info!("{name} stopped by a signal"),
        e => {
            tracing::error!("{name} failed: {e}");
            last_words(&mut std::io::stderr(), binary, e);
        }
    }
    e.exit_code()
}

/// `<binary>: <why>` on `out`, whatever `out` says (a write error is dropped).
fn last_words(out: &mut impl std::io::Write, binary: &str, why: &RoleError) {
    let _ = writeln!(out, "{binary}: {why}");
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        role: RoleArgs,
    }

    #[test]
    fn a_sibling_actor_is_found_by_its_arguments_and_its_parent() {
        let dir = tempfile::tempdir().unwrap();
        // Not under a launcher of ours: this test's parent is cargo, which started no actor.
        assert_eq!(sibling_actor(dir.path(), 0), None);
        // A shell stands in for the launcher: it starts an "actor" (bash under the actor's
        // name, sleeping; its arguments after the script are not parsed) with the launcher's
        // arguments, and lookalikes of another run and of another actor.
        let d = dir.path().display();
        let actor = |run: &str, k: u32| {
            format!("{d}/imagine-actor -c 'sleep 30; :' x --run-dir {d}/{run} --actor {k} &")
        };
        let script = format!(
            "ln -s \"$(command -v bash)\" {d}/imagine-actor; {} {} {} echo $!; wait",
            actor("other", 1),
            actor("run", 2),
            actor("run", 1)
        );
        let mut launcher = std::process::Command::new("bash");
        // A group of its own, so the shell and its sleeping children go in one kill.
        std::os::unix::process::CommandExt::process_group(&mut launcher, 0);
        let mut launcher = launcher
            .args(["-c", &script])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufRead::read_line(
            &mut std::io::BufReader::new(launcher.stdout.take().unwrap()),
            &mut line,
        )
        .unwrap();
        let want: i32 = line.trim().parse().unwrap();
        let shell = launcher.id() as i32;
        // The shell has forked the actor; its exec may still be under way.
        let start = std::time::Instant::now();
        let mut found = None;
        while found.is_none() && start.elapsed().as_secs() < 10 {
            found = actor_child_of(shell, &dir.path().join("run"), 1);
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        assert_eq!(found, Some(want));
        assert_eq!(actor_child_of(shell, &dir.path().join("run"), 3), None);
        assert_eq!(
            actor_child_of(shell, &dir.path().join("elsewhere"), 1),
            None
        );
        assert_eq!(
            actor_child_of(std::process::id() as i32, &dir.path().join("run"), 1),
            None
        );
        // SAFETY: kill on the process group this test made.
        unsafe { libc::kill(-shell, libc::SIGKILL) };
        let _ = launcher.wait();
    }

    #[test]
    fn the_launchers_arguments_are_required() {
        let w = Wrapper::try_parse_from([
            "x",
            "--run-id",
            "r",
            "--run-dir",
            "d",
            "--config",
            "c",
            "--launch",
            "00ff",
        ])
        .unwrap();
        assert_eq!(w.role.launch, 255);
        assert_eq!(w.role.run_id, "r");
        assert_eq!(w.role.run_dir, PathBuf::from("d"));
        assert_eq!(w.role.config, PathBuf::from("c"));
        assert!(Wrapper::try_parse_from(["x", "--run-id", "r", "--run-dir", "d"]).is_err());
    }

    /// A writer on a full disk.
    struct Full;

    impl std::io::Write for Full {
        fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
            Err(std::io::Error::from_raw_os_error(libc::ENOSPC))
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Err(std::io::Error::from_raw_os_error(libc::ENOSPC))
        }
    }

    #[test]
    fn last_words_on_a_full_disk_do_not_panic() {
        let why = RoleError::Crash("x".into());
        last_words(&mut Full, "imagine-test", &why);
        let mut ok = Vec::new();
        last_words(&mut ok, "imagine-test", &why);
        assert_eq!(ok, b"imagine-test: x\n");
    }

    // The only test that calls role_main: it installs the process's global log subscriber.
    #[test]
    fn a_config_that_does_not_load_is_refused_with_status_2_and_logged() {
        let dir = tempfile::tempdir().unwrap();
        let args = RoleArgs {
            run_id: "t".into(),
            run_dir: dir.path().to_path_buf(),
            config: dir.path().join("missing.toml"),
            launch: 1,
        };
        let mut ran = false;
        let code = role_main(Role::Actor(7), &args, |_| {
            ran = true;
            Ok(())
        });
        assert_eq!(code, ExitCode::from(2));
        assert!(!ran, "the work ran without a config");
        let log = std::fs::read_to_string(dir.path().join("logs/actor-7.log")).unwrap();
        assert!(
            log.contains("actor-7 failed") && log.contains("missing.toml"),
            "{log}"
        );
    }
}

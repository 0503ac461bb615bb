//! What every role process (actor, learner, reward-trainer) shares: the arguments the launcher
//! gives it ([`RoleArgs`]) and its `main` around the role's work ([`role_main`]): logging,
//! the config, and the exit status of the contract with the launcher (docs/processes.md).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::config::Config;
use crate::exit::RoleError;

/// The launcher's arguments to every role (`#[command(flatten)]` them into the role's own).
#[derive(clap::Args, Debug, Clone)]
pub struct RoleArgs {
    /// Run id (namespaces shared memory).
    #[arg(long)]
    pub run_id: String,
    /// Run directory (logs in <run-dir>/logs/, metrics, checkpoints).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run's resolved config.toml.
    #[arg(long)]
    pub config: PathBuf,
}

/// What every role process's `main` does around its work: log to `<run_dir>/logs/<name>.log`,
/// load the run's resolved config, run `work` on it, and end with the contract's status. An
/// early end is logged; unless a stop signal caused it, it is also printed on stderr as
/// `<binary>: <why>`, the line the launcher reports.
pub fn role_main(
    binary: &str,
    name: &str,
    args: &RoleArgs,
    work: impl FnOnce(Config) -> Result<(), RoleError>,
) -> ExitCode {
    let (run_dir, config) = (&args.run_dir, &args.config);
    // Kept to the end: dropping it flushes the log.
    let _log = match crate::logging::init(run_dir, name) {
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
    fn the_launchers_three_arguments_are_required() {
        let w = Wrapper::try_parse_from(["x", "--run-id", "r", "--run-dir", "d", "--config", "c"])
            .unwrap();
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
        };
        let mut ran = false;
        let code = role_main("imagine-test", "tester-0", &args, |_| {
            ran = true;
            Ok(())
        });
        assert_eq!(code, ExitCode::from(2));
        assert!(!ran, "the work ran without a config");
        let log = std::fs::read_to_string(dir.path().join("logs/tester-0.log")).unwrap();
        assert!(
            log.contains("tester-0 failed") && log.contains("missing.toml"),
            "{log}"
        );
    }
}

//! The launcher's command line, as `docs/processes.md` ("The launcher's command line") fixes it.

use std::path::PathBuf;

use std::io::Write;

use clap::Parser;
use imagine_contract::overrides::Overrides;
use imagine_contract::run_id::check_run_id;
use imagine_contract::status::ToolStatus;

/// The preset a fresh run uses when neither `--preset` nor `--config` is given.
pub const DEFAULT_PRESET: &str = "smoke";

/// `deploy/run_local.sh [options]`: one run of the actors, the learner and the reward-trainer.
#[derive(Parser, Debug, Clone, PartialEq)]
#[command(
    name = "run_local.sh",
    bin_name = "deploy/run_local.sh",
    about = "Launch, supervise, stop and resume an IMAGINE run on this machine",
    after_help = "Before anything is made the config is resolved and checked, with the memory \
the run needs at most (its replay, its reward memory, its processes) against what this machine \
has available. \
Exit status: 0 every epoch done; 1 failed (a restart budget ran out, or anything else); 2 \
refused (bad option or config, a run too big for the memory, a runs directory that cannot be \
written, live run, changed config on --resume, a role that exits 2 or 5, a full disk); 3 \
stopped by SIGTERM, SIGINT, SIGHUP or SIGQUIT (resume with --resume --run-id ID). \
The contract is docs/processes.md."
)]
pub struct Args {
    /// A preset, deploy/presets/NAME.toml (default: smoke; with --resume: the stored config).
    #[arg(long, value_name = "NAME", conflicts_with = "config", value_parser = parse_preset)]
    pub preset: Option<String>,
    /// A config file (TOML), relative to the current directory.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The config's values this launch changes (`--actors`, `--epochs`, `--seed`,
    /// `--free-running`, `--device`: the contract's).
    #[command(flatten)]
    pub overrides: Overrides,
    /// The run id (1 to 64 letters, digits, '-', '_', not starting with '-'; default:
    /// <preset>-<date>-<time>).
    #[arg(long, value_name = "ID", value_parser = parse_run_id)]
    pub run_id: Option<String>,
    /// Where run directories live (default: <repo>/runs); a path that is not a writable
    /// directory is refused before anything starts.
    #[arg(long, value_name = "DIR")]
    pub runs_dir: Option<PathBuf>,
    /// Continue the run in an existing run directory from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// At most this many restarts of each process kind in any sliding hour.
    #[arg(long, value_name = "K", default_value_t = 5)]
    pub max_restarts: u32,
    /// Seconds the learner gets to checkpoint and exit after SIGTERM, SIGINT, SIGHUP or SIGQUIT.
    #[arg(long, value_name = "SECONDS", default_value_t = 120.0, value_parser = parse_seconds)]
    pub stop_grace: f64,
    /// Skip the build and run the binaries already in target/release (run_local.sh acts on it;
    /// the launcher itself never builds).
    #[arg(long)]
    pub no_build: bool,
    /// Where the role binaries and imagine-config are (default: next to this binary, or
    /// $IMAGINE_BIN_DIR).
    #[arg(long, hide = true, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
}

impl Args {
    /// Parse the process's arguments; a bad one ends the process with one line and status 2.
    pub fn from_env() -> Args {
        match Args::try_parse() {
            Ok(a) => a,
            Err(e) if !e.use_stderr() => e.exit(), // --help, --version: status 0
            Err(e) => {
                let text = e.to_string();
                let first = text.lines().next().unwrap_or("bad arguments");
                // Not eprintln!: it panics when stderr cannot be written.
                let _ = writeln!(
                    std::io::stderr(),
                    "imagine-launch: {} (see --help)",
                    first.trim_start_matches("error: ")
                );
                ToolStatus::Refused.exit();
            }
        }
    }
}

/// A run id by the contract's rule (`imagine_contract::run_id`, which the roles and the IPC
/// names use too).
pub fn parse_run_id(s: &str) -> Result<String, String> {
    check_run_id(s).map_err(|e| e.to_string())?;
    Ok(s.to_string())
}

/// A preset is a file name inside deploy/presets/, never a path.
fn parse_preset(s: &str) -> Result<String, String> {
    parse_run_id(s).map_err(|_| format!("{s:?}: a preset is a name in deploy/presets/, not a path"))
}

/// The longest `--stop-grace`: a day (longer is surely a typo, and must not overflow a clock).
const MAX_GRACE: f64 = 86_400.0;

fn parse_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if (0.0..=MAX_GRACE).contains(&x) => Ok(x),
        _ => Err(format!("{s:?}: expected seconds from 0 to {MAX_GRACE}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Args, clap::Error> {
        Args::try_parse_from(std::iter::once("run_local.sh").chain(args.iter().copied()))
    }

    #[test]
    fn defaults_are_the_contracts() {
        let a = parse(&[]).unwrap();
        assert_eq!(a.preset, None);
        assert_eq!(a.config, None);
        assert_eq!(a.max_restarts, 5);
        assert_eq!(a.stop_grace, 120.0);
        assert!(!a.resume && !a.overrides.free_running && !a.overrides.any());
    }

    #[test]
    fn every_option_of_the_contract_parses() {
        let a = parse(&[
            "--preset",
            "paper",
            "--actors",
            "6",
            "--epochs",
            "167",
            "--seed",
            "3",
            "--run-id",
            "p-3",
            "--runs-dir",
            "/data/runs",
            "--resume",
            "--free-running",
            "--device",
            "cuda",
            "--no-build",
            "--max-restarts",
            "2",
            "--stop-grace",
            "0.5",
        ])
        .unwrap();
        assert_eq!(a.preset.as_deref(), Some("paper"));
        let o = &a.overrides;
        assert_eq!((o.actors, o.epochs, o.seed), (Some(6), Some(167), Some(3)));
        assert_eq!(a.run_id.as_deref(), Some("p-3"));
        assert_eq!(a.runs_dir, Some(PathBuf::from("/data/runs")));
        assert!(a.resume && o.free_running && a.no_build && o.any());
        assert_eq!((a.max_restarts, a.stop_grace), (2, 0.5));
        assert_eq!(o.device.as_deref(), Some("cuda"));
        assert!(parse(&["--device", "wgpu-cpu"]).unwrap().overrides.any());
    }

    /// run_local.sh passes options on without knowing them, except which take no value (it
    /// must not swallow the next argument after those): its one restatement of the launcher's
    /// options, checked here against the launcher's own.
    #[test]
    fn run_local_sh_knows_which_options_take_no_value() {
        use clap::CommandFactory;
        let script = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../run_local.sh"),
        )
        .unwrap();
        let line = script
            .lines()
            .find(|l| l.trim_start().starts_with("--resume|"))
            .expect("run_local.sh's case for the options without a value");
        let mut in_script: Vec<&str> = line.trim().split(')').next().unwrap().split('|').collect();
        in_script.sort_unstable();
        let mut flags: Vec<String> = Args::command()
            .get_arguments()
            .filter(|a| !a.get_action().takes_values())
            .filter_map(|a| a.get_long())
            // run_local.sh handles these itself (its own build switch, help).
            .filter(|l| !["no-build", "help", "version"].contains(l))
            .map(|l| format!("--{l}"))
            .collect();
        flags.sort_unstable();
        assert_eq!(in_script, flags);
    }

    #[test]
    fn preset_and_config_exclude_each_other() {
        let e = parse(&["--preset", "smoke", "--config", "x.toml"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::ArgumentConflict);
        let a = parse(&["--config", "x.toml"]).unwrap();
        assert_eq!(a.config, Some(PathBuf::from("x.toml")));
    }

    #[test]
    fn bad_values_are_refused() {
        for bad in [
            &["--run-id", "a/b"][..],
            &["--run-id", ""],
            &["--run-id=-x"],
            &["--run-id=--help"],
            &["--preset", "../x"],
            &["--stop-grace", "-1"],
            &["--stop-grace", "inf"],
            &["--stop-grace", "nan"],
            &["--stop-grace", "1e30"],
            &["--actors", "two"],
            &["--max-restarts", "-1"],
            &["--epoch", "3"],
        ] {
            assert!(parse(bad).is_err(), "{bad:?} accepted");
        }
        assert!(parse_run_id(&"x".repeat(64)).is_ok());
        assert!(parse_run_id(&"x".repeat(65)).is_err());
        assert_eq!(
            parse_run_id("-x").unwrap_err(),
            "\"-x\": must not start with '-'"
        );
        assert!(parse_run_id("x-").is_ok() && parse_run_id("_x").is_ok());
    }
}

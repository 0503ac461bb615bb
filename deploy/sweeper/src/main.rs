//! `imagine-sweep` (run it as `deploy/sweep`): sweeps of IMAGINE runs over conditions and
//! seeds, here or on a Slurm cluster. Exit status: 0 done, 1 a run or a step failed, 2 a bad
//! sweep file or option (nothing started), 3 stopped (run it again to continue).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use imagine_contract::status::ToolStatus;
use imagine_sweep::layout::Layout;
use imagine_sweep::local::{self, LocalOptions, Outcome};
use imagine_sweep::spec::{Sweep, SweepArgs, known_presets};
use imagine_sweep::{Error, prepare, report, slurm, status};

#[derive(Parser)]
#[command(
    name = "deploy/sweep",
    bin_name = "deploy/sweep",
    about = "Many seeds and conditions of IMAGINE runs: here (run) or on Slurm (submit), then status and one report",
    after_help = "Examples:\n  deploy/sweep run deploy/sweeps/fig3.toml\n  deploy/sweep run --presets paper,no-imagination --seeds 0-4 --name quick --cores 2\n  deploy/sweep submit deploy/sweeps/fig3.toml\n  deploy/sweep status deploy/sweeps/fig3.toml\n  deploy/sweep report deploy/sweeps/fig3.toml\n\nExit status: 0 done, 1 a run failed, 2 bad input (nothing started), 3 stopped (run again to continue)."
)]
struct Cli {
    /// The repository root (default: $IMAGINE_REPO, else the checkout this program was built in).
    #[arg(long, global = true, value_name = "DIR")]
    repo: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Cmd,
}

/// Which sweep: a file, or the same on the command line.
#[derive(Args, Clone)]
struct SweepOpts {
    /// The sweep file (TOML; see docs/sweeps.md).
    file: Option<PathBuf>,
    /// No file: one condition per preset, named after it (e.g. paper,no-imagination).
    #[arg(long, value_name = "A,B,…")]
    presets: Option<String>,
    /// Seeds: a range "0-9", a list "0,3,7" or both "0-4,10" (overrides the file's).
    #[arg(long, value_name = "SEEDS")]
    seeds: Option<String>,
    /// The sweep's name (overrides the file's).
    #[arg(long)]
    name: Option<String>,
    /// Cores per run (overrides the file's resources.cores; default 2).
    #[arg(long, value_name = "N")]
    cores: Option<usize>,
    /// Where the runs go (overrides the file's runs_dir; default <repo>/runs).
    #[arg(long, value_name = "DIR")]
    runs_dir: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the sweep on this machine: a few runs at once, each on its own cores; finished runs
    /// are skipped and unfinished ones resume when it is run again.
    Run {
        #[command(flatten)]
        sweep: SweepOpts,
        /// At most N runs at once (default: the available cores ÷ cores per run).
        #[arg(long, value_name = "N")]
        parallel: Option<usize>,
        /// Do not build the workspace first.
        #[arg(long)]
        no_build: bool,
        /// Seconds stopping launchers may take before their processes are killed.
        #[arg(long, value_name = "SECONDS", default_value_t = 300)]
        stop_deadline: u64,
    },
    /// Submit the sweep's unfinished runs to Slurm as one job array.
    Submit {
        #[command(flatten)]
        sweep: SweepOpts,
        /// Write the batch script but do not submit it.
        #[arg(long)]
        dry_run: bool,
        /// Do not build the workspace first.
        #[arg(long)]
        no_build: bool,
    },
    /// A table of the sweep's runs: state, epochs, last SR_train, time left (and Slurm's view).
    Status {
        #[command(flatten)]
        sweep: SweepOpts,
    },
    /// One report over the finished runs: a group per condition, Welch's t-tests between them.
    Report {
        #[command(flatten)]
        sweep: SweepOpts,
    },
}

fn find_repo(given: Option<PathBuf>) -> anyhow::Result<PathBuf> {
    let is_repo = |p: &Path| p.join("deploy/run_local.sh").is_file();
    if let Some(r) = given.or_else(|| std::env::var_os("IMAGINE_REPO").map(PathBuf::from)) {
        anyhow::ensure!(
            is_repo(&r),
            "{}: not an IMAGINE checkout (no deploy/run_local.sh)",
            r.display()
        );
        return Ok(std::fs::canonicalize(&r)?);
    }
    let exe = std::env::current_exe().context("where this program is")?;
    exe.ancestors()
        .find(|p| is_repo(p))
        .map(Path::to_path_buf)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "cannot find the repository from {}; pass --repo",
                exe.display()
            )
        })
}

fn resolve(opts: &SweepOpts, repo: &Path) -> Result<Sweep, Error> {
    let presets = known_presets(repo)?;
    let cwd = std::env::current_dir().map_err(|e| Error::io(".", e))?;
    let args = SweepArgs {
        file: opts.file.clone(),
        presets: opts.presets.clone(),
        seeds: opts.seeds.clone(),
        name: opts.name.clone(),
        cores: opts.cores,
        runs_dir: opts.runs_dir.clone(),
    };
    Sweep::resolve(&args, &presets, repo, &cwd)
}

/// The command that continues a stopped sweep: this one again.
fn continue_cmd() -> String {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .map(|a| slurm::shell_quote(&a))
        .collect();
    format!("deploy/sweep {}", args.join(" "))
}

fn real_main(cli: Cli) -> anyhow::Result<ExitCode> {
    let repo = find_repo(cli.repo)?;
    match cli.cmd {
        Cmd::Run {
            sweep,
            parallel,
            no_build,
            stop_deadline,
        } => {
            let sweep = resolve(&sweep, &repo)?;
            let layout = Layout::of(&sweep);
            if !no_build {
                prepare::build(&repo)?;
            }
            let files = prepare::write_conditions(&sweep, &layout, &repo)?;
            let opts = LocalOptions {
                repo,
                parallel,
                continue_cmd: continue_cmd(),
                stop_deadline: Duration::from_secs(stop_deadline),
                tail_lines: 15,
            };
            Ok(match local::run(&sweep, &layout, &files, &opts)? {
                Outcome::AllDone => ExitCode::SUCCESS,
                Outcome::Stopped => ToolStatus::Stopped.into(),
                Outcome::NotFinished(ids) => {
                    eprintln!(
                        "deploy/sweep: {} runs did not finish: {} (see above; `deploy/sweep status` for the table)",
                        ids.len(),
                        ids.join(", ")
                    );
                    ToolStatus::Failed.into()
                }
            })
        }
        Cmd::Submit {
            sweep,
            dry_run,
            no_build,
        } => {
            let sweep = resolve(&sweep, &repo)?;
            let layout = Layout::of(&sweep);
            if !no_build {
                prepare::build(&repo)?;
            }
            prepare::write_conditions(&sweep, &layout, &repo)?;
            slurm::submit(&sweep, &layout, &repo, dry_run)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Status { sweep } => {
            let sweep = resolve(&sweep, &repo)?;
            let layout = Layout::of(&sweep);
            let queue = slurm::queue_view(&layout);
            let rows = status::sweep_status(&layout, &sweep, &queue);
            print!("{}", status::render(&rows, &queue));
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Report { sweep } => {
            let sweep = resolve(&sweep, &repo)?;
            let layout = Layout::of(&sweep);
            let queue = slurm::queue_view(&layout);
            let rows = status::sweep_status(&layout, &sweep, &queue);
            report::write(&sweep, &layout, &repo, &rows)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match real_main(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("deploy/sweep: {e}");
            let code = e
                .downcast_ref::<Error>()
                .map_or(ToolStatus::Refused.code(), Error::exit_code);
            ExitCode::from(code)
        }
    }
}

//! Plots and reproduction reports from IMAGINE run directories (`runs/<id>/`).
//!
//! `imagine-report RUN_DIR…` draws each run's curves into `RUN_DIR/plots/` and writes
//! `RUN_DIR/report.md`; `--group NAME=DIR,DIR…` (repeatable) compares conditions across
//! seeds. The crate depends on no other project crate: it only reads the CSV files.

pub mod data;
pub mod group;
pub mod paper;
pub mod plot;
pub mod report;
pub mod stats;

use std::path::PathBuf;

use clap::Parser;
use imagine_contract::status::ToolStatus;

use data::{InputError, Run};

/// Command-line arguments.
#[derive(Parser, Debug)]
#[command(
    name = "imagine-report",
    about = "Plots and a reproduction report from IMAGINE run directories",
    after_help = "Examples:\n  imagine-report runs/paper-s1\n  imagine-report --group imagination=runs/a,runs/b --group none=runs/c,runs/d --out runs/report"
)]
pub struct Args {
    /// Run directories: each gets RUN_DIR/plots/*.{png,svg} and RUN_DIR/report.md.
    pub runs: Vec<PathBuf>,
    /// A condition to compare: NAME=DIR,DIR… (repeat for each group).
    #[arg(long = "group", value_name = "NAME=DIR,DIR…")]
    pub groups: Vec<String>,
    /// Where the group report goes (plots/ and report.md).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Why the tool failed: bad input (exit code 2) or a failure to write (exit code 1).
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    /// A bad argument or run directory.
    #[error(transparent)]
    Input(#[from] InputError),
    /// Drawing or writing an output file failed.
    #[error("{0}")]
    Output(String),
}

impl Failure {
    /// The process exit code for this failure.
    pub fn exit_code(&self) -> i32 {
        let status = match self {
            Failure::Input(_) => ToolStatus::Refused,
            Failure::Output(_) => ToolStatus::Failed,
        };
        i32::from(status.code())
    }
}

/// Do what the arguments ask; every input is read and checked before anything is written.
pub fn run(args: &Args) -> Result<(), Failure> {
    if args.runs.is_empty() && args.groups.is_empty() {
        return Err(InputError(
            "nothing to do: give run directories and/or --group NAME=DIR,DIR… (see --help)".into(),
        )
        .into());
    }
    if args.out.is_some() && args.groups.is_empty() {
        return Err(InputError(
            "--out is for --group reports; a run's report goes into its own directory".into(),
        )
        .into());
    }
    let runs: Vec<Run> = args
        .runs
        .iter()
        .map(|d| Run::load(d))
        .collect::<Result<_, _>>()?;
    let mut groups: Vec<group::Group> = Vec::new();
    for spec in &args.groups {
        let (name, dirs) = group::parse_spec(spec)?;
        if groups.iter().any(|g| g.name == name) {
            return Err(InputError(format!("--group \"{name}\" is given twice")).into());
        }
        let runs = dirs
            .iter()
            .map(|d| Run::load(d))
            .collect::<Result<_, _>>()?;
        groups.push(group::Group { name, runs });
    }
    for r in &runs {
        report::write_run(r).map_err(Failure::Output)?;
    }
    if !groups.is_empty() {
        let out = args
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs/report"));
        group::write_groups(&groups, &out).map_err(Failure::Output)?;
    }
    Ok(())
}

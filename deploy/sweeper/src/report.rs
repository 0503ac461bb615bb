//! One report for the sweep: `deploy/report` with a `--group` per condition over its finished
//! runs (mean ± sem curves and Welch's t-tests between every pair of conditions).

use std::path::Path;
use std::process::Command;

use crate::error::Error;
use crate::layout::Layout;
use crate::spec::Sweep;
use crate::status::{RunStatus, State};

/// The `deploy/report` arguments for `rows` (the sweep's statuses): one group per condition
/// with at least one done run, and the conditions left out (with why).
pub fn report_args(
    sweep: &Sweep,
    layout: &Layout,
    rows: &[RunStatus],
) -> (Vec<String>, Vec<String>) {
    let mut args = Vec::new();
    let mut notes = Vec::new();
    for c in &sweep.conditions {
        let mine: Vec<&RunStatus> = rows.iter().filter(|r| r.condition == c.name).collect();
        let done: Vec<String> = mine
            .iter()
            .filter(|r| r.state == State::Done)
            .map(|r| layout.run_dir(&r.id).display().to_string())
            .collect();
        let missing = mine.len() - done.len();
        if done.is_empty() {
            notes.push(format!(
                "condition {}: no finished run yet, left out of the report",
                c.name
            ));
            continue;
        }
        if missing > 0 {
            notes.push(format!(
                "condition {}: {} of {} runs finished; the report uses those",
                c.name,
                done.len(),
                mine.len()
            ));
        }
        args.push("--group".into());
        args.push(format!("{}={}", c.name, done.join(",")));
    }
    if !args.is_empty() {
        args.push("--out".into());
        args.push(layout.report_dir().display().to_string());
    }
    (args, notes)
}

/// Write the sweep's report into `<runs_dir>/<sweep>/report/`.
pub fn write(sweep: &Sweep, layout: &Layout, repo: &Path, rows: &[RunStatus]) -> Result<(), Error> {
    let (args, notes) = report_args(sweep, layout, rows);
    for n in &notes {
        eprintln!("{n}");
    }
    if args.is_empty() {
        return Err(Error::Input(format!(
            "sweep {}: no run has finished, so there is nothing to report",
            sweep.name
        )));
    }
    let tool = repo.join("deploy/report");
    let st = Command::new(&tool)
        .args(&args)
        .status()
        .map_err(|e| Error::Failed(format!("{}: {e}", tool.display())))?;
    if !st.success() {
        return Err(Error::Failed(format!(
            "{} failed ({st}); arguments: {}",
            tool.display(),
            args.join(" ")
        )));
    }
    eprintln!(
        "report: {}",
        layout.report_dir().join("report.md").display()
    );
    Ok(())
}

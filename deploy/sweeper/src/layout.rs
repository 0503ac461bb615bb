//! Where a sweep keeps its files.
//!
//! ```text
//! <runs_dir>/<run id>/                        each run: an ordinary run directory (the launcher's)
//! <runs_dir>/<sweep>/sweep.toml               what the sweep was (conditions, seeds, resources)
//! <runs_dir>/<sweep>/conditions/<cond>.toml   each condition's config, resolved once (--config)
//! <runs_dir>/<sweep>/state/<run id>           the last thing the sweeper knows of the run's launcher
//! <runs_dir>/<sweep>/logs/<run id>.log        the launcher's output (local mode)
//! <runs_dir>/<sweep>/slurm/                   sweep.sbatch, tasks.tsv, jobs.txt, logs/%A_%a.out
//! <runs_dir>/<sweep>/report/                  deploy/report's output (report.md, plots/)
//! <runs_dir>/<sweep>/sweep.lock               held by a live `deploy/sweep run`
//! ```

use std::path::{Path, PathBuf};

use crate::spec::Sweep;

/// The paths of one sweep.
#[derive(Debug, Clone)]
pub struct Layout {
    /// `<runs_dir>`.
    pub runs_dir: PathBuf,
    /// `<runs_dir>/<sweep>`.
    pub dir: PathBuf,
}

impl Layout {
    /// The layout of `sweep`.
    pub fn of(sweep: &Sweep) -> Layout {
        Layout {
            runs_dir: sweep.runs_dir.clone(),
            dir: sweep.runs_dir.join(&sweep.name),
        }
    }

    /// A run's directory (the launcher's `<runs-dir>/<run-id>`).
    pub fn run_dir(&self, run_id: &str) -> PathBuf {
        self.runs_dir.join(run_id)
    }

    /// `conditions/`.
    pub fn conditions_dir(&self) -> PathBuf {
        self.dir.join("conditions")
    }

    /// A condition's resolved config.
    pub fn condition_file(&self, condition: &str) -> PathBuf {
        self.conditions_dir().join(format!("{condition}.toml"))
    }

    /// `state/`.
    pub fn state_dir(&self) -> PathBuf {
        self.dir.join("state")
    }

    /// A run's state record.
    pub fn state_file(&self, run_id: &str) -> PathBuf {
        self.state_dir().join(run_id)
    }

    /// A run's launcher output in local mode.
    pub fn launcher_log(&self, run_id: &str) -> PathBuf {
        self.dir.join("logs").join(format!("{run_id}.log"))
    }

    /// `slurm/`.
    pub fn slurm_dir(&self) -> PathBuf {
        self.dir.join("slurm")
    }

    /// The generated batch script.
    pub fn sbatch_script(&self) -> PathBuf {
        self.slurm_dir().join("sweep.sbatch")
    }

    /// Task index → run, one line each: `index<TAB>run id<TAB>condition<TAB>seed<TAB>config`.
    pub fn tasks_file(&self) -> PathBuf {
        self.slurm_dir().join("tasks.tsv")
    }

    /// Job ids of every submission, one per line.
    pub fn jobs_file(&self) -> PathBuf {
        self.slurm_dir().join("jobs.txt")
    }

    /// The Slurm output of array task `%a` of job `%A`.
    pub fn slurm_log_dir(&self) -> PathBuf {
        self.slurm_dir().join("logs")
    }

    /// The report's directory.
    pub fn report_dir(&self) -> PathBuf {
        self.dir.join("report")
    }

    /// The lock a live `deploy/sweep run` holds.
    pub fn lock_file(&self) -> PathBuf {
        self.dir.join("sweep.lock")
    }

    /// The sweep's description.
    pub fn sweep_file(&self) -> PathBuf {
        self.dir.join("sweep.toml")
    }
}

/// The last `n` lines of a file (empty if it cannot be read).
pub fn tail(path: &Path, n: usize) -> Vec<String> {
    let text = std::fs::read(path).unwrap_or_default();
    let text = String::from_utf8_lossy(&text);
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..]
        .iter()
        .map(|l| l.to_string())
        .collect()
}

//! The layout of a run directory, stated once (see docs/processes.md): every role and tool
//! finds a run's files through [`RunPaths`], and the run's checkpoint through [`Manifest`].

use std::path::{Path, PathBuf};

use crate::roles::Role;

/// `config.toml`: the resolved configuration.
pub const CONFIG: &str = "config.toml";
/// `status.txt`: the one line the launcher shows.
pub const STATUS: &str = "status.txt";
/// `run.lock`: held (flock) by the live launcher, holding its pid ([`crate::lock`]).
pub const LOCK: &str = "run.lock";
/// `logs/`.
pub const LOGS: &str = "logs";
/// `metrics/`.
pub const METRICS: &str = "metrics";
/// `tensorboard/`.
pub const TENSORBOARD: &str = "tensorboard";
/// `checkpoints/`.
pub const CHECKPOINTS: &str = "checkpoints";
/// `checkpoints/manifest.json`.
pub const MANIFEST: &str = "manifest.json";
/// The learner's checkpoint files: `checkpoints/learner-<cycles>.bin`.
pub const LEARNER_CHECKPOINT: &str = "learner-";
/// The reward-trainer's state files: `checkpoints/reward-trainer-<epoch>.bin`.
pub const TRAINER_CHECKPOINT: &str = "reward-trainer-";
/// The reward-trainer's journals: `checkpoints/reward-journal-<epoch>.bin`.
pub const TRAINER_JOURNAL: &str = "reward-journal-";
/// The directories a launch makes before it starts the roles.
pub const DIRS: [&str; 3] = [LOGS, METRICS, CHECKPOINTS];

/// The files of the run in one directory (`runs/<id>/`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunPaths {
    root: PathBuf,
}

impl RunPaths {
    /// The run in `root`.
    pub fn new(root: &Path) -> RunPaths {
        RunPaths {
            root: root.to_path_buf(),
        }
    }

    /// The run directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `config.toml`: the resolved configuration.
    pub fn config(&self) -> PathBuf {
        self.root.join(CONFIG)
    }

    /// `status.txt`: the one line the launcher shows.
    pub fn status(&self) -> PathBuf {
        self.root.join(STATUS)
    }

    /// `run.lock`: the live launcher's lock.
    pub fn lock(&self) -> PathBuf {
        self.root.join(LOCK)
    }

    /// `logs/`.
    pub fn logs(&self) -> PathBuf {
        self.root.join(LOGS)
    }

    /// `logs/<file>` (the roles' `<stem>.log` and `<stem>.stderr`, `launcher.log`).
    pub fn log(&self, file: &str) -> PathBuf {
        self.logs().join(file)
    }

    /// `logs/<stem>.log`: the tracing log of `role`.
    pub fn role_log(&self, role: Role) -> PathBuf {
        self.log(&format!("{}.log", role.stem()))
    }

    /// `logs/<stem>.stderr`: what `role` printed on stderr (its last words).
    pub fn role_stderr(&self, role: Role) -> PathBuf {
        self.log(&format!("{}.stderr", role.stem()))
    }

    /// `logs/launcher.log`: every event of the launcher.
    pub fn launcher_log(&self) -> PathBuf {
        self.log("launcher.log")
    }

    /// `metrics/<file>` (`epochs.csv`, `reward.csv`, `reward_goals.csv`).
    pub fn metrics(&self, file: &str) -> PathBuf {
        self.root.join(METRICS).join(file)
    }

    /// The metrics file of row type `R` (`metrics/epochs.csv` for [`crate::metrics::EpochRow`]).
    pub fn metrics_of<R: crate::metrics::MetricsRow>(&self) -> PathBuf {
        self.metrics(R::FILE)
    }

    /// `tensorboard/<role>/` (`learner`, `reward-trainer`: [`Role::name`]).
    pub fn tensorboard(&self, role: Role) -> PathBuf {
        self.root.join(TENSORBOARD).join(role.name())
    }

    /// `checkpoints/`.
    pub fn checkpoints(&self) -> PathBuf {
        self.root.join(CHECKPOINTS)
    }

    /// `checkpoints/manifest.json`: which checkpoint the run resumes from.
    pub fn manifest(&self) -> PathBuf {
        self.checkpoints().join(MANIFEST)
    }

    /// `checkpoints/learner-<cycles>.bin`: the learner after `cycles` cycles.
    pub fn learner_checkpoint(&self, cycles: u64) -> PathBuf {
        self.checkpoints()
            .join(format!("{LEARNER_CHECKPOINT}{cycles}.bin"))
    }

    /// `checkpoints/reward-trainer-<epoch>.bin`: the reward-trainer after epoch `epoch`.
    pub fn trainer_checkpoint(&self, epoch: u64) -> PathBuf {
        self.checkpoints()
            .join(format!("{TRAINER_CHECKPOINT}{epoch}.bin"))
    }

    /// `checkpoints/reward-journal-<epoch>.bin`: what the reward-trainer ingested in epoch
    /// `epoch`, cycle by cycle.
    pub fn trainer_journal(&self, epoch: u64) -> PathBuf {
        self.checkpoints()
            .join(format!("{TRAINER_JOURNAL}{epoch}.bin"))
    }

    /// `checkpoints/<name>.bpk`: the last epoch's inference networks (`actor`, `encoder`,
    /// `reward`), a directory `playground --checkpoint` reads.
    pub fn network(&self, name: &str) -> PathBuf {
        self.checkpoints().join(format!("{name}.bpk"))
    }

    /// The numbers N of the files `checkpoints/<prefix>N.bin`, ascending.
    pub fn numbered(&self, prefix: &str) -> Vec<u64> {
        let mut v: Vec<u64> = std::fs::read_dir(self.checkpoints())
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.strip_prefix(prefix)?
                    .strip_suffix(".bin")?
                    .parse()
                    .ok()
            })
            .collect();
        v.sort_unstable();
        v
    }
}

/// `checkpoints/manifest.json`: the run's checkpoint, one epoch/cycle identity for the learner
/// and the reward-trainer. Written last (atomically), after every file it depends on is durable.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// Epochs closed (metrics rows written): 0 … run.epochs.
    pub epoch: u64,
    /// Cycles done.
    pub cycle: u64,
    /// The learner's file, relative to `checkpoints/`.
    pub learner: String,
}

impl Manifest {
    /// The run's manifest, `None` when the run has no checkpoint yet; a file that does not parse
    /// is an error naming it.
    pub fn read(paths: &RunPaths) -> Result<Option<Manifest>, String> {
        let p = paths.manifest();
        match std::fs::read_to_string(&p) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(format!("{}: {e}", p.display())),
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| format!("{}: not a checkpoint manifest: {e}", p.display())),
        }
    }

    /// Write it atomically and durably.
    pub fn write(&self, paths: &RunPaths) -> Result<(), crate::durable::WriteError> {
        let text = serde_json::to_string_pretty(self).expect("manifest serialises");
        crate::durable::write_atomic(&paths.manifest(), format!("{text}\n").as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{EpochRow, MetricsRow, RewardGoalRow, RewardRow};

    #[test]
    fn the_files_of_a_run() {
        let p = RunPaths::new(Path::new("runs/x"));
        let at = |s: &str| PathBuf::from("runs/x").join(s);
        assert_eq!(p.config(), at("config.toml"));
        assert_eq!(p.lock(), at("run.lock"));
        assert_eq!(p.status(), at("status.txt"));
        assert_eq!(p.manifest(), at("checkpoints/manifest.json"));
        assert_eq!(p.learner_checkpoint(7), at("checkpoints/learner-7.bin"));
        assert_eq!(
            p.trainer_checkpoint(2),
            at("checkpoints/reward-trainer-2.bin")
        );
        assert_eq!(p.trainer_journal(2), at("checkpoints/reward-journal-2.bin"));
        assert_eq!(p.network("actor"), at("checkpoints/actor.bpk"));
        assert_eq!(p.metrics_of::<EpochRow>(), at("metrics/epochs.csv"));
        assert_eq!(p.metrics_of::<RewardRow>(), at("metrics/reward.csv"));
        assert_eq!(RewardGoalRow::FILE, "reward_goals.csv");
        assert_eq!(
            p.tensorboard(Role::Trainer),
            at("tensorboard/reward-trainer")
        );
        assert_eq!(p.role_log(Role::Actor(2)), at("logs/actor-2.log"));
        assert_eq!(p.role_stderr(Role::Learner), at("logs/learner-0.stderr"));
        assert_eq!(p.launcher_log(), at("logs/launcher.log"));
    }

    #[test]
    fn the_manifest_round_trips_and_names_a_bad_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = RunPaths::new(dir.path());
        assert_eq!(Manifest::read(&p), Ok(None));
        std::fs::create_dir_all(p.checkpoints()).unwrap();
        let m = Manifest {
            epoch: 2,
            cycle: 40,
            learner: "learner-40.bin".into(),
        };
        m.write(&p).unwrap();
        assert_eq!(Manifest::read(&p), Ok(Some(m)));
        std::fs::write(p.learner_checkpoint(3), b"").unwrap();
        std::fs::write(p.learner_checkpoint(40), b"").unwrap();
        assert_eq!(p.numbered(LEARNER_CHECKPOINT), [3, 40]);
        std::fs::write(p.manifest(), "{").unwrap();
        let e = Manifest::read(&p).unwrap_err();
        assert!(
            e.contains("manifest.json: not a checkpoint manifest"),
            "{e}"
        );
    }
}

//! The layout of a run directory, stated once (see docs/processes.md): every role and tool
//! finds a run's files through [`RunPaths`].

use std::path::{Path, PathBuf};

/// A run id names a directory and the run's iceoryx2 services: 1–64 letters, digits, `-` or
/// `_`, not starting with `-` (it would read as an option on every command line it is on).
pub fn check_run_id(id: &str) -> Result<(), String> {
    let alphabet = id
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if id.is_empty() || id.len() > 64 || !alphabet {
        return Err(format!(
            "run id {id:?}: use 1–64 letters, digits, '-' or '_'"
        ));
    }
    if id.starts_with('-') {
        return Err(format!("run id {id:?}: must not start with '-'"));
    }
    Ok(())
}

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
        self.root.join("config.toml")
    }

    /// `status.txt`: the one line the launcher shows.
    pub fn status(&self) -> PathBuf {
        self.root.join("status.txt")
    }

    /// `logs/`.
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }

    /// `metrics/<file>` (`epochs.csv`, `reward.csv`, `reward_goals.csv`).
    pub fn metrics(&self, file: &str) -> PathBuf {
        self.root.join("metrics").join(file)
    }

    /// `tensorboard/<role>/`.
    pub fn tensorboard(&self, role: &str) -> PathBuf {
        self.root.join("tensorboard").join(role)
    }

    /// `checkpoints/`.
    pub fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }

    /// `checkpoints/manifest.json`: which checkpoint the run resumes from.
    pub fn manifest(&self) -> PathBuf {
        self.checkpoints().join("manifest.json")
    }

    /// `checkpoints/learner-<cycles>.bin`: the learner after `cycles` cycles.
    pub fn learner_checkpoint(&self, cycles: u64) -> PathBuf {
        self.checkpoints().join(format!("learner-{cycles}.bin"))
    }

    /// `checkpoints/reward-trainer-<epoch>.bin`: the reward-trainer after epoch `epoch`.
    pub fn trainer_checkpoint(&self, epoch: u64) -> PathBuf {
        self.checkpoints()
            .join(format!("reward-trainer-{epoch}.bin"))
    }

    /// `checkpoints/reward-journal-<epoch>.bin`: what the reward-trainer ingested in epoch
    /// `epoch`, cycle by cycle.
    pub fn trainer_journal(&self, epoch: u64) -> PathBuf {
        self.checkpoints()
            .join(format!("reward-journal-{epoch}.bin"))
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

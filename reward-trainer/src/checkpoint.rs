//! The reward-trainer's side of the run's checkpoint (docs/processes.md).
//!
//! - `reward-trainer-<e>.bin`: its whole state after epoch e (the reward update included), with
//!   the next cycle it expects; the two newest are kept.
//! - `reward-journal-<e>.bin`: what it ingested in each cycle of epoch e (s_T and the
//!   descriptions of the 12 episodes), appended and fsynced before it reports the cycle done.
//!
//! Lock-step resume to the learner's checkpoint of C cycles: the newest state file whose next
//! cycle is ≤ C (or a fresh state), then the journal's cycles up to C − 1 ingested again —
//! ingestion is deterministic, so this is exactly the state the learner's checkpoint saw.
//! Free-running (not reproducible) resumes from the newest state file.

use std::io::Write;

use serde::{Deserialize, Serialize};

use imagine_common::durable::{WriteError, sync_dir, write_atomic};
use imagine_common::exit::RoleError;
use imagine_common::nets::TrainingState;
use imagine_common::run_dir::{Manifest, RunPaths};
use imagine_common::wire::{
    Checkpointed, GoalBook, TrainerStatus, decode_checkpoint, encode_checkpoint,
};
use imagine_env::grammar::DescrId;
use imagine_env::imagination::GoalGenerator;
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;

use crate::memory::{MemorySnapshot, RewardMemory};
use crate::state::{Final, Trainer};

/// The reward-trainer's state at the end of an epoch.
#[derive(Serialize, Deserialize)]
struct TrainerCheckpoint {
    trainer: TrainingState,
    memory: MemorySnapshot,
    book: GoalBook,
    known: Vec<DescrId>,
    generator: GoalGenerator,
    imagination_started: bool,
    rng: Rng,
    sp_rng: Rng,
    reward_version: u64,
    status: TrainerStatus,
    states_at_last_update: u64,
    next_cycle: u64,
}

impl Checkpointed for TrainerCheckpoint {
    const FORMAT_4_LAYOUT: Option<u32> = Some(0x8112_3c89);
}

/// One journal record: the inputs of one ingested cycle.
#[derive(Serialize, Deserialize)]
struct JournalEntry {
    cycle: u64,
    episodes: Vec<Final>,
}

impl Checkpointed for JournalEntry {
    const FORMAT_4_LAYOUT: Option<u32> = Some(0x9345_85e0);
}

fn refuse(path: &std::path::Path, why: impl std::fmt::Display) -> RoleError {
    RoleError::Refused(format!("{}: {why}", path.display()))
}

impl Trainer {
    /// Write the state after `epoch` (atomically) and drop the files no checkpoint of the run
    /// can need any more (state files older than `epoch − 1`, journals older than `epoch`).
    pub fn save_checkpoint(
        &self,
        paths: &RunPaths,
        epoch: u64,
        next_cycle: u64,
    ) -> Result<(), RoleError> {
        let ck = TrainerCheckpoint {
            trainer: self.trainer.save_state().map_err(RoleError::crash)?,
            memory: self.memory.snapshot(),
            book: self.book.clone(),
            known: self.known.clone(),
            generator: self.generator.clone(),
            imagination_started: self.imagination_started,
            rng: self.rng.clone(),
            sp_rng: self.sp_rng.clone(),
            reward_version: self.reward_version,
            status: self.status.clone(),
            states_at_last_update: self.states_at_last_update,
            next_cycle,
        };
        write_atomic(
            &paths.trainer_checkpoint(epoch),
            &encode_checkpoint(next_cycle, &ck),
        )?;
        imagine_common::fault::point("trainer.checkpoint");
        for old in paths.numbered("reward-trainer-") {
            if old + 1 < epoch {
                let _ = std::fs::remove_file(paths.trainer_checkpoint(old));
            }
        }
        for old in paths.numbered("reward-journal-") {
            if old < epoch {
                let _ = std::fs::remove_file(paths.trainer_journal(old));
            }
        }
        tracing::debug!(epoch, next_cycle, "reward-trainer checkpoint written");
        Ok(())
    }

    /// Continue from a state file; returns its next cycle.
    fn load_checkpoint(&mut self, path: &std::path::Path) -> Result<u64, RoleError> {
        let bytes = std::fs::read(path).map_err(|e| refuse(path, e))?;
        let (_, ck): (u64, TrainerCheckpoint) =
            decode_checkpoint(&bytes).map_err(|e| refuse(path, e.unloadable("checkpoint")))?;
        self.trainer
            .restore_state(&ck.trainer)
            .map_err(|e| refuse(path, e))?;
        self.memory = RewardMemory::from_snapshot(ck.memory)
            .map_err(|e| refuse(path, format!("reward memory: {e}")))?;
        ck.book
            .validate()
            .map_err(|e| refuse(path, format!("goal book: {e}")))?;
        self.by_text = ck
            .book
            .goals
            .iter()
            .enumerate()
            .map(|(i, g)| (g.text.clone(), i))
            .collect();
        self.book = ck.book;
        self.known = ck.known;
        self.generator = ck.generator;
        self.imagination_started = ck.imagination_started;
        self.rng = ck.rng;
        self.sp_rng = ck.sp_rng;
        self.reward_version = ck.reward_version;
        self.status = ck.status;
        self.states_at_last_update = ck.states_at_last_update;
        Ok(ck.next_cycle)
    }

    /// Append the inputs of an ingested cycle to its epoch's journal and make them durable.
    pub fn journal(
        &self,
        paths: &RunPaths,
        cycle: u64,
        episodes: &[Final],
    ) -> Result<(), RoleError> {
        let epoch = cycle / self.cfg.run.cycles_per_epoch;
        let path = paths.trainer_journal(epoch);
        let record = encode_checkpoint(
            cycle,
            &JournalEntry {
                cycle,
                episodes: episodes.to_vec(),
            },
        );
        let fresh = !path.exists();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| WriteError::at(&path, e))?;
        f.write_all(&(record.len() as u64).to_le_bytes())
            .and_then(|_| f.write_all(&record))
            .and_then(|_| f.sync_data())
            .map_err(|e| WriteError::at(&path, e))?;
        if fresh {
            sync_dir(&paths.checkpoints())?;
        }
        Ok(())
    }

    /// Lock-step: bring a fresh trainer to the learner's checkpoint (the manifest's cycle
    /// count), from the newest usable state file and the journals; the journal of the epoch
    /// it resumes in is cut back to the cycles before the resume point, so cycles ingested
    /// again are journalled once. Returns the next cycle to ingest (0 for a new run).
    pub fn resume_lock_step(&mut self, paths: &RunPaths) -> Result<u64, RoleError> {
        let target = Manifest::read(paths)
            .map_err(RoleError::Refused)?
            .map_or(0, |m| m.cycle);
        let per_epoch = self.cfg.run.cycles_per_epoch;
        let usable = paths
            .numbered("reward-trainer-")
            .into_iter()
            .rev()
            .find(|&e| (e + 1) * per_epoch <= target);
        let mut next = 0;
        if let Some(e) = usable {
            next = self.load_checkpoint(&paths.trainer_checkpoint(e))?;
            if next > target {
                return Err(RoleError::Refused(format!(
                    "{} continues at cycle {next} but {} is at cycle {target}: inconsistent checkpoint",
                    paths.trainer_checkpoint(e).display(),
                    paths.manifest().display()
                )));
            }
        }
        // Files beyond the resume point belong to an incarnation whose progress was not
        // checkpointed by the learner: they are written again.
        for e in paths.numbered("reward-trainer-") {
            if (e + 1) * per_epoch > target {
                let _ = std::fs::remove_file(paths.trainer_checkpoint(e));
            }
        }
        for e in paths.numbered("reward-journal-") {
            if e > target / per_epoch {
                let _ = std::fs::remove_file(paths.trainer_journal(e));
            }
        }
        self.open_metrics(paths, next)?;
        let replay = read_journals(paths, per_epoch, next, target)?;
        for (cycle, episodes) in &replay {
            self.ingest(*cycle, episodes)?;
            if cycle % per_epoch == per_epoch - 1 {
                self.finish_epoch(cycle / per_epoch)?;
                self.save_checkpoint(paths, cycle / per_epoch, cycle + 1)?;
            }
        }
        cut_journal(paths, target / per_epoch, target)?;
        if next > 0 || !replay.is_empty() {
            tracing::info!(
                from_cycle = next,
                replayed = replay.len(),
                next_cycle = target,
                "resumed from the checkpoint and the journal"
            );
        }
        Ok(target)
    }

    /// Free-running: continue from the newest state file, if any; returns its next cycle.
    pub fn resume_free(&mut self, paths: &RunPaths) -> Result<u64, RoleError> {
        match paths.numbered("reward-trainer-").last() {
            Some(&e) => {
                let path = paths.trainer_checkpoint(e);
                let next = self.load_checkpoint(&path)?;
                tracing::info!(next_cycle = next, "resumed from {}", path.display());
                self.open_metrics(paths, next)?;
                Ok(next)
            }
            None => {
                self.open_metrics(paths, 0)?;
                Ok(0)
            }
        }
    }

    /// Open the metrics files, cut back to what the state being resumed (at `next_cycle`) has
    /// recorded.
    fn open_metrics(&mut self, paths: &RunPaths, next_cycle: u64) -> Result<(), RoleError> {
        let last_step = (next_cycle * self.cfg.run.episodes_per_cycle() as u64) as i64;
        let next_update = self.status.reward_updates + 1;
        self.metrics = Some(crate::metrics::RewardMetrics::open(
            paths,
            next_update,
            last_step,
        )?);
        Ok(())
    }
}

/// The journal records of a file, in order, up to a torn tail (a kill while appending).
fn records(path: &std::path::Path) -> Result<Vec<JournalEntry>, RoleError> {
    let Ok(bytes) = std::fs::read(path) else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    let mut at = 0;
    while at + 8 <= bytes.len() {
        let n = u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8")) as usize;
        let Some(record) = bytes.get(at + 8..at + 8 + n) else {
            break;
        };
        let (_, e): (u64, JournalEntry) =
            decode_checkpoint(record).map_err(|e| refuse(path, e.unloadable("journal record")))?;
        if e.episodes.iter().any(|f| f.state.len() != STATE_DIM) {
            return Err(refuse(
                path,
                format!(
                    "cycle {}: a final state that is not {STATE_DIM} floats",
                    e.cycle
                ),
            ));
        }
        out.push(e);
        at += 8 + n;
    }
    Ok(out)
}

/// The journalled cycles `from..to`, each exactly once; a missing one refuses the start.
fn read_journals(
    paths: &RunPaths,
    per_epoch: u64,
    from: u64,
    to: u64,
) -> Result<Vec<(u64, Vec<Final>)>, RoleError> {
    let mut out: Vec<(u64, Vec<Final>)> = Vec::new();
    for epoch in from / per_epoch..to.div_ceil(per_epoch) {
        for e in records(&paths.trainer_journal(epoch))? {
            if e.cycle >= from && e.cycle < to && out.last().is_none_or(|l| l.0 < e.cycle) {
                out.push((e.cycle, e.episodes));
            }
        }
    }
    if let Some(missing) =
        (from..to).find(|c| out.get((c - from) as usize).is_none_or(|e| e.0 != *c))
    {
        return Err(RoleError::Refused(format!(
            "{}: cycle {missing} is not in the reward-trainer's journal, but {} needs cycles {from}..{to}",
            paths.trainer_journal(missing / per_epoch).display(),
            paths.manifest().display()
        )));
    }
    Ok(out)
}

/// Keep only the records of cycles before `to` in epoch `epoch`'s journal (atomically).
fn cut_journal(paths: &RunPaths, epoch: u64, to: u64) -> Result<(), RoleError> {
    let path = paths.trainer_journal(epoch);
    let Ok(bytes) = std::fs::read(&path) else {
        return Ok(());
    };
    let mut kept = Vec::with_capacity(bytes.len());
    let mut at = 0;
    while at + 8 <= bytes.len() {
        let n = u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8")) as usize;
        let Some(record) = bytes.get(at + 8..at + 8 + n) else {
            break;
        };
        match imagine_common::wire::peek_version(record) {
            Ok(cycle) if cycle < to => kept.extend_from_slice(&bytes[at..at + 8 + n]),
            _ => break,
        }
        at += 8 + n;
    }
    if kept != bytes {
        write_atomic(&path, &kept)?;
    }
    Ok(())
}

#[cfg(test)]
mod layout_tests {
    use super::*;

    /// Both of the reward-trainer's file types are traced to distinct layouts, and a journal
    /// record is refused as a state file with the layout error, naming no damage.
    #[test]
    fn the_trainer_files_have_derived_layouts() {
        let (state, journal) = (TrainerCheckpoint::layout(), JournalEntry::layout());
        eprintln!("layouts: trainer state {state:08x}, journal record {journal:08x}");
        assert_ne!(state, journal);
        let record = encode_checkpoint(
            4,
            &JournalEntry {
                cycle: 4,
                episodes: Vec::new(),
            },
        );
        let e = decode_checkpoint::<TrainerCheckpoint>(&record)
            .err()
            .expect("refused");
        let why = e.unloadable("checkpoint");
        assert!(
            why.starts_with(&format!(
                "checkpoint layout {journal:08x}, this build reads layout {state:08x}"
            )),
            "{why}"
        );
        let (_, back): (u64, JournalEntry) = decode_checkpoint(&record).unwrap();
        assert_eq!(back.cycle, 4);
    }
}

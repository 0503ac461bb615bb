//! The reward-trainer process of a run: ingests every cycle's episodes (in slot order, once all
//! of them arrived), lets the social partner give feedback, keeps the known goals and the
//! reward memory, runs goal imagination from its onset, retrains the reward function at the end
//! of every second epoch, and publishes the goal book, the reward model and its status.
//!
//! Main loop: wait for a wake-up → drain episodes into their cycle → while the next cycle is
//! complete: ingest it, maybe imagine, maybe retrain, publish → repeat until SIGTERM.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use burn::prelude::Device;
use imagine_common::config::{Architecture, Config, HeldOut, Schedule};
use imagine_common::ipc::{BlobService, Ipc, Wake, wake};
use imagine_common::nets::EMBED_DIM;
use imagine_common::nets::{FlatRewardConfig, LanguageEncoderConfig, RewardNetConfig};
use imagine_common::wire::{
    BlobKind, EpisodeMsg, GoalBook, GoalEntry, TrainerStatus, decode, encode,
};
use imagine_env::grammar::{DescrId, Split, catalog};
use imagine_env::imagination::GoalGenerator;
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;
use serde::{Deserialize, Serialize};

use crate::memory::{MemoryConfig, MemorySnapshot, RewardMemory};
use crate::metrics::{RewardMetrics, UpdateRow};
use crate::trainer::{RewardModule, RewardTrainer, TrainerState};

type Error = Box<dyn std::error::Error>;

/// What the trainer keeps of an episode.
struct Final {
    state: [f32; STATE_DIM],
    descriptions: Vec<DescrId>,
}

fn final_state(m: &EpisodeMsg) -> [f32; STATE_DIM] {
    imagine_env::state::final_state(&m.observations)
}

/// The trainer's state across cycles.
struct Trainer<M: RewardModule> {
    cfg: Config,
    trainer: RewardTrainer<M>,
    memory: RewardMemory,
    book: GoalBook,
    by_text: HashMap<String, usize>,
    known: Vec<DescrId>,
    generator: GoalGenerator,
    imagination_started: bool,
    rng: Rng,
    sp_rng: Rng,
    reward_version: u64,
    status: TrainerStatus,
    states_at_last_update: u64,
    /// Free-running: the reward update running in a thread (its epoch, first held-out state,
    /// start).
    background: Option<Background<M>>,
    /// reward.csv, reward_goals.csv and TensorBoard (`None` if they could not be opened).
    metrics: Option<RewardMetrics>,
}

/// A reward update running in a thread: the trainer comes back with its outcome.
type Background<M> = (
    std::thread::JoinHandle<(
        RewardTrainer<M>,
        Result<crate::trainer::UpdateReport, imagine_common::nets::NetIoError>,
    )>,
    u64,
    u64,
    Instant,
);

impl<M: RewardModule> Trainer<M> {
    fn embed(&mut self, texts: &[&str]) -> Vec<Vec<f32>> {
        // Imagined sentences are built from known words, so they always encode.
        self.trainer
            .embed_texts(texts)
            .expect("goal words are in the vocabulary")
    }

    fn add_goal(&mut self, text: &str, imagined: bool) {
        if let Some(&i) = self.by_text.get(text) {
            if !imagined && self.book.goals[i].imagined {
                self.book.goals[i].imagined = false; // described by the SP: no longer imagined
                self.book.version += 1;
            }
            return;
        }
        let embedding = self.embed(&[text]).remove(0);
        let id = self.book.goals.len();
        self.book.goals.push(GoalEntry {
            id: id as u32,
            text: text.to_string(),
            imagined,
            embedding,
        });
        self.by_text.insert(text.to_string(), id);
        self.book.version += 1;
    }

    fn refresh_embeddings(&mut self) {
        let texts: Vec<String> = self.book.goals.iter().map(|g| g.text.clone()).collect();
        if texts.is_empty() {
            return;
        }
        let refs: Vec<&str> = texts.iter().map(|s| s.as_str()).collect();
        let emb = self.embed(&refs);
        for (g, e) in self.book.goals.iter_mut().zip(emb) {
            g.embedding = e;
        }
        self.book.reward_version = self.reward_version;
        self.book.version += 1;
    }

    /// Ingest one complete cycle (episodes in slot order).
    fn ingest(&mut self, cycle: u64, episodes: &[Final]) -> bool {
        let per_epoch = self.cfg.run.cycles_per_epoch;
        let epoch = cycle / per_epoch;
        let episodes_before = cycle * self.cfg.run.episodes_per_cycle() as u64;
        let present =
            self.cfg
                .social_partner
                .availability
                .present(cycle, episodes_before, &mut self.sp_rng);
        let book_before = self.book.version;
        let mut new_goals = false;
        if present {
            let known_before = self.known.clone();
            for e in episodes {
                let train: Vec<DescrId> = e
                    .descriptions
                    .iter()
                    .copied()
                    .filter(|&d| catalog().split(d) == Split::Train)
                    .collect();
                let fb =
                    self.cfg
                        .social_partner
                        .feedback
                        .feedback(&train, &known_before, &mut self.rng);
                let id = self.memory.add(&e.state, &fb.positives, &fb.negatives);
                self.memory.set_descriptions(id, &e.descriptions);
                for g in fb.positives {
                    if !self.known.contains(&g) {
                        self.known.push(g);
                        new_goals = true;
                        self.add_goal(catalog().text(g), false);
                    }
                }
            }
            let active = self.cfg.imagination.active(epoch);
            let onset =
                active && !self.imagination_started && self.cfg.imagination.imagine_on_onset;
            if active && (new_goals || onset) {
                let known: Vec<&str> = self.known.iter().map(|&g| catalog().text(g)).collect();
                let imagined = self.generator.imagine(&known);
                for s in imagined {
                    self.add_goal(&s, true);
                }
                self.imagination_started = true;
                tracing::info!(
                    cycle,
                    imagined = self.book.goals.iter().filter(|g| g.imagined).count(),
                    "goal imagination ran"
                );
            }
        }
        let end_of_epoch = cycle % per_epoch == per_epoch - 1;
        if end_of_epoch {
            self.end_of_epoch(epoch);
        }
        self.status.cycle = Some(cycle);
        self.status.sp_present = present;
        self.status.goal_book_version = self.book.version;
        self.status.reward_version = self.reward_version;
        self.book.version != book_before || end_of_epoch
    }

    fn end_of_epoch(&mut self, epoch: u64) {
        let added = self.memory.next_id() - self.states_at_last_update;
        let k = match self.cfg.reward.held_out {
            HeldOut::Code => added.min((0.2 * self.cfg.run.episodes_per_epoch() as f64) as u64),
            HeldOut::Paper => (0.2 * 1200.0) as u64,
        }
        .min(self.memory.len() as u64);
        let held_out_from = self.memory.next_id() - k;
        self.states_at_last_update = self.memory.next_id();
        if epoch % self.cfg.reward.update_every_epochs != 0 || self.memory.is_empty() {
            return;
        }
        if self.cfg.run.schedule == Schedule::FreeRunning {
            self.start_background(epoch, held_out_from);
            return;
        }
        let t = Instant::now();
        let report =
            self.trainer
                .update(&self.memory, held_out_from, &mut self.rng, |e, loss, f1| {
                    tracing::debug!(epoch = e, loss, f1, "reward epoch")
                });
        self.apply(epoch, held_out_from, report, t.elapsed().as_secs_f64());
    }

    /// Free-running: train on a snapshot of the memory in a thread while ingestion goes on;
    /// a twin with the old parameters embeds new goals meanwhile. An update that falls due
    /// while one is running is skipped (logged).
    fn start_background(&mut self, epoch: u64, held_out_from: u64) {
        if self.background.is_some() {
            tracing::warn!(
                epoch,
                "reward update skipped: the previous one is still running"
            );
            return;
        }
        let twin = self.trainer.twin();
        let mut trainer = std::mem::replace(&mut self.trainer, twin);
        let memory = self.memory.clone();
        let mut rng = Rng::new(self.rng.next_u64());
        let started = Instant::now();
        let handle = std::thread::spawn(move || {
            let report = trainer.update(&memory, held_out_from, &mut rng, |e, loss, f1| {
                tracing::debug!(epoch = e, loss, f1, "reward epoch (background)")
            });
            (trainer, report)
        });
        tracing::info!(epoch, "reward update started in the background");
        self.background = Some((handle, epoch, held_out_from, started));
    }

    /// Free-running: adopt a finished background update. True if one was adopted.
    fn poll_background(&mut self) -> bool {
        if !self
            .background
            .as_ref()
            .is_some_and(|(h, ..)| h.is_finished())
        {
            return false;
        }
        let (handle, epoch, held_out_from, started) = self.background.take().expect("checked");
        match handle.join() {
            Ok((trainer, report)) => {
                self.trainer = trainer;
                self.apply(
                    epoch,
                    held_out_from,
                    report,
                    started.elapsed().as_secs_f64(),
                );
                true
            }
            Err(_) => {
                tracing::error!("background reward update panicked; keeping the old model");
                false
            }
        }
    }

    /// Adopt an update's outcome: new version, refreshed embeddings, status and logs.
    fn apply(
        &mut self,
        epoch: u64,
        held_out_from: u64,
        report: Result<crate::trainer::UpdateReport, imagine_common::nets::NetIoError>,
        seconds: f64,
    ) {
        match report {
            Ok(r) => {
                self.reward_version += 1;
                self.refresh_embeddings();
                self.status.reward_f1 = r.best_f1;
                self.status.reward_f1_per_goal = r
                    .per_goal
                    .iter()
                    .map(|(g, f, _)| (catalog().text(*g).to_string(), *f))
                    .collect();
                self.status.reward_updates += 1;
                self.status.reward_update_seconds = seconds;
                tracing::info!(
                    epoch,
                    version = self.reward_version,
                    f1 = r.best_f1,
                    train_epochs = r.epochs,
                    seconds,
                    "reward function updated"
                );
                for (g, f1) in &self.status.reward_f1_per_goal {
                    tracing::info!(goal = %g, f1, "reward F1 per goal");
                }
                let row = UpdateRow {
                    update: self.status.reward_updates,
                    epoch,
                    episodes: (epoch + 1) * self.cfg.run.episodes_per_epoch(),
                    memory_states: self.memory.len(),
                    epochs_trained: r.epochs,
                    best_epoch: r.best_epoch,
                    seconds: self.status.reward_update_seconds,
                };
                self.record_update(&row, held_out_from);
            }
            Err(e) => tracing::error!("reward update failed: {e}"),
        }
    }
}

impl<M: RewardModule> Trainer<M> {
    /// F1 of the updated reward function on the held-out states (ids ≥ `from`) for every train
    /// and test goal, labels from all the descriptions of each state; then append the rows.
    fn record_update(&mut self, row: &UpdateRow, from: u64) {
        let Some(metrics) = self.metrics.as_mut() else {
            return;
        };
        let c = catalog();
        let ids: Vec<u64> = (from.max(self.memory.oldest())..self.memory.next_id()).collect();
        let goals: Vec<DescrId> = c.ids(Split::Train).chain(c.ids(Split::Test)).collect();
        let descriptions: Vec<Vec<DescrId>> = ids
            .iter()
            .map(|&i| self.memory.descriptions(i).to_vec())
            .collect();
        let labels = imagine_common::metrics::labels_from_descriptions(&goals, &descriptions);
        let emb = self.trainer.embeddings(&goals);
        let n = ids.len();
        // Goal-major pairs, a few goals at a time so the materialised states stay small.
        let mut predictions = Vec::with_capacity(goals.len() * n);
        for chunk in emb.chunks(16) {
            let mut states = Vec::with_capacity(chunk.len() * n * STATE_DIM);
            let mut h = Vec::with_capacity(chunk.len() * n * EMBED_DIM);
            for e in chunk {
                for &i in &ids {
                    states.extend_from_slice(self.memory.state(i));
                    h.extend_from_slice(e);
                }
            }
            predictions.extend(
                self.trainer
                    .probabilities(&states, &h)
                    .into_iter()
                    .map(imagine_common::nets::binary_reward),
            );
        }
        let per_goal = imagine_common::metrics::f1_by_goal(&goals, &labels, &predictions);
        let s = imagine_common::metrics::summarise(&per_goal);
        tracing::info!(
            update = row.update,
            held_out = n,
            f1_train = s.train,
            f1_test = s.test,
            "held-out F1 after the update"
        );
        if let Err(e) = metrics.record(row, &per_goal) {
            tracing::warn!("reward metrics not written: {e}");
        }
    }
}

/// The reward-trainer's checkpoint: its whole state at the end of an epoch, so that a
/// restarted trainer continues exactly (lock-step) where the learner's checkpoint of the same
/// epoch left off.
#[derive(Serialize, Deserialize)]
struct TrainerCheckpoint {
    trainer: TrainerState,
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

/// `checkpoints/reward-trainer-<epoch>.bin`.
fn checkpoint_file(run_dir: &Path, epoch: u64) -> PathBuf {
    run_dir
        .join("checkpoints")
        .join(format!("reward-trainer-{epoch}.bin"))
}

/// The epochs of the reward-trainer checkpoints present, ascending.
fn checkpoint_epochs(run_dir: &Path) -> Vec<u64> {
    let mut v: Vec<u64> = std::fs::read_dir(run_dir.join("checkpoints"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_prefix("reward-trainer-")?
                .strip_suffix(".bin")?
                .parse()
                .ok()
        })
        .collect();
    v.sort_unstable();
    v
}

/// Which checkpoint a starting trainer resumes from. Lock-step: the one of the epoch the
/// learner's checkpoint ends (`checkpoints/learner.epoch` = epochs done), so both continue from
/// the same cycle; none if the learner starts afresh. Free-running: the newest.
fn checkpoint_to_resume(run_dir: &Path, free: bool) -> Result<Option<PathBuf>, String> {
    if free {
        return Ok(checkpoint_epochs(run_dir)
            .last()
            .map(|&e| checkpoint_file(run_dir, e)));
    }
    let marker = run_dir.join("checkpoints").join("learner.epoch");
    let Ok(text) = std::fs::read_to_string(&marker) else {
        return Ok(None);
    };
    let done: u64 = text.trim().parse().map_err(|_| {
        format!(
            "{}: expected an epoch count, found {text:?}",
            marker.display()
        )
    })?;
    if done == 0 {
        return Ok(None);
    }
    let path = checkpoint_file(run_dir, done - 1);
    if !path.exists() {
        return Err(format!(
            "{}: missing: the learner resumes after epoch {done}, and the reward-trainer must \
             resume from the same epoch",
            path.display()
        ));
    }
    Ok(Some(path))
}

impl<M: RewardModule> Trainer<M> {
    /// Write the checkpoint of `epoch` (atomically) and drop those older than `epoch − 1`.
    fn save_checkpoint(&self, run_dir: &Path, epoch: u64, next_cycle: u64) -> Result<(), Error> {
        let ck = TrainerCheckpoint {
            trainer: self.trainer.save_state()?,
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
        let path = checkpoint_file(run_dir, epoch);
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, encode(BlobKind::Control, epoch, &ck))?;
        std::fs::rename(&tmp, &path)?;
        for old in checkpoint_epochs(run_dir) {
            if old + 1 < epoch {
                let _ = std::fs::remove_file(checkpoint_file(run_dir, old));
            }
        }
        tracing::debug!(epoch, next_cycle, "reward-trainer checkpoint written");
        Ok(())
    }

    /// Continue from a checkpoint file; returns the next cycle to ingest.
    fn resume(&mut self, path: &Path, run_dir: &Path) -> Result<u64, Error> {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let (_, ck): (u64, TrainerCheckpoint) = decode(BlobKind::Control, &bytes)
            .map_err(|e| format!("{}: corrupted checkpoint: {e}", path.display()))?;
        self.trainer
            .restore_state(&ck.trainer)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        self.memory = RewardMemory::from_snapshot(ck.memory)
            .map_err(|e| format!("{}: reward memory: {e}", path.display()))?;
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
        // Updates after the checkpoint are done (and written) again by this incarnation.
        let next_update = self.status.reward_updates + 1;
        for f in ["reward.csv", "reward_goals.csv"] {
            let path = run_dir.join("metrics").join(f);
            imagine_common::metrics::drop_rows_from(&path, next_update)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        tracing::info!(
            next_cycle = ck.next_cycle,
            reward_version = self.reward_version,
            goals = self.book.goals.len(),
            "resumed from {}",
            path.display()
        );
        Ok(ck.next_cycle)
    }
}

/// Run the reward-trainer process until SIGTERM.
pub fn serve(cfg: Config, run_id: &str, run_dir: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let device = Device::flex().autodiff();
    let mut rng = Rng::derive(cfg.run.seed, 0xBEEF);
    let encoder = LanguageEncoderConfig::new().with_init(cfg.reward.lstm_init);
    match cfg.reward.arch {
        Architecture::Modular => {
            let m = RewardNetConfig::new()
                .with_encoder(encoder)
                .init(&device, &mut rng)?;
            serve_with(m, cfg, run_id, run_dir, device, rng)
        }
        Architecture::Flat => {
            let m = FlatRewardConfig::new()
                .with_encoder(encoder)
                .init(&device, &mut rng);
            serve_with(m, cfg, run_id, run_dir, device, rng)
        }
    }
}

fn serve_with<M: RewardModule>(
    model: M,
    cfg: Config,
    run_id: &str,
    run_dir: &Path,
    device: Device,
    rng: Rng,
) -> Result<(), Box<dyn std::error::Error>> {
    let metrics = match RewardMetrics::open(run_dir) {
        Ok(m) => Some(m),
        Err(e) => {
            tracing::warn!("{}: reward metrics disabled: {e}", run_dir.display());
            None
        }
    };
    let ipc = Ipc::open(run_id, "reward-trainer")?;
    let episodes = ipc.episode_subscriber()?;
    let book_pub = ipc.blob_publisher(BlobService::GoalBook)?;
    let model_pub = ipc.blob_publisher(BlobService::RewardModel)?;
    let status_pub = ipc.blob_publisher(BlobService::TrainerStatus)?;
    let wake_learner = ipc.notifier(Wake::Learner)?;
    let wake_actors = ipc.notifier(Wake::Actors)?;
    let listener = ipc.listener(Wake::RewardTrainer)?;
    let per_cycle = cfg.run.episodes_per_cycle();
    let mut t = Trainer {
        trainer: RewardTrainer::new(model, cfg.reward.clone(), device),
        memory: RewardMemory::new(
            MemoryConfig {
                capacity: cfg.reward.memory,
                batch_goals: cfg.reward.batch_goals,
                p_positive: cfg.reward.p_positive,
            },
            catalog().strings.len(),
        ),
        book: GoalBook::default(),
        by_text: HashMap::new(),
        known: Vec::new(),
        generator: GoalGenerator::new(cfg.imagination.generator(), cfg.run.seed ^ 0x1A61),
        imagination_started: false,
        rng,
        sp_rng: Rng::derive(cfg.run.seed, 0x5A),
        reward_version: 0,
        status: TrainerStatus {
            reward_f1: -1.0,
            ..Default::default()
        },
        states_at_last_update: 0,
        background: None,
        metrics,
        cfg,
    };
    let publish = |t: &Trainer<M>, model_too: bool| -> Result<(), Box<dyn std::error::Error>> {
        if model_too {
            model_pub.send(&encode(
                BlobKind::RewardModel,
                t.reward_version,
                &t.trainer.model_bytes()?,
            ))?;
        }
        book_pub.send(&encode(BlobKind::GoalBook, t.book.version, &t.book))?;
        status_pub.send(&encode(
            BlobKind::Status,
            t.status.cycle.unwrap_or(0),
            &t.status,
        ))?;
        Ok(())
    };
    let free = t.cfg.run.schedule == Schedule::FreeRunning;
    let mut next_cycle = 0u64;
    if let Some(path) = checkpoint_to_resume(run_dir, free)? {
        next_cycle = t.resume(&path, run_dir)?;
    }
    publish(&t, true)?;
    wake(&wake_learner);
    let mut pending: BTreeMap<u64, Vec<Option<Final>>> = BTreeMap::new();
    let mut arrived: Vec<Final> = Vec::new();
    let cycles_per_epoch = t.cfg.run.cycles_per_epoch;
    tracing::info!(run = run_id, free, "reward-trainer started");
    while ipc.wait(&listener, Duration::from_millis(500)) {
        book_pub.update_connections();
        model_pub.update_connections();
        status_pub.update_connections();
        if free {
            // Arrival order, a cycle (12) at a time: there are no cycles to wait for.
            episodes.drain(|m| {
                arrived.push(Final {
                    state: final_state(m),
                    descriptions: m.description_ids().collect(),
                })
            })?;
            let adopted = t.poll_background();
            let mut changed = adopted;
            let mut epoch_done = adopted;
            while arrived.len() >= per_cycle {
                let eps: Vec<Final> = arrived.drain(..per_cycle).collect();
                changed |= t.ingest(next_cycle, &eps);
                epoch_done |= (next_cycle + 1) % cycles_per_epoch == 0;
                next_cycle += 1;
            }
            // Not while an update runs in the background: the optimiser state is with it.
            if epoch_done && t.background.is_none() {
                let epoch = (next_cycle / cycles_per_epoch).saturating_sub(1);
                t.save_checkpoint(run_dir, epoch, next_cycle)?;
            }
            if changed {
                publish(&t, adopted)?;
                wake(&wake_learner);
            }
            continue;
        }
        episodes.drain(|m| {
            if m.cycle < next_cycle || m.slot as usize >= per_cycle {
                return; // a duplicate from a restarted actor, or garbage
            }
            let slots = pending
                .entry(m.cycle)
                .or_insert_with(|| (0..per_cycle).map(|_| None).collect());
            slots[m.slot as usize] = Some(Final {
                state: final_state(m),
                descriptions: m.description_ids().collect(),
            });
        })?;
        while pending
            .get(&next_cycle)
            .is_some_and(|s| s.iter().all(|e| e.is_some()))
        {
            let slots = pending.remove(&next_cycle).expect("checked");
            let eps: Vec<Final> = slots.into_iter().map(|e| e.expect("complete")).collect();
            let before = t.reward_version;
            let changed = t.ingest(next_cycle, &eps);
            if changed || t.reward_version != before {
                tracing::debug!(
                    cycle = next_cycle,
                    goals = t.book.goals.len(),
                    "goal book changed"
                );
            }
            if next_cycle % cycles_per_epoch == cycles_per_epoch - 1 {
                t.save_checkpoint(run_dir, next_cycle / cycles_per_epoch, next_cycle + 1)?;
            }
            publish(&t, t.reward_version != before)?;
            wake(&wake_learner);
            wake(&wake_actors);
            next_cycle += 1;
        }
    }
    tracing::info!(cycles = next_cycle, "reward-trainer stopped");
    Ok(())
}

//! The reward-trainer's state across cycles (spec §2.4, §4.4, §8): the social partner's
//! feedback on each ingested cycle, the known goals and the goal book, goal imagination from its
//! onset, the reward memory, and the reward update at the end of every second epoch (in the
//! background when free-running) with its metrics rows.

use std::collections::HashMap;
use std::time::Instant;

use imagine_common::config::{Config, HeldOut, Schedule};
use imagine_common::exit::RoleError;
use imagine_common::metrics::{f1_by_goal, labels_from_descriptions, summarise};
use imagine_common::nets::{EMBED_DIM, NetIoError, binary_reward};
use imagine_common::wire::{EpisodeMsg, GoalBook, GoalEntry, TrainerStatus};
use imagine_env::grammar::{DescrId, Split, catalog};
use imagine_env::imagination::GoalGenerator;
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;
use serde::{Deserialize, Serialize};

use crate::memory::{MemoryConfig, RewardMemory};
use crate::metrics::{RewardMetrics, UpdateRow};
use crate::trainer::{RewardTrainer, UpdateReport};

/// What the trainer keeps of an episode: s_T and the social partner's descriptions of it (also
/// what its journal records, so a replayed cycle is ingested exactly as the first time).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Final {
    /// s_T = [o_T, o_T − o_0].
    #[serde(with = "imagine_common::wire::bulk_f32")]
    pub state: Vec<f32>,
    /// Descriptions (catalog ids: train, test and extra).
    pub descriptions: Vec<DescrId>,
}

impl Final {
    /// From a received (already validated) episode.
    pub fn of(m: &EpisodeMsg) -> Final {
        Final {
            state: imagine_env::state::final_state(&m.observations).to_vec(),
            descriptions: m.description_ids().collect(),
        }
    }
}

/// The reward-trainer's state across cycles.
pub struct Trainer {
    pub(crate) cfg: Config,
    pub(crate) trainer: RewardTrainer,
    pub(crate) memory: RewardMemory,
    pub(crate) book: GoalBook,
    pub(crate) by_text: HashMap<String, usize>,
    pub(crate) known: Vec<DescrId>,
    pub(crate) generator: GoalGenerator,
    pub(crate) imagination_started: bool,
    pub(crate) rng: Rng,
    pub(crate) sp_rng: Rng,
    pub(crate) reward_version: u64,
    pub(crate) status: TrainerStatus,
    pub(crate) states_at_last_update: u64,
    /// Free-running: the reward update running in a thread.
    pub(crate) background: Option<Background>,
    /// reward.csv, reward_goals.csv and TensorBoard.
    pub(crate) metrics: Option<RewardMetrics>,
}

/// A reward update running in a thread (free-running): the trainer comes back with its
/// outcome; the epoch, the first held-out state and the start time stay here.
pub(crate) struct Background {
    handle: std::thread::JoinHandle<(RewardTrainer, Result<UpdateReport, NetIoError>)>,
    epoch: u64,
    held_out_from: u64,
    started: Instant,
}

impl Trainer {
    /// A fresh trainer of the run (`cfg.reward.arch`, on `device` with autodiff).
    pub fn new(cfg: Config, device: burn::prelude::Device) -> Result<Trainer, RoleError> {
        let mut rng = Rng::derive(cfg.run.seed, 0xBEEF);
        let model = cfg
            .reward
            .arch
            .reward_model(cfg.reward.lstm_init, &device, &mut rng)
            .map_err(RoleError::crash)?;
        let memory = RewardMemory::new(
            MemoryConfig {
                capacity: cfg.reward.memory,
                batch_goals: cfg.reward.batch_goals,
                p_positive: cfg.reward.p_positive,
            },
            catalog().strings.len(),
        );
        Ok(Trainer {
            trainer: RewardTrainer::new(model, cfg.reward.clone(), device),
            memory,
            book: GoalBook::default(),
            by_text: HashMap::new(),
            known: Vec::new(),
            generator: GoalGenerator::new(cfg.imagination, cfg.run.seed ^ 0x1A61),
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
            metrics: None,
            cfg,
        })
    }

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

    /// Ingest one complete cycle (episodes in slot order); true if the goal book changed.
    pub fn ingest(&mut self, cycle: u64, episodes: &[Final]) -> Result<bool, RoleError> {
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
        self.status.feedback = vec![Vec::new(); episodes.len()];
        if present {
            let known_before = self.known.clone();
            for (k, e) in episodes.iter().enumerate() {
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
                let state: &[f32; STATE_DIM] = e.state.as_slice().try_into().expect("checked s_T");
                let id = self.memory.add(state, &fb.positives, &fb.negatives);
                self.memory.set_descriptions(id, &e.descriptions);
                self.status.feedback[k] = fb.listed.iter().map(|d| d.0).collect();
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
        self.status.cycle = Some(cycle);
        self.status.sp_present = present;
        self.status.goal_book_version = self.book.version;
        self.status.reward_version = self.reward_version;
        Ok(self.book.version != book_before)
    }

    /// The end of `epoch`, after its last cycle was ingested and reported (spec §7.7: the
    /// authors update the reward function after the epoch's last updates): the held-out split
    /// and, every `reward.update_every_epochs` epochs, the reward update — in a thread when
    /// free-running.
    pub fn finish_epoch(&mut self, epoch: u64) -> Result<(), RoleError> {
        self.end_of_epoch(epoch)?;
        self.status.epochs_done = epoch + 1;
        self.status.goal_book_version = self.book.version;
        self.status.reward_version = self.reward_version;
        Ok(())
    }

    fn end_of_epoch(&mut self, epoch: u64) -> Result<(), RoleError> {
        let added = self.memory.next_id() - self.states_at_last_update;
        let k = match self.cfg.reward.held_out {
            HeldOut::Code => added.min((0.2 * self.cfg.run.episodes_per_epoch() as f64) as u64),
            HeldOut::Paper => (0.2 * 1200.0) as u64,
        }
        .min(self.memory.len() as u64);
        let held_out_from = self.memory.next_id() - k;
        self.states_at_last_update = self.memory.next_id();
        if !epoch.is_multiple_of(self.cfg.reward.update_every_epochs) || self.memory.is_empty() {
            return Ok(());
        }
        if self.cfg.run.schedule == Schedule::FreeRunning {
            // Episodes keep arriving until the learner's stop order, beyond the run's last
            // epoch: an update for them would reach no one.
            if epoch < self.cfg.run.epochs {
                self.start_background(epoch, held_out_from);
            }
            return Ok(());
        }
        let t = Instant::now();
        let report =
            self.trainer
                .update(&self.memory, held_out_from, &mut self.rng, |e, loss, f1| {
                    tracing::debug!(epoch = e, loss, f1, "reward epoch");
                    imagine_common::fault::point("trainer.reward-update");
                });
        self.apply(epoch, held_out_from, report, t.elapsed().as_secs_f64())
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
        let handle = std::thread::spawn(move || {
            let report = trainer.update(&memory, held_out_from, &mut rng, |e, loss, f1| {
                tracing::debug!(epoch = e, loss, f1, "reward epoch (background)")
            });
            (trainer, report)
        });
        tracing::info!(epoch, "reward update started in the background");
        self.status.background_epoch = Some(epoch);
        self.background = Some(Background {
            handle,
            epoch,
            held_out_from,
            started: Instant::now(),
        });
    }

    /// Free-running: adopt a finished background update. True if one was adopted.
    pub fn poll_background(&mut self) -> Result<bool, RoleError> {
        if !self
            .background
            .as_ref()
            .is_some_and(|b| b.handle.is_finished())
        {
            return Ok(false);
        }
        let Background {
            handle,
            epoch,
            held_out_from,
            started,
        } = self.background.take().expect("checked");
        self.status.background_epoch = None;
        match handle.join() {
            Ok((trainer, report)) => {
                self.trainer = trainer;
                let seconds = started.elapsed().as_secs_f64();
                self.apply(epoch, held_out_from, report, seconds)?;
                Ok(true)
            }
            Err(_) => Err(RoleError::crash("the background reward update panicked")),
        }
    }

    /// Adopt an update's outcome: new version, refreshed embeddings, status and logs.
    fn apply(
        &mut self,
        epoch: u64,
        held_out_from: u64,
        report: Result<UpdateReport, NetIoError>,
        seconds: f64,
    ) -> Result<(), RoleError> {
        match report {
            Ok(r) => {
                self.reward_version += 1;
                self.status.reward_version = self.reward_version;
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
                self.record_update(&row, held_out_from)
            }
            // The parameters of the best epoch did not round-trip: a bug, not bad input.
            Err(e) => Err(RoleError::crash(format!("reward update failed: {e}"))),
        }
    }
}

impl Trainer {
    /// F1 of the updated reward function on the held-out states (ids ≥ `from`) for every train
    /// and test goal, labels from all the descriptions of each state; then append the rows.
    fn record_update(&mut self, row: &UpdateRow, from: u64) -> Result<(), RoleError> {
        let Some(metrics) = self.metrics.as_mut() else {
            return Ok(());
        };
        let ids: Vec<u64> = (from.max(self.memory.oldest())..self.memory.next_id()).collect();
        let goals = crate::metrics::reported_goals();
        let descriptions: Vec<Vec<DescrId>> = ids
            .iter()
            .map(|&i| self.memory.descriptions(i).to_vec())
            .collect();
        let labels = labels_from_descriptions(&goals, &descriptions);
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
                    .map(binary_reward),
            );
        }
        let per_goal = f1_by_goal(&goals, &labels, &predictions);
        let s = summarise(&per_goal);
        tracing::info!(
            update = row.update,
            held_out = n,
            f1_train = s.train,
            f1_test = s.test,
            "held-out F1 after the update"
        );
        metrics.record(row, &per_goal)
    }
}

//! The learner's state, its start and its ports' first wait; the epoch loop is `epoch.rs`.
//!
//! One lock-step epoch, top to bottom (spec §7.7): for each of the 50 cycles, draw the 12
//! targets → publish the order → wait for the 12 episodes and for the reward-trainer to have
//! ingested them → store them (modular buffer) → 50 updates (from epoch 1) → soft target
//! update → publish the new policy. Then: wait for the reward-trainer's end-of-epoch work (the
//! reward update every second epoch) → evaluate on the actors → write the metrics row →
//! checkpoint. Free-running differs only in where a cycle's episodes come from
//! (`free_running.rs`).
//!
//! A stop (SIGTERM or SIGINT; the launcher passes SIGHUP and SIGQUIT on as SIGTERM) is honoured
//! at the next cycle boundary: the state of the last boundary is checkpointed and the process
//! exits with status 3.

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::time::Instant;

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use imagine_common::config::{Config, Deadlines};
use imagine_common::contract::roles::Role;
use imagine_common::exit::RoleError;
use imagine_common::ipc::{Ipc, WaitError};
use imagine_common::run_dir::RunPaths;
use imagine_common::wire::{BlobKind, EpisodeCheck, EpisodeMsg, GoalBook, TrainerStatus, encode};
use imagine_env::exploration::InteractionCounts;
use imagine_env::rng::Rng;

use crate::ddpg::Ddpg;
use crate::ports::Ports;
use crate::record::Recorder;
use crate::replay::ReplayShard;
use crate::scorer::Scorer;

/// Counters and random streams that a checkpoint restores.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct Counters {
    /// Epochs closed (metrics rows written).
    pub epoch: u64,
    /// Cycles done.
    pub cycle: u64,
    /// Version of the policy the actors act with.
    pub policy_version: u64,
    /// Evaluation request counter.
    pub eval_id: u64,
    /// DDPG updates done.
    pub updates: u64,
    /// Rank 0's stream: targets, exploit flags, SP-away acceptance samples.
    pub rng: Rng,
    /// Each logical worker's stream: batch sampling, hindsight, imagined acceptance samples.
    pub worker_rngs: Vec<Rng>,
    /// Rank 0's stream of the goal-acceptance sample when the social partner is away.
    pub rank0_rng: Rng,
    /// Free-running: received episodes skipped because the learner was behind.
    pub skipped: u64,
}

/// Per-epoch accumulators for the metrics row.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub(crate) struct EpochStats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub mean_q: f64,
    pub positive_ratio: f64,
    pub updates: u64,
    pub t_rollout: f64,
    pub t_trainer: f64,
    pub t_store: f64,
    pub t_update: f64,
    pub t_hindsight: f64,
    pub episodes: u64,
    pub lag: u64,
    pub lag_sum: u64,
    /// I2C counts of the epoch's episodes.
    pub i2c: InteractionCounts,
    /// Seconds of the epoch up to the last cycle boundary, over incarnations: saved with the
    /// other accumulators (as the checkpoint's last field, `checkpoint.rs`), so a resumed
    /// epoch's `epoch_seconds` counts the span its phase columns count.
    #[serde(skip)]
    pub t_epoch: f64,
    /// The part of the epoch's seconds spent by earlier incarnations (0 in a fresh epoch).
    #[serde(skip)]
    pub t_earlier: f64,
}

/// What a stop before the next cycle boundary checkpoints: the state at the last boundary
/// (between boundaries only these change before the next wait).
#[derive(Clone, Debug)]
pub(crate) struct Boundary {
    pub counters: Counters,
    pub stats: EpochStats,
}

/// The learner process.
pub struct Learner {
    pub(crate) cfg: Config,
    pub(crate) paths: RunPaths,
    pub(crate) deadlines: Deadlines,
    pub(crate) ddpg: Ddpg,
    pub(crate) shards: Vec<ReplayShard>,
    pub(crate) c: Counters,
    pub(crate) stats: EpochStats,
    pub(crate) boundary: Boundary,
    /// The reward-trainer's newest news: goal book, reward model, status.
    pub(crate) trainer: FromTrainer,
    pub(crate) recorder: Recorder,
    /// Identifies this process in its orders (a restarted learner re-issues cycles the actors
    /// already ran; they must run them again).
    pub(crate) incarnation: u64,
    /// When the current epoch started in this incarnation (timing columns only; the seconds of
    /// earlier incarnations are `stats.t_earlier`).
    pub(crate) epoch_start: Instant,
    /// Free-running: received episodes not yet stored, oldest first.
    pub(crate) free_pending: VecDeque<Box<EpisodeMsg>>,
    /// Checks every received episode (and counts the ones it drops).
    pub(crate) check: EpisodeCheck,
}

/// What the learner holds of the reward-trainer's, as of its last read
/// ([`Learner::refresh`]): the goal book, the reward model (the scorer hindsight and the
/// evaluation's zero-shot F1 use) and the trainer's status.
pub(crate) struct FromTrainer {
    /// The known and imagined goals, with their ids.
    pub book: GoalBook,
    /// Goal text → id in `book`.
    pub book_ids: BTreeMap<String, u32>,
    /// The reward model of version `reward_version`.
    pub scorer: Scorer,
    /// The trainer's last status (cycle ingested, feedback, reward F1, epochs done).
    pub status: TrainerStatus,
    /// The reward model's version; None until the first one arrived.
    pub reward_version: Option<u64>,
    /// Counts trainer statuses read after a newer reward model.
    pub status_order: StatusOrder,
}

/// The order of the reward-trainer's two news: it publishes a new reward model, then the
/// status that reports it, on separate services, so the learner can read the model of a
/// reward update together with (or before) a status of the cycle before it (e.g. cycle 49's,
/// reward version v, after model v + 1). Such a status says less than the model in use (its
/// F1 and update count are the previous update's); it is still taken (it is the trainer's
/// newest), but never silently: each one is counted and logged, and the epoch's log line
/// carries the count.
#[derive(Debug, Default)]
pub(crate) struct StatusOrder {
    /// Statuses read whose reward version was older than the model applied.
    pub stale: u64,
}

impl StatusOrder {
    /// Check a status read while the reward model of `model_version` is applied; true (and
    /// counted, and logged) when the status reports an older model.
    pub fn check(&mut self, status: &TrainerStatus, model_version: Option<u64>) -> bool {
        let Some(model) = model_version.filter(|&v| status.reward_version < v) else {
            return false;
        };
        self.stale += 1;
        tracing::warn!(
            status_cycle = status.cycle,
            status_reward_version = status.reward_version,
            model_version = model,
            stale_statuses = self.stale,
            "a trainer status older than the reward model applied (its model's report comes \
             next); taken, counted"
        );
        true
    }
}

/// The plain device of `learner.device`; a device this build cannot open (its feature is not
/// compiled in, or it is absent) refuses the start with one line.
pub fn learner_device(cfg: &Config) -> Result<Device, RoleError> {
    let spec = cfg.learner.device_spec().map_err(RoleError::Refused)?;
    let device = spec.open("learner.device").map_err(RoleError::Refused)?;
    if spec != imagine_common::compute::DeviceSpec::Cpu {
        tracing::info!(device = %spec, "learner computes on {device:?}");
    }
    Ok(device)
}

impl Learner {
    /// The learner of the run in `run_dir`, resumed from its checkpoint when it has one.
    pub fn new(cfg: Config, run_dir: &Path) -> Result<Learner, RoleError> {
        crate::tune_allocator();
        let paths = RunPaths::new(run_dir);
        let device = learner_device(&cfg)?;
        let mut rng = Rng::derive(cfg.run.seed, 0x1EA);
        let ddpg = Ddpg::new(&cfg.policy, device.clone(), &mut rng);
        let workers = cfg.run.logical_workers;
        let c = Counters {
            epoch: 0,
            cycle: 0,
            policy_version: 0,
            eval_id: 0,
            updates: 0,
            worker_rngs: (0..workers as u64)
                .map(|w| Rng::derive(cfg.run.seed, 0x3000 + w))
                .collect(),
            rank0_rng: Rng::derive(cfg.run.seed, 0x2000),
            skipped: 0,
            rng,
        };
        let mut resumed = crate::checkpoint::load(&paths, &cfg, device.clone())?;
        // A restored learner takes the checkpoint's shards; fresh ones would reserve a second
        // replay's address space (≈ 0.5 GB of heap at paper scale) only to be dropped.
        let shards = match resumed.as_mut() {
            Some(r) => std::mem::take(&mut r.shards),
            None => (0..workers)
                .map(|_| ReplayShard::new(cfg.policy.buffer_episodes))
                .collect(),
        };
        let cfg_per_cycle = cfg.run.episodes_per_cycle();
        let epochs_done = resumed.as_ref().map_or(0, |r| r.counters.epoch);
        let recorder = Recorder::open(&paths, &cfg, epochs_done)?;
        let scorer = Scorer::new(&cfg.reward, device).map_err(RoleError::crash)?;
        let mut l = Learner {
            deadlines: Deadlines::of(&cfg),
            shards,
            boundary: Boundary {
                counters: c.clone(),
                stats: EpochStats::default(),
            },
            c,
            stats: EpochStats::default(),
            cfg,
            paths,
            ddpg,
            trainer: FromTrainer {
                book: GoalBook::default(),
                book_ids: BTreeMap::new(),
                scorer,
                status: TrainerStatus::default(),
                reward_version: None,
                status_order: StatusOrder::default(),
            },
            recorder,
            incarnation: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64),
            epoch_start: Instant::now(),
            free_pending: VecDeque::new(),
            check: EpisodeCheck::new(cfg_per_cycle),
        };
        if let Some(r) = resumed {
            tracing::info!(
                epoch = r.counters.epoch,
                cycle = r.counters.cycle,
                "resumed from checkpoint"
            );
            (l.ddpg, l.c, l.stats) = (r.ddpg, r.counters, r.stats);
            l.mark_boundary();
            // The checkpoint's bytes and what decoding them left behind are freed.
            crate::trim_allocator();
        }
        // Fresh or restored, the update path follows this run's config.
        let o = &mut l.ddpg.options;
        o.host_kernels &= l.cfg.learner.host_kernels;
        o.grad_shards = l.cfg.learner.grad_shards;
        o.shard_threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        tracing::info!(
            host_kernels = o.host_kernels,
            grad_shards = o.grad_shards,
            shard_threads = o.shard_threads,
            cpu_kernels = imagine_common::compute::cpu_kernels(),
            "DDPG update path (learner.host_kernels, burn autodiff when false; \
             learner.grad_shards on the host kernels)"
        );
        Ok(l)
    }

    /// Run the schedule until the configured epoch count; a stop request checkpoints the last
    /// cycle boundary and returns [`RoleError::Stopped`].
    /// `launch` is the launcher's token of this launch (`--launch`).
    pub fn run(&mut self, run_id: &str, launch: u64) -> Result<(), RoleError> {
        let ports = Ports::open(Ipc::open(
            run_id,
            self.paths.root(),
            Role::Learner.name(),
            launch,
        )?)?;
        ports.announce();
        // The reward-trainer publishes its model once it is subscribed to the episodes, so no
        // order goes out before it can see the episodes.
        let start = self.deadlines.start;
        ports
            .ipc
            .wait_for(&ports.listener, "first reward model", start, |woken| {
                ports.greet(woken);
                self.refresh(&ports).map_err(WaitError::Other)?;
                Ok(self.trainer.reward_version.map(|_| ()))
            })
            .map_err(|e| self.stopped_at_boundary(e))?;
        self.publish_policy(&ports)?;
        match self.run_epochs(&ports) {
            Ok(()) => self.finish(&ports),
            Err(e) => Err(self.stopped_at_boundary(e)),
        }
    }

    /// A stop request: checkpoint the last boundary (other outcomes pass through).
    fn stopped_at_boundary(&mut self, e: impl Into<RoleError>) -> RoleError {
        match e.into() {
            RoleError::Stopped => match crate::checkpoint::save_boundary(self) {
                Ok(()) => {
                    tracing::info!(
                        epoch = self.boundary.counters.epoch,
                        cycle = self.boundary.counters.cycle,
                        "stopped: checkpoint written"
                    );
                    RoleError::Stopped
                }
                Err(e) => e,
            },
            other => other,
        }
    }

    /// Remember the current state as the last cycle boundary.
    pub(crate) fn mark_boundary(&mut self) {
        self.stats.t_epoch = self.epoch_seconds();
        self.boundary = Boundary {
            counters: self.c.clone(),
            stats: self.stats.clone(),
        };
    }

    /// Tell the actors to exit after the last epoch.
    fn finish(&self, ports: &Ports) -> Result<(), RoleError> {
        ports.send_order(u64::MAX, &imagine_common::wire::Order::Stop)?;
        tracing::info!(epochs = self.c.epoch, "training finished");
        Ok(())
    }

    /// Read the reward-trainer's newest goal book, reward model and status.
    pub(crate) fn refresh(&mut self, ports: &Ports) -> Result<(), String> {
        let news = ports.trainer_news()?;
        if let Some(book) = news.book {
            self.trainer.book_ids = book.goals.iter().map(|g| (g.text.clone(), g.id)).collect();
            self.trainer.book = book;
        }
        if let Some((v, params)) = news.model {
            // A model that does not load or holds a NaN is dropped like any bad message.
            let loaded = self
                .trainer
                .scorer
                .try_load(&params)
                .map_err(|e| format!("version {v}: {e}"));
            if ports.keep("reward-model", loaded)?.is_some() {
                self.trainer.reward_version = Some(v);
                tracing::info!(version = v, "reward model loaded");
            }
        }
        if let Some(s) = news.status {
            self.trainer
                .status_order
                .check(&s, self.trainer.reward_version);
            self.trainer.status = s;
        }
        Ok(())
    }

    /// Broadcast the current policy (version `c.policy_version`).
    pub(crate) fn publish_policy(&self, ports: &Ports) -> Result<(), RoleError> {
        let bytes = self.ddpg.actor_bytes().map_err(RoleError::crash)?;
        ports
            .policy
            .send(&encode(BlobKind::Policy, self.c.policy_version, &bytes))?;
        Ok(())
    }

    /// Whether the epoch of the cycles done is still to be closed (evaluated and recorded).
    pub(crate) fn epoch_end_pending(&self) -> bool {
        self.c.epoch < self.c.cycle / self.cfg.run.cycles_per_epoch
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A status of the cycle before a reward update (reward version 2) read after model 3 is
    /// applied is counted; one that reports the applied model, or any before a model, is not.
    #[test]
    fn a_status_older_than_the_applied_model_is_counted() {
        let mut order = StatusOrder::default();
        let status = |cycle: u64, reward_version: u64| TrainerStatus {
            cycle: Some(cycle),
            reward_version,
            ..TrainerStatus::default()
        };
        assert!(!order.check(&status(10, 0), None));
        assert!(!order.check(&status(49, 2), Some(2)));
        assert!(order.check(&status(49, 2), Some(3)));
        assert!(!order.check(&status(50, 3), Some(3)));
        assert!(
            !order.check(&status(51, 4), Some(3)),
            "a status ahead of the model"
        );
        assert!(order.check(&status(49, 2), Some(3)));
        assert_eq!(order.stale, 2);
    }
}

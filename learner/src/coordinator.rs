//! The learner process: coordinates lock-step cycles, stores episodes in the replay shards,
//! runs hindsight + DDPG, broadcasts the policy, evaluates, writes metrics and checkpoints.
//!
//! One epoch, top to bottom (spec §7.7):
//! for each of the 50 cycles: sample the 12 targets → publish the order → wait for the 12
//! episodes and for the reward-trainer to have ingested them → store them (modular buffer) →
//! 50 updates (from epoch 1) → soft target update → publish the new policy. Then: evaluate the
//! train goals (and every 10 epochs the test goals) on the actors, write a metrics row, and
//! checkpoint.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use burn::prelude::*;
use imagine_common::config::{Architecture, Config, HindsightState, Schedule};
use imagine_common::ipc::{BlobService, Ipc, Wake, wake};
use imagine_common::nets::{
    FlatReward, FlatRewardConfig, LanguageEncoder, NetIoError, RewardNet, RewardNetConfig,
    binary_reward, load_bytes, to_bytes,
};
use imagine_common::tensorboard::EventWriter;
use imagine_common::wire::{
    BlobKind, EMBED_DIM, EpisodeMsg, EvalFinal, EvalJob, EvalResult, GoalBook, Order, SlotOrder,
    TargetGoal, TargetPool, TrainerStatus, decode, encode,
};
use imagine_env::exploration::InteractionCounts;
use imagine_env::grammar::{DescrId, Split, catalog};
use imagine_env::imagination::coverage_precision;
use imagine_env::playground::{ACTION_DIM, STATE_DIM};
use imagine_env::rng::Rng;
use imagine_env::social_partner::Descriptions;
use serde::{Deserialize, Serialize};

use crate::ddpg::{Arch, Batch, Ddpg, DdpgConfig};
use crate::hindsight::{
    CycleEpisode, GoalMemory, HindsightConfig, RandomGoalScoring, ScoreQuery, ScoreState,
    cycle_reached_goals, materialise_training_batch, relabel,
};
use crate::metrics::{GoalCounts, SuccessRates, adaptation, tag_of};
use crate::replay::{BATCH_SIZE, ReplayShard};

type Error = Box<dyn std::error::Error>;

/// Counters that a checkpoint restores.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Counters {
    epoch: u64,
    cycle: u64,
    policy_version: u64,
    eval_id: u64,
    updates: u64,
    rng: Rng,
    worker_rngs: Vec<Rng>,
    rank0_rng: Rng,
    /// Free-running: received episodes skipped because the learner was behind.
    skipped: u64,
}

/// The learner's inference copy of the reward function, in the architecture the
/// reward-trainer trains (its parameter blobs only load into the same architecture).
#[derive(Clone, Debug)]
enum ScorerNet {
    /// MA-R (default): scored with the fast pair path.
    Modular(RewardNet),
    /// FA-R (`reward.arch = "flat"`).
    Flat(FlatReward),
}

impl ScorerNet {
    fn new(arch: Architecture, device: &Device) -> Result<Self, Error> {
        let mut rng = Rng::new(0);
        Ok(match arch {
            Architecture::Modular => {
                ScorerNet::Modular(RewardNetConfig::new().init(device, &mut rng)?)
            }
            Architecture::Flat => ScorerNet::Flat(FlatRewardConfig::new().init(device, &mut rng)),
        })
    }

    /// Reward probabilities of (state index, goal index) pairs: `states` n×240, `goals` k×100.
    fn score_pairs(
        &self,
        states: &[f32],
        goals: &[f32],
        pairs: &[(u32, u32)],
        device: &Device,
    ) -> Vec<f32> {
        match self {
            ScorerNet::Modular(n) => n.score_pairs(states, goals, pairs),
            ScorerNet::Flat(n) => {
                if pairs.is_empty() {
                    return Vec::new();
                }
                let mut s = Vec::with_capacity(pairs.len() * STATE_DIM);
                let mut h = Vec::with_capacity(pairs.len() * EMBED_DIM);
                for &(i, j) in pairs {
                    let (i, j) = (i as usize, j as usize);
                    s.extend_from_slice(&states[i * STATE_DIM..(i + 1) * STATE_DIM]);
                    h.extend_from_slice(&goals[j * EMBED_DIM..(j + 1) * EMBED_DIM]);
                }
                let b = pairs.len();
                let s = Tensor::<2>::from_data(TensorData::new(s, [b, STATE_DIM]), device);
                let h = Tensor::<2>::from_data(TensorData::new(h, [b, EMBED_DIM]), device);
                n.forward_embedding(s, h)
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32")
            }
        }
    }

    fn encoder(&self) -> &LanguageEncoder {
        match self {
            ScorerNet::Modular(n) => &n.encoder,
            ScorerNet::Flat(n) => &n.encoder,
        }
    }

    fn load(&self, bytes: &[u8]) -> Result<Self, NetIoError> {
        Ok(match self {
            ScorerNet::Modular(n) => ScorerNet::Modular(load_bytes(n.clone(), bytes)?),
            ScorerNet::Flat(n) => ScorerNet::Flat(load_bytes(n.clone(), bytes)?),
        })
    }
}

/// Scores (state, goal) pairs with the learned reward function (inference copy).
struct Scorer {
    net: ScorerNet,
    device: Device,
}

impl crate::hindsight::RewardScorer for Scorer {
    fn score(&mut self, q: &ScoreQuery, out: &mut [bool]) {
        // One batched call per query; the fast path skips the per-object input's zero columns.
        for (o, p) in
            out.iter_mut().zip(
                self.net
                    .score_pairs(&q.states, &q.goals, &q.pairs, &self.device),
            )
        {
            *o = binary_reward(p);
        }
    }
}

impl Scorer {
    /// Binary rewards of every (state, goal) pair, goal-major (entry g·n + i), scored in chunks
    /// of states with the fast pair path so memory stays bounded on big evaluations.
    fn reward_matrix(&self, states: &[f32], goals: &[f32]) -> Vec<bool> {
        let n = states.len() / STATE_DIM;
        let k = goals.len() / EMBED_DIM;
        let mut out = vec![false; n * k];
        let chunk = (32_768 / k.max(1)).max(1);
        for a in (0..n).step_by(chunk) {
            let b = (a + chunk).min(n);
            let pairs: Vec<(u32, u32)> = (0..b - a)
                .flat_map(|i| (0..k).map(move |j| (i as u32, j as u32)))
                .collect();
            let p = self.net.score_pairs(
                &states[a * STATE_DIM..b * STATE_DIM],
                goals,
                &pairs,
                &self.device,
            );
            for (&(i, j), &v) in pairs.iter().zip(&p) {
                out[j as usize * n + a + i as usize] = binary_reward(v);
            }
        }
        out
    }
}

/// Per-epoch accumulators for the metrics row.
#[derive(Default)]
struct EpochStats {
    critic_loss: f64,
    actor_loss: f64,
    mean_q: f64,
    positive_ratio: f64,
    updates: u64,
    t_rollout: f64,
    t_trainer: f64,
    t_store: f64,
    t_update: f64,
    t_hindsight: f64,
    episodes: u64,
    lag: u64,
    lag_sum: u64,
}

/// The learner.
pub struct Learner<A: Arch> {
    cfg: Config,
    run_dir: PathBuf,
    ipc: Ipc,
    ddpg: Ddpg<A>,
    shards: Vec<ReplayShard>,
    c: Counters,
    book: GoalBook,
    book_ids: BTreeMap<String, u32>,
    scorer: Scorer,
    status: TrainerStatus,
    hindsight: HindsightConfig,
    metrics: std::fs::File,
    reward_loaded: bool,
    incarnation: u64,
    /// Free-running: received episodes not yet stored, oldest first.
    free_pending: std::collections::VecDeque<Box<EpisodeMsg>>,
    /// Scalars for TensorBoard (`None` if the event file could not be created: metrics still go
    /// to the CSV).
    tb: Option<EventWriter>,
    /// When this process started, and the `wall_seconds` of the last row an earlier incarnation
    /// wrote: together they make `wall_seconds` cumulative across resumes.
    started: Instant,
    wall_offset: f64,
}

fn ddpg_config(cfg: &Config) -> DdpgConfig {
    let p = &cfg.policy;
    DdpgConfig {
        lr_actor: p.lr_actor,
        lr_critic: p.lr_critic,
        gamma: p.gamma,
        clip_return: 1.0 / (1.0 - p.gamma),
        action_l2: p.action_l2,
        polyak: p.polyak,
    }
}

/// Metrics CSV header (one row per epoch; documented in the README). The columns after
/// `epoch_seconds` were appended later; tools read columns by name.
pub const METRICS_HEADER: &str = concat!(
    "epoch,episodes,cycles,updates,sr_train,sr_test,sr_test_type1,\
sr_test_type2,sr_test_type3,sr_test_type4,sr_test_type5,i2c_train,i2c_test,i2c_extra,\
sr_train_go,sr_train_grasp,sr_train_grow,known_goals,imagined_goals,imagined_in_test,reward_f1,reward_updates,critic_loss,actor_loss,\
mean_q,pos_rew_ratio,episodes_per_s,updates_per_s,policy_lag,seconds_rollout,seconds_trainer,\
seconds_store,seconds_update,seconds_hindsight,seconds_eval,epoch_seconds",
    ",wall_seconds,imagination_active,known_train,known_test,known_other,imagined_train,\
imagined_test,imagined_other,imagined_coverage,imagined_precision,reward_f1_zs_test,\
reward_f1_zs_type1,reward_f1_zs_type2,reward_f1_zs_type3,reward_f1_zs_type4,reward_f1_zs_type5,\
adapt_water,adapt_food,policy_lag_mean,episodes_skipped,learner_peak_rss_mib"
);

/// Open `epochs.csv` for appending. A file written with another header is moved aside (its
/// rows could not be read under the new one); returns the file and the last `wall_seconds`
/// found in it (0 for a new file).
fn open_metrics(path: &Path) -> Result<(std::fs::File, f64), Error> {
    let mut offset = 0.0;
    if let Ok(text) = std::fs::read_to_string(path) {
        let mut lines = text.lines();
        let header = lines.next().unwrap_or("");
        if header != METRICS_HEADER {
            let aside = path.with_extension(format!(
                "{}.csv.old",
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs())
            ));
            tracing::warn!(
                from = %path.display(),
                to = %aside.display(),
                "epochs.csv has another header; moved aside"
            );
            std::fs::rename(path, &aside)?;
        } else if let Some(col) = header.split(',').position(|h| h == "wall_seconds") {
            offset = lines
                .rev()
                .find_map(|l| l.split(',').nth(col)?.parse::<f64>().ok())
                .unwrap_or(0.0);
        }
    }
    Ok((
        imagine_common::metrics::append_csv(path, METRICS_HEADER)?,
        offset,
    ))
}

impl<A: Arch> Learner<A> {
    /// Connect to the run, resuming from `checkpoints/learner.bin` when it exists.
    pub fn new(cfg: Config, run_id: &str, run_dir: &Path) -> Result<Self, Error> {
        crate::tune_allocator();
        let ipc = Ipc::open(run_id, "learner")?;
        let mut rng = Rng::derive(cfg.run.seed, 0x1EA);
        let ddpg = Ddpg::<A>::new(ddpg_config(&cfg), &mut rng);
        let workers = cfg.run.logical_workers;
        let shards = (0..workers)
            .map(|_| ReplayShard::new(cfg.policy.buffer_episodes))
            .collect();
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
        let device = Device::flex();
        let net = ScorerNet::new(cfg.reward.arch, &device)?;
        let metrics_dir = run_dir.join("metrics");
        std::fs::create_dir_all(&metrics_dir)?;
        std::fs::create_dir_all(run_dir.join("checkpoints"))?;
        let (metrics, wall_offset) = open_metrics(&metrics_dir.join("epochs.csv"))?;
        let tb = match EventWriter::create(&run_dir.join("tensorboard").join("learner"), "learner")
        {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::warn!("no TensorBoard events: {e}");
                None
            }
        };
        let hindsight = HindsightConfig {
            max_candidates: cfg.hindsight.candidates,
            positive_ratio: cfg.hindsight.positive_ratio,
            score_state: match cfg.hindsight.score_state {
                HindsightState::Before => ScoreState::Current,
                HindsightState::After => ScoreState::Next,
            },
            random_goal: RandomGoalScoring::LastCached,
        };
        let mut l = Learner {
            cfg,
            run_dir: run_dir.to_path_buf(),
            ipc,
            ddpg,
            shards,
            c,
            book: GoalBook::default(),
            book_ids: BTreeMap::new(),
            scorer: Scorer { net, device },
            status: TrainerStatus::default(),
            hindsight,
            metrics,
            reward_loaded: false,
            incarnation: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64),
            free_pending: Default::default(),
            tb,
            started: Instant::now(),
            wall_offset,
        };
        l.resume()?;
        Ok(l)
    }

    fn checkpoint_path(&self) -> PathBuf {
        self.run_dir.join("checkpoints").join("learner.bin")
    }

    /// Save networks, optimisers, replay and counters atomically (write then rename).
    fn checkpoint(&self) -> Result<(), Error> {
        let shards: Vec<Vec<u8>> = self.shards.iter().map(|s| s.to_bytes()).collect();
        let blob = (self.ddpg.to_bytes()?, shards, self.c.clone());
        let bytes = encode(BlobKind::Control, self.c.epoch, &blob);
        let tmp = self.checkpoint_path().with_extension("tmp");
        std::fs::write(&tmp, &bytes)?;
        std::fs::rename(&tmp, self.checkpoint_path())?;
        // The epoch count the checkpoint ends, for a restarted reward-trainer to resume from its
        // own checkpoint of the same epoch.
        let marker = self.run_dir.join("checkpoints").join("learner.epoch");
        std::fs::write(marker.with_extension("tmp"), format!("{}\n", self.c.epoch))?;
        std::fs::rename(marker.with_extension("tmp"), marker)?;
        // The inference networks in the `playground --checkpoint DIR` format, so a user can
        // render or evaluate the policy of the last epoch (modular policies only: that command
        // builds the modular actor).
        if self.cfg.policy.arch == Architecture::Modular {
            let dir = self.run_dir.join("checkpoints");
            let mut files = vec![
                ("actor.bpk", self.ddpg.actor_bytes()?),
                ("encoder.bpk", to_bytes(self.scorer.net.encoder())?),
            ];
            if let ScorerNet::Modular(n) = &self.scorer.net {
                files.push(("reward.bpk", to_bytes(n)?));
            }
            for (name, bytes) in files {
                let tmp = dir.join(format!("{name}.tmp"));
                std::fs::write(&tmp, &bytes)?;
                std::fs::rename(&tmp, dir.join(name))?;
            }
        }
        Ok(())
    }

    fn resume(&mut self) -> Result<(), Error> {
        let path = self.checkpoint_path();
        if !path.exists() {
            return Ok(());
        }
        let bytes = std::fs::read(&path)?;
        let (_, (ddpg, shards, c)): (u64, (Vec<u8>, Vec<Vec<u8>>, Counters)) =
            decode(BlobKind::Control, &bytes)
                .map_err(|e| format!("{}: corrupted checkpoint: {e}", path.display()))?;
        self.ddpg = Ddpg::from_bytes(&ddpg).map_err(|e| format!("{}: {e}", path.display()))?;
        self.shards = shards
            .iter()
            .map(|b| ReplayShard::from_bytes(b))
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{}: replay: {e:?}", path.display()))?;
        self.c = c;
        // Rows of epochs after the checkpoint are written again by this incarnation.
        let csv = self.run_dir.join("metrics").join("epochs.csv");
        let dropped = imagine_common::metrics::drop_rows_from(&csv, self.c.epoch)?;
        tracing::info!(
            epoch = self.c.epoch,
            cycle = self.c.cycle,
            metrics_rows_dropped = dropped,
            "resumed from checkpoint"
        );
        Ok(())
    }

    /// Read the latest goal book, reward model and trainer status.
    fn refresh(&mut self, subs: &Subs) -> Result<(), Error> {
        if let Some(b) = subs.book.latest()? {
            let (_, book): (u64, GoalBook) = decode(BlobKind::GoalBook, &b)?;
            self.book_ids = book.goals.iter().map(|g| (g.text.clone(), g.id)).collect();
            self.book = book;
        }
        if let Some(b) = subs.model.latest()? {
            let (v, params): (u64, Vec<u8>) = decode(BlobKind::RewardModel, &b)?;
            self.scorer.net = self.scorer.net.load(&params)?;
            self.reward_loaded = true;
            tracing::info!(version = v, "reward model loaded");
        }
        if let Some(b) = subs.status.latest()? {
            let (_, s): (u64, TrainerStatus) = decode(BlobKind::Status, &b)?;
            self.status = s;
        }
        Ok(())
    }

    fn publish_policy(&self, subs: &Subs) -> Result<(), Error> {
        let bytes = self.ddpg.actor_bytes()?;
        subs.policy
            .send(&encode(BlobKind::Policy, self.c.policy_version, &bytes))?;
        Ok(())
    }

    /// Targets of one lock-step cycle (spec §7.6): all imagined or all known, per cycle;
    /// imagined ones only while imagination is active.
    fn targets(&mut self) -> Vec<TargetGoal> {
        let active = self.cfg.imagination.active(self.c.epoch);
        let pool = self.target_pool(active);
        pool.draw(self.cfg.run.episodes_per_cycle(), &mut self.c.rng)
    }

    /// Run the whole training schedule until the configured epoch count or SIGTERM.
    pub fn run(&mut self) -> Result<(), Error> {
        let subs = Subs::open(&self.ipc)?;
        let per_cycle = self.cfg.run.episodes_per_cycle();
        let per_worker = self.cfg.run.episodes_per_worker;
        let actors = self.cfg.run.actors as u32;
        // Wait for the reward-trainer's first model (it publishes one at start-up).
        while !self.reward_loaded {
            if !self.ipc.wait(&subs.listener, Duration::from_millis(200)) {
                return Ok(());
            }
            self.refresh(&subs)?;
        }
        self.refresh(&subs)?;
        self.publish_policy(&subs)?;
        if self.cfg.run.schedule == Schedule::FreeRunning {
            self.run_free(&subs)?;
            return self.stop(&subs);
        }
        let mut i2c = InteractionCounts::new();
        let mut st = EpochStats::default();
        let mut epoch_start = Instant::now();
        while self.c.epoch < self.cfg.run.epochs {
            let epoch = self.c.epoch;
            // 1. Orders.
            let t0 = Instant::now();
            let targets = self.targets();
            let exploit: Vec<bool> = (0..self.cfg.run.logical_workers)
                .map(|_| self.c.rng.bernoulli(self.cfg.policy.p_exploit))
                .collect();
            let slots: Vec<SlotOrder> = targets
                .into_iter()
                .enumerate()
                .map(|(k, t)| SlotOrder {
                    slot: k as u32,
                    goal_id: t.id,
                    goal: t.text,
                    embedding: t.embedding,
                    exploit: exploit[k / per_worker],
                    seed: Rng::derive(self.cfg.run.seed, (self.c.cycle << 8) | k as u64).next_u64(),
                })
                .collect();
            let order = Order::Cycle {
                incarnation: self.incarnation,
                cycle: self.c.cycle,
                epoch,
                policy_version: self.c.policy_version,
                actors,
                slots,
            };
            subs.orders
                .send(&encode(BlobKind::CycleOrder, self.c.cycle, &order))?;
            wake(&subs.wake_actors);
            // 2. Wait for every slot's episode, then for the reward-trainer.
            let mut got: Vec<Option<Box<EpisodeMsg>>> = (0..per_cycle).map(|_| None).collect();
            let cycle = self.c.cycle;
            let mut last_resend = Instant::now();
            while got.iter().any(|e| e.is_none()) {
                if !self.ipc.wait(&subs.listener, Duration::from_millis(500)) {
                    return Ok(());
                }
                subs.policy.update_connections();
                subs.orders.update_connections();
                subs.episodes.drain(|m| {
                    if m.cycle == cycle && (m.slot as usize) < per_cycle {
                        got[m.slot as usize] = Some(Box::new(*m));
                    }
                })?;
                // A restarted actor gets the order through history; nudge it now and then.
                if last_resend.elapsed() > Duration::from_secs(2) {
                    wake(&subs.wake_actors);
                    last_resend = Instant::now();
                }
            }
            st.t_rollout += t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            while self.status.cycle.is_none_or(|c| c < cycle) {
                if !self.ipc.wait(&subs.listener, Duration::from_millis(500)) {
                    return Ok(());
                }
                self.refresh(&subs)?;
            }
            self.refresh(&subs)?;
            st.t_trainer += t1.elapsed().as_secs_f64();
            // 3. Store (modular buffer: SP descriptions, plus imagined goals the learned reward
            // accepts on s_T).
            let t2 = Instant::now();
            let episodes: Vec<Box<EpisodeMsg>> = got.into_iter().map(|e| e.expect("all")).collect();
            self.store_cycle(&episodes, &mut i2c, &mut st)?;
            st.t_store += t2.elapsed().as_secs_f64();
            // 4. Updates.
            let t3 = Instant::now();
            if epoch >= self.cfg.policy.first_update_epoch {
                for _ in 0..self.cfg.policy.updates_per_cycle {
                    self.update_once(&mut st);
                }
                self.ddpg.soft_update();
            }
            st.t_update += t3.elapsed().as_secs_f64();
            if !self.finish_cycle(&subs, &mut st, &mut i2c, &mut epoch_start)? {
                return Ok(());
            }
        }
        self.stop(&subs)
    }

    /// Tell the actors to exit (after the last epoch, or on shutdown).
    fn stop(&self, subs: &Subs) -> Result<(), Error> {
        if self.c.epoch >= self.cfg.run.epochs {
            subs.orders
                .send(&encode(BlobKind::CycleOrder, u64::MAX, &Order::Stop))?;
            wake(&subs.wake_actors);
            tracing::info!(epochs = self.c.epoch, "training finished");
        }
        Ok(())
    }

    /// Store one cycle's episodes (in slot order: episode k belongs to logical worker
    /// k / episodes_per_worker) with their modular-buffer goals: the social partner's
    /// descriptions, plus imagined goals the learned reward accepts on s_T.
    fn store_cycle(
        &mut self,
        episodes: &[Box<EpisodeMsg>],
        i2c: &mut InteractionCounts,
        st: &mut EpochStats,
    ) -> Result<(), Error> {
        let per_worker = self.cfg.run.episodes_per_worker;
        let sp_reached: Vec<Vec<u32>> = episodes
            .iter()
            .map(|m| {
                m.description_ids()
                    .filter(|&d| catalog().split(d) == Split::Train)
                    .filter_map(|d| self.book_ids.get(catalog().text(d)).copied())
                    .collect()
            })
            .collect();
        for m in episodes {
            let ids: Vec<DescrId> = m.description_ids().collect();
            i2c.add_episode(&Descriptions::from_ids(&ids));
            // Saturating: a resumed learner's counter can be behind its predecessor's actors.
            let lag = self.c.policy_version.saturating_sub(m.policy_version);
            st.lag = st.lag.max(lag);
            st.lag_sum += lag;
        }
        let reached = {
            let memory = GoalMemory::from_book(&self.book);
            let ce: Vec<CycleEpisode> = episodes
                .iter()
                .zip(&sp_reached)
                .enumerate()
                .map(|(k, (m, r))| CycleEpisode {
                    worker: k / per_worker,
                    msg: m,
                    sp_reached: self.status.sp_present.then_some(r.as_slice()),
                })
                .collect();
            cycle_reached_goals(
                &ce,
                &memory,
                50,
                &mut self.c.rank0_rng,
                &mut self.c.worker_rngs,
                &mut self.scorer,
            )
        };
        for (k, (m, r)) in episodes.iter().zip(&reached).enumerate() {
            self.shards[k / per_worker]
                .add_episode(m, r)
                .map_err(|e| format!("replay: {e:?}"))?;
        }
        st.episodes += episodes.len() as u64;
        Ok(())
    }

    /// After a cycle's updates: new policy version, and at the end of an epoch the evaluation,
    /// the metrics row and the checkpoint. False if shut down meanwhile.
    fn finish_cycle(
        &mut self,
        subs: &Subs,
        st: &mut EpochStats,
        i2c: &mut InteractionCounts,
        epoch_start: &mut Instant,
    ) -> Result<bool, Error> {
        let epoch = self.c.epoch;
        self.c.policy_version += 1;
        self.publish_policy(subs)?;
        self.c.cycle += 1;
        if self.c.cycle % self.cfg.run.cycles_per_epoch == 0 {
            let te = Instant::now();
            let eval = self.evaluate(subs, epoch)?;
            let Some(eval) = eval else { return Ok(false) };
            let t_eval = te.elapsed().as_secs_f64();
            self.c.epoch += 1;
            self.write_metrics(
                epoch,
                st,
                i2c,
                &eval,
                t_eval,
                epoch_start.elapsed().as_secs_f64(),
            )?;
            self.checkpoint()?;
            let (rss, peak) = imagine_common::logging::resident_mib().unwrap_or((-1.0, -1.0));
            tracing::info!(
                epoch,
                episodes_skipped = self.c.skipped,
                rss_mib = rss,
                peak_rss_mib = peak,
                "epoch done"
            );
            i2c.clear();
            *st = EpochStats::default();
            *epoch_start = Instant::now();
        }
        Ok(true)
    }

    /// The target distribution (spec §7.6) of the current goal book; imagined batches only
    /// with `imagined_allowed`.
    fn target_pool(&self, imagined_allowed: bool) -> TargetPool {
        let goal = |g: &imagine_common::wire::GoalEntry| TargetGoal {
            id: g.id as i32,
            text: g.text.clone(),
            embedding: g.embedding.clone(),
        };
        let imagined: Vec<TargetGoal> = self
            .book
            .goals
            .iter()
            .filter(|g| g.imagined)
            .map(goal)
            .collect();
        TargetPool {
            book_version: self.book.version,
            known: self
                .book
                .goals
                .iter()
                .filter(|g| !g.imagined)
                .map(goal)
                .collect(),
            p_imagined: if imagined_allowed && !imagined.is_empty() {
                self.cfg.imagination.p_imagined_targets
            } else {
                0.0
            },
            imagined,
            p_exploit: self.cfg.policy.p_exploit,
            episodes_per_worker: self.cfg.run.episodes_per_worker as u32,
        }
    }

    /// The free-running order: actors draw from the target distribution themselves. The
    /// reward-trainer decides the onset: imagined goals exist only after it.
    fn free_order(&self) -> Order {
        Order::Free {
            incarnation: self.incarnation,
            epoch: self.c.epoch,
            actors: self.cfg.run.actors as u32,
            pool: self.target_pool(true),
        }
    }

    /// The free-running schedule: actors never wait; the learner takes the received episodes a
    /// cycle (12) at a time and runs the cycle's 50 updates before taking the next, so the
    /// update-to-episode ratio is the lock-step one. Episodes that pile up beyond
    /// `run.free_pending_cycles` cycles while it updates are skipped (oldest first, counted);
    /// the reward-trainer still sees them all. Not bit-reproducible: which episodes form a
    /// cycle depends on timing.
    fn run_free(&mut self, subs: &Subs) -> Result<(), Error> {
        let per_cycle = self.cfg.run.episodes_per_cycle();
        let mut i2c = InteractionCounts::new();
        let mut st = EpochStats::default();
        let mut epoch_start = Instant::now();
        let mut sent_book: Option<(u64, u64)> = None;
        let mut owed = 0u64;
        let mut t_updates = Instant::now();
        while self.c.epoch < self.cfg.run.epochs {
            if !self.ipc.alive() {
                return Ok(());
            }
            self.refresh(subs)?;
            if sent_book != Some((self.book.version, self.c.epoch)) {
                let order = self.free_order();
                subs.orders
                    .send(&encode(BlobKind::CycleOrder, self.c.cycle, &order))?;
                wake(&subs.wake_actors);
                sent_book = Some((self.book.version, self.c.epoch));
            }
            subs.policy.update_connections();
            subs.orders.update_connections();
            self.drain_free(subs)?;
            if owed > 0 {
                self.update_once(&mut st);
                owed -= 1;
                if owed == 0 {
                    self.ddpg.soft_update();
                    st.t_update += t_updates.elapsed().as_secs_f64();
                    if !self.finish_cycle(subs, &mut st, &mut i2c, &mut epoch_start)? {
                        return Ok(());
                    }
                }
                continue;
            }
            if self.free_pending.len() >= per_cycle {
                let t = Instant::now();
                let episodes: Vec<Box<EpisodeMsg>> = self.free_pending.drain(..per_cycle).collect();
                self.store_cycle(&episodes, &mut i2c, &mut st)?;
                st.t_store += t.elapsed().as_secs_f64();
                if self.c.epoch >= self.cfg.policy.first_update_epoch
                    && self.cfg.policy.updates_per_cycle > 0
                {
                    owed = self.cfg.policy.updates_per_cycle as u64;
                    t_updates = Instant::now();
                } else if !self.finish_cycle(subs, &mut st, &mut i2c, &mut epoch_start)? {
                    return Ok(());
                }
                continue;
            }
            // Nothing to do until more episodes arrive.
            let t = Instant::now();
            if !self.ipc.wait(&subs.listener, Duration::from_millis(200)) {
                return Ok(());
            }
            st.t_rollout += t.elapsed().as_secs_f64();
        }
        Ok(())
    }

    /// Free-running: move received episodes into the pending queue, keeping at most
    /// `run.free_pending_cycles` cycles of them (the newest).
    fn drain_free(&mut self, subs: &Subs) -> Result<(), Error> {
        let pending = &mut self.free_pending;
        subs.episodes.drain(|m| pending.push_back(Box::new(*m)))?;
        let cap = self.cfg.run.episodes_per_cycle() * self.cfg.run.free_pending_cycles;
        while self.free_pending.len() > cap {
            self.free_pending.pop_front();
            self.c.skipped += 1;
        }
        Ok(())
    }

    fn update_once(&mut self, st: &mut EpochStats) {
        let n = self.cfg.policy.batch_per_worker.min(BATCH_SIZE);
        let memory = GoalMemory::from_book(&self.book);
        let active = self.cfg.imagination.active(self.c.epoch);
        let workers = self.shards.len();
        let mut s = vec![0.0f32; workers * n * STATE_DIM];
        let mut a = vec![0.0f32; workers * n * ACTION_DIM];
        let mut s2 = vec![0.0f32; workers * n * STATE_DIM];
        let mut g = vec![0.0f32; workers * n * EMBED_DIM];
        let mut r = vec![0.0f32; workers * n];
        let mut pos = 0.0;
        let th = Instant::now();
        for w in 0..workers {
            let rng = &mut self.c.worker_rngs[w];
            let refs = self.shards[w].sample(w as u16, n, rng);
            let batch = relabel(
                &self.shards,
                &refs,
                &memory,
                active,
                &self.hindsight,
                &mut self.scorer,
                rng,
            );
            pos += batch.positive_ratio();
            materialise_training_batch(
                &self.shards,
                &batch,
                &memory,
                &mut s[w * n * STATE_DIM..],
                &mut a[w * n * ACTION_DIM..],
                &mut s2[w * n * STATE_DIM..],
                &mut g[w * n * EMBED_DIM..],
                &mut r[w * n..],
            );
        }
        let batches: Vec<Batch> = (0..workers)
            .map(|w| Batch {
                states: &s[w * n * STATE_DIM..(w + 1) * n * STATE_DIM],
                actions: &a[w * n * ACTION_DIM..(w + 1) * n * ACTION_DIM],
                rewards: &r[w * n..(w + 1) * n],
                next_states: &s2[w * n * STATE_DIM..(w + 1) * n * STATE_DIM],
                goals: &g[w * n * EMBED_DIM..(w + 1) * n * EMBED_DIM],
            })
            .collect();
        st.t_hindsight += th.elapsed().as_secs_f64();
        let stats = self.ddpg.update(&batches);
        st.critic_loss += stats.critic_loss;
        st.actor_loss += stats.actor_loss;
        st.mean_q += stats.mean_q;
        st.positive_ratio += pos / workers as f64;
        st.updates += 1;
        self.c.updates += 1;
    }

    /// Evaluate on the actors: each train goal `eval.train_episodes` times, and every
    /// `test_every` epochs each test goal `test_episodes` times. `None` if shut down meanwhile.
    fn evaluate(&mut self, subs: &Subs, epoch: u64) -> Result<Option<EvalOutcome>, Error> {
        let c = catalog();
        let mut goals: Vec<(DescrId, usize)> = c
            .ids(Split::Train)
            .map(|id| (id, self.cfg.eval.train_episodes))
            .collect();
        let test_now = (epoch + 1) % self.cfg.eval.test_every == 0;
        if test_now {
            goals.extend(
                c.ids(Split::Test)
                    .map(|id| (id, self.cfg.eval.test_episodes)),
            );
        }
        let texts: Vec<&str> = goals.iter().map(|(g, _)| c.text(*g)).collect();
        let emb = self.embed(&texts);
        let mut jobs = Vec::new();
        let mut job_goal = Vec::new();
        for (k, ((g, reps), e)) in goals.iter().zip(&emb).enumerate() {
            for rep in 0..*reps {
                jobs.push(EvalJob {
                    goal: c.text(*g).to_string(),
                    embedding: e.clone(),
                    seed: Rng::derive(
                        self.cfg.run.seed ^ 0xE7A1,
                        (epoch << 32) | ((k as u64) << 12) | rep as u64,
                    )
                    .next_u64(),
                });
                job_goal.push(*g);
            }
        }
        self.c.eval_id += 1;
        let id = self.c.eval_id;
        let order = Order::Eval {
            incarnation: self.incarnation,
            id,
            policy_version: self.c.policy_version,
            actors: self.cfg.run.actors as u32,
            jobs,
            final_states: test_now,
        };
        subs.orders
            .send(&encode(BlobKind::CycleOrder, id, &order))?;
        wake(&subs.wake_actors);
        let mut results: BTreeMap<u32, (bool, bool, bool)> = BTreeMap::new();
        let mut finals: BTreeMap<u32, EvalFinal> = BTreeMap::new();
        let mut last = Instant::now();
        while results.len() < job_goal.len() {
            if !self.ipc.wait(&subs.listener, Duration::from_millis(500)) {
                return Ok(None);
            }
            subs.orders.update_connections();
            subs.policy.update_connections();
            if self.cfg.run.schedule == Schedule::FreeRunning {
                // Actors keep publishing while they evaluate: keep their episodes.
                self.drain_free(subs)?;
            }
            subs.results
                .drain(|b| match decode::<EvalResult>(BlobKind::Eval, b) {
                    Ok((_, r)) if r.id == id => {
                        for (k, s, w, f) in r.outcomes {
                            results.insert(k, (s, w, f));
                        }
                        for f in r.finals {
                            finals.insert(f.job, f);
                        }
                    }
                    Ok(_) => {}
                    Err(e) => tracing::error!("bad eval result: {e}"),
                })?;
            if last.elapsed() > Duration::from_secs(2) {
                wake(&subs.wake_actors);
                last = Instant::now();
            }
        }
        let sr = SuccessRates::from_outcomes(
            results
                .iter()
                .map(|(k, (s, _, _))| (job_goal[*k as usize], *s)),
        );
        // Adaptation and zero-shot reward F1 are test-set measures: only on test epochs.
        let adapt = if test_now {
            adaptation(
                results
                    .iter()
                    .map(|(k, (_, w, f))| (job_goal[*k as usize], *w, *f)),
            )
        } else {
            None
        };
        let zero_shot = (test_now && !finals.is_empty()).then(|| self.zero_shot_f1(&finals));
        tracing::info!(
            epoch,
            sr_train = sr.train,
            sr_test = sr.test,
            f1_zs_test = zero_shot.map_or(f64::NAN, |z| z.test),
            "evaluation"
        );
        Ok(Some(EvalOutcome {
            sr_train: sr.train,
            sr_test: sr.test,
            by_type: sr.by_type,
            by_predicate: sr.by_predicate,
            adaptation: adapt.map(|(w, f, _)| (w, f)),
            zero_shot,
        }))
    }

    /// Zero-shot F1 of the current reward function on the test goals, over the final states of
    /// the evaluation episodes, labelled by the social partner's descriptions of those states.
    fn zero_shot_f1(
        &self,
        finals: &BTreeMap<u32, EvalFinal>,
    ) -> imagine_common::metrics::F1Summary {
        let c = catalog();
        let goals: Vec<DescrId> = c.ids(Split::Test).collect();
        let texts: Vec<&str> = goals.iter().map(|&g| c.text(g)).collect();
        let emb = self.embed(&texts).concat();
        let states: Vec<f32> = finals
            .values()
            .flat_map(|f| f.state.iter().copied())
            .collect();
        let descriptions: Vec<Vec<DescrId>> = finals
            .values()
            .map(|f| f.descriptions.iter().map(|&d| DescrId(d)).collect())
            .collect();
        let labels = imagine_common::metrics::labels_from_descriptions(&goals, &descriptions);
        let predictions = self.scorer.reward_matrix(&states, &emb);
        let per_goal = imagine_common::metrics::f1_by_goal(&goals, &labels, &predictions);
        let summary = imagine_common::metrics::summarise(&per_goal);
        tracing::info!(
            states = descriptions.len(),
            goals_with_positives = per_goal.iter().filter(|g| g.positives > 0).count(),
            f1_test = summary.test,
            "zero-shot reward F1"
        );
        summary
    }

    /// Goal embeddings with the current reward-trainer encoder.
    fn embed(&self, texts: &[&str]) -> Vec<Vec<f32>> {
        let x =
            imagine_common::nets::goals_tensor(texts, &self.scorer.device).expect("catalog goals");
        self.scorer
            .net
            .encoder()
            .forward(x)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32")
            .chunks(EMBED_DIM)
            .map(|c| c.to_vec())
            .collect()
    }

    fn write_metrics(
        &mut self,
        epoch: u64,
        st: &EpochStats,
        i2c: &InteractionCounts,
        ev: &EvalOutcome,
        t_eval: f64,
        epoch_seconds: f64,
    ) -> Result<(), Error> {
        let c = catalog();
        let known = self.book.goals.iter().filter(|g| !g.imagined).count();
        let imagined: Vec<String> = self
            .book
            .goals
            .iter()
            .filter(|g| g.imagined)
            .map(|g| g.text.clone())
            .collect();
        let in_test = imagined
            .iter()
            .filter(|t| c.id(t).is_some_and(|id| c.split(id) == Split::Test))
            .count();
        let counts = GoalCounts::of(&self.book);
        let (coverage, precision) = if imagined.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            coverage_precision(&imagined)
        };
        let zs = ev.zero_shot;
        let zs_type = |t: usize| zs.map_or(f64::NAN, |z| z.by_type[t]);
        let (water, food) = ev.adaptation.unwrap_or((f64::NAN, f64::NAN));
        let u = st.updates.max(1) as f64;
        let episodes = self.c.cycle * self.cfg.run.episodes_per_cycle() as u64;
        let wall = self.wall_offset + self.started.elapsed().as_secs_f64();
        // Each cell as (CSV text, value for TensorBoard); integers print as integers, reals with
        // 6 decimals, NaN as an empty cell (and no TensorBoard point).
        let int = |x: u64| (x.to_string(), x as f64);
        let f = |x: f64| {
            if x.is_nan() {
                (String::new(), x)
            } else {
                (format!("{x:.6}"), x)
            }
        };
        let row = [
            int(epoch),
            int(episodes),
            int(self.c.cycle),
            int(self.c.updates),
            f(ev.sr_train),
            f(ev.sr_test),
            f(ev.by_type[0]),
            f(ev.by_type[1]),
            f(ev.by_type[2]),
            f(ev.by_type[3]),
            f(ev.by_type[4]),
            int(i2c.i2c(Split::Train)),
            int(i2c.i2c(Split::Test)),
            int(i2c.i2c(Split::Extra)),
            f(ev.by_predicate[0]),
            f(ev.by_predicate[1]),
            f(ev.by_predicate[2]),
            int(known as u64),
            int(imagined.len() as u64),
            int(in_test as u64),
            f(self.status.reward_f1),
            int(self.status.reward_updates),
            f(st.critic_loss / u),
            f(st.actor_loss / u),
            f(st.mean_q / u),
            f(st.positive_ratio / u),
            f(st.episodes as f64 / epoch_seconds),
            f(st.updates as f64 / st.t_update.max(1e-9)),
            int(st.lag),
            f(st.t_rollout),
            f(st.t_trainer),
            f(st.t_store),
            f(st.t_update),
            f(st.t_hindsight),
            f(t_eval),
            f(epoch_seconds),
            // Appended columns.
            f(wall),
            int(self.cfg.imagination.active(epoch) as u64),
            int(counts.known[0] as u64),
            int(counts.known[1] as u64),
            int(counts.known[2] as u64),
            int(counts.imagined[0] as u64),
            int(counts.imagined[1] as u64),
            int(counts.imagined[2] as u64),
            f(coverage),
            f(precision),
            f(zs.map_or(f64::NAN, |z| z.test)),
            f(zs_type(0)),
            f(zs_type(1)),
            f(zs_type(2)),
            f(zs_type(3)),
            f(zs_type(4)),
            f(water),
            f(food),
            f(st.lag_sum as f64 / st.episodes.max(1) as f64),
            int(self.c.skipped),
            f(imagine_common::logging::resident_mib().map_or(f64::NAN, |m| m.1)),
        ];
        let header: Vec<&str> = METRICS_HEADER.split(',').collect();
        debug_assert_eq!(header.len(), row.len());
        let line: Vec<&str> = row.iter().map(|(t, _)| t.as_str()).collect();
        writeln!(self.metrics, "{}", line.join(","))?;
        self.metrics.flush()?;
        if let Some(tb) = &mut self.tb {
            let tags: Vec<(String, f64)> = header
                .iter()
                .zip(&row)
                .filter_map(|(h, (_, v))| tag_of(h).map(|t| (t, *v)))
                .collect();
            let refs: Vec<(&str, f64)> = tags.iter().map(|(t, v)| (t.as_str(), *v)).collect();
            if let Err(e) = tb.scalars(episodes as i64, &refs).and_then(|_| tb.flush()) {
                tracing::warn!("TensorBoard events not written: {e}");
            }
        }
        // One line for the launcher's status display.
        let status = format!(
            "epoch {} cycle {} episodes {} sr_train {} known {} imagined {} eps/s {:.1}\n",
            epoch + 1,
            self.c.cycle,
            episodes,
            f(ev.sr_train).0,
            known,
            imagined.len(),
            st.episodes as f64 / epoch_seconds
        );
        std::fs::write(self.run_dir.join("status.txt"), status)?;
        Ok(())
    }
}

struct EvalOutcome {
    sr_train: f64,
    sr_test: f64,
    by_type: Vec<f64>,
    by_predicate: Vec<f64>,
    /// (water, food) fractions on the adaptation goals, on test epochs.
    adaptation: Option<(f64, f64)>,
    /// Zero-shot reward F1 on the test goals, on test epochs.
    zero_shot: Option<imagine_common::metrics::F1Summary>,
}

/// The learner's ports.
struct Subs {
    orders: imagine_common::ipc::BlobPublisher,
    policy: imagine_common::ipc::BlobPublisher,
    episodes: imagine_common::ipc::EpisodeSubscriber,
    book: imagine_common::ipc::BlobSubscriber,
    model: imagine_common::ipc::BlobSubscriber,
    status: imagine_common::ipc::BlobSubscriber,
    results: imagine_common::ipc::BlobSubscriber,
    wake_actors: iceoryx2::port::notifier::Notifier<iceoryx2::prelude::ipc::Service>,
    listener: iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service>,
}

impl Subs {
    fn open(ipc: &Ipc) -> Result<Subs, Error> {
        Ok(Subs {
            orders: ipc.blob_publisher(BlobService::Orders)?,
            policy: ipc.blob_publisher(BlobService::Policy)?,
            episodes: ipc.episode_subscriber()?,
            book: ipc.blob_subscriber(BlobService::GoalBook)?,
            model: ipc.blob_subscriber(BlobService::RewardModel)?,
            status: ipc.blob_subscriber(BlobService::TrainerStatus)?,
            results: ipc.blob_subscriber(BlobService::EvalResults)?,
            wake_actors: ipc.notifier(Wake::Actors)?,
            listener: ipc.listener(Wake::Learner)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_file_continues_wall_time_and_moves_an_old_header_aside() {
        let dir = std::env::temp_dir().join(format!("imagine-epochs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("epochs.csv");
        // New file: header only, offset 0.
        let (f, offset) = open_metrics(&path).unwrap();
        drop(f);
        assert_eq!(offset, 0.0);
        // Two rows with wall_seconds: a resumed learner continues from the last one.
        let col = METRICS_HEADER
            .split(',')
            .position(|h| h == "wall_seconds")
            .unwrap();
        let n = METRICS_HEADER.split(',').count();
        let row = |w: &str| {
            let mut r = vec!["0"; n];
            r[col] = w;
            r.join(",")
        };
        let text = format!("{METRICS_HEADER}\n{}\n{}\n", row("1.5"), row("12.25"));
        std::fs::write(&path, &text).unwrap();
        let (_, offset) = open_metrics(&path).unwrap();
        assert_eq!(offset, 12.25);
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            text,
            "no second header"
        );
        // A file of the old 36-column layout is moved aside, not mixed with new rows.
        std::fs::write(&path, "epoch,episodes\n0,24\n").unwrap();
        let (_, offset) = open_metrics(&path).unwrap();
        assert_eq!(offset, 0.0);
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            format!("{METRICS_HEADER}\n")
        );
        let aside = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".csv.old"))
            .count();
        assert_eq!(aside, 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

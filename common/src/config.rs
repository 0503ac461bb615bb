//! The run configuration: one TOML schema read by every process. Every field has its default
//! (the authors' code value) and says where it comes from; the paper's values are options.
//! Unknown keys and bad values are rejected with the file, the key and the reason.

use std::path::Path;
use std::time::Duration;

use serde::{Deserialize, Serialize};

pub use crate::compute::DeviceSpec;
use crate::nets::LstmInit;
use imagine_env::exploration::I2cMode;
pub use imagine_env::imagination::{ImaginationConfig, Onset};
use imagine_env::social_partner::{Availability, FeedbackStrategy};

/// The whole configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Run size, seed and schedule.
    pub run: RunConfig,
    /// Social-partner presence and feedback.
    pub social_partner: SocialPartnerConfig,
    /// Goal imagination.
    pub imagination: ImaginationConfig,
    /// Reward function (architecture and training).
    pub reward: RewardConfig,
    /// Policy, critic and DDPG.
    pub policy: PolicyConfig,
    /// Where the learner computes.
    pub learner: LearnerConfig,
    /// Reward-guided hindsight replay.
    pub hindsight: HindsightConfig,
    /// Online evaluation.
    pub eval: EvalSettings,
}

/// How the processes proceed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// The original's cycle structure; reproducible from the seed.
    LockStep,
    /// Actors never wait; the learner keeps the update-to-episode ratio; not bit-reproducible.
    FreeRunning,
}

/// Run size, seed and schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Master seed. Default 0.
    pub seed: u64,
    /// Epochs to run. Default 167 (the paper's runs; train.py's default is 500).
    pub epochs: u64,
    /// Cycles per epoch. Default 50 (code `n_cycles`).
    pub cycles_per_epoch: u64,
    /// Logical workers: replay shards, batches summed per update, targets per cycle / 2.
    /// Default 6 (the code's `--num_cpu=6`); independent of the number of actor processes.
    pub logical_workers: usize,
    /// Episodes per logical worker per cycle. Default 2 (code `rollout_batch_size`).
    pub episodes_per_worker: usize,
    /// Actor processes. Default 6.
    pub actors: usize,
    /// Lock-step (default, faithful) or free-running.
    pub schedule: Schedule,
    /// Free-running only: the most cycles' worth of received episodes the learner keeps
    /// waiting for its updates; older ones are skipped (counted in the metrics) so the
    /// update-to-episode ratio holds and the policy lag stays bounded. Default 2 (ours).
    pub free_pending_cycles: usize,
    /// The shortest time any process waits for a peer before it gives up (exit 4, and the
    /// launcher restarts the run from its checkpoint); waits whose work grows with the config
    /// (reward updates, evaluations, a cycle's updates) get more, see [`Deadlines`]. Default
    /// 300 s (ours).
    pub peer_timeout_seconds: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            seed: 0,
            epochs: 167,
            cycles_per_epoch: 50,
            logical_workers: 6,
            episodes_per_worker: 2,
            actors: 6,
            schedule: Schedule::LockStep,
            free_pending_cycles: 2,
            peer_timeout_seconds: 300.0,
        }
    }
}

impl RunConfig {
    /// Episodes per cycle (code: 6 × 2 = 12).
    pub fn episodes_per_cycle(&self) -> usize {
        self.logical_workers * self.episodes_per_worker
    }
    /// Episodes per epoch (code: 600).
    pub fn episodes_per_epoch(&self) -> u64 {
        self.episodes_per_cycle() as u64 * self.cycles_per_epoch
    }
}

/// How long each wait for a peer may take: `run.peer_timeout_seconds` plus a generous bound on
/// the peer's work for that wait, from the config's sizes and per-unit costs about 10× those
/// measured on the 2-core development machines (a reward batch of 512 goals 25 ms, an evaluation
/// episode 2 ms, a DDPG update of 6 × 256 transitions 0.2 s: docs/results.md#small-timings,
/// #compute-2026-12-15 and the 2026-12-24 entries).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Deadlines {
    /// A cycle's episodes or the reward-trainer's report of a cycle (ms of work: the floor).
    pub cycle: Duration,
    /// A reward update at the end of an epoch (≤ max_epochs × batches_per_epoch batches).
    pub reward_update: Duration,
    /// A whole evaluation (train goals, and test goals every `test_every` epochs).
    pub evaluation: Duration,
    /// The next order or cycle while the learner updates, updates the reward function and
    /// evaluates (actors, reward-trainer): the sum of the above, a cycle's updates, and one
    /// more `peer_timeout_seconds` in which the learner replaces an actor that did not answer
    /// (so the peers of a frozen actor wait for its replacement instead of giving up too).
    pub between_cycles: Duration,
    /// A process starting up (the reward-trainer may replay a journal and redo a reward update).
    pub start: Duration,
}

impl Deadlines {
    /// The deadlines of `cfg`.
    pub fn of(cfg: &Config) -> Deadlines {
        let floor = cfg.run.peer_timeout_seconds;
        let r = &cfg.reward;
        let reward = r.max_epochs as f64
            * r.batches_per_epoch as f64
            * (r.batch_goals as f64 / 512.0)
            * 0.25;
        let e = &cfg.eval;
        let c = imagine_env::grammar::catalog();
        let episodes = c.ids(imagine_env::grammar::Split::Train).count() * e.train_episodes
            + c.ids(imagine_env::grammar::Split::Test).count() * e.test_episodes;
        let eval = episodes as f64 * 0.02;
        let p = &cfg.policy;
        let workers = cfg.run.logical_workers as f64;
        let updates = p.updates_per_cycle as f64
            * 2.0
            * (workers * p.batch_per_worker as f64 / 1536.0).max(0.1);
        let s = |x: f64| Duration::from_secs_f64(floor + x);
        Deadlines {
            cycle: s(0.0),
            reward_update: s(reward),
            evaluation: s(eval),
            between_cycles: s(floor + reward + eval + updates),
            start: s(reward),
        }
    }
}

/// The largest `run.seed`. TOML integers are 64-bit signed, so a larger seed could not be
/// written into the run's `config.toml` at all (nor read back by the roles).
pub const MAX_SEED: u64 = i64::MAX as u64;

/// Bytes of one episode slot in a replay shard, the learner's compact layout
/// (`imagine_learner::replay::BYTES_PER_EPISODE`, restated here because the launcher's memory
/// check must not depend on the learner; `learner/tests/memory_estimate.rs` checks both
/// against a real shard): the 15 dynamic floats of o_0 … o_T (agent x, y, gripper; per object
/// x, y, size, grasped), the actions, the goal embedding, the goal id, and per object its type
/// index and RGB.
pub const REPLAY_EPISODE_BYTES: u64 = {
    use imagine_env::playground::{ACTION_DIM, BODY_DIM, EPISODE_STEPS, N_OBJECTS};
    let dyn_dim = BODY_DIM + 4 * N_OBJECTS;
    (crate::wire::EPISODE_OBS * dyn_dim * 4
        + EPISODE_STEPS * ACTION_DIM * 4
        + crate::wire::EMBED_DIM * 4
        + 4
        + N_OBJECTS
        + N_OBJECTS * 3 * 4) as u64
};

/// The most goal lists of the modular buffer one stored episode is in: the social partner's
/// descriptions of its final state, or, when the partner is away, up to 50 known and 50
/// imagined goals accepted in hindsight (the learner's `ACCEPTANCE_GOALS`).
pub const REPLAY_LISTS_PER_EPISODE: u64 = 100;

/// Memory a run takes besides its replay and its reward memory, per process: the networks,
/// their optimiser state, batches and buffers, the binary itself. About 1.3–1.5× the largest
/// peak resident memory measured of each role at the paper's learner scale on the CPU
/// (docs/results.md#peak-rss-2026-12-24).
const LEARNER_BASE_BYTES: u64 = 320 << 20;
/// See [`LEARNER_BASE_BYTES`].
const TRAINER_BASE_BYTES: u64 = 320 << 20;
/// See [`LEARNER_BASE_BYTES`].
const ACTOR_BASE_BYTES: u64 = 96 << 20;

/// The most memory a run of a config takes at its peak, by part (bytes). The replay is
/// reserved in full when the learner starts; the reward memory grows to its size. A checkpoint
/// is one blob serialised in memory before it is written: the learner's holds the replay
/// twice meanwhile (the serialised payload, and the blob it is copied into), the
/// reward-trainer's its memory three times (a snapshot too). Reading a checkpoint back takes
/// less (the file, and the state decoded from it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryNeed {
    /// The learner's replay shards (`policy.buffer_episodes` each, `run.logical_workers` of
    /// them): episodes and goal lists, and their serialised copy.
    pub replay: u64,
    /// The reward-trainer's memory of `reward.memory` final states: states, descriptions and
    /// the per-goal lists, and their copy in its checkpoint.
    pub reward_memory: u64,
    /// Everything else: the learner, the reward-trainer and `run.actors` actors.
    pub processes: u64,
}

impl MemoryNeed {
    /// Bytes of one replay slot while the learner runs: the episode, and its goal-list
    /// entries (8 B each) with the lists' growth slack (a `VecDeque` at most doubles).
    pub const REPLAY_LIVE: u64 = REPLAY_EPISODE_BYTES + REPLAY_LISTS_PER_EPISODE * 8 * 2;
    /// Bytes of one replay slot in one serialised copy (the goal-list entries without slack).
    pub const REPLAY_COPY: u64 = REPLAY_EPISODE_BYTES + REPLAY_LISTS_PER_EPISODE * 8;
    /// Copies of the replay while the learner writes a checkpoint.
    pub const REPLAY_COPIES: u64 = 2;
    /// Bytes of one replay slot at the peak.
    pub const REPLAY_SLOT: u64 = Self::REPLAY_LIVE + Self::REPLAY_COPIES * Self::REPLAY_COPY;
    /// Copies of the reward memory while the reward-trainer writes a checkpoint.
    pub const REWARD_COPIES: u64 = 3;

    /// The reward memory's bytes per state while it runs, and in one copy: `(live, copy)`.
    /// A state (`STATE_DIM` floats) in a `Vec` that grows by doubling; its descriptions (at
    /// most `MAX_DESCRIPTIONS` ids of 2 B, behind a 24-byte `Vec` header in a doubling `Vec`);
    /// and an entry (8 B, in a doubling `VecDeque`) in the positive or the negative list of
    /// each train goal, the goals the social partner's feedback labels. A copy has the exact
    /// sizes.
    pub fn reward_state_bytes() -> (u64, u64) {
        use imagine_env::grammar::{Split, catalog};
        let state = (imagine_env::playground::STATE_DIM * 4) as u64;
        let descriptions = (imagine_env::social_partner::MAX_DESCRIPTIONS * 2) as u64;
        let lists = catalog().ids(Split::Train).count() as u64 * 8;
        let live = 2 * state + 2 * 24 + descriptions + 2 * lists;
        let copy = state + 24 + descriptions + lists;
        (live, copy)
    }

    /// The need of `cfg`.
    pub fn of(cfg: &Config) -> MemoryNeed {
        let slots = cfg.run.logical_workers as u64 * cfg.policy.buffer_episodes as u64;
        let (live, copy) = MemoryNeed::reward_state_bytes();
        MemoryNeed {
            replay: slots * Self::REPLAY_SLOT,
            reward_memory: cfg.reward.memory as u64 * (live + Self::REWARD_COPIES * copy),
            processes: LEARNER_BASE_BYTES
                + TRAINER_BASE_BYTES
                + cfg.run.actors as u64 * ACTOR_BASE_BYTES,
        }
    }

    /// All parts together.
    pub fn total(&self) -> u64 {
        self.replay + self.reward_memory + self.processes
    }

    /// `None` when the run fits in `available`; else the refusal, one line naming the key
    /// behind the largest part, what it needs, the total, and what is available.
    pub fn refusal(&self, cfg: &Config, available: &Available) -> Option<String> {
        let total = self.total();
        if total <= available.bytes {
            return None;
        }
        let part = if self.replay >= self.reward_memory.max(self.processes) {
            format!(
                "policy.buffer_episodes = {} needs {} of replay ({} shards × {} episodes × {} \
                 B: the episodes, their goal lists and a checkpoint's copies)",
                cfg.policy.buffer_episodes,
                human_bytes(self.replay),
                cfg.run.logical_workers,
                cfg.policy.buffer_episodes,
                Self::REPLAY_SLOT,
            )
        } else if self.reward_memory >= self.processes {
            format!(
                "reward.memory = {} needs {} of reward memory",
                cfg.reward.memory,
                human_bytes(self.reward_memory)
            )
        } else {
            format!(
                "run.actors = {} needs {} for the processes",
                cfg.run.actors,
                human_bytes(self.processes)
            )
        };
        Some(format!(
            "{part}, the run {} in all; {} available ({})",
            human_bytes(total),
            human_bytes(available.bytes),
            available.source
        ))
    }
}

/// Memory this machine can give a run now.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Available {
    /// Bytes.
    pub bytes: u64,
    /// Where the figure comes from ("MemAvailable", or the cgroup file that is smaller).
    pub source: String,
}

impl Available {
    /// `MemAvailable` of /proc/meminfo, or this process's cgroup memory limit where that is
    /// smaller (cgroup v2 `memory.max`, v1 `memory.limit_in_bytes`); `None` where neither can
    /// be read (not Linux).
    pub fn now() -> Option<Available> {
        let meminfo = std::fs::read_to_string("/proc/meminfo").ok();
        let cgroup = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
        let mut best = meminfo
            .as_deref()
            .and_then(mem_available)
            .map(|b| Available {
                bytes: b,
                source: "MemAvailable in /proc/meminfo".into(),
            });
        for file in cgroup_limit_files(&cgroup) {
            let Some(limit) = std::fs::read_to_string(&file)
                .ok()
                .and_then(|t| t.trim().parse::<u64>().ok())
            else {
                continue; // absent, or "max"
            };
            if best.as_ref().is_none_or(|b| limit < b.bytes) {
                best = Some(Available {
                    bytes: limit,
                    source: format!("the cgroup limit {}", file.display()),
                });
            }
        }
        best
    }
}

/// `MemAvailable` of a /proc/meminfo text, in bytes.
fn mem_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The memory-limit files that may apply to a process with this /proc/self/cgroup: its own
/// cgroup's (v2 `0::<path>`, v1 `<n>:memory:<path>`) and the mount's root (a container sees
/// its own cgroup there).
fn cgroup_limit_files(cgroup: &str) -> Vec<std::path::PathBuf> {
    let root = Path::new("/sys/fs/cgroup");
    let mut out = vec![
        root.join("memory.max"),
        root.join("memory/memory.limit_in_bytes"),
    ];
    for line in cgroup.lines() {
        let mut f = line.splitn(3, ':');
        let (Some(_), Some(ctrl), Some(path)) = (f.next(), f.next(), f.next()) else {
            continue;
        };
        let rel = path.trim_start_matches('/');
        if rel.is_empty() {
            continue;
        }
        if ctrl.is_empty() {
            out.push(root.join(rel).join("memory.max"));
        } else if ctrl.split(',').any(|c| c == "memory") {
            out.push(root.join("memory").join(rel).join("memory.limit_in_bytes"));
        }
    }
    out
}

/// Bytes for people: "30.6 GB", "492.4 MB", "512 B" (decimal units, one decimal).
pub fn human_bytes(b: u64) -> String {
    let x = b as f64;
    if x >= 1e9 {
        format!("{:.1} GB", x / 1e9)
    } else if x >= 1e6 {
        format!("{:.1} MB", x / 1e6)
    } else {
        format!("{b} B")
    }
}

/// Social-partner presence and feedback.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SocialPartnerConfig {
    /// When the partner is present. Default always (code p_availability = 1); the paper's
    /// 10% is `{ kind = "probability", p = 0.1 }`; "first 10% of episodes" is
    /// `{ kind = "first_episodes", episodes = 10020 }`.
    pub availability: Availability,
    /// Feedback: "exhaustive" (code default) or "one_pos_one_neg".
    pub feedback: FeedbackStrategy,
}

impl Default for SocialPartnerConfig {
    fn default() -> Self {
        SocialPartnerConfig {
            availability: Availability::Always,
            feedback: FeedbackStrategy::Exhaustive,
        }
    }
}

/// Modular attention (the paper's MA) or flat attention (FA, an assumption: spec §6.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Architecture {
    /// Per-object shared network with goal-cast attention.
    Modular,
    /// Attention over the whole state, then an MLP.
    Flat,
}

/// How many of the latest states are held out for F1 early stopping.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeldOut {
    /// min(states added since the last update, 0.2 × episodes per epoch) = 120 (code).
    Code,
    /// 20% of the last 1,200 episodes = 240 (paper).
    Paper,
}

/// Reward function: architecture and training (spec §8).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// MA-R (default) or FA-R.
    pub arch: Architecture,
    /// LSTM initialisation. Default "Torch" (PyTorch defaults, the code's); "Tf" is the paper's
    /// TF BasicLSTMCell (U(±0.1) weights, zero biases, forget bias 1).
    pub lstm_init: LstmInit,
    /// Final states kept. Code: 50,000.
    pub memory: usize,
    /// Goals per batch. Code: 512.
    pub batch_goals: usize,
    /// Probability of a positive per batch goal. Code: 0.2.
    pub p_positive: f64,
    /// Adam learning rate over encoder + cast + per-object net (OR frozen). Code: 0.001.
    pub lr: f64,
    /// Batches per training epoch. Code: 200 (paper: 100).
    pub batches_per_epoch: usize,
    /// Maximum training epochs per update. Code: 100.
    pub max_epochs: usize,
    /// Epochs without F1 improvement before stopping. Code: 15 (paper: 10).
    pub patience: usize,
    /// Train every this many RL epochs (after epochs 0, 2, 4, …). Code: 2 (= 1,200 episodes).
    pub update_every_epochs: u64,
    /// Held-out split. Default "code" (120 states); "paper" = 20% of 1,200.
    pub held_out: HeldOut,
    /// Where the reward-trainer trains (see [`LearnerConfig::device`] for the values).
    /// Default "cpu" (ours; the authors' code trains on the CPU).
    pub device: String,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            arch: Architecture::Modular,
            lstm_init: LstmInit::Torch,
            memory: 50_000,
            batch_goals: 512,
            p_positive: 0.2,
            lr: 1e-3,
            batches_per_epoch: 200,
            max_epochs: 100,
            patience: 15,
            update_every_epochs: 2,
            held_out: HeldOut::Code,
            device: "cpu".into(),
        }
    }
}

/// Policy, critic and DDPG (spec §7.1–7.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    /// MA (default) or FA.
    pub arch: Architecture,
    /// Actor Adam learning rate. Code: 0.001.
    pub lr_actor: f64,
    /// Critic Adam learning rate. Code: 0.001.
    pub lr_critic: f64,
    /// Discount. Code: 0.98 = 1 − 1/T.
    pub gamma: f64,
    /// Target update: target ← polyak·target + (1 − polyak)·main, once per cycle. Code: 0.95.
    pub polyak: f64,
    /// Weight of mean(π(s, g)²) in the actor loss. Code: 1.0.
    pub action_l2: f64,
    /// Transitions per logical worker per update. Code: 256.
    pub batch_per_worker: usize,
    /// Updates per cycle. Code: 50 (`n_batches`).
    pub updates_per_cycle: usize,
    /// First epoch with updates. Code: 1.
    pub first_update_epoch: u64,
    /// Gaussian action noise std. Code: 0.2 (`noise_eps`).
    pub noise_eps: f64,
    /// Per-step probability of a uniform random action. Code: 0.3 (`random_eps`).
    pub random_eps: f64,
    /// Per-cycle, per-worker probability of a noise-free (exploit) cycle. Code: 0.1.
    pub p_exploit: f64,
    /// Episodes kept per replay shard (FIFO). Code: 20,000 (10⁶ transitions).
    pub buffer_episodes: usize,
}

impl PolicyConfig {
    /// The target clip 1/(1 − γ): targets are clamped to [−clip, 0] (spec §7.1: 50).
    pub fn clip_return(&self) -> f64 {
        1.0 / (1.0 - self.gamma)
    }
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            arch: Architecture::Modular,
            lr_actor: 1e-3,
            lr_critic: 1e-3,
            gamma: 0.98,
            polyak: 0.95,
            action_l2: 1.0,
            batch_per_worker: 256,
            updates_per_cycle: 50,
            first_update_epoch: 1,
            noise_eps: 0.2,
            random_eps: 0.3,
            p_exploit: 0.1,
            buffer_episodes: 20_000,
        }
    }
}

/// The learner process (DDPG updates, hindsight scoring, evaluation scoring).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// Where the learner's networks (actor, critic, targets, its copy of the reward function)
    /// compute: "cpu" (default, ours: burn's flex backend with the CPU fast paths; the authors'
    /// code ran on CPUs), "cuda" / "cuda:N" (CUDA device N, a build with `--features cuda`),
    /// "wgpu" / "wgpu:N" (discrete GPU N through wgpu, `--features wgpu`) or "wgpu-cpu" (wgpu's
    /// software adapter, e.g. Mesa's lavapipe: for tests). The actors always run on the CPU.
    pub device: String,
    /// On the CPU, compute the MA update with the host kernels (`learner/src/ddpg/host.rs`:
    /// the same function as burn autodiff up to float rounding and faster,
    /// docs/results.md#ddpg-update-2026-12-15; ours). Default true; false gives burn autodiff,
    /// the reference (over 20 paired `learn-go` seeds the two reached the learning check
    /// equally fast, docs/results.md#learning-2026-12-15). No effect on other
    /// devices or for FA.
    pub host_kernels: bool,
    /// With the host kernels: each update's transitions split into this many consecutive
    /// shards whose gradients are computed in parallel (one core each, as many at once as the
    /// learner has cores) and added in shard order. Default 6: one logical worker's
    /// transitions per shard, as the authors' 6 MPI workers each computed and then summed
    /// theirs; faster than one pass at the paper's batch in the 2-core learner
    /// (docs/results.md#gradient-shards-2026-12-16). 1: one pass over the batch with the two
    /// sides as two concurrent steps
    /// (faster for small batches: the shards' fixed costs). The update depends on this value
    /// (float sums in another order) but never on the number of cores.
    pub grad_shards: usize,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            device: "cpu".into(),
            host_kernels: true,
            grad_shards: 6,
        }
    }
}

impl LearnerConfig {
    /// The parsed `learner.device` (checked by [`Config::validate`]).
    pub fn device_spec(&self) -> Result<DeviceSpec, String> {
        self.device.parse()
    }
}

impl RewardConfig {
    /// The parsed `reward.device` (checked by [`Config::validate`]).
    pub fn device_spec(&self) -> Result<DeviceSpec, String> {
        self.device.parse()
    }
}

/// Which state the learned reward scores in hindsight.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HindsightState {
    /// o_t, the state before the action (the code's quirk, default).
    Before,
    /// o_{t+1}.
    After,
}

/// Which embedding scores the original goal of a transition whose stored goal id is −1
/// ("Random Goal", spec §6.1) in the fill rule (spec §7.5 quirk).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RandomGoalScoring {
    /// The last cached embedding (the code's negative indexing; default). Falls back to the
    /// stored embedding when no goal is known.
    LastCached,
    /// The random vector stored with the episode.
    Stored,
}

/// Reward-guided hindsight (spec §7.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HindsightConfig {
    /// Candidate goals per batch. Code: 50 (paper: 40).
    pub candidates: usize,
    /// Target fraction of positives per batch. Code: 0.5.
    pub positive_ratio: f64,
    /// Fraction of candidates drawn from imagined goals after onset. Code: 0.5.
    pub p_imagined: f64,
    /// State scored by the learned reward. Default "before" (o_t, code).
    pub score_state: HindsightState,
    /// Embedding that scores an original "Random Goal" (id −1). Default "last_cached" (code).
    pub random_goal: RandomGoalScoring,
}

impl Default for HindsightConfig {
    fn default() -> Self {
        HindsightConfig {
            candidates: 50,
            positive_ratio: 0.5,
            p_imagined: 0.5,
            score_state: HindsightState::Before,
            random_goal: RandomGoalScoring::LastCached,
        }
    }
}

/// Online evaluation and exploration metrics (spec §5, §9).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSettings {
    /// Evaluate every train goal after every this many epochs (and the last). Code: 1.
    pub train_every: u64,
    /// Episodes per train goal per evaluation. Code: 6 (one per worker).
    pub train_episodes: usize,
    /// Evaluate the test goals at epochs 0, `test_every`, 2·`test_every`, … (and the last).
    /// Paper: 10 (the authors' periodic checkpoints, epochs 0, 10, …, 160).
    pub test_every: u64,
    /// Episodes per test goal. Paper: 30.
    pub test_episodes: usize,
    /// I2C counting. Default "paper" (every episode); "code_rank0" deduplicates per cycle.
    pub i2c: I2cMode,
}

impl Default for EvalSettings {
    fn default() -> Self {
        EvalSettings {
            train_every: 1,
            train_episodes: 6,
            test_every: 10,
            test_episodes: 30,
            i2c: I2cMode::Paper,
        }
    }
}

/// A configuration problem: where and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

impl Config {
    /// Parse TOML text (`origin` names the file in errors) and validate it.
    pub fn from_toml(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| {
            let msg = e.message().to_string();
            let at = e
                .span()
                .map(|s| {
                    let line = text[..s.start].matches('\n').count() + 1;
                    format!(" (line {line})")
                })
                .unwrap_or_default();
            ConfigError(format!("{origin}{at}: {msg}"))
        })?;
        cfg.validate()
            .map_err(|(key, why)| ConfigError(format!("{origin}: {key}: {why}")))?;
        Ok(cfg)
    }

    /// Read and validate a TOML file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError(format!("{}: {e}", path.display())))?;
        Config::from_toml(&text, &path.display().to_string())
    }

    /// The fully resolved configuration as TOML (every default written out).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config serialises")
    }

    /// Apply the overrides of a launch (`--epochs`, `--seed`, …: the contract's
    /// [`imagine_contract::overrides::Overrides`]); validate afterwards.
    pub fn apply(&mut self, o: &imagine_contract::overrides::Overrides) {
        if let Some(e) = o.epochs {
            self.run.epochs = e;
        }
        if let Some(s) = o.seed {
            self.run.seed = s;
        }
        if let Some(n) = o.actors {
            // Beyond usize: too many actors all the same, which validate() refuses.
            self.run.actors = usize::try_from(n).unwrap_or(usize::MAX);
        }
        if o.free_running {
            self.run.schedule = Schedule::FreeRunning;
        }
        if let Some(d) = &o.device {
            self.learner.device = d.clone();
            self.reward.device = d.clone();
        }
    }

    /// Check ranges; returns the offending key and the reason.
    pub fn validate(&self) -> Result<(), (String, String)> {
        type Check = Result<(), (String, String)>;
        let bad = |key: &str, why: String| -> Check { Err((key.to_string(), why)) };
        let prob = |key: &str, p: f64| -> Check {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                bad(key, format!("{p} is not a probability in [0, 1]"))
            }
        };
        let real = |key: &str, x: f64, lo: f64, hi: f64| -> Check {
            if x.is_finite() && (lo..=hi).contains(&x) {
                Ok(())
            } else {
                bad(key, format!("{x} is not a finite number in [{lo}, {hi}]"))
            }
        };
        let positive = |key: &str, x: f64| -> Check {
            if x > 0.0 && x.is_finite() {
                Ok(())
            } else {
                bad(key, format!("{x} must be a positive finite number"))
            }
        };
        let count = |key: &str, n: u64, lo: u64, hi: u64, why: &str| -> Check {
            if (lo..=hi).contains(&n) {
                Ok(())
            } else {
                bad(key, format!("{n} is outside {lo}..={hi} ({why})"))
            }
        };
        let r = &self.run;
        count(
            "run.seed",
            r.seed,
            0,
            MAX_SEED,
            "TOML integers are 64-bit signed",
        )?;
        count("run.epochs", r.epochs, 1, 1 << 20, "epochs to run")?;
        count(
            "run.cycles_per_epoch",
            r.cycles_per_epoch,
            1,
            1 << 20,
            "cycles per epoch",
        )?;
        count(
            "run.logical_workers",
            r.logical_workers as u64,
            1,
            256,
            "replay shards",
        )?;
        count(
            "run.episodes_per_worker",
            r.episodes_per_worker as u64,
            1,
            256,
            "episodes per worker and cycle",
        )?;
        // A cycle's slots get seeds from (cycle << 8 | slot) and must fit the episode
        // subscribers' buffers.
        let per_cycle = r.episodes_per_cycle() as u64;
        let max_cycle = crate::ipc::EPISODE_BUFFER.min(256) as u64;
        if per_cycle > max_cycle {
            return bad(
                "run.logical_workers",
                format!(
                    "{} workers × {} episodes = {per_cycle} episodes per cycle, at most {max_cycle} \
                     (slot seeds and the episode buffers)",
                    r.logical_workers, r.episodes_per_worker
                ),
            );
        }
        count(
            "run.actors",
            r.actors as u64,
            1,
            crate::wire::MAX_ACTORS as u64,
            "actor processes",
        )?;
        if r.actors as u64 > per_cycle {
            return bad(
                "run.actors",
                format!(
                    "{} actors for {per_cycle} episodes per cycle: some would never run one",
                    r.actors
                ),
            );
        }
        // Free-running, the learner lists an episode under its own train descriptions (it has
        // no per-cycle report of the partner's feedback): exhaustive feedback only.
        if r.schedule == Schedule::FreeRunning
            && self.social_partner.feedback == FeedbackStrategy::OnePosOneNeg
        {
            return bad(
                "social_partner.feedback",
                "\"one_pos_one_neg\" needs run.schedule = \"lock_step\" (the free-running \
                 learner can only apply exhaustive feedback)"
                    .into(),
            );
        }
        count(
            "run.free_pending_cycles",
            r.free_pending_cycles as u64,
            1,
            64,
            "pending cycles",
        )?;
        real(
            "run.peer_timeout_seconds",
            r.peer_timeout_seconds,
            1.0,
            7.0 * 86400.0,
        )?;
        match self.social_partner.availability {
            Availability::Probability { p } => prob("social_partner.availability.p", p)?,
            Availability::Always | Availability::FirstEpisodes { .. } => {}
        }
        prob(
            "imagination.p_imagined_targets",
            self.imagination.p_imagined_targets,
        )?;
        let w = &self.reward;
        count(
            "reward.memory",
            w.memory as u64,
            1,
            10_000_000,
            "final states kept",
        )?;
        count(
            "reward.batch_goals",
            w.batch_goals as u64,
            1,
            65_536,
            "goals per batch",
        )?;
        prob("reward.p_positive", w.p_positive)?;
        positive("reward.lr", w.lr)?;
        count(
            "reward.batches_per_epoch",
            w.batches_per_epoch as u64,
            1,
            1 << 20,
            "batches",
        )?;
        count(
            "reward.max_epochs",
            w.max_epochs as u64,
            1,
            1 << 20,
            "training epochs",
        )?;
        count("reward.patience", w.patience as u64, 0, 1 << 20, "epochs")?;
        count(
            "reward.update_every_epochs",
            w.update_every_epochs,
            1,
            1 << 20,
            "RL epochs",
        )?;
        let p = &self.policy;
        positive("policy.lr_actor", p.lr_actor)?;
        positive("policy.lr_critic", p.lr_critic)?;
        if !(p.gamma.is_finite() && (0.0..1.0).contains(&p.gamma)) {
            return bad("policy.gamma", format!("{} is not in [0, 1)", p.gamma));
        }
        prob("policy.polyak", p.polyak)?;
        real("policy.action_l2", p.action_l2, 0.0, 1e6)?;
        count(
            "policy.batch_per_worker",
            p.batch_per_worker as u64,
            1,
            crate::wire::MAX_BATCH_PER_WORKER as u64,
            "transitions per worker and update",
        )?;
        count(
            "policy.updates_per_cycle",
            p.updates_per_cycle as u64,
            0,
            1 << 20,
            "updates",
        )?;
        real("policy.noise_eps", p.noise_eps, 0.0, 1e3)?;
        prob("policy.random_eps", p.random_eps)?;
        prob("policy.p_exploit", p.p_exploit)?;
        count(
            "policy.buffer_episodes",
            p.buffer_episodes as u64,
            1,
            10_000_000,
            "episodes per shard",
        )?;
        count(
            "learner.grad_shards",
            self.learner.grad_shards as u64,
            1,
            4096,
            "gradient shards per update",
        )?;
        for (key, spec) in [
            ("learner.device", self.learner.device_spec()),
            ("reward.device", self.reward.device_spec()),
        ] {
            if let Err(why) = spec {
                return bad(key, why);
            }
        }
        let h = &self.hindsight;
        count(
            "hindsight.candidates",
            h.candidates as u64,
            1,
            4096,
            "candidate goals",
        )?;
        prob("hindsight.positive_ratio", h.positive_ratio)?;
        prob("hindsight.p_imagined", h.p_imagined)?;
        let e = &self.eval;
        count("eval.train_every", e.train_every, 1, 1 << 20, "epochs")?;
        count("eval.test_every", e.test_every, 1, 1 << 20, "epochs")?;
        // Evaluation episode seeds use 12 bits for the repetition.
        count(
            "eval.train_episodes",
            e.train_episodes as u64,
            1,
            4096,
            "episodes per train goal",
        )?;
        count(
            "eval.test_episodes",
            e.test_episodes as u64,
            1,
            4096,
            "episodes per test goal",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_the_code() {
        let c = Config::default();
        assert_eq!(c.run.episodes_per_cycle(), 12);
        assert_eq!(c.run.episodes_per_epoch(), 600);
        assert!(!c.imagination.active(11));
        assert!(
            c.imagination.active(12),
            "from_epoch_10 → first active epoch 12"
        );
        assert_eq!(c.hindsight.candidates, 50);
        assert_eq!(c.reward.patience, 15);
        c.validate().unwrap();
    }

    #[test]
    fn round_trip_and_partial_files() {
        let c = Config::default();
        let back = Config::from_toml(&c.to_toml(), "x.toml").unwrap();
        assert_eq!(back, c);
        let c = Config::from_toml(
            "[run]\nepochs = 3\n[social_partner]\navailability = { kind = \"probability\", p = 0.1 }\n[imagination]\nvariant = \"low_coverage\"\n",
            "x.toml",
        )
        .unwrap();
        assert_eq!(c.run.epochs, 3);
        assert_eq!(c.run.logical_workers, 6);
        assert_eq!(
            c.social_partner.availability,
            Availability::Probability { p: 0.1 }
        );
        assert_eq!(
            c.imagination.variant,
            imagine_env::imagination::ImaginationMethod::LowCoverage
        );
        let c = Config::from_toml("[reward]\nlstm_init = \"Tf\"\n", "x.toml").unwrap();
        assert_eq!(c.reward.lstm_init, LstmInit::Tf);
        assert_eq!(c.learner.device_spec(), Ok(DeviceSpec::Cpu));
        assert_eq!(c.reward.device_spec(), Ok(DeviceSpec::Cpu));
        let c = Config::from_toml(
            "[learner]\ndevice = \"wgpu-cpu\"\n[reward]\ndevice = \"cuda:1\"\n",
            "x.toml",
        )
        .unwrap();
        assert_eq!(c.learner.device_spec(), Ok(DeviceSpec::WgpuCpu));
        assert_eq!(c.reward.device_spec(), Ok(DeviceSpec::Cuda(1)));
        assert_eq!(Config::from_toml(&c.to_toml(), "y.toml").unwrap(), c);
        for (text, x) in [
            ("\"never\"", None),
            ("\"half_way\"", Some(80)),
            ("{ from_epoch = 3 }", Some(3)),
        ] {
            let c =
                Config::from_toml(&format!("[imagination]\nonset = {text}\n"), "x.toml").unwrap();
            assert_eq!(c.imagination.onset.from_epoch(), x);
            assert_eq!(Config::from_toml(&c.to_toml(), "y.toml").unwrap(), c);
        }
    }

    #[test]
    fn unknown_keys_and_bad_values_name_file_key_and_reason() {
        let e = Config::from_toml("[run]\nepoch = 3\n", "presets/x.toml")
            .unwrap_err()
            .0;
        assert!(
            e.starts_with("presets/x.toml (line 2): unknown field `epoch`"),
            "{e}"
        );
        let e = Config::from_toml("[policy]\nrandom_eps = 1.5\n", "a.toml")
            .unwrap_err()
            .0;
        assert_eq!(
            e,
            "a.toml: policy.random_eps: 1.5 is not a probability in [0, 1]"
        );
        let e = Config::from_toml("[imagination]\nvariant = \"magic\"\n", "a.toml")
            .unwrap_err()
            .0;
        assert!(e.contains("unknown variant `magic`"), "{e}");
        let e = Config::from_toml("[run]\nseed = \"zero\"\n", "a.toml")
            .unwrap_err()
            .0;
        assert!(e.starts_with("a.toml (line 2):"), "{e}");
        let e = Config::from_toml("[[run]]", "a.toml").unwrap_err().0;
        assert!(e.starts_with("a.toml"), "{e}");
        // Every float finite and in range, every count within what the IPC and seeds allow.
        for (text, key) in [
            (
                "[policy]\nnoise_eps = nan\n",
                "policy.noise_eps: NaN is not a finite number",
            ),
            (
                "[policy]\naction_l2 = inf\n",
                "policy.action_l2: inf is not a finite number",
            ),
            (
                "[policy]\nlr_actor = -1e-3\n",
                "policy.lr_actor: -0.001 must be a positive",
            ),
            (
                "[policy]\ngamma = 1.0\n",
                "policy.gamma: 1 is not in [0, 1)",
            ),
            (
                "[policy]\nbatch_per_worker = 300\n",
                "policy.batch_per_worker: 300 is outside 1..=256",
            ),
            (
                "[run]\nactors = 13\n",
                "run.actors: 13 actors for 12 episodes per cycle",
            ),
            (
                "[run]\nlogical_workers = 200\n",
                "run.logical_workers: 200 workers × 2 episodes = 400",
            ),
            (
                "[run]\npeer_timeout_seconds = 0\n",
                "run.peer_timeout_seconds: 0 is not a finite number in [1, 604800]",
            ),
            (
                "[eval]\ntest_episodes = 0\n",
                "eval.test_episodes: 0 is outside 1..=4096",
            ),
            (
                "[run]\nschedule = \"free_running\"\n[social_partner]\nfeedback = \"one_pos_one_neg\"\n",
                "social_partner.feedback: \"one_pos_one_neg\" needs run.schedule = \"lock_step\"",
            ),
            (
                "[learner]\ndevice = \"tpu\"\n",
                "learner.device: \"tpu\" is not a device (expected cpu, cuda[:N], wgpu[:N] or wgpu-cpu)",
            ),
            (
                "[learner]\ngrad_shards = 0\n",
                "learner.grad_shards: 0 is outside 1..=4096",
            ),
            (
                "[reward]\ndevice = \"cuda:x\"\n",
                "reward.device: \"cuda:x\" is not a device",
            ),
            (
                "[hindsight]\np_imagined = 1.5\n",
                "hindsight.p_imagined: 1.5 is not a probability",
            ),
        ] {
            let e = Config::from_toml(text, "b.toml").unwrap_err().0;
            assert!(
                e.starts_with(&format!("b.toml: {key}")),
                "{text:?} gave {e}"
            );
        }
    }

    #[test]
    fn the_seed_is_bounded_by_what_toml_can_hold() {
        let mut c = Config::default();
        c.run.seed = MAX_SEED;
        c.validate().unwrap();
        assert_eq!(
            Config::from_toml(&c.to_toml(), "x.toml").unwrap().run.seed,
            MAX_SEED
        );
        for seed in [MAX_SEED + 1, u64::MAX] {
            c.run.seed = seed;
            let (key, why) = c.validate().unwrap_err();
            assert_eq!(key, "run.seed");
            assert_eq!(
                why,
                format!("{seed} is outside 0..={MAX_SEED} (TOML integers are 64-bit signed)")
            );
        }
        // A file may hold one (this toml reads it as a u64): refused by the same check.
        let e = Config::from_toml("[run]\nseed = 9223372036854775808\n", "a.toml")
            .unwrap_err()
            .0;
        assert!(
            e.starts_with("a.toml: run.seed: 9223372036854775808 is outside"),
            "{e}"
        );
    }

    #[test]
    fn the_memory_need_grows_with_the_replay_and_the_reward_memory() {
        let c = Config::default();
        let n = MemoryNeed::of(&c);
        assert_eq!(REPLAY_EPISODE_BYTES, 4103);
        assert_eq!(
            n.replay,
            6 * 20_000 * (3 * 4103 + 4 * 100 * 8),
            "episodes three times, lists with slack and in the two copies"
        );
        let (live, copy) = MemoryNeed::reward_state_bytes();
        assert_eq!((live, copy), (5120, 2608));
        assert_eq!(n.reward_memory, 50_000 * (live + 3 * copy));
        assert_eq!(n.processes, (320 + 320 + 6 * 96) << 20);
        // The paper's run fits a laptop.
        assert!(n.total() < 4_000_000_000, "{}", n.total());
        let plenty = Available {
            bytes: 64 << 30,
            source: "test".into(),
        };
        assert_eq!(n.refusal(&c, &plenty), None);

        let mut big = c.clone();
        big.policy.buffer_episodes = 10_000_000;
        let n = MemoryNeed::of(&big);
        let small = Available {
            bytes: 22_100_000_000,
            source: "MemAvailable in /proc/meminfo".into(),
        };
        assert_eq!(
            n.refusal(&big, &small).unwrap(),
            format!(
                "policy.buffer_episodes = 10000000 needs 930.5 GB of replay (6 shards × 10000000 \
                 episodes × 15509 B: the episodes, their goal lists and a checkpoint's copies), \
                 the run {} in all; 22.1 GB available (MemAvailable in /proc/meminfo)",
                human_bytes(n.total())
            )
        );
        let mut big = c.clone();
        big.reward.memory = 10_000_000;
        let line = MemoryNeed::of(&big).refusal(&big, &small).unwrap();
        assert!(
            line.starts_with("reward.memory = 10000000 needs "),
            "{line}"
        );
    }

    #[test]
    fn available_memory_is_the_smaller_of_meminfo_and_the_cgroup_limit() {
        let meminfo = "MemTotal:       24683712 kB\nMemFree: 1 kB\nMemAvailable:   23476572 kB\n";
        assert_eq!(mem_available(meminfo), Some(23_476_572 * 1024));
        assert_eq!(mem_available("MemTotal: 1 kB\n"), None);
        let files = cgroup_limit_files("4:memory:/a/b\n0::/c\n1:cpu:/d\n");
        let shown: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
        assert_eq!(
            shown,
            [
                "/sys/fs/cgroup/memory.max",
                "/sys/fs/cgroup/memory/memory.limit_in_bytes",
                "/sys/fs/cgroup/memory/a/b/memory.limit_in_bytes",
                "/sys/fs/cgroup/c/memory.max",
            ]
        );
        // This machine: some figure, no larger than its RAM.
        let a = Available::now().expect("Linux has /proc/meminfo");
        assert!(a.bytes > 0, "{a:?}");
        assert_eq!(human_bytes(30_600_000_000), "30.6 GB");
        assert_eq!(human_bytes(492_400_000), "492.4 MB");
        assert_eq!(human_bytes(512), "512 B");
    }
}

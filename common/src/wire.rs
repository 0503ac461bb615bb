//! What the processes send each other. Episodes are a fixed-size `repr(C)` type written straight
//! into shared memory (no serialisation); everything of variable size (policy and reward
//! parameters, the goal book, cycle orders, evaluation results) is a [`Blob`]: serde + bincode 2
//! behind a header with a magic number, a schema version, the message kind, a version counter
//! and a checksum, so a reader rejects a truncated, foreign or stale-schema message with a
//! clear error instead of misreading it.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize, de::DeserializeOwned};

use imagine_env::playground::{ACTION_DIM, EPISODE_STEPS, OBS_DIM};
use imagine_env::social_partner::MAX_DESCRIPTIONS;

/// Goal-embedding width.
pub const EMBED_DIM: usize = 100;
/// Observations per episode (o_0 … o_T).
pub const EPISODE_OBS: usize = EPISODE_STEPS + 1;
/// Goal id of the "Random Goal" used before any goal is known (spec §6.1).
pub const RANDOM_GOAL: i32 = -1;

/// One episode, as an actor publishes it: fixed size (≈ 25 KB), plain data.
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend)]
pub struct EpisodeMsg {
    /// o_0 … o_T, 51 × 120 floats (f32; the actor's physics ran in f64).
    pub observations: [[f32; OBS_DIM]; EPISODE_OBS],
    /// The actions as stored: after noise, before the environment's clipping.
    pub actions: [[f32; ACTION_DIM]; EPISODE_STEPS],
    /// The embedding of the target goal the actor used (may be stale by the time it is replayed,
    /// as in the code).
    pub goal_embedding: [f32; EMBED_DIM],
    /// Target goal id in the goal book, or [`RANDOM_GOAL`].
    pub goal_id: i32,
    /// Number of valid entries in `descriptions`.
    pub n_descriptions: u32,
    /// The social partner's descriptions of the final state (catalog ids, SP order, duplicates
    /// kept), train, test and extra alike.
    pub descriptions: [u16; MAX_DESCRIPTIONS],
    /// Actor process that ran it.
    pub actor: u32,
    /// Slot in the cycle (0 … episodes_per_cycle − 1): decides the replay shard, so the algorithm
    /// does not depend on which process ran the episode.
    pub slot: u32,
    /// Cycle index since the start of the run.
    pub cycle: u64,
    /// Policy version used to act.
    pub policy_version: u64,
    /// 1 if the episode was run without exploration noise.
    pub exploit: u32,
    /// Reserved; keeps the layout 8-byte aligned.
    pub _pad: u32,
}

impl EpisodeMsg {
    /// An all-zero message (to be filled in place in a loaned sample).
    pub fn zeroed() -> EpisodeMsg {
        EpisodeMsg {
            observations: [[0.0; OBS_DIM]; EPISODE_OBS],
            actions: [[0.0; ACTION_DIM]; EPISODE_STEPS],
            goal_embedding: [0.0; EMBED_DIM],
            goal_id: RANDOM_GOAL,
            n_descriptions: 0,
            descriptions: [0; MAX_DESCRIPTIONS],
            actor: 0,
            slot: 0,
            cycle: 0,
            policy_version: 0,
            exploit: 0,
            _pad: 0,
        }
    }

    /// Copy an episode's observations, stored actions and final descriptions into the message.
    pub fn set_episode(&mut self, r: &imagine_env::rollout::EpisodeRecord) {
        for (dst, src) in self.observations.iter_mut().zip(&r.observations) {
            *dst = *src;
        }
        for (dst, src) in self.actions.iter_mut().zip(&r.actions) {
            *dst = *src;
        }
        let d = r.descriptions.as_slice();
        self.n_descriptions = d.len() as u32;
        for (dst, id) in self.descriptions.iter_mut().zip(d) {
            *dst = id.0;
        }
    }

    /// The description ids.
    pub fn description_ids(&self) -> impl Iterator<Item = imagine_env::grammar::DescrId> + '_ {
        self.descriptions[..self.n_descriptions as usize]
            .iter()
            .map(|&d| imagine_env::grammar::DescrId(d))
    }
}

/// Kinds of blob message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum BlobKind {
    /// Actor parameters (burnpack record bytes).
    Policy = 1,
    /// Encoder + reward-network parameters.
    RewardModel = 2,
    /// Known and imagined goals with embeddings.
    GoalBook = 3,
    /// What the actors run next.
    CycleOrder = 4,
    /// Evaluation request or result.
    Eval = 5,
    /// Stop / checkpoint / heartbeat.
    Control = 6,
    /// The reward-trainer's progress.
    Status = 7,
}

/// Bumped whenever a message layout changes.
pub const SCHEMA_VERSION: u32 = 2;
const MAGIC: [u8; 4] = *b"IMGN";
/// Header bytes before the payload.
pub const HEADER_LEN: usize = 4 + 4 + 1 + 8 + 8 + 8;

/// A decoding failure.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BlobError {
    /// Shorter than its header or its declared length.
    Truncated {
        /// Bytes present.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// Not one of our messages.
    BadMagic,
    /// Written by another schema version.
    Schema {
        /// Found version.
        found: u32,
    },
    /// A different kind than expected.
    Kind {
        /// Expected kind.
        expected: BlobKind,
        /// Found byte.
        found: u8,
    },
    /// The payload does not match its checksum.
    Checksum,
    /// The payload does not decode.
    Decode(String),
}

impl std::fmt::Display for BlobError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BlobError::Truncated { len, needed } => {
                write!(f, "message truncated: {len} bytes, {needed} needed")
            }
            BlobError::BadMagic => write!(f, "not an IMAGINE message (bad magic)"),
            BlobError::Schema { found } => write!(
                f,
                "message schema version {found}, this build reads {SCHEMA_VERSION}"
            ),
            BlobError::Kind { expected, found } => {
                write!(f, "expected a {expected:?} message, found kind {found}")
            }
            BlobError::Checksum => write!(f, "message checksum mismatch (corrupted)"),
            BlobError::Decode(e) => write!(f, "message payload does not decode: {e}"),
        }
    }
}

impl std::error::Error for BlobError {}

/// 64-bit checksum over 8-byte words (FNV-style multiply-xor): fast on MB-sized parameter
/// blobs, and catches truncation and bit flips; not a cryptographic hash.
pub fn checksum(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ bytes.len() as u64;
    let mut chunks = bytes.chunks_exact(8);
    for c in &mut chunks {
        let w = u64::from_le_bytes(c.try_into().expect("8 bytes"));
        h = (h ^ w).wrapping_mul(0x0000_0100_0000_01b3).rotate_left(29);
    }
    for &b in chunks.remainder() {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h ^ (h >> 32)
}

/// Encode a message: header (magic, schema, kind, version, payload length, checksum) + bincode.
pub fn encode<T: Serialize>(kind: BlobKind, version: u64, value: &T) -> Vec<u8> {
    let payload = bincode::serde::encode_to_vec(value, bincode::config::standard())
        .expect("in-memory encoding cannot fail");
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    out.push(kind as u8);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&checksum(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

/// Read the version counter of a message without decoding its payload.
pub fn peek_version(bytes: &[u8]) -> Result<u64, BlobError> {
    check_header(bytes, None).map(|(v, _)| v)
}

fn check_header(bytes: &[u8], kind: Option<BlobKind>) -> Result<(u64, &[u8]), BlobError> {
    if bytes.len() < HEADER_LEN {
        return Err(BlobError::Truncated {
            len: bytes.len(),
            needed: HEADER_LEN,
        });
    }
    if bytes[..4] != MAGIC {
        return Err(BlobError::BadMagic);
    }
    let schema = u32::from_le_bytes(bytes[4..8].try_into().expect("4"));
    if schema != SCHEMA_VERSION {
        return Err(BlobError::Schema { found: schema });
    }
    if let Some(k) = kind {
        if bytes[8] != k as u8 {
            return Err(BlobError::Kind {
                expected: k,
                found: bytes[8],
            });
        }
    }
    let version = u64::from_le_bytes(bytes[9..17].try_into().expect("8"));
    let len = u64::from_le_bytes(bytes[17..25].try_into().expect("8")) as usize;
    let sum = u64::from_le_bytes(bytes[25..33].try_into().expect("8"));
    let payload = bytes
        .get(HEADER_LEN..HEADER_LEN + len)
        .ok_or(BlobError::Truncated {
            len: bytes.len(),
            needed: HEADER_LEN + len,
        })?;
    if checksum(payload) != sum {
        return Err(BlobError::Checksum);
    }
    Ok((version, payload))
}

/// Decode a message of the expected kind; returns (version, value).
pub fn decode<T: DeserializeOwned>(kind: BlobKind, bytes: &[u8]) -> Result<(u64, T), BlobError> {
    let (version, payload) = check_header(bytes, Some(kind))?;
    let (value, _) = bincode::serde::decode_from_slice(payload, bincode::config::standard())
        .map_err(|e| BlobError::Decode(e.to_string()))?;
    Ok((version, value))
}

/// One goal of the goal book.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GoalEntry {
    /// Goal id (index in the book; stable for the whole run).
    pub id: u32,
    /// The sentence.
    pub text: String,
    /// Imagined (not yet described by the social partner).
    pub imagined: bool,
    /// Current embedding under the latest encoder.
    pub embedding: Vec<f32>,
}

/// Known and imagined goals with their embeddings, as the reward-trainer publishes them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GoalBook {
    /// Bumped on every change.
    pub version: u64,
    /// Reward-model version the embeddings were computed with.
    pub reward_version: u64,
    /// Goals in order of discovery.
    pub goals: Vec<GoalEntry>,
}

/// Service names of one run: everything lives under `imagine/<run-id>/`, so two runs never
/// see each other's messages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Services {
    run_id: String,
}

impl Services {
    /// The names for `run_id` (letters, digits, `-` and `_` only).
    pub fn new(run_id: &str) -> Result<Services, String> {
        if run_id.is_empty()
            || run_id.len() > 64
            || !run_id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(format!(
                "run id {run_id:?}: use 1–64 letters, digits, '-' or '_'"
            ));
        }
        Ok(Services {
            run_id: run_id.to_string(),
        })
    }
    /// The run id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }
    /// Full name of a service.
    pub fn name(&self, service: &str) -> String {
        format!("imagine/{}/{service}", self.run_id)
    }
    /// A short, stable tag of the run id: iceoryx2 builds Unix-socket paths from the root and
    /// the prefix, and those are limited to 108 bytes, so the run id itself cannot be used.
    fn tag(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in self.run_id.bytes() {
            h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{:010x}", h & 0xff_ffff_ffff)
    }
    /// The prefix of every shared-memory file of this run (`/dev/shm/<prefix>…`).
    pub fn shm_prefix(&self) -> String {
        format!("im{}_", self.tag())
    }
    /// The iceoryx2 root directory of this run (node and service metadata, event sockets).
    pub fn ipc_root(&self) -> String {
        format!("/tmp/iox2im/{}/", self.tag())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_running_targets_follow_the_lock_step_distribution() {
        let goal = |id: i32| TargetGoal {
            id,
            text: format!("Go {id}"),
            embedding: vec![id as f32; EMBED_DIM],
        };
        let mut rng = imagine_env::rng::Rng::new(3);
        // No known goal yet: "Random Goal" with a random embedding.
        let pool = TargetPool {
            p_imagined: 0.5,
            episodes_per_worker: 2,
            ..Default::default()
        };
        let t = pool.draw(4, &mut rng);
        assert!(
            t.iter()
                .all(|g| g.id == RANDOM_GOAL && g.embedding.len() == EMBED_DIM)
        );
        assert_ne!(t[0].embedding, t[1].embedding);
        // Known 0..3, imagined 10..13: each batch is all known or all imagined, about half each.
        let pool = TargetPool {
            known: (0..3).map(goal).collect(),
            imagined: (10..13).map(goal).collect(),
            p_imagined: 0.5,
            ..pool
        };
        let mut imagined_batches = 0;
        for _ in 0..2000 {
            let t = pool.draw(6, &mut rng);
            let n = t.iter().filter(|g| g.id >= 10).count();
            assert!(n == 0 || n == 6, "mixed batch {n}");
            imagined_batches += (n == 6) as u32;
            assert!(t.iter().all(|g| g.embedding[0] == g.id as f32));
        }
        assert!(
            (900..1100).contains(&imagined_batches),
            "{imagined_batches}"
        );
        // Before the onset (p 0) only known goals.
        let pool = TargetPool {
            p_imagined: 0.0,
            ..pool
        };
        assert!((0..200).all(|_| pool.draw(6, &mut rng).iter().all(|g| g.id < 10)));
    }

    #[test]
    fn episode_message_is_fixed_size_plain_data() {
        let size = std::mem::size_of::<EpisodeMsg>();
        assert!(size > 24_000 && size < 26_000, "{size}");
        assert_eq!(size % 8, 0);
    }

    #[test]
    fn blob_round_trip_and_every_corruption_is_caught() {
        let book = GoalBook {
            version: 7,
            reward_version: 2,
            goals: vec![GoalEntry {
                id: 0,
                text: "Grasp any cat".into(),
                imagined: false,
                embedding: vec![0.5; EMBED_DIM],
            }],
        };
        let bytes = encode(BlobKind::GoalBook, 7, &book);
        assert_eq!(peek_version(&bytes).unwrap(), 7);
        let (v, back): (u64, GoalBook) = decode(BlobKind::GoalBook, &bytes).unwrap();
        assert_eq!((v, &back), (7, &book));
        assert!(matches!(
            decode::<GoalBook>(BlobKind::Policy, &bytes),
            Err(BlobError::Kind { .. })
        ));
        let mut flipped = bytes.clone();
        *flipped.last_mut().unwrap() ^= 1;
        assert_eq!(
            decode::<GoalBook>(BlobKind::GoalBook, &flipped).unwrap_err(),
            BlobError::Checksum
        );
        assert!(matches!(
            decode::<GoalBook>(BlobKind::GoalBook, &bytes[..bytes.len() - 3]),
            Err(BlobError::Truncated { .. })
        ));
        let mut other = bytes.clone();
        other[4] = 99;
        assert_eq!(
            decode::<GoalBook>(BlobKind::GoalBook, &other).unwrap_err(),
            BlobError::Schema { found: 99 }
        );
        assert_eq!(
            decode::<GoalBook>(
                BlobKind::GoalBook,
                b"nonsense but long enough to pass the header"
            )
            .unwrap_err(),
            BlobError::BadMagic
        );
    }

    #[test]
    fn run_ids_are_checked_and_namespace_everything() {
        let s = Services::new("smoke-1").unwrap();
        assert_eq!(s.name("episodes"), "imagine/smoke-1/episodes");
        assert!(Services::new("a/b").is_err());
        assert!(Services::new("").is_err());
        assert_ne!(
            Services::new("a").unwrap().shm_prefix(),
            Services::new("b").unwrap().shm_prefix()
        );
        // Socket paths stay short whatever the run id's length.
        let long = Services::new(&"x".repeat(64)).unwrap();
        assert!(long.ipc_root().len() + long.shm_prefix().len() < 40);
    }
}

/// One episode to run in a cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlotOrder {
    /// Slot in the cycle (decides the replay shard: slot / episodes_per_worker).
    pub slot: u32,
    /// Target goal id in the goal book, or [`RANDOM_GOAL`].
    pub goal_id: i32,
    /// Target goal sentence (used by the social partner to organise the scene).
    pub goal: String,
    /// Goal embedding the policy is conditioned on.
    pub embedding: Vec<f32>,
    /// Run without exploration noise.
    pub exploit: bool,
    /// Seed of this episode's scene and noise (depends on the cycle and slot only, so results
    /// do not depend on which actor runs it).
    pub seed: u64,
}

/// One deterministic evaluation episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalJob {
    /// Goal sentence.
    pub goal: String,
    /// Its embedding.
    pub embedding: Vec<f32>,
    /// Scene seed.
    pub seed: u64,
}

/// What the learner asks the actors to do next.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Order {
    /// Run the slots of a training cycle with the given policy version.
    Cycle {
        /// Identifies the learner process that issued it (a restarted learner re-issues cycles
        /// the actors already ran; they must run them again).
        incarnation: u64,
        /// Run-wide cycle index.
        cycle: u64,
        /// Epoch of the cycle.
        epoch: u64,
        /// Policy version to act with (actors wait until they have it).
        policy_version: u64,
        /// Actor processes sharing the slots (slot k goes to actor k mod n).
        actors: u32,
        /// The episodes.
        slots: Vec<SlotOrder>,
    },
    /// Run evaluation episodes (job k goes to actor k mod n).
    Eval {
        /// Identifies the learner process that issued it.
        incarnation: u64,
        /// Request id.
        id: u64,
        /// Policy version to act with.
        policy_version: u64,
        /// Actor processes sharing the jobs.
        actors: u32,
        /// The episodes.
        jobs: Vec<EvalJob>,
        /// Also send back each episode's final state and descriptions (for the zero-shot reward
        /// F1; only on test-evaluation epochs, because it makes the answer ≈ 1 KB per episode).
        final_states: bool,
    },
    /// Free-running: run episodes without waiting, toward targets drawn from `pool`, until a
    /// newer order replaces it.
    Free {
        /// Identifies the learner process that issued it.
        incarnation: u64,
        /// Learner epoch when it was issued (for logs).
        epoch: u64,
        /// Actor processes sharing the logical workers (worker w goes to actor w mod n).
        actors: u32,
        /// Where the targets come from.
        pool: TargetPool,
    },
    /// Finish: exit cleanly.
    Stop,
}

/// One goal an actor may target in free-running mode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetGoal {
    /// Goal id in the goal book, or [`RANDOM_GOAL`].
    pub id: i32,
    /// The sentence (the social partner organises the scene for it).
    pub text: String,
    /// Its embedding under the current encoder.
    pub embedding: Vec<f32>,
}

/// The target distribution of spec §7.6 as data, so that free-running actors draw their own
/// targets: per batch, all imagined goals with probability `p_imagined`, else all known goals.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TargetPool {
    /// Goal-book version this pool was built from.
    pub book_version: u64,
    /// Goals the social partner described (empty before the first: "Random Goal" targets).
    pub known: Vec<TargetGoal>,
    /// Imagined goals (empty before the onset).
    pub imagined: Vec<TargetGoal>,
    /// Probability that one batch's targets are all imagined (0 before the onset).
    pub p_imagined: f64,
    /// Probability that a logical worker's batch runs without noise (code: 0.1).
    pub p_exploit: f64,
    /// Episodes per logical worker per batch (code: 2).
    pub episodes_per_worker: u32,
}

impl TargetPool {
    /// Draw `n` targets (the learner's per-cycle draw and the free-running actors' per-batch
    /// one): one known/imagined decision for the batch, then goals uniformly from that set;
    /// random embeddings before the first known goal. No random number is spent on the
    /// decision while imagined batches are impossible.
    pub fn draw(&self, n: usize, rng: &mut imagine_env::rng::Rng) -> Vec<TargetGoal> {
        if self.known.is_empty() {
            return (0..n)
                .map(|_| TargetGoal {
                    id: RANDOM_GOAL,
                    text: "Random Goal".to_string(),
                    embedding: (0..EMBED_DIM).map(|_| rng.normal() as f32).collect(),
                })
                .collect();
        }
        let use_imagined =
            !self.imagined.is_empty() && self.p_imagined > 0.0 && rng.bernoulli(self.p_imagined);
        let set = if use_imagined {
            &self.imagined
        } else {
            &self.known
        };
        (0..n).map(|_| set[rng.below(set.len())].clone()).collect()
    }
}

/// One actor's answer to an evaluation order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Request id.
    pub id: u64,
    /// Actor that ran the jobs.
    pub actor: u32,
    /// (job index, success, water touched the target, food touched the target).
    pub outcomes: Vec<(u32, bool, bool, bool)>,
    /// Final states and descriptions of the jobs, when the order asked for them.
    pub finals: Vec<EvalFinal>,
}

/// The end of one evaluation episode, as the reward function sees it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalFinal {
    /// Job index.
    pub job: u32,
    /// s_T = [o_T, o_T − o_0] (240 floats).
    pub state: Vec<f32>,
    /// The social partner's descriptions of s_T (catalog ids: train, test and extra).
    pub descriptions: Vec<u16>,
}

/// The reward-trainer's progress, published after every cycle it has ingested.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainerStatus {
    /// Last cycle fully ingested (all its episodes), or `None` before the first.
    pub cycle: Option<u64>,
    /// Whether the social partner was present in that cycle.
    pub sp_present: bool,
    /// Goal-book version after ingesting it.
    pub goal_book_version: u64,
    /// Reward-model version after ingesting it (bumped by each reward update).
    pub reward_version: u64,
    /// Mean held-out F1 of the latest reward update (−1 before the first).
    pub reward_f1: f64,
    /// Held-out F1 per goal of the latest update: (goal, F1).
    pub reward_f1_per_goal: Vec<(String, f64)>,
    /// Reward updates done.
    pub reward_updates: u64,
    /// Seconds the latest update took.
    pub reward_update_seconds: f64,
}

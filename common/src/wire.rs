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

/// The identity of this build's message definitions (a hash of this file, see build.rs).
pub const WIRE_SCHEMA: &str = env!("IMAGINE_WIRE_SCHEMA");

/// [`WIRE_SCHEMA`] as the number the episode message carries.
pub fn wire_schema_id() -> u64 {
    u64::from_str_radix(WIRE_SCHEMA, 16).expect("build.rs writes 16 hex digits")
}

/// One episode, as an actor publishes it: fixed size (≈ 25 KB), plain data.
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend)]
pub struct EpisodeMsg {
    /// [`wire_schema_id`] of the build that wrote it: a process built from other message
    /// definitions is refused, not misread.
    pub schema: u64,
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
            schema: wire_schema_id(),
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

    /// The description ids (the receiver checked `n_descriptions` with [`EpisodeMsg::problem`]).
    pub fn description_ids(&self) -> impl Iterator<Item = imagine_env::grammar::DescrId> + '_ {
        self.descriptions[..(self.n_descriptions as usize).min(MAX_DESCRIPTIONS)]
            .iter()
            .map(|&d| imagine_env::grammar::DescrId(d))
    }

    /// What is wrong with a received episode, if anything: another build, a count or an index
    /// out of range, a value that is not finite.
    pub fn problem(&self, episodes_per_cycle: usize) -> Option<String> {
        if self.schema != wire_schema_id() {
            return Some(format!(
                "built from wire schema {:016x} but the run uses {WIRE_SCHEMA}",
                self.schema
            ));
        }
        if self.n_descriptions as usize > MAX_DESCRIPTIONS {
            return Some(format!(
                "{} descriptions, at most {MAX_DESCRIPTIONS}",
                self.n_descriptions
            ));
        }
        let catalogue = imagine_env::grammar::catalog().strings.len();
        if let Some(d) = self.descriptions[..self.n_descriptions as usize]
            .iter()
            .find(|&&d| d as usize >= catalogue)
        {
            return Some(format!(
                "description id {d} outside the catalogue of {catalogue}"
            ));
        }
        if self.slot as usize >= episodes_per_cycle {
            return Some(format!(
                "slot {} of a {episodes_per_cycle}-episode cycle",
                self.slot
            ));
        }
        if self.goal_id < RANDOM_GOAL || self.exploit > 1 {
            return Some(format!(
                "goal id {} / exploit flag {}",
                self.goal_id, self.exploit
            ));
        }
        let finite = self.observations.iter().flatten().all(|x| x.is_finite())
            && self.actions.iter().flatten().all(|x| x.is_finite())
            && self.goal_embedding.iter().all(|x| x.is_finite());
        (!finite)
            .then(|| "a NaN or infinite value in the observations, actions or embedding".into())
    }
}

/// Checks every received episode ([`EpisodeMsg::problem`] plus the receiver's own rules),
/// counts the ones it drops and logs each kind of problem once; a stream of bad episodes is an
/// error that stops the process ([`EpisodeCheck::too_many`]).
pub struct EpisodeCheck {
    per_cycle: usize,
    dropped: std::cell::Cell<u64>,
    in_a_row: imagine_contract::streak::BadStreak,
    logged: std::cell::RefCell<std::collections::BTreeSet<String>>,
}

impl EpisodeCheck {
    /// A check for cycles of `episodes_per_cycle` episodes.
    pub fn new(episodes_per_cycle: usize) -> EpisodeCheck {
        EpisodeCheck {
            per_cycle: episodes_per_cycle,
            dropped: Default::default(),
            in_a_row: Default::default(),
            logged: Default::default(),
        }
    }

    /// Whether to accept `m`; `extra` is the receiver's own check (e.g. what its storage needs).
    pub fn accept_with(
        &self,
        m: &EpisodeMsg,
        extra: impl Fn(&EpisodeMsg) -> Option<String>,
    ) -> bool {
        let Some(why) = m.problem(self.per_cycle).or_else(|| extra(m)) else {
            self.in_a_row.good();
            return true;
        };
        self.dropped.set(self.dropped.get() + 1);
        // Past the limit the receiver's next `too_many` ends it.
        let _ = self.in_a_row.bad();
        // Each kind of problem is logged once (its text up to the first number).
        let kind: String = why.chars().take_while(|c| !c.is_ascii_digit()).collect();
        if self.logged.borrow_mut().insert(kind) {
            tracing::error!(
                actor = m.actor,
                cycle = m.cycle,
                slot = m.slot,
                dropped = self.dropped.get(),
                "bad episode dropped: {why}"
            );
        }
        false
    }

    /// Whether to accept `m` ([`EpisodeMsg::problem`] only).
    pub fn accept(&self, m: &EpisodeMsg) -> bool {
        self.accept_with(m, |_| None)
    }

    /// Episodes dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.get()
    }

    /// An error once the contract's streak of bad episodes
    /// ([`imagine_contract::streak::BadStreak::LIMIT`] in a row) is reached.
    pub fn too_many(&self) -> Result<(), crate::ipc::WaitError> {
        self.in_a_row.check().map_err(|e| {
            crate::ipc::WaitError::Other(format!(
                "{} bad episodes in a row (the first ones are in this log): a process of another \
                 build or a broken actor",
                e.0
            ))
        })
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
    /// A checkpoint file's contents (its header carries the type's layout, not the wire schema).
    Control = 6,
    /// The reward-trainer's progress.
    Status = 7,
}

/// The format number every checkpoint file carried before layouts were derived from the types
/// (the last value of a hand-bumped number). Such a file is read while its type's layout is still
/// the one it had then ([`Checkpointed::FORMAT_4_LAYOUT`]).
pub const LEGACY_CHECKPOINT_FORMAT: u32 = 4;

/// A type stored in checkpoint files (`BlobKind::Control` blobs, written by [`encode_checkpoint`],
/// read by [`decode_checkpoint`]). Its blobs carry its [`layout`](Checkpointed::layout), derived
/// from its definition, where messages between processes carry the build's [`WIRE_SCHEMA`]: a
/// build reads a checkpoint exactly when the file's layout is its own, so checkpoints survive
/// every rebuild that keeps their contents and are refused, with one line, after one that does
/// not. Nothing to bump by hand.
pub trait Checkpointed: Serialize + DeserializeOwned + 'static {
    /// This type's layout when format-4 files (before derived layouts) were written; `None` if
    /// none holds it. Format-4 files are read while [`Checkpointed::layout`] still equals this.
    const FORMAT_4_LAYOUT: Option<u32> = None;

    /// Valid sample values of the types inside `Self` whose deserialisation checks its input
    /// (the layout trace deserialises made-up values, which such a check refuses).
    fn layout_samples(_samples: &mut LayoutSamples) {}

    /// The layout number of this type ([`layout_of`]).
    fn layout() -> u32 {
        layout_of::<Self>(Self::layout_samples)
    }
}

/// Sample values for [`layout_of`]'s trace, recorded through their `Serialize`.
pub struct LayoutSamples {
    tracer: serde_reflection::Tracer,
    samples: serde_reflection::Samples,
    error: Option<String>,
}

impl LayoutSamples {
    /// Record `value` as the sample of every struct it serialises (its serde names must be the
    /// ones its type deserialises).
    pub fn add<S: Serialize>(&mut self, value: &S) {
        if let Err(e) = self.tracer.trace_value(&mut self.samples, value) {
            self.error.get_or_insert(e.to_string());
        }
    }
}

/// The layout of `T` as a number: a hash of `T`'s serde data format as serde-reflection traces
/// it through `Deserialize` (every container reached from `T`, its fields or variants in order,
/// their names and types). It changes when a field, a type or an order of the stored contents
/// changes, never with the code around them. Traced once per type and process; a type that
/// cannot be traced panics, naming it (the checkpoint tests trace every checkpoint type).
pub fn layout_of<T: DeserializeOwned + 'static>(samples: fn(&mut LayoutSamples)) -> u32 {
    use std::any::TypeId;
    use std::collections::BTreeMap;
    use std::sync::{Mutex, MutexGuard};
    static CACHE: Mutex<BTreeMap<TypeId, u32>> = Mutex::new(BTreeMap::new());
    let cache = || -> MutexGuard<'_, BTreeMap<TypeId, u32>> {
        CACHE.lock().unwrap_or_else(|e| e.into_inner())
    };
    let id = TypeId::of::<T>();
    if let Some(&h) = cache().get(&id) {
        return h;
    }
    let h = trace_layout::<T>(samples).unwrap_or_else(|e| {
        panic!(
            "the checkpoint type {} cannot be traced: {e}",
            std::any::type_name::<T>()
        )
    });
    cache().insert(id, h);
    h
}

/// [`layout_of`]'s work: record the samples, trace `T` until every variant of every enum it
/// reaches is traced, then hash ([`checksum`]) the root's format and the registry of named
/// containers as JSON.
///
/// serde-reflection explores one variant of an enum per pass and, for an enum it has not been
/// pointed at, stops there; the enums inside `T` are learned from its "missing variants"
/// error, and the trace restarts pointing at them, until none is missing.
fn trace_layout<T: DeserializeOwned>(samples: fn(&mut LayoutSamples)) -> Result<u32, String> {
    use serde_reflection::{Error, Samples, Tracer, TracerConfig};
    let mut enums: Vec<String> = Vec::new();
    for _attempt in 0..64 {
        let mut s = LayoutSamples {
            tracer: Tracer::new(TracerConfig::default().record_samples_for_structs(true)),
            samples: Samples::new(),
            error: None,
        };
        samples(&mut s);
        if let Some(e) = s.error {
            return Err(format!("a sample does not trace: {e}"));
        }
        let LayoutSamples {
            mut tracer,
            samples,
            ..
        } = s;
        let mut root = None;
        for _pass in 0..10_000 {
            let (format, _) = tracer
                .trace_type_once::<T>(&samples)
                .map_err(|e| e.to_string())?;
            root = Some(format);
            // Every known enum still short of variants is explored further in the next pass.
            let mut incomplete = false;
            for name in &enums {
                incomplete |= tracer.check_incomplete_enum(name).is_some();
            }
            if let Some(serde_reflection::Format::TypeName(name)) = &root {
                incomplete |= tracer.check_incomplete_enum(name).is_some();
            }
            if !incomplete {
                break;
            }
        }
        match tracer.registry() {
            Ok(registry) => {
                let text = serde_json::to_string(&(root, registry)).map_err(|e| e.to_string())?;
                return Ok(checksum(text.as_bytes()) as u32);
            }
            Err(Error::MissingVariants(names)) if names.iter().any(|n| !enums.contains(n)) => {
                for n in names {
                    if !enums.contains(&n) {
                        enums.push(n);
                    }
                }
            }
            Err(e) => return Err(e.to_string()),
        }
    }
    Err("the enums inside it never finish tracing".into())
}

/// The schema number a message of `kind` carries (checkpoints carry their layout instead).
fn schema_of(kind: BlobKind) -> u32 {
    assert!(
        kind != BlobKind::Control,
        "checkpoint blobs go through encode_checkpoint and decode_checkpoint"
    );
    wire_schema_id() as u32
}
const MAGIC: [u8; 4] = *b"IMGN";
/// Header bytes before the payload.
pub const HEADER_LEN: usize = 4 + 4 + 1 + 8 + 8 + 8;

/// A decoding failure.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BlobError {
    /// Shorter than its header or its declared length.
    #[error("message truncated: {len} bytes, {needed} needed")]
    Truncated {
        /// Bytes present.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// Not one of our messages.
    #[error("not an IMAGINE message (bad magic)")]
    BadMagic,
    /// Written by another build (a message) or with other contents (a checkpoint).
    #[error("{}", schema_mismatch(*found, *expected, *kind))]
    Schema {
        /// Found schema number (a checkpoint's: its layout).
        found: u32,
        /// The number this build reads.
        expected: u32,
        /// The kind expected.
        kind: BlobKind,
    },
    /// A different kind than expected.
    #[error("expected a {expected:?} message, found kind {found}")]
    Kind {
        /// Expected kind.
        expected: BlobKind,
        /// Found byte.
        found: u8,
    },
    /// The payload does not match its checksum.
    #[error("message checksum mismatch (corrupted)")]
    Checksum,
    /// The payload does not decode.
    #[error("message payload does not decode: {0}")]
    Decode(String),
}

impl BlobError {
    /// Why a state file (`what`: "checkpoint", "journal record") does not load, as a role says
    /// it: a file of another build's contents is named as such (not damage: the message says
    /// whose), anything else is "corrupted {what}: …". One wording for every role.
    pub fn unloadable(&self, what: &str) -> String {
        match self {
            BlobError::Schema { .. } => self.to_string(),
            _ => format!("corrupted {what}: {self}"),
        }
    }
}

/// The message of [`BlobError::Schema`]: a checkpoint of other contents, or another build.
fn schema_mismatch(found: u32, expected: u32, kind: BlobKind) -> String {
    match kind {
        BlobKind::Control => format!(
            "checkpoint layout {found:08x}, this build reads layout {expected:08x}: the file \
             was written by a build whose checkpoint contents differ"
        ),
        _ => format!(
            "a {kind:?} message built from wire schema …{found:08x} but the run uses \
             {WIRE_SCHEMA}: every process of a run must come from the same build"
        ),
    }
}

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
/// Panics for `BlobKind::Control` (checkpoints: [`encode_checkpoint`]).
pub fn encode<T: Serialize>(kind: BlobKind, version: u64, value: &T) -> Vec<u8> {
    encode_with(kind, schema_of(kind), version, value)
}

/// Encode a checkpoint blob (`BlobKind::Control`), its header carrying `T`'s layout.
pub fn encode_checkpoint<T: Checkpointed>(version: u64, value: &T) -> Vec<u8> {
    encode_with(BlobKind::Control, T::layout(), version, value)
}

/// [`encode_checkpoint`] of a borrowed form of `T` (one that serialises exactly as `T` does),
/// so a large checkpoint is written without copying it first.
pub fn encode_checkpoint_as<T: Checkpointed, S: Serialize>(version: u64, value: &S) -> Vec<u8> {
    encode_with(BlobKind::Control, T::layout(), version, value)
}

/// Encode a checkpoint blob as builds before derived layouts wrote it (format 4): for tests
/// that read such files.
pub fn encode_legacy_checkpoint<T: Serialize>(version: u64, value: &T) -> Vec<u8> {
    encode_with(BlobKind::Control, LEGACY_CHECKPOINT_FORMAT, version, value)
}

fn encode_with<T: Serialize>(kind: BlobKind, schema: u32, version: u64, value: &T) -> Vec<u8> {
    let payload = bincode::serde::encode_to_vec(value, bincode::config::standard())
        .expect("in-memory encoding cannot fail");
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&schema.to_le_bytes());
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

/// Check a blob's header (and, with `kind`, its kind and schema: one of `schemas`) and its
/// checksum; returns (version, payload).
fn check_header<'a>(
    bytes: &'a [u8],
    kind: Option<(BlobKind, &[u32])>,
) -> Result<(u64, &'a [u8]), BlobError> {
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
    if let Some((k, schemas)) = kind {
        if !schemas.contains(&schema) {
            return Err(BlobError::Schema {
                found: schema,
                expected: schemas[0],
                kind: k,
            });
        }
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

/// Decode a message of the expected kind; returns (version, value). Panics for
/// `BlobKind::Control` (checkpoints: [`decode_checkpoint`]).
pub fn decode<T: DeserializeOwned>(kind: BlobKind, bytes: &[u8]) -> Result<(u64, T), BlobError> {
    decode_payload(check_header(bytes, Some((kind, &[schema_of(kind)])))?)
}

/// Decode a checkpoint blob of `T`: its layout must be `T`'s (or the legacy format 4 while
/// `T`'s layout is still the one it had then); returns (version, value).
pub fn decode_checkpoint<T: Checkpointed>(bytes: &[u8]) -> Result<(u64, T), BlobError> {
    let layout = T::layout();
    let legacy = (T::FORMAT_4_LAYOUT == Some(layout)).then_some(LEGACY_CHECKPOINT_FORMAT);
    let schemas: Vec<u32> = std::iter::once(layout).chain(legacy).collect();
    decode_payload(check_header(bytes, Some((BlobKind::Control, &schemas)))?)
}

fn decode_payload<T: DeserializeOwned>(
    (version, payload): (u64, &[u8]),
) -> Result<(u64, T), BlobError> {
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

fn embedding_problem(e: &[f32]) -> Option<String> {
    if e.len() != EMBED_DIM {
        return Some(format!(
            "an embedding of {} floats, {EMBED_DIM} expected",
            e.len()
        ));
    }
    (!e.iter().all(|x| x.is_finite())).then(|| "a NaN or infinite embedding value".into())
}

impl GoalBook {
    /// Check a received book: ids equal to their index, embeddings of 100 finite floats.
    pub fn validate(&self) -> Result<(), String> {
        for (i, g) in self.goals.iter().enumerate() {
            if g.id as usize != i {
                return Err(format!("goal {i} has id {}", g.id));
            }
            if let Some(p) = embedding_problem(&g.embedding) {
                return Err(format!("goal {i} ({:?}): {p}", g.text));
            }
        }
        Ok(())
    }
}

/// Most actor processes of a run (the services are sized for them).
pub const MAX_ACTORS: u32 = 64;

/// Most transitions per logical worker in one update (the replay's sampling buffers and the
/// batch index of a relabelled transition are sized for it).
pub const MAX_BATCH_PER_WORKER: usize = 256;

impl Order {
    /// Check a received order: an actor count the run can have, embeddings of 100 finite
    /// floats, probabilities in [0, 1].
    pub fn validate(&self) -> Result<(), String> {
        let actors = match self {
            Order::Cycle { actors, .. }
            | Order::Eval { actors, .. }
            | Order::Free { actors, .. } => *actors,
            Order::Stop => return Ok(()),
        };
        if actors == 0 || actors > MAX_ACTORS {
            return Err(format!("{actors} actors, expected 1 to {MAX_ACTORS}"));
        }
        let problem = match self {
            Order::Cycle { slots, .. } => {
                slots.iter().find_map(|s| embedding_problem(&s.embedding))
            }
            Order::Eval { jobs, .. } => jobs.iter().find_map(|j| embedding_problem(&j.embedding)),
            Order::Free { pool, .. } => {
                let probability = |p: f64| (0.0..=1.0).contains(&p);
                if !probability(pool.p_imagined)
                    || !probability(pool.p_exploit)
                    || pool.episodes_per_worker == 0
                {
                    Some(format!(
                        "p_imagined {}, p_exploit {}, {} episodes per worker",
                        pool.p_imagined, pool.p_exploit, pool.episodes_per_worker
                    ))
                } else {
                    pool.known
                        .iter()
                        .chain(&pool.imagined)
                        .find_map(|t| embedding_problem(&t.embedding))
                }
            }
            Order::Stop => None,
        };
        problem.map_or(Ok(()), Err)
    }
}

impl TrainerStatus {
    /// Check a received status: feedback ids in the catalogue, a finite F1.
    pub fn validate(&self) -> Result<(), String> {
        let catalogue = imagine_env::grammar::catalog().strings.len();
        if let Some(d) = self
            .feedback
            .iter()
            .flatten()
            .find(|&&d| d as usize >= catalogue)
        {
            return Err(format!("feedback id {d} outside the catalogue"));
        }
        if !self.reward_f1.is_finite() {
            return Err(format!("reward F1 {}", self.reward_f1));
        }
        Ok(())
    }
}

impl EvalResult {
    /// Check a received result against its order of `jobs` episodes: job indices in range,
    /// final states of 240 finite floats, description ids in the catalogue.
    pub fn validate(&self, jobs: usize) -> Result<(), String> {
        if let Some((k, ..)) = self.outcomes.iter().find(|o| o.0 as usize >= jobs) {
            return Err(format!("job {k} of a {jobs}-job evaluation"));
        }
        let catalogue = imagine_env::grammar::catalog().strings.len();
        for f in &self.finals {
            if f.job as usize >= jobs {
                return Err(format!(
                    "final state of job {} of a {jobs}-job evaluation",
                    f.job
                ));
            }
            if f.state.len() != imagine_env::playground::STATE_DIM
                || !f.state.iter().all(|x| x.is_finite())
            {
                return Err(format!(
                    "job {}: a final state of {} floats (240 finite expected)",
                    f.job,
                    f.state.len()
                ));
            }
            if let Some(d) = f.descriptions.iter().find(|&&d| d as usize >= catalogue) {
                return Err(format!(
                    "job {}: description id {d} outside the catalogue",
                    f.job
                ));
            }
        }
        Ok(())
    }
}

/// Service names of one run: everything lives under `imagine/<run-id>/`, in files and a root
/// directory tagged by the run **directory**, so two runs never see each other's messages, not
/// even two runs of one id in two runs directories.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Services {
    run_id: String,
    run_dir: std::path::PathBuf,
}

/// The file in a run's iceoryx2 root that names the run directory owning it: a second run
/// whose directory hashes to the same tag finds it and is refused (docs/processes.md).
pub const IPC_OWNER_FILE: &str = "run-dir";

impl Services {
    /// The names of run `run_id` (letters, digits, `-` and `_` only, not starting with `-`)
    /// whose directory is `run_dir` (the tag is taken from its canonical path, so the directory
    /// or at least its parent must exist).
    pub fn new(run_id: &str, run_dir: &std::path::Path) -> Result<Services, String> {
        crate::run_dir::check_run_id(run_id).map_err(|e| format!("run id {e}"))?;
        let canonical =
            run_dir
                .canonicalize()
                .or_else(|e| match (run_dir.parent(), run_dir.file_name()) {
                    (Some(p), Some(name)) => p.canonicalize().map(|p| p.join(name)),
                    _ => Err(e),
                });
        let run_dir = canonical.map_err(|e| format!("run directory {}: {e}", run_dir.display()))?;
        Ok(Services {
            run_id: run_id.to_string(),
            run_dir,
        })
    }
    /// The run id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }
    /// The run directory, canonical.
    pub fn run_dir(&self) -> &std::path::Path {
        &self.run_dir
    }
    /// Full name of a service.
    pub fn name(&self, service: &str) -> String {
        format!("imagine/{}/{service}", self.run_id)
    }
    /// A short, stable tag of the run directory: iceoryx2 builds Unix-socket paths from the
    /// root and the prefix, and those are limited to 108 bytes, so the path itself cannot be
    /// used. 40 bits of FNV-1a: two directories that collide are caught by the owner file.
    fn tag(&self) -> String {
        use std::os::unix::ffi::OsStrExt;
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in self.run_dir.as_os_str().as_bytes() {
            h = (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{:010x}", h & 0xff_ffff_ffff)
    }
    /// The prefix of every shared-memory file of this run (`/dev/shm/<prefix>…`).
    pub fn shm_prefix(&self) -> String {
        format!("im{}_", self.tag())
    }
    /// The iceoryx2 root directory of this run (node and service metadata, event sockets):
    /// `<this user's runtime dir>/<tag>/` ([`crate::ipc::runtime_dir`]).
    pub fn ipc_root(&self) -> String {
        format!("{}/{}/", crate::ipc::runtime_dir().display(), self.tag())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint type as a first build defines it.
    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    #[serde(rename = "Toy")]
    struct ToyV1 {
        cycle: u64,
        weights: Vec<f32>,
        mode: ToyMode,
    }

    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    enum ToyMode {
        Plain,
        Scaled(f32),
        Named { name: String, level: Option<u8> },
    }

    impl Checkpointed for ToyV1 {
        const FORMAT_4_LAYOUT: Option<u32> = Some(0x9324_fe1b);
    }

    /// The same type in another build: renamed in Rust, same contents.
    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    #[serde(rename = "Toy")]
    struct ToyRenamed {
        cycle: u64,
        weights: Vec<f32>,
        mode: ToyMode,
    }

    impl Checkpointed for ToyRenamed {}

    /// A later build: one field more.
    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    #[serde(rename = "Toy")]
    struct ToyV2 {
        cycle: u64,
        weights: Vec<f32>,
        mode: ToyMode,
        seconds: f64,
    }

    impl Checkpointed for ToyV2 {
        const FORMAT_4_LAYOUT: Option<u32> = Some(0x9324_fe1b);
    }

    /// A later build: a field's type changed.
    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    #[serde(rename = "Toy")]
    struct ToyWide {
        cycle: u64,
        weights: Vec<f64>,
        mode: ToyMode,
    }

    impl Checkpointed for ToyWide {}

    /// A later build: the nested enum gained a variant after its last one.
    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    #[serde(rename = "Toy")]
    struct ToyMoreModes {
        cycle: u64,
        weights: Vec<f32>,
        mode: ToyModeMore,
    }

    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    #[serde(rename = "ToyMode")]
    enum ToyModeMore {
        Plain,
        Scaled(f32),
        Named { name: String, level: Option<u8> },
        Off,
    }

    impl Checkpointed for ToyMoreModes {}

    #[test]
    fn a_checkpoint_is_read_exactly_by_builds_whose_contents_are_its_own() {
        let v1 = ToyV1 {
            cycle: 7,
            weights: vec![0.5, -1.0],
            mode: ToyMode::Named {
                name: "x".into(),
                level: Some(3),
            },
        };
        let blob = encode_checkpoint(7, &v1);
        // The layout follows the serde contents: a Rust rename keeps it, a field more or a
        // field of another type changes it.
        assert_eq!(ToyV1::layout(), ToyRenamed::layout());
        assert_ne!(ToyV1::layout(), ToyV2::layout());
        assert_ne!(ToyV1::layout(), ToyWide::layout());
        let (v, back): (u64, ToyRenamed) = decode_checkpoint(&blob).unwrap();
        assert_eq!(
            (v, back.weights, back.mode),
            (7, v1.weights.clone(), v1.mode)
        );
        let e = decode_checkpoint::<ToyV2>(&blob).unwrap_err();
        assert_eq!(
            e,
            BlobError::Schema {
                found: ToyV1::layout(),
                expected: ToyV2::layout(),
                kind: BlobKind::Control
            }
        );
        assert!(e.to_string().starts_with("checkpoint layout "), "{e}");
        assert!(decode_checkpoint::<ToyWide>(&blob).is_err());
        // Every variant of the nested enum is in the layout, the last one too: a variant more
        // changes it.
        assert_ne!(ToyV1::layout(), ToyMoreModes::layout());
    }

    #[test]
    fn format_4_files_are_read_while_the_layout_is_the_one_they_had() {
        assert_eq!(
            ToyV1::FORMAT_4_LAYOUT,
            Some(ToyV1::layout()),
            "{:08x}",
            ToyV1::layout()
        );
        let old = ToyV1 {
            cycle: 1,
            weights: vec![2.0],
            mode: ToyMode::Plain,
        };
        let blob = encode_legacy_checkpoint(1, &old);
        let (_, back): (u64, ToyV1) = decode_checkpoint(&blob).unwrap();
        assert_eq!(back, old);
        // A later layout (ToyV2 claims format 4 had ToyV1's layout, which it no longer has).
        let e = decode_checkpoint::<ToyV2>(&blob).unwrap_err();
        assert!(
            matches!(
                e,
                BlobError::Schema {
                    found: LEGACY_CHECKPOINT_FORMAT,
                    ..
                }
            ),
            "{e}"
        );
        // A type format-4 files never held.
        assert!(decode_checkpoint::<ToyWide>(&blob).is_err());
    }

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
        other[4..8].copy_from_slice(&99u32.to_le_bytes());
        assert_eq!(
            decode::<GoalBook>(BlobKind::GoalBook, &other).unwrap_err(),
            BlobError::Schema {
                found: 99,
                expected: wire_schema_id() as u32,
                kind: BlobKind::GoalBook
            }
        );
        assert_eq!(
            decode::<GoalBook>(
                BlobKind::GoalBook,
                b"nonsense but long enough to pass the header"
            )
            .unwrap_err(),
            BlobError::BadMagic
        );
        // A role's line: damage is "corrupted", another build's contents are not.
        assert_eq!(
            BlobError::Checksum.unloadable("journal record"),
            "corrupted journal record: message checksum mismatch (corrupted)"
        );
        let layout = BlobError::Schema {
            found: 1,
            expected: 2,
            kind: BlobKind::Control,
        };
        assert_eq!(layout.unloadable("checkpoint"), layout.to_string());
        assert!(!layout.unloadable("checkpoint").contains("corrupted"));
    }

    #[test]
    fn run_ids_are_checked_and_names_follow_the_run_directory() {
        let d = tempfile::tempdir().unwrap();
        let (a, b) = (d.path().join("a"), d.path().join("b"));
        std::fs::create_dir_all(a.join("r")).unwrap();
        std::fs::create_dir_all(b.join("r")).unwrap();
        let s = Services::new("r", &a.join("r")).unwrap();
        assert_eq!(s.name("episodes"), "imagine/r/episodes");
        for bad in ["a/b", "", "-x", "--help"] {
            assert!(Services::new(bad, &a).is_err(), "{bad:?}");
        }
        // One id in two runs directories: two sets of names.
        let t = Services::new("r", &b.join("r")).unwrap();
        assert_ne!(s.shm_prefix(), t.shm_prefix());
        assert_ne!(s.ipc_root(), t.ipc_root());
        // The same directory however it is spelled.
        let u = Services::new("r", &a.join("../a/r")).unwrap();
        assert_eq!(s.shm_prefix(), u.shm_prefix());
        // A run directory not made yet has the names it will have.
        let v = Services::new("n", &a.join("n")).unwrap();
        std::fs::create_dir(a.join("n")).unwrap();
        assert_eq!(v, Services::new("n", &a.join("n")).unwrap());
        // Without even a parent there is nothing to name.
        assert!(Services::new("r", &a.join("absent/r")).is_err());
        // Socket paths stay short whatever the run id's and the directory's length.
        // (The runtime directory is at most 24 bytes, see `ipc::runtime_dir`.)
        assert!(s.ipc_root().len() + s.shm_prefix().len() <= 24 + 12 + 13);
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
    /// Epochs whose end-of-epoch work (the reward update when one is due) is done.
    pub epochs_done: u64,
    /// Free-running: the epoch whose reward update is running in the background, if one is.
    pub background_epoch: Option<u64>,
    /// Lock-step: for each slot of that cycle, the goals (catalog ids) the social partner's
    /// feedback lists the episode under in the modular buffer (empty when it was away).
    pub feedback: Vec<Vec<u16>>,
}

/// serde for bulk `Vec<f32>` (replay storage, states): written as one byte string (bincode: a
/// length and the raw little-endian bytes, via bytemuck) instead of element by element, so a
/// 400 MB replay checkpoint encodes and decodes at memory speed.
pub mod bulk_f32 {
    use serde::{Deserializer, Serializer, de};

    /// Serialise as bytes (`Vec<f32>` or `&[f32]` fields).
    pub fn serialize<S: Serializer, V: AsRef<[f32]>>(v: &V, s: S) -> Result<S::Ok, S::Error> {
        // The project runs on little-endian machines only (x86-64, aarch64); say so if not.
        const {
            assert!(
                cfg!(target_endian = "little"),
                "bulk_f32 assumes little-endian"
            )
        };
        s.serialize_bytes(bytemuck::cast_slice(v.as_ref()))
    }

    /// Deserialise from bytes (a length that is not a multiple of 4 is an error).
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        struct V;
        impl<'de> de::Visitor<'de> for V {
            type Value = Vec<f32>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte string of little-endian f32")
            }
            fn visit_bytes<E: de::Error>(self, b: &[u8]) -> Result<Vec<f32>, E> {
                if !b.len().is_multiple_of(4) {
                    return Err(E::custom(format!("{} bytes are not whole f32s", b.len())));
                }
                Ok(bytemuck::pod_collect_to_vec(b))
            }
            fn visit_byte_buf<E: de::Error>(self, b: Vec<u8>) -> Result<Vec<f32>, E> {
                self.visit_bytes(&b)
            }
        }
        d.deserialize_bytes(V)
    }
}

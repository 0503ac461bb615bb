//! Replay shards (spec §7.4): one per logical worker, FIFO in episodes, stored compactly, with
//! the per-goal episode lists of the "modular buffer" and the goal-uniform batch sampler.
//!
//! Storage. Within an episode the type one-hot and the RGB of each object never change, so they
//! are kept once (type index + 3 floats); per observation only the 15 dynamic floats are kept
//! (agent x, y, gripper; per object x, y, size, grasped). The 51 observations o_0 … o_T include
//! o_0, from which Δ = o_t − o_0 is rebuilt. Materialising s_t = [o_t, o_t − o_0] reproduces,
//! bit for bit, the 240-float state built in f32 from the episode's observations (static Δ
//! entries are x − x = +0.0). See `docs/replay_hindsight.md` for the byte counts.
//!
//! Episode indices are absolute (0, 1, 2, … since the shard was created); the slot of absolute
//! index e is e mod capacity, and e is valid while e ≥ stored − capacity.

use std::collections::VecDeque;

use imagine_common::wire::{Checkpointed, EMBED_DIM, EPISODE_OBS, EpisodeMsg, LayoutSamples};
use imagine_env::grammar::N_TYPES;
use imagine_env::playground::{
    ACTION_DIM, BODY_DIM, EPISODE_STEPS, N_OBJECTS, OBS_DIM, OFF_GRASPED, OFF_POS, OFF_RGB,
    OFF_SIZE, STATE_DIM, obj_offset,
};
use imagine_env::rng::Rng;
use serde::{Deserialize, Serialize};

/// Dynamic floats per observation: agent x, y, gripper + per object x, y, size, grasped.
pub const DYN_DIM: usize = BODY_DIM + 4 * N_OBJECTS;

/// Bytes one stored episode takes in a shard (excluding the modular lists).
pub const BYTES_PER_EPISODE: usize = EPISODE_OBS * DYN_DIM * 4 // dynamic part of o_0 … o_T
    + EPISODE_STEPS * ACTION_DIM * 4 // actions
    + EMBED_DIM * 4 // goal embedding
    + 4 // goal id
    + N_OBJECTS // type indices
    + N_OBJECTS * 3 * 4; // RGB

/// Bytes one entry of a modular list takes (an absolute episode index).
pub const BYTES_PER_LIST_ENTRY: usize = 8;

/// A stored episode that does not have the observation layout the compact format relies on.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// Object `object`'s type block is not an exact one-hot at observation `t`.
    #[error("object {object} has no exact type one-hot at o_{t}")]
    NotOneHot {
        /// Observation index.
        t: usize,
        /// Object index.
        object: usize,
    },
    /// A static feature (type or RGB) changed within the episode.
    #[error("object {object}'s type or RGB changed at o_{t}")]
    StaticChanged {
        /// Observation index.
        t: usize,
        /// Object index.
        object: usize,
    },
    /// A checkpoint blob does not decode.
    #[error("replay checkpoint does not decode: {0}")]
    Decode(String),
}

/// One sampled transition: where it lives and which goal it is trained with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TransitionRef {
    /// Shard (logical worker) index.
    pub shard: u16,
    /// Absolute episode index in that shard.
    pub episode: u64,
    /// Step t ∈ [0, 49]: the transition is (s_t, a_t, s_{t+1}).
    pub t: u8,
    /// Goal id: the episode's stored goal as sampled, or the relabelled goal after hindsight.
    pub goal_id: i32,
    /// True: the goal embedding is the one stored with the episode (original goal, possibly
    /// stale); false: the goal's current cached embedding (relabelled).
    pub use_stored_embedding: bool,
}

/// A replay shard: a FIFO ring of compact episodes plus the modular buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayShard {
    capacity: usize,
    /// Episodes ever stored (the next absolute index).
    stored: u64,
    types: Vec<[u8; N_OBJECTS]>,
    rgb: Vec<[f32; 3 * N_OBJECTS]>,
    /// Per slot: EPISODE_OBS × DYN_DIM.
    dynamic: Vec<f32>,
    /// Per slot: EPISODE_STEPS × ACTION_DIM.
    actions: Vec<f32>,
    /// Per slot: EMBED_DIM.
    embeddings: Vec<f32>,
    goal_ids: Vec<i32>,
    /// Modular buffer: per goal id, the absolute indices of the episodes whose final state
    /// satisfies it, ascending (duplicates allowed). Evicted entries are popped from the front.
    lists: Vec<VecDeque<u64>>,
}

impl ReplayShard {
    /// An empty shard holding at most `capacity` episodes. The episode storage is reserved
    /// exactly up front (virtual memory; pages are touched only as episodes arrive).
    pub fn new(capacity: usize) -> ReplayShard {
        assert!(capacity > 0, "replay capacity must be positive");
        ReplayShard {
            capacity,
            stored: 0,
            types: Vec::with_capacity(capacity),
            rgb: Vec::with_capacity(capacity),
            dynamic: Vec::with_capacity(capacity * EPISODE_OBS * DYN_DIM),
            actions: Vec::with_capacity(capacity * EPISODE_STEPS * ACTION_DIM),
            embeddings: Vec::with_capacity(capacity * EMBED_DIM),
            goal_ids: Vec::with_capacity(capacity),
            lists: Vec::new(),
        }
    }

    /// Capacity in episodes.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Episodes currently held.
    pub fn len(&self) -> usize {
        (self.stored as usize).min(self.capacity)
    }

    /// Whether no episode is held.
    pub fn is_empty(&self) -> bool {
        self.stored == 0
    }

    /// Oldest absolute index still held.
    pub fn oldest(&self) -> u64 {
        self.stored.saturating_sub(self.capacity as u64)
    }

    /// Whether absolute index `episode` is held.
    pub fn contains(&self, episode: u64) -> bool {
        episode >= self.oldest() && episode < self.stored
    }

    #[inline]
    fn slot(&self, episode: u64) -> usize {
        debug_assert!(self.contains(episode), "episode {episode} not held");
        (episode % self.capacity as u64) as usize
    }

    /// Store an episode and list it under `reached` goal ids (duplicates are kept, as in the
    /// code). Returns its absolute index. Evicts the oldest episode when full and drops it from
    /// every goal list.
    pub fn add_episode(&mut self, msg: &EpisodeMsg, reached: &[u32]) -> Result<u64, ReplayError> {
        let (types, rgb) = statics(msg)?;

        let episode = self.stored;
        let full = self.stored as usize >= self.capacity;
        let slot = (episode % self.capacity as u64) as usize;
        let dyn_len = EPISODE_OBS * DYN_DIM;
        let act_len = EPISODE_STEPS * ACTION_DIM;
        if !full {
            self.types.push(types);
            self.rgb.push(rgb);
            self.dynamic.resize(self.dynamic.len() + dyn_len, 0.0);
            self.actions.resize(self.actions.len() + act_len, 0.0);
            self.embeddings
                .resize(self.embeddings.len() + EMBED_DIM, 0.0);
            self.goal_ids.push(msg.goal_id);
        } else {
            self.types[slot] = types;
            self.rgb[slot] = rgb;
            self.goal_ids[slot] = msg.goal_id;
        }
        let d = &mut self.dynamic[slot * dyn_len..(slot + 1) * dyn_len];
        for (t, o) in msg.observations.iter().enumerate() {
            let row = &mut d[t * DYN_DIM..(t + 1) * DYN_DIM];
            row[..BODY_DIM].copy_from_slice(&o[..BODY_DIM]);
            for i in 0..N_OBJECTS {
                let b = obj_offset(i);
                let r = &mut row[BODY_DIM + 4 * i..BODY_DIM + 4 * i + 4];
                r[0] = o[b + OFF_POS];
                r[1] = o[b + OFF_POS + 1];
                r[2] = o[b + OFF_SIZE];
                r[3] = o[b + OFF_GRASPED];
            }
        }
        let a = &mut self.actions[slot * act_len..(slot + 1) * act_len];
        for (t, act) in msg.actions.iter().enumerate() {
            a[t * ACTION_DIM..(t + 1) * ACTION_DIM].copy_from_slice(act);
        }
        self.embeddings[slot * EMBED_DIM..(slot + 1) * EMBED_DIM]
            .copy_from_slice(&msg.goal_embedding);
        self.stored += 1;

        if full {
            let oldest = self.oldest();
            for list in &mut self.lists {
                while list.front().is_some_and(|&e| e < oldest) {
                    list.pop_front();
                }
            }
        }
        for &g in reached {
            let g = g as usize;
            if g >= self.lists.len() {
                self.lists.resize_with(g + 1, VecDeque::new);
            }
            self.lists[g].push_back(episode);
        }
        Ok(episode)
    }

    /// The stored goal id of an episode.
    pub fn goal_id(&self, episode: u64) -> i32 {
        self.goal_ids[self.slot(episode)]
    }

    /// The stored goal embedding of an episode.
    pub fn goal_embedding(&self, episode: u64) -> &[f32] {
        let s = self.slot(episode);
        &self.embeddings[s * EMBED_DIM..(s + 1) * EMBED_DIM]
    }

    /// The stored (noisy, unclipped) action a_t.
    pub fn action(&self, episode: u64, t: usize) -> &[f32] {
        let s = self.slot(episode);
        let base = s * EPISODE_STEPS * ACTION_DIM + t * ACTION_DIM;
        &self.actions[base..base + ACTION_DIM]
    }

    /// The episodes listed under goal `goal` (ascending absolute indices, duplicates kept).
    pub fn goal_list(&self, goal: u32) -> impl ExactSizeIterator<Item = u64> + '_ {
        self.lists
            .get(goal as usize)
            .map(|l| l.iter())
            .unwrap_or_default()
            .copied()
    }

    /// Ids of the goals whose list is non-empty, ascending.
    pub fn non_empty_goals(&self) -> Vec<u32> {
        (0..self.lists.len() as u32)
            .filter(|&g| !self.lists[g as usize].is_empty())
            .collect()
    }

    /// Write o_t (120 floats) into `out`.
    #[inline]
    pub fn write_observation(&self, episode: u64, t: usize, out: &mut [f32]) {
        let s = self.slot(episode);
        let d = &self.dynamic[(s * EPISODE_OBS + t) * DYN_DIM..(s * EPISODE_OBS + t + 1) * DYN_DIM];
        let out = &mut out[..OBS_DIM];
        out.fill(0.0);
        out[..BODY_DIM].copy_from_slice(&d[..BODY_DIM]);
        let types = &self.types[s];
        let rgb = &self.rgb[s];
        for i in 0..N_OBJECTS {
            let b = obj_offset(i);
            let r = &d[BODY_DIM + 4 * i..BODY_DIM + 4 * i + 4];
            out[b + types[i] as usize] = 1.0;
            out[b + OFF_POS] = r[0];
            out[b + OFF_POS + 1] = r[1];
            out[b + OFF_SIZE] = r[2];
            out[b + OFF_RGB..b + OFF_RGB + 3].copy_from_slice(&rgb[3 * i..3 * i + 3]);
            out[b + OFF_GRASPED] = r[3];
        }
    }

    /// Write s_t = [o_t, o_t − o_0] (240 floats) into `out`; t ∈ [0, 50].
    #[inline]
    pub fn write_state(&self, episode: u64, t: usize, out: &mut [f32]) {
        debug_assert!(t < EPISODE_OBS);
        let s = self.slot(episode);
        let base = s * EPISODE_OBS * DYN_DIM;
        let d = &self.dynamic[base + t * DYN_DIM..base + (t + 1) * DYN_DIM];
        let d0 = &self.dynamic[base..base + DYN_DIM];
        let out = &mut out[..STATE_DIM];
        self.write_observation(episode, t, &mut out[..OBS_DIM]);
        let delta = &mut out[OBS_DIM..];
        delta.fill(0.0);
        for k in 0..BODY_DIM {
            delta[k] = d[k] - d0[k];
        }
        for i in 0..N_OBJECTS {
            let b = obj_offset(i);
            let j = BODY_DIM + 4 * i;
            delta[b + OFF_POS] = d[j] - d0[j];
            delta[b + OFF_POS + 1] = d[j + 1] - d0[j + 1];
            delta[b + OFF_SIZE] = d[j + 2] - d0[j + 2];
            delta[b + OFF_GRASPED] = d[j + 3] - d0[j + 3];
        }
    }

    /// Sample a batch (spec §7.4 step 1): `batch` picks of a goal list uniformly (with
    /// replacement) among the non-empty ones, each followed by a uniform episode of that list;
    /// if every list is empty, `batch` uniform episodes of the shard. The episode indices are
    /// shuffled, then t ∈ [0, 49] is drawn for each. The refs carry the stored goal and
    /// `use_stored_embedding = true`. An empty shard gives an empty batch.
    pub fn sample(&self, shard: u16, batch: usize, rng: &mut Rng) -> Vec<TransitionRef> {
        let mut out = Vec::with_capacity(batch);
        self.sample_into(shard, batch, rng, &mut out);
        out
    }

    /// [`ReplayShard::sample`] into a reused vector (cleared first).
    pub fn sample_into(
        &self,
        shard: u16,
        batch: usize,
        rng: &mut Rng,
        out: &mut Vec<TransitionRef>,
    ) {
        out.clear();
        if self.is_empty() {
            return;
        }
        let mut episodes: Vec<u64> = Vec::with_capacity(batch);
        let non_empty: Vec<&VecDeque<u64>> = self.lists.iter().filter(|l| !l.is_empty()).collect();
        if non_empty.is_empty() {
            let oldest = self.oldest();
            let n = self.len();
            episodes.extend((0..batch).map(|_| oldest + rng.below(n) as u64));
        } else {
            for _ in 0..batch {
                let list = non_empty[rng.below(non_empty.len())];
                episodes.push(list[rng.below(list.len())]);
            }
        }
        rng.shuffle(&mut episodes);
        out.extend(episodes.into_iter().map(|episode| TransitionRef {
            shard,
            episode,
            t: rng.below(EPISODE_STEPS) as u8,
            goal_id: self.goal_id(episode),
            use_stored_embedding: true,
        }));
    }

    /// Bytes held by the episode storage and the lists (allocated capacity of the episode
    /// arrays, which are reserved exactly, plus the list entries).
    pub fn heap_bytes(&self) -> usize {
        self.types.capacity() * N_OBJECTS
            + self.rgb.capacity() * 3 * N_OBJECTS * 4
            + self.dynamic.capacity() * 4
            + self.actions.capacity() * 4
            + self.embeddings.capacity() * 4
            + self.goal_ids.capacity() * 4
            + self
                .lists
                .iter()
                .map(|l| l.capacity() * BYTES_PER_LIST_ENTRY)
                .sum::<usize>()
    }

    /// Serialise the shard for a checkpoint: serde through the checked blob of
    /// `imagine_common::wire` (magic, schema, checksum), the bulk arrays as raw bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        imagine_common::wire::encode_checkpoint(self.stored, self)
    }

    /// Read a shard written by [`ReplayShard::to_bytes`]; corruption, truncation and a shard
    /// whose contents break the storage invariants are errors.
    pub fn from_bytes(bytes: &[u8]) -> Result<ReplayShard, ReplayError> {
        let (_, shard): (u64, ReplayShard) = imagine_common::wire::decode_checkpoint(bytes)
            .map_err(|e| ReplayError::Decode(e.to_string()))?;
        Ok(shard)
    }

    /// Check what a decoded shard must satisfy: lengths consistent with `stored` and the
    /// capacity, type indices in range, list entries held and ascending.
    fn validate(self) -> Result<ReplayShard, String> {
        if self.capacity == 0 {
            return Err("zero capacity".into());
        }
        let n = self.len();
        let lengths = [
            (self.types.len(), n, "types"),
            (self.rgb.len(), n, "rgb"),
            (
                self.dynamic.len(),
                n * EPISODE_OBS * DYN_DIM,
                "observations",
            ),
            (
                self.actions.len(),
                n * EPISODE_STEPS * ACTION_DIM,
                "actions",
            ),
            (self.embeddings.len(), n * EMBED_DIM, "embeddings"),
            (self.goal_ids.len(), n, "goal ids"),
        ];
        for (got, want, what) in lengths {
            if got != want {
                return Err(format!(
                    "{what}: {got} values for {n} episodes, {want} expected"
                ));
            }
        }
        if self.types.iter().flatten().any(|&t| t as usize >= N_TYPES) {
            return Err("type index out of range".into());
        }
        let oldest = self.oldest();
        for l in &self.lists {
            let sorted = l.iter().zip(l.iter().skip(1)).all(|(a, b)| a <= b);
            if !sorted || l.iter().any(|&e| e < oldest || e >= self.stored) {
                return Err("list entry out of range or out of order".into());
            }
        }
        Ok(self)
    }
}

/// The serialised form of a shard, borrowed on the way out ([`ShardData`] is the same layout,
/// owned, on the way in), so a checkpoint does not copy the replay first.
#[derive(Serialize)]
// The name the owned form deserialises under, so a shard traced through `Serialize` is the
// sample [`ShardData`]'s layout trace needs (`Checkpointed::layout_samples`).
#[serde(rename = "ShardData")]
struct ShardRef<'a> {
    capacity: usize,
    stored: u64,
    types: &'a [[u8; N_OBJECTS]],
    rgb: &'a [[f32; 3 * N_OBJECTS]],
    #[serde(with = "imagine_common::wire::bulk_f32")]
    dynamic: &'a [f32],
    #[serde(with = "imagine_common::wire::bulk_f32")]
    actions: &'a [f32],
    #[serde(with = "imagine_common::wire::bulk_f32")]
    embeddings: &'a [f32],
    goal_ids: &'a [i32],
    lists: &'a [VecDeque<u64>],
}

/// [`ShardRef`], owned (the episode arrays get their full capacity reserved again after
/// decoding, so a restored shard grows exactly like a fresh one).
#[derive(Deserialize)]
struct ShardData {
    capacity: usize,
    stored: u64,
    types: Vec<[u8; N_OBJECTS]>,
    rgb: Vec<[f32; 3 * N_OBJECTS]>,
    #[serde(with = "imagine_common::wire::bulk_f32")]
    dynamic: Vec<f32>,
    #[serde(with = "imagine_common::wire::bulk_f32")]
    actions: Vec<f32>,
    #[serde(with = "imagine_common::wire::bulk_f32")]
    embeddings: Vec<f32>,
    goal_ids: Vec<i32>,
    lists: Vec<VecDeque<u64>>,
}

impl Checkpointed for ReplayShard {
    const FORMAT_4_LAYOUT: Option<u32> = Some(0x5169_e5c7);
    /// A shard's deserialisation checks its invariants, which the trace's made-up values
    /// break: a valid shard of one episode (every array non-empty, so the trace sees the
    /// element types) is the sample.
    fn layout_samples(s: &mut LayoutSamples) {
        s.add(&ReplayShard {
            capacity: 1,
            stored: 1,
            types: vec![[0; N_OBJECTS]],
            rgb: vec![[0.0; 3 * N_OBJECTS]],
            dynamic: vec![0.0; EPISODE_OBS * DYN_DIM],
            actions: vec![0.0; EPISODE_STEPS * ACTION_DIM],
            embeddings: vec![0.0; EMBED_DIM],
            goal_ids: vec![0],
            lists: vec![VecDeque::from([0])],
        });
    }
}

impl Serialize for ReplayShard {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        ShardRef {
            capacity: self.capacity,
            stored: self.stored,
            types: &self.types,
            rgb: &self.rgb,
            dynamic: &self.dynamic,
            actions: &self.actions,
            embeddings: &self.embeddings,
            goal_ids: &self.goal_ids,
            lists: &self.lists,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for ReplayShard {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<ReplayShard, D::Error> {
        let x = ShardData::deserialize(d)?;
        let mut shard = ReplayShard {
            capacity: x.capacity,
            stored: x.stored,
            types: x.types,
            rgb: x.rgb,
            dynamic: x.dynamic,
            actions: x.actions,
            embeddings: x.embeddings,
            goal_ids: x.goal_ids,
            lists: x.lists,
        }
        .validate()
        .map_err(serde::de::Error::custom)?;
        let spare = shard.capacity.saturating_sub(shard.len());
        shard.types.reserve_exact(spare);
        shard.rgb.reserve_exact(spare);
        shard.dynamic.reserve_exact(spare * EPISODE_OBS * DYN_DIM);
        shard
            .actions
            .reserve_exact(spare * EPISODE_STEPS * ACTION_DIM);
        shard.embeddings.reserve_exact(spare * EMBED_DIM);
        shard.goal_ids.reserve_exact(spare);
        Ok(shard)
    }
}

/// The static features of an episode (type index and RGB per object, from o_0), checked to be
/// an exact one-hot and constant over the episode, as the compact storage requires. The learner
/// checks every received episode with it before storing.
pub fn statics(msg: &EpisodeMsg) -> Result<([u8; N_OBJECTS], [f32; 3 * N_OBJECTS]), ReplayError> {
    let mut types = [0u8; N_OBJECTS];
    let mut rgb = [0f32; 3 * N_OBJECTS];
    let o0 = &msg.observations[0];
    for i in 0..N_OBJECTS {
        let b = obj_offset(i);
        let hot = &o0[b..b + N_TYPES];
        let mut idx = None;
        for (k, &v) in hot.iter().enumerate() {
            if v.to_bits() == 1f32.to_bits() && idx.is_none() {
                idx = Some(k);
            } else if v.to_bits() != 0f32.to_bits() {
                return Err(ReplayError::NotOneHot { t: 0, object: i });
            }
        }
        types[i] = idx.ok_or(ReplayError::NotOneHot { t: 0, object: i })? as u8;
        rgb[3 * i..3 * i + 3].copy_from_slice(&o0[b + OFF_RGB..b + OFF_RGB + 3]);
    }
    for (t, o) in msg.observations.iter().enumerate().skip(1) {
        for i in 0..N_OBJECTS {
            let b = obj_offset(i);
            let same = o[b..b + N_TYPES]
                .iter()
                .zip(&o0[b..b + N_TYPES])
                .chain(
                    o[b + OFF_RGB..b + OFF_RGB + 3]
                        .iter()
                        .zip(&rgb[3 * i..3 * i + 3]),
                )
                .all(|(a, c)| a.to_bits() == c.to_bits());
            if !same {
                return Err(ReplayError::StaticChanged { t, object: i });
            }
        }
    }
    Ok((types, rgb))
}

/// Why an episode cannot be stored, if it cannot ([`statics`]).
pub fn storable(msg: &EpisodeMsg) -> Option<String> {
    statics(msg).err().map(|e| e.to_string())
}

/// Build s_t = [o_t, o_t − o_0] in f32 straight from an episode message (the reference the
/// compact storage must reproduce; also s_T for the acceptance tests before storing).
pub fn state_from_msg(msg: &EpisodeMsg, t: usize, out: &mut [f32]) {
    imagine_env::state::write(&msg.observations[t], &msg.observations[0], out, |x| x);
}

/// Materialise a batch of transitions from the shards: row i of `s` (240), `a` (3) and `s_next`
/// (240) get s_t, a_t and s_{t+1} of `refs[i]`. No allocation.
pub fn materialise(
    shards: &[ReplayShard],
    refs: &[TransitionRef],
    s: &mut [f32],
    a: &mut [f32],
    s_next: &mut [f32],
) {
    assert!(s.len() >= refs.len() * STATE_DIM && s_next.len() >= refs.len() * STATE_DIM);
    assert!(a.len() >= refs.len() * ACTION_DIM);
    for (i, r) in refs.iter().enumerate() {
        let sh = &shards[r.shard as usize];
        let t = r.t as usize;
        sh.write_state(r.episode, t, &mut s[i * STATE_DIM..(i + 1) * STATE_DIM]);
        sh.write_state(
            r.episode,
            t + 1,
            &mut s_next[i * STATE_DIM..(i + 1) * STATE_DIM],
        );
        a[i * ACTION_DIM..(i + 1) * ACTION_DIM].copy_from_slice(sh.action(r.episode, t));
    }
}

/// Materialise only the states s_{t + offset} (offset 0: s_t, 1: s_{t+1}) of a batch.
pub fn materialise_states(
    shards: &[ReplayShard],
    refs: &[TransitionRef],
    offset: usize,
    s: &mut [f32],
) {
    assert!(offset <= 1 && s.len() >= refs.len() * STATE_DIM);
    for (i, r) in refs.iter().enumerate() {
        shards[r.shard as usize].write_state(
            r.episode,
            r.t as usize + offset,
            &mut s[i * STATE_DIM..(i + 1) * STATE_DIM],
        );
    }
}

/// Total heap bytes of a full paper run, estimated from the layout: `shards` shards each
/// holding `episodes_per_shard` episodes (storage reserved for `capacity`) listed under
/// `lists_per_episode` goals on average.
pub fn estimated_run_bytes(
    shards: usize,
    capacity: usize,
    episodes_per_shard: usize,
    lists_per_episode: usize,
) -> usize {
    shards
        * (capacity.max(episodes_per_shard) * BYTES_PER_EPISODE
            + episodes_per_shard * lists_per_episode * BYTES_PER_LIST_ENTRY)
}

/// `n` real Playground episodes toward train goals with heavy noise (Gaussian 0.5, random 0.3)
/// and zero actions from the policy, as messages: realistic replay content for benchmarks.
pub fn noisy_playground_episodes(n: usize) -> Vec<Box<EpisodeMsg>> {
    use imagine_env::rollout::{EpisodeSpec, Noise, run_batch};
    let zero = vec![0.0f32; imagine_common::wire::EMBED_DIM];
    let goals = imagine_env::grammar::catalog().train();
    let noise = Noise {
        gaussian: 0.5,
        random: 0.3,
    };
    let specs: Vec<EpisodeSpec> = (0..n)
        .map(|k| EpisodeSpec::seeded(&goals[k % goals.len()], &zero, k as u64, Some(noise)))
        .collect();
    run_batch(specs, |_, _, n| vec![0.0; n * 3])
        .iter()
        .map(|r| {
            let mut m = Box::new(EpisodeMsg::zeroed());
            m.set_episode(r);
            m
        })
        .collect()
}

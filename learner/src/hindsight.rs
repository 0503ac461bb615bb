//! Reward-guided goal substitution (spec §7.5), the imagined-goal acceptance on s_T (§7.4 (b))
//! and the SP-unavailable "goals reached" branch (§2.4).
//!
//! The learned reward network is owned by the caller. Everything here asks it questions through
//! one batched [`ScoreQuery`] (a set of states, a set of goal embeddings, and the (state, goal)
//! pairs to score) answered by a [`RewardScorer`]. A hindsight batch is ONE query: the 256 × k
//! candidate pairs plus one pair per transition for its original goal (needed by the fill rule).
//! [`HindsightPlan`] splits the work in two so that a caller can also merge the queries of
//! several workers into a single network call.

use imagine_common::config::{HindsightConfig, HindsightState, RandomGoalScoring};
use imagine_common::wire::{EMBED_DIM, EpisodeMsg, GoalBook, RANDOM_GOAL};
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;

use crate::ddpg::BatchMut;
use crate::replay::{ReplayShard, TransitionRef, materialise, materialise_states, state_from_msg};

/// The goal memory as the replay side needs it: every goal's current cached embedding (index =
/// goal id, in order of discovery) and the known (non-imagined) / imagined id lists.
#[derive(Clone, Debug, Default)]
pub struct GoalMemory<'a> {
    embeddings: Vec<&'a [f32]>,
    known: Vec<u32>,
    imagined: Vec<u32>,
}

impl<'a> GoalMemory<'a> {
    /// From per-goal embeddings (index = id) and imagined flags.
    pub fn new(embeddings: Vec<&'a [f32]>, imagined: &[bool]) -> GoalMemory<'a> {
        assert_eq!(embeddings.len(), imagined.len());
        assert!(embeddings.iter().all(|e| e.len() == EMBED_DIM));
        let ids = 0..embeddings.len() as u32;
        GoalMemory {
            known: ids.clone().filter(|&g| !imagined[g as usize]).collect(),
            imagined: ids.filter(|&g| imagined[g as usize]).collect(),
            embeddings,
        }
    }

    /// From the goal book (ids must equal their index, as the book guarantees).
    pub fn from_book(book: &'a GoalBook) -> GoalMemory<'a> {
        for (i, g) in book.goals.iter().enumerate() {
            assert_eq!(g.id as usize, i, "goal book ids must be their index");
        }
        let emb = book.goals.iter().map(|g| g.embedding.as_slice()).collect();
        let imagined: Vec<bool> = book.goals.iter().map(|g| g.imagined).collect();
        GoalMemory::new(emb, &imagined)
    }

    /// Goals in memory, imagined included.
    pub fn len(&self) -> usize {
        self.embeddings.len()
    }

    /// Whether no goal is known.
    pub fn is_empty(&self) -> bool {
        self.embeddings.is_empty()
    }

    /// Known (non-imagined) goal ids, ascending.
    pub fn known(&self) -> &[u32] {
        &self.known
    }

    /// Imagined goal ids, ascending.
    pub fn imagined(&self) -> &[u32] {
        &self.imagined
    }

    /// Current cached embedding of goal `id`.
    pub fn embedding(&self, id: u32) -> &'a [f32] {
        self.embeddings[id as usize]
    }
}

/// One batched question to the learned reward function.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScoreQuery {
    /// n_states × STATE_DIM, row-major (full states [o, o − o_0]).
    pub states: Vec<f32>,
    /// n_goals × EMBED_DIM, row-major (goal embeddings).
    pub goals: Vec<f32>,
    /// (state row, goal row) pairs to score.
    pub pairs: Vec<(u32, u32)>,
}

impl ScoreQuery {
    /// Number of state rows.
    pub fn n_states(&self) -> usize {
        self.states.len() / STATE_DIM
    }
    /// Number of goal rows.
    pub fn n_goals(&self) -> usize {
        self.goals.len() / EMBED_DIM
    }
    /// State row `i`.
    pub fn state(&self, i: usize) -> &[f32] {
        &self.states[i * STATE_DIM..(i + 1) * STATE_DIM]
    }
    /// Goal row `j`.
    pub fn goal(&self, j: usize) -> &[f32] {
        &self.goals[j * EMBED_DIM..(j + 1) * EMBED_DIM]
    }
    fn push_goal(&mut self, e: &[f32]) -> u32 {
        let row = self.n_goals() as u32;
        self.goals.extend_from_slice(e);
        row
    }
}

/// The learned reward function, batched: `out[p]` = true iff the binary learned reward says
/// goal row `pairs[p].1` is satisfied in state row `pairs[p].0` (RL reward 0; false = −1).
/// `out.len() == query.pairs.len()`. Called once per hindsight batch / per acceptance test.
pub trait RewardScorer {
    /// Score every pair of `query` into `out`.
    fn score(&mut self, query: &ScoreQuery, out: &mut [bool]);
}

impl<F: FnMut(&ScoreQuery, &mut [bool])> RewardScorer for F {
    fn score(&mut self, query: &ScoreQuery, out: &mut [bool]) {
        self(query, out)
    }
}

/// `min(max, ids.len())` ids drawn uniformly without replacement, in draw order.
pub fn sample_goals(ids: &[u32], max: usize, rng: &mut Rng) -> Vec<u32> {
    rng.sample_indices(ids.len(), max.min(ids.len()))
        .into_iter()
        .map(|i| ids[i])
        .collect()
}

/// The batch's candidate goal list (§7.5 step 1): n = min(max, goals in memory); after the
/// onset m = min(⌊p_imagined · n⌋, #imagined) imagined ids without replacement (code: p = 0.5),
/// then min(n − m, #known) known ids without replacement (so the list can be shorter than n);
/// before it m = 0.
pub fn candidate_goals(
    memory: &GoalMemory,
    imagination_active: bool,
    cfg: &HindsightConfig,
    rng: &mut Rng,
) -> Vec<u32> {
    let n = cfg.candidates.min(memory.len());
    let m = if imagination_active {
        ((cfg.p_imagined * n as f64).floor() as usize).min(memory.imagined().len())
    } else {
        0
    };
    let mut c = sample_goals(memory.imagined(), m, rng);
    c.extend(sample_goals(memory.known(), n - m, rng));
    c
}

/// How a transition of a relabelled batch got its goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Label {
    /// Relabelled with a candidate the learned reward accepts (reward 0).
    Positive,
    /// Relabelled with a candidate the learned reward rejects (reward −1).
    Negative,
    /// Original goal and stored embedding, reward = learned reward with that goal (fill rule).
    Original,
}

/// One transition of a relabelled batch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relabelled {
    /// The transition with its final goal (`goal_id`, `use_stored_embedding`).
    pub transition: TransitionRef,
    /// Index in the sampled batch it comes from.
    pub batch_index: u16,
    /// 0 or −1.
    pub reward: f32,
    /// How its goal was chosen.
    pub label: Label,
}

/// The output of hindsight: the training batch (shuffled) and its statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct RelabelledBatch {
    /// Transitions, as many as the sampled batch, shuffled.
    pub transitions: Vec<Relabelled>,
    /// The candidate goal ids used.
    pub candidates: Vec<u32>,
    /// Positives found (at most ⌊ratio · batch⌋).
    pub n_positive: usize,
    /// Negatives found.
    pub n_negative: usize,
    /// Transitions kept with their original goal.
    pub n_original: usize,
}

impl RelabelledBatch {
    /// The `pos_rew_ratio` metric: positives / batch size.
    pub fn positive_ratio(&self) -> f64 {
        if self.transitions.is_empty() {
            0.0
        } else {
            self.n_positive as f64 / self.transitions.len() as f64
        }
    }
}

/// A hindsight batch between building its score query and reading the scores.
#[derive(Clone, Debug)]
pub struct HindsightPlan {
    batch: Vec<TransitionRef>,
    candidates: Vec<u32>,
    query: ScoreQuery,
}

impl HindsightPlan {
    /// Draw the candidates and build the query: states = the batch's s_t (or s_{t+1}); goal
    /// rows = the k candidates, then the embeddings scoring the original goals (current cached
    /// embedding for ids ≥ 0, see [`RandomGoalScoring`] for −1), deduplicated by goal id;
    /// pairs = (i, j) for every transition i and candidate j (row-major, n·k pairs), then
    /// (i, original row of i) for every i.
    pub fn new(
        shards: &[ReplayShard],
        batch: &[TransitionRef],
        memory: &GoalMemory,
        imagination_active: bool,
        cfg: &HindsightConfig,
        rng: &mut Rng,
    ) -> HindsightPlan {
        let candidates = candidate_goals(memory, imagination_active, cfg, rng);
        let n = batch.len();
        let k = candidates.len();
        let mut q = ScoreQuery {
            states: vec![0.0; n * STATE_DIM],
            goals: Vec::with_capacity((k + 8) * EMBED_DIM),
            pairs: Vec::with_capacity(n * (k + 1)),
        };
        let offset = match cfg.score_state {
            HindsightState::Before => 0,
            HindsightState::After => 1,
        };
        materialise_states(shards, batch, offset, &mut q.states);
        let mut row_of_id = vec![u32::MAX; memory.len()];
        for &c in &candidates {
            row_of_id[c as usize] = q.push_goal(memory.embedding(c));
        }
        for i in 0..n as u32 {
            for j in 0..k as u32 {
                q.pairs.push((i, j));
            }
        }
        for (i, tr) in batch.iter().enumerate() {
            let id = match (tr.goal_id, cfg.random_goal) {
                (g, _) if g >= 0 && (g as usize) < memory.len() => Some(g as u32),
                (RANDOM_GOAL, RandomGoalScoring::LastCached) if !memory.is_empty() => {
                    Some(memory.len() as u32 - 1)
                }
                _ => None,
            };
            let row = match id {
                Some(g) => {
                    if row_of_id[g as usize] == u32::MAX {
                        row_of_id[g as usize] = q.push_goal(memory.embedding(g));
                    }
                    row_of_id[g as usize]
                }
                None => q.push_goal(shards[tr.shard as usize].goal_embedding(tr.episode)),
            };
            q.pairs.push((i as u32, row));
        }
        HindsightPlan {
            batch: batch.to_vec(),
            candidates,
            query: q,
        }
    }

    /// The query to score (one network call).
    pub fn query(&self) -> &ScoreQuery {
        &self.query
    }

    /// The candidate goal ids (goal rows 0 … k − 1 of the query).
    pub fn candidates(&self) -> &[u32] {
        &self.candidates
    }

    /// Apply §7.5 steps 3–6 to the scores of [`HindsightPlan::query`].
    pub fn finish(&self, scores: &[bool], cfg: &HindsightConfig, rng: &mut Rng) -> RelabelledBatch {
        let n = self.batch.len();
        let k = self.candidates.len();
        assert_eq!(scores.len(), self.query.pairs.len(), "one score per pair");
        let matrix = &scores[..n * k];
        let original = &scores[n * k..];
        let row = |i: usize| &matrix[i * k..(i + 1) * k];
        let max_pos = ((cfg.positive_ratio * n as f64).floor() as usize).min(n);
        let mut out: Vec<Relabelled> = Vec::with_capacity(n);
        let mut used_pos = vec![false; n];
        let mut used_neg = vec![false; n];
        let relabel = |i: usize, want: bool, rng: &mut Rng| -> Option<u32> {
            let r = row(i);
            let count = r.iter().filter(|&&s| s == want).count();
            if count == 0 {
                return None;
            }
            let pick = rng.below(count);
            let j = r
                .iter()
                .enumerate()
                .filter(|&(_, &s)| s == want)
                .nth(pick)
                .map(|(j, _)| j)
                .expect("pick < count");
            Some(self.candidates[j])
        };
        let make = |i: usize, goal: u32, label: Label| Relabelled {
            transition: TransitionRef {
                goal_id: goal as i32,
                use_stored_embedding: false,
                ..self.batch[i]
            },
            batch_index: i as u16,
            reward: if label == Label::Positive { 0.0 } else { -1.0 },
            label,
        };
        // Step 3: positives, greedy in batch order.
        for (i, used) in used_pos.iter_mut().enumerate() {
            if out.len() >= max_pos {
                break;
            }
            if let Some(g) = relabel(i, true, rng) {
                out.push(make(i, g, Label::Positive));
                *used = true;
            }
        }
        let n_positive = out.len();
        // Step 4: negatives, non-positive transitions first, then the positive ones.
        let want_neg = n - n_positive;
        let order = (0..n)
            .filter(|&i| !used_pos[i])
            .chain((0..n).filter(|&i| used_pos[i]));
        let mut n_negative = 0;
        for i in order {
            if n_negative >= want_neg {
                break;
            }
            if let Some(g) = relabel(i, false, rng) {
                out.push(make(i, g, Label::Negative));
                used_neg[i] = true;
                n_negative += 1;
            }
        }
        // Step 5: fill with original goals, unused transitions first, then uniform draws.
        let keep = |i: usize| Relabelled {
            transition: self.batch[i],
            batch_index: i as u16,
            reward: if original[i] { 0.0 } else { -1.0 },
            label: Label::Original,
        };
        let mut n_original = 0;
        for i in 0..n {
            if out.len() >= n {
                break;
            }
            if !used_pos[i] && !used_neg[i] {
                out.push(keep(i));
                n_original += 1;
            }
        }
        while out.len() < n {
            out.push(keep(rng.below(n)));
            n_original += 1;
        }
        // Step 6: shuffle.
        rng.shuffle(&mut out);
        RelabelledBatch {
            transitions: out,
            candidates: self.candidates.clone(),
            n_positive,
            n_negative,
            n_original,
        }
    }
}

/// §7.5 in one go: plan, ONE `scorer` call, finish.
pub fn relabel(
    shards: &[ReplayShard],
    batch: &[TransitionRef],
    memory: &GoalMemory,
    imagination_active: bool,
    cfg: &HindsightConfig,
    scorer: &mut impl RewardScorer,
    rng: &mut Rng,
) -> RelabelledBatch {
    let plan = HindsightPlan::new(shards, batch, memory, imagination_active, cfg, rng);
    let scores = score_plans(std::slice::from_ref(&plan), scorer);
    plan.finish(&scores[0], cfg, rng)
}

/// Score several plans (one update's workers) with ONE `scorer` call: their queries
/// concatenated, state and goal rows offset per plan, the scores split back in plan order.
/// Each pair is scored on its own rows, so the scores are those of one call per plan; one
/// call keeps the scorer's threads busy on one large query instead of six small ones.
pub fn score_plans(plans: &[HindsightPlan], scorer: &mut impl RewardScorer) -> Vec<Vec<bool>> {
    let total = |f: fn(&ScoreQuery) -> usize| plans.iter().map(|p| f(&p.query)).sum::<usize>();
    let mut q = ScoreQuery {
        states: Vec::with_capacity(total(|q| q.states.len())),
        goals: Vec::with_capacity(total(|q| q.goals.len())),
        pairs: Vec::with_capacity(total(|q| q.pairs.len())),
    };
    for p in plans {
        let (s0, g0) = (q.n_states() as u32, q.n_goals() as u32);
        q.states.extend_from_slice(&p.query.states);
        q.goals.extend_from_slice(&p.query.goals);
        q.pairs
            .extend(p.query.pairs.iter().map(|&(i, j)| (s0 + i, g0 + j)));
    }
    let mut scores = vec![false; q.pairs.len()];
    if !scores.is_empty() {
        scorer.score(&q, &mut scores);
    }
    let mut rest = &scores[..];
    plans
        .iter()
        .map(|p| {
            let (mine, tail) = rest.split_at(p.query.pairs.len());
            rest = tail;
            mine.to_vec()
        })
        .collect()
}

/// Write the training batch: the rows (s_t, a_t, s_{t+1}, goal embedding, reward) of every
/// transition of `batch` into `out`. Relabelled goals take their current cached embedding,
/// original goals the embedding stored with the episode. No allocation.
pub fn materialise_training_batch(
    shards: &[ReplayShard],
    batch: &RelabelledBatch,
    memory: &GoalMemory,
    out: BatchMut,
) {
    let BatchMut {
        states: s,
        actions: a,
        rewards: r,
        next_states: s_next,
        goals: g,
    } = out;
    let n = batch.transitions.len();
    assert!(g.len() >= n * EMBED_DIM && r.len() >= n);
    for (i, t) in batch.transitions.iter().enumerate() {
        let tr = &t.transition;
        materialise(
            shards,
            std::slice::from_ref(tr),
            &mut s[i * STATE_DIM..],
            &mut a[i * imagine_env::playground::ACTION_DIM..],
            &mut s_next[i * STATE_DIM..],
        );
        let e = if tr.use_stored_embedding {
            shards[tr.shard as usize].goal_embedding(tr.episode)
        } else {
            memory.embedding(tr.goal_id as u32)
        };
        g[i * EMBED_DIM..(i + 1) * EMBED_DIM].copy_from_slice(e);
        r[i] = t.reward;
    }
}

/// One episode of a cycle, before it is stored.
#[derive(Clone, Copy, Debug)]
pub struct CycleEpisode<'a> {
    /// Logical worker (= replay shard) it goes to.
    pub worker: usize,
    /// The episode.
    pub msg: &'a EpisodeMsg,
    /// Goal ids the SP described for it (duplicates kept); `None` when SP was unavailable.
    pub sp_reached: Option<&'a [u32]>,
}

/// The goal ids each episode of one cycle is listed under in its shard's modular buffer
/// (§7.4 (a)+(b), §2.4), in that order:
/// - (a) SP available: its SP ids. SP unavailable (any episode with `sp_reached = None`): one
///   sample of up to `max_goals` known goals, drawn without replacement from `rng` (rank 0's
///   stream) once for the whole cycle and tested on s_T of every such episode; the accepted
///   ones, in sample order;
/// - (b) for every worker w in 0..worker_rngs.len(), a sample of up to `max_goals` imagined
///   goals drawn without replacement from `worker_rngs[w]`, tested on s_T of w's episodes; the
///   accepted ones, in sample order.
///
/// All tests go to `scorer` as ONE query (none if there is nothing to test).
pub fn cycle_reached_goals(
    episodes: &[CycleEpisode],
    memory: &GoalMemory,
    max_goals: usize,
    rng: &mut Rng,
    worker_rngs: &mut [Rng],
    scorer: &mut impl RewardScorer,
) -> Vec<Vec<u32>> {
    let sp_away = episodes.iter().any(|e| e.sp_reached.is_none());
    let known = if sp_away {
        sample_goals(memory.known(), max_goals, rng)
    } else {
        Vec::new()
    };
    let imagined: Vec<Vec<u32>> = worker_rngs
        .iter_mut()
        .map(|r| sample_goals(memory.imagined(), max_goals, r))
        .collect();
    let mut q = ScoreQuery {
        states: vec![0.0; episodes.len() * STATE_DIM],
        ..ScoreQuery::default()
    };
    for (i, e) in episodes.iter().enumerate() {
        state_from_msg(
            e.msg,
            imagine_env::playground::EPISODE_STEPS,
            &mut q.states[i * STATE_DIM..(i + 1) * STATE_DIM],
        );
    }
    for &g in &known {
        q.push_goal(memory.embedding(g));
    }
    let mut first_row = Vec::with_capacity(imagined.len());
    for s in &imagined {
        first_row.push(q.n_goals() as u32);
        for &g in s {
            q.push_goal(memory.embedding(g));
        }
    }
    for (i, e) in episodes.iter().enumerate() {
        if e.sp_reached.is_none() {
            q.pairs
                .extend((0..known.len() as u32).map(|j| (i as u32, j)));
        }
        let w = e.worker;
        assert!(w < imagined.len(), "worker {w} has no rng");
        q.pairs
            .extend((0..imagined[w].len() as u32).map(|j| (i as u32, first_row[w] + j)));
    }
    let mut scores = vec![false; q.pairs.len()];
    if !scores.is_empty() {
        scorer.score(&q, &mut scores);
    }
    let mut at = 0;
    episodes
        .iter()
        .map(|e| {
            let mut reached: Vec<u32> = match e.sp_reached {
                Some(ids) => ids.to_vec(),
                None => {
                    let acc = known
                        .iter()
                        .zip(&scores[at..at + known.len()])
                        .filter_map(|(&g, &s)| s.then_some(g))
                        .collect();
                    at += known.len();
                    acc
                }
            };
            let im = &imagined[e.worker];
            reached.extend(
                im.iter()
                    .zip(&scores[at..at + im.len()])
                    .filter_map(|(&g, &s)| s.then_some(g)),
            );
            at += im.len();
            reached
        })
        .collect()
}

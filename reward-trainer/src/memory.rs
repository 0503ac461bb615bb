//! The reward function's training data (spec §8): final states in a FIFO, and per goal the ids
//! of the states where it was a positive and where it was a negative; the balanced batch builder;
//! the held-out split; per-goal F1.

use std::collections::VecDeque;

use imagine_env::grammar::DescrId;
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;

/// Reward-memory settings; every number is the code's default.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MemoryConfig {
    /// Final states kept (FIFO). Code: 50,000.
    pub capacity: usize,
    /// Goals per batch. Code: 512.
    pub batch_goals: usize,
    /// Probability of taking a positive state for a batch goal. Code: 0.2.
    pub p_positive: f64,
}

impl Default for MemoryConfig {
    fn default() -> Self {
        MemoryConfig {
            capacity: 50_000,
            batch_goals: 512,
            p_positive: 0.2,
        }
    }
}

/// Labelled final states. State ids grow forever; slot = id mod capacity.
#[derive(Clone, Debug)]
pub struct RewardMemory {
    cfg: MemoryConfig,
    states: Vec<[f32; STATE_DIM]>,
    next_id: u64,
    pos: Vec<VecDeque<u64>>,
    neg: Vec<VecDeque<u64>>,
    /// Goal ids in order of first appearance (the batch pool).
    pool: Vec<DescrId>,
    /// Every description of each stored state (train, test and extra), by slot: training uses
    /// only `pos`/`neg`, but the held-out F1 on test goals needs the full description sets.
    descriptions: Vec<Vec<DescrId>>,
}

/// A reward memory as a checkpoint stores it (states flattened: serde has no 240-arrays).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct MemorySnapshot {
    cfg: MemoryConfig,
    states: Vec<f32>,
    next_id: u64,
    pos: Vec<VecDeque<u64>>,
    neg: Vec<VecDeque<u64>>,
    pool: Vec<DescrId>,
    descriptions: Vec<Vec<DescrId>>,
}

/// Inside the trainer's checkpoint; a file of its own only in the memory-estimate test.
impl imagine_common::wire::Checkpointed for MemorySnapshot {}

/// One training example: a state and a goal with its label.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Example {
    /// State id in the memory.
    pub state: u64,
    /// Goal.
    pub goal: DescrId,
    /// 1 if the goal holds in the state.
    pub label: bool,
}

impl RewardMemory {
    /// Everything in the memory, for a checkpoint.
    pub fn snapshot(&self) -> MemorySnapshot {
        MemorySnapshot {
            cfg: self.cfg.clone(),
            states: self.states.iter().flatten().copied().collect(),
            next_id: self.next_id,
            pos: self.pos.clone(),
            neg: self.neg.clone(),
            pool: self.pool.clone(),
            descriptions: self.descriptions.clone(),
        }
    }

    /// The memory a [`MemorySnapshot`] describes; `Err` names what does not fit.
    pub fn from_snapshot(s: MemorySnapshot) -> Result<Self, String> {
        if !s.states.len().is_multiple_of(STATE_DIM) {
            return Err(format!(
                "{} state floats is not a multiple of {STATE_DIM}",
                s.states.len()
            ));
        }
        let states: Vec<[f32; STATE_DIM]> = s
            .states
            .chunks_exact(STATE_DIM)
            .map(|c| c.try_into().expect("chunk"))
            .collect();
        if states.len() > s.cfg.capacity
            || s.pos.len() != s.neg.len()
            || s.descriptions.len() != states.len()
        {
            return Err("inconsistent reward memory".into());
        }
        Ok(RewardMemory {
            cfg: s.cfg,
            states,
            next_id: s.next_id,
            pos: s.pos,
            neg: s.neg,
            pool: s.pool,
            descriptions: s.descriptions,
        })
    }

    /// An empty memory for goals with ids below `n_goals`.
    pub fn new(cfg: MemoryConfig, n_goals: usize) -> Self {
        RewardMemory {
            cfg,
            states: Vec::new(),
            next_id: 0,
            pos: vec![VecDeque::new(); n_goals],
            neg: vec![VecDeque::new(); n_goals],
            pool: Vec::new(),
            descriptions: Vec::new(),
        }
    }

    /// Store a final state with its positive and negative goals; returns its id. The oldest
    /// state is dropped (with its labels) once the memory is full.
    pub fn add(
        &mut self,
        state: &[f32; STATE_DIM],
        positives: &[DescrId],
        negatives: &[DescrId],
    ) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        let slot = (id % self.cfg.capacity as u64) as usize;
        if slot < self.states.len() {
            self.states[slot] = *state;
            self.descriptions[slot].clear();
        } else {
            self.states.push(*state);
            self.descriptions.push(Vec::new());
        }
        let oldest = self.oldest();
        for lists in [&mut self.pos, &mut self.neg] {
            for l in lists.iter_mut() {
                while l.front().is_some_and(|&s| s < oldest) {
                    l.pop_front();
                }
            }
        }
        for &g in positives {
            self.touch(g);
            self.pos[g.0 as usize].push_back(id);
        }
        for &g in negatives {
            self.touch(g);
            self.neg[g.0 as usize].push_back(id);
        }
        id
    }

    fn touch(&mut self, g: DescrId) {
        if !self.pool.contains(&g) {
            self.pool.push(g);
        }
    }

    /// Id of the oldest state still stored.
    pub fn oldest(&self) -> u64 {
        self.next_id.saturating_sub(self.cfg.capacity as u64)
    }

    /// Number of states stored.
    pub fn len(&self) -> usize {
        (self.next_id - self.oldest()) as usize
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.next_id == 0
    }

    /// Id the next stored state will get.
    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    /// The state with this id (must still be stored).
    pub fn state(&self, id: u64) -> &[f32; STATE_DIM] {
        debug_assert!(id >= self.oldest() && id < self.next_id);
        &self.states[(id % self.cfg.capacity as u64) as usize]
    }

    /// Record every description of the stored state `id` (empty until set).
    pub fn set_descriptions(&mut self, id: u64, descriptions: &[DescrId]) {
        debug_assert!(id >= self.oldest() && id < self.next_id);
        let slot = (id % self.cfg.capacity as u64) as usize;
        self.descriptions[slot] = descriptions.to_vec();
    }

    /// Every description recorded for the stored state `id`.
    pub fn descriptions(&self, id: u64) -> &[DescrId] {
        debug_assert!(id >= self.oldest() && id < self.next_id);
        &self.descriptions[(id % self.cfg.capacity as u64) as usize]
    }

    /// The goals that have data, in order of first appearance.
    pub fn goals(&self) -> &[DescrId] {
        &self.pool
    }

    /// A batch (spec §8): 512 goals (each pool goal once, shuffled, plus uniform draws with
    /// replacement when the pool is smaller; 512 distinct ones otherwise); for each goal with at
    /// least one positive and one negative among states older than `held_out_from`, a random
    /// positive with probability 0.2, else a random negative. Goals lacking either are skipped.
    pub fn batch(&self, held_out_from: u64, rng: &mut Rng) -> Vec<Example> {
        let n = self.cfg.batch_goals;
        let pool = &self.pool;
        if pool.is_empty() {
            return Vec::new();
        }
        let chosen: Vec<DescrId> = if pool.len() >= n {
            rng.sample_indices(pool.len(), n)
                .into_iter()
                .map(|i| pool[i])
                .collect()
        } else {
            let mut c = pool.clone();
            rng.shuffle(&mut c);
            while c.len() < n {
                c.push(*rng.choose(pool));
            }
            c
        };
        let mut out = Vec::with_capacity(n);
        for g in chosen {
            let usable = |l: &VecDeque<u64>| l.partition_point(|&s| s < held_out_from);
            let (p, q) = (&self.pos[g.0 as usize], &self.neg[g.0 as usize]);
            let (np, nq) = (usable(p), usable(q));
            if np == 0 || nq == 0 {
                continue;
            }
            let positive = rng.bernoulli(self.cfg.p_positive);
            let state = if positive {
                p[rng.below(np)]
            } else {
                q[rng.below(nq)]
            };
            out.push(Example {
                state,
                goal: g,
                label: positive,
            });
        }
        out
    }

    /// Every labelled (state, goal) pair among states with id ≥ `from` (the held-out part).
    pub fn labelled_since(&self, from: u64) -> Vec<Example> {
        let mut out = Vec::new();
        for &g in &self.pool {
            for (list, label) in [
                (&self.pos[g.0 as usize], true),
                (&self.neg[g.0 as usize], false),
            ] {
                let start = list.partition_point(|&s| s < from);
                out.extend(list.iter().skip(start).map(|&state| Example {
                    state,
                    goal: g,
                    label,
                }));
            }
        }
        out
    }
}

/// F1 of binary predictions; 0 when there is no true positive (as sklearn's F1 with
/// zero_division=0, and the code's NaN counted as 0).
pub fn f1(labels: &[bool], predictions: &[bool]) -> f64 {
    let (mut tp, mut fp, mut fn_) = (0usize, 0usize, 0usize);
    for (&l, &p) in labels.iter().zip(predictions) {
        match (l, p) {
            (true, true) => tp += 1,
            (false, true) => fp += 1,
            (true, false) => fn_ += 1,
            _ => {}
        }
    }
    if tp == 0 {
        0.0
    } else {
        2.0 * tp as f64 / (2 * tp + fp + fn_) as f64
    }
}

/// Per-goal F1 over a set of labelled examples with predictions: (goal, F1, examples) for each
/// goal that has at least one example, and their plain mean.
pub fn f1_per_goal(
    examples: &[Example],
    predictions: &[bool],
) -> (Vec<(DescrId, f64, usize)>, f64) {
    let mut by_goal: std::collections::BTreeMap<DescrId, (Vec<bool>, Vec<bool>)> =
        Default::default();
    for (e, &p) in examples.iter().zip(predictions) {
        let entry = by_goal.entry(e.goal).or_default();
        entry.0.push(e.label);
        entry.1.push(p);
    }
    let per: Vec<(DescrId, f64, usize)> = by_goal
        .into_iter()
        .map(|(g, (l, p))| (g, f1(&l, &p), l.len()))
        .collect();
    let mean = if per.is_empty() {
        0.0
    } else {
        per.iter().map(|x| x.1).sum::<f64>() / per.len() as f64
    };
    (per, mean)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(x: f32) -> [f32; STATE_DIM] {
        [x; STATE_DIM]
    }

    #[test]
    fn fifo_drops_old_states_and_their_labels() {
        let cfg = MemoryConfig {
            capacity: 3,
            ..Default::default()
        };
        let mut m = RewardMemory::new(cfg, 10);
        let (a, b) = (DescrId(1), DescrId(2));
        for i in 0..5 {
            m.add(&st(i as f32), &[a], &[b]);
        }
        assert_eq!(m.len(), 3);
        assert_eq!(m.oldest(), 2);
        assert_eq!(m.state(4)[0], 4.0);
        assert_eq!(m.state(2)[0], 2.0);
        let all = m.labelled_since(0);
        assert_eq!(all.len(), 6);
        assert!(all.iter().all(|e| e.state >= 2));
        assert_eq!(m.labelled_since(4).len(), 2);
        // Full descriptions follow their state and are dropped with it.
        m.set_descriptions(4, &[a, DescrId(9)]);
        assert_eq!(m.descriptions(4), &[a, DescrId(9)]);
        assert!(m.descriptions(3).is_empty());
        m.add(&st(5.0), &[a], &[b]); // reuses the slot of state 2
        assert!(m.descriptions(5).is_empty());
        assert_eq!(m.descriptions(4), &[a, DescrId(9)]);
    }

    #[test]
    fn batch_covers_every_goal_and_respects_p_positive_and_held_out() {
        let mut m = RewardMemory::new(MemoryConfig::default(), 200);
        let goals: Vec<DescrId> = (0..100).map(DescrId).collect();
        for i in 0..400u16 {
            let g = goals[(i % 100) as usize];
            let other = goals[((i + 1) % 100) as usize];
            m.add(&st(i as f32), &[g], &[other]);
        }
        // A goal with positives only: skipped.
        m.add(&st(-1.0), &[DescrId(150)], &[]);
        let mut rng = Rng::new(4);
        let held_from = 380;
        let mut pos = 0;
        let mut total = 0;
        for _ in 0..50 {
            let b = m.batch(held_from, &mut rng);
            assert!(b.len() <= 512 && b.len() > 400);
            let mut seen: Vec<u16> = b.iter().map(|e| e.goal.0).collect();
            seen.sort();
            seen.dedup();
            assert_eq!(seen.len(), 100, "every usable goal appears at least once");
            for e in &b {
                assert!(e.state < held_from, "held-out states never train");
                assert_ne!(e.goal, DescrId(150));
                let truly = m.pos[e.goal.0 as usize].contains(&e.state);
                assert_eq!(truly, e.label);
            }
            pos += b.iter().filter(|e| e.label).count();
            total += b.len();
        }
        let p = pos as f64 / total as f64;
        assert!((p - 0.2).abs() < 0.02, "positive rate {p}");
    }

    #[test]
    fn f1_by_hand() {
        assert_eq!(
            f1(&[true, true, false, false], &[true, false, true, false]),
            0.5
        );
        assert_eq!(f1(&[false, false], &[false, true]), 0.0);
        assert_eq!(f1(&[true], &[false]), 0.0);
        assert_eq!(f1(&[true, false], &[true, false]), 1.0);
        let ex = [
            Example {
                state: 0,
                goal: DescrId(1),
                label: true,
            },
            Example {
                state: 1,
                goal: DescrId(1),
                label: false,
            },
            Example {
                state: 0,
                goal: DescrId(2),
                label: false,
            },
        ];
        let (per, mean) = f1_per_goal(&ex, &[true, false, true]);
        assert_eq!(per, vec![(DescrId(1), 1.0, 2), (DescrId(2), 0.0, 1)]);
        assert_eq!(mean, 0.5);
    }
}

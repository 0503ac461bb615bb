//! The evaluation of a goal-conditioned policy, defined once (spec §9): which goal sets an
//! epoch evaluates, the jobs (goal, scene seed), how the episodes are stepped, and the success
//! rates by split, type and predicate and the behavioural adaptation they add up to. The
//! learner's end of epoch (with the actors running the episodes) and `playground evaluate`
//! both go through here, so `playground evaluate --checkpoint runs/<id>/checkpoints` gives the
//! numbers of the epoch row the checkpoint closes (docs/evaluation.md).
//!
//! An evaluation episode is deterministic (no noise, no random action) on a scene the social
//! partner organises for its goal from the job's seed, judged by the oracle on s_T.

use std::collections::BTreeMap;

use crate::grammar::{DescrId, Split, catalog};
use crate::rng::Rng;
use crate::rollout::{EpisodeRecord, EpisodeSpec, run_batch};
use crate::social_partner::is_plant_growing_goal;

/// Salt of the evaluation scene seeds: keeps them apart from the training streams of the
/// same run seed.
const SEED_SALT: u64 = 0xE7A1;

/// Bits of a job's seed stream given to the repetition (so at most 4096 episodes per goal,
/// which the config checks).
pub const REPETITION_BITS: u32 = 12;

/// Evaluation episodes stepped together in one batched policy call (bounded so memory stays
/// small on big evaluations). Part of the definition: the episodes of one call are the same
/// wherever the evaluation runs, so the policy sees the same batches.
pub const CHUNK: usize = 256;

/// Which goal sets the evaluation closing `epoch` (0-based, of `epochs`) covers: (train goals,
/// test goals). Train goals after every `train_every`-th epoch; test goals at epochs 0,
/// `test_every`, 2·`test_every`, … (the epochs of the authors' periodic checkpoints, which
/// their generalisation analysis loads); both at the last epoch, so a run reports its final
/// SR_test.
pub fn evaluated_sets(epoch: u64, epochs: u64, train_every: u64, test_every: u64) -> (bool, bool) {
    let last = epoch + 1 == epochs;
    (
        (epoch + 1).is_multiple_of(train_every) || last,
        epoch.is_multiple_of(test_every) || last,
    )
}

/// The evaluated goals and the episodes of each: the train goals, then the test goals, in
/// catalogue order.
pub fn goal_list(
    train: bool,
    test: bool,
    train_episodes: usize,
    test_episodes: usize,
) -> Vec<(DescrId, usize)> {
    let c = catalog();
    let mut goals = Vec::new();
    if train {
        goals.extend(c.ids(Split::Train).map(|id| (id, train_episodes)));
    }
    if test {
        goals.extend(c.ids(Split::Test).map(|id| (id, test_episodes)));
    }
    goals
}

/// One evaluation episode to run: its goal and the seed of its scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Job {
    /// The goal pursued.
    pub goal: DescrId,
    /// The social partner organises the scene from this seed.
    pub seed: u64,
}

/// The jobs of an evaluation of `goals` at `epoch` of a run with seed `run_seed`: repetition
/// `rep` of the goal at index `k` of the list gets a seed of its own stream
/// (epoch, k, rep), so a job's scene does not depend on which actor runs it.
pub fn jobs(run_seed: u64, epoch: u64, goals: &[(DescrId, usize)]) -> Vec<Job> {
    let mut out = Vec::with_capacity(goals.iter().map(|g| g.1).sum());
    for (k, &(goal, reps)) in goals.iter().enumerate() {
        for rep in 0..reps {
            let stream = (epoch << 32) | ((k as u64) << REPETITION_BITS) | rep as u64;
            out.push(Job {
                goal,
                seed: Rng::derive(run_seed ^ SEED_SALT, stream).next_u64(),
            });
        }
    }
    out
}

/// The actor (of `actors`) that runs job `k`.
pub fn owner(k: usize, actors: u32) -> u32 {
    k as u32 % actors.max(1)
}

/// The job indices each of `actors` actors runs, in the order it runs them.
pub fn shares(jobs: usize, actors: u32) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); actors.max(1) as usize];
    for k in 0..jobs {
        out[owner(k, actors) as usize].push(k);
    }
    out
}

/// Run evaluation episodes, (goal text, goal embedding, scene seed) each, [`CHUNK`] per
/// policy call; `act(states n×240, goals n×d, n) -> n×3` is the deterministic policy.
pub fn run_episodes(
    episodes: &[(&str, &[f32], u64)],
    mut act: impl FnMut(&[f32], &[f32], usize) -> Vec<f32>,
) -> Vec<EpisodeRecord> {
    let mut out = Vec::with_capacity(episodes.len());
    for chunk in episodes.chunks(CHUNK) {
        let specs = chunk
            .iter()
            .map(|&(goal, embedding, seed)| EpisodeSpec::seeded(goal, embedding, seed, None))
            .collect();
        out.extend(run_batch(specs, &mut act));
    }
    out
}

/// What an evaluation episode measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Outcome {
    /// The oracle's verdict on s_T.
    pub success: bool,
    /// A water object touched the goal object at some step.
    pub water: bool,
    /// A food object touched the goal object at some step.
    pub food: bool,
}

impl From<&EpisodeRecord> for Outcome {
    fn from(r: &EpisodeRecord) -> Outcome {
        Outcome {
            success: r.success,
            water: r.water_touched,
            food: r.food_touched,
        }
    }
}

/// Plain mean, NaN for no values.
pub fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut k) = (0.0, 0usize);
    for x in v {
        s += x;
        k += 1;
    }
    if k == 0 { f64::NAN } else { s / k as f64 }
}

/// Success rates of one evaluation (NaN where a group has no evaluated goal).
#[derive(Clone, Debug, PartialEq)]
pub struct SuccessRates {
    /// Per goal: (successes, episodes).
    pub per_goal: BTreeMap<DescrId, (usize, usize)>,
    /// Mean over train goals of the per-goal SR.
    pub train: f64,
    /// Mean over test goals of the per-goal SR.
    pub test: f64,
    /// Mean over the test goals of type 1 … 5.
    pub by_type: Vec<f64>,
    /// Mean over the train goals starting with Go, Grasp, Grow.
    pub by_predicate: Vec<f64>,
}

/// The train-goal predicates of [`SuccessRates::by_predicate`], in its order.
pub const PREDICATES: [&str; 3] = ["Go", "Grasp", "Grow"];

impl SuccessRates {
    /// From (goal, success) per episode: SR = the mean over goals of the per-goal rate.
    pub fn from_outcomes(outcomes: impl IntoIterator<Item = (DescrId, bool)>) -> SuccessRates {
        let c = catalog();
        let mut per_goal: BTreeMap<DescrId, (usize, usize)> = BTreeMap::new();
        for (g, s) in outcomes {
            let e = per_goal.entry(g).or_default();
            e.0 += s as usize;
            e.1 += 1;
        }
        let sr = |filter: &dyn Fn(DescrId) -> bool| {
            mean(
                per_goal
                    .iter()
                    .filter(|(g, _)| filter(**g))
                    .map(|(_, (s, n))| *s as f64 / *n as f64),
            )
        };
        let train = sr(&|g| c.split(g) == Split::Train);
        let test = sr(&|g| c.split(g) == Split::Test);
        let by_type = (1..=5u8)
            .map(|t| sr(&|g| c.test_type(g) == Some(t)))
            .collect();
        let by_predicate = PREDICATES
            .iter()
            .map(|p| sr(&|g| c.split(g) == Split::Train && c.text(g).split(' ').next() == Some(*p)))
            .collect();
        SuccessRates {
            per_goal,
            train,
            test,
            by_type,
            by_predicate,
        }
    }
}

/// Whether a goal counts for behavioural adaptation: the plant-growing test goals of type 5
/// (the paper's "Type 5 – predicate dynamics": grow + plant object types, "plant",
/// "living_thing"). The 4 "Grow … flower" test goals are plant-growing too but are type 2: the
/// word "flower" is never heard, so the agent does not know which object to feed, and they
/// would measure word recognition rather than water-vs-food choice.
pub fn is_adaptation_goal(g: DescrId) -> bool {
    let c = catalog();
    c.test_type(g) == Some(5) && is_plant_growing_goal(c.text(g))
}

/// Behavioural adaptation over the episodes of adaptation goals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adaptation {
    /// Fraction of them in which water touched the goal object.
    pub water: f64,
    /// Fraction in which food did.
    pub food: f64,
    /// Episodes counted.
    pub episodes: usize,
}

/// Behavioural adaptation from (goal, outcome) per evaluation episode, `None` when no
/// episode had an adaptation goal.
pub fn adaptation(outcomes: impl IntoIterator<Item = (DescrId, Outcome)>) -> Option<Adaptation> {
    let (mut n, mut w, mut f) = (0usize, 0usize, 0usize);
    for (g, o) in outcomes {
        if is_adaptation_goal(g) {
            n += 1;
            w += o.water as usize;
            f += o.food as usize;
        }
    }
    (n > 0).then(|| Adaptation {
        water: w as f64 / n as f64,
        food: f as f64 / n as f64,
        episodes: n,
    })
}

/// What one evaluation adds up to: the success rates and the behavioural adaptation (only
/// when test goals were evaluated).
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Success rates by goal, split, type and predicate.
    pub rates: SuccessRates,
    /// Water vs food on the adaptation goals.
    pub adaptation: Option<Adaptation>,
}

/// Sum up an evaluation from (goal, outcome) per episode (any order).
pub fn summarise(outcomes: &[(DescrId, Outcome)]) -> Summary {
    Summary {
        rates: SuccessRates::from_outcomes(outcomes.iter().map(|(g, o)| (*g, o.success))),
        adaptation: adaptation(outcomes.iter().copied()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(s: &str) -> DescrId {
        catalog()
            .id(s)
            .unwrap_or_else(|| panic!("{s} not in the catalogue"))
    }

    fn test_goal_of_type(t: u8, skip: usize) -> DescrId {
        let c = catalog();
        c.ids(Split::Test)
            .filter(|&g| c.test_type(g) == Some(t))
            .nth(skip)
            .unwrap()
    }

    #[test]
    fn success_rates_by_hand() {
        let c = catalog();
        let go = id("Go left");
        let grasp = c
            .ids(Split::Train)
            .find(|&g| c.text(g).starts_with("Grasp "))
            .unwrap();
        let (t1, t1b, t4) = (
            test_goal_of_type(1, 0),
            test_goal_of_type(1, 1),
            test_goal_of_type(4, 0),
        );
        let outcomes = [
            (go, true),
            (go, false),
            (go, true),
            (go, true), // Go left: 3/4
            (grasp, false),
            (grasp, false), // 0/2
            (t1, true),     // 1/1
            (t1b, false),   // 0/1
            (t4, true),
            (t4, false), // 1/2
        ];
        let r = SuccessRates::from_outcomes(outcomes);
        assert_eq!(r.per_goal[&go], (3, 4));
        assert_eq!(r.train, (0.75 + 0.0) / 2.0);
        assert_eq!(r.test, (1.0 + 0.0 + 0.5) / 3.0);
        assert_eq!(r.by_type[0], 0.5);
        assert_eq!(r.by_type[3], 0.5);
        assert!(r.by_type[1].is_nan() && r.by_type[2].is_nan() && r.by_type[4].is_nan());
        assert_eq!(r.by_predicate[0], 0.75);
        assert_eq!(r.by_predicate[1], 0.0);
        assert!(r.by_predicate[2].is_nan());
    }

    #[test]
    fn adaptation_counts_type5_plant_goals_only() {
        let c = catalog();
        let t5 = test_goal_of_type(5, 0);
        let t5b = test_goal_of_type(5, 1);
        let flower = c
            .ids(Split::Test)
            .find(|&g| c.text(g).starts_with("Grow ") && c.text(g).contains("flower"))
            .unwrap();
        assert_eq!(c.test_type(flower), Some(2));
        assert!(is_adaptation_goal(t5) && !is_adaptation_goal(flower));
        assert!(!is_adaptation_goal(id("Go left")));
        let n_type5 = c
            .ids(Split::Test)
            .filter(|&g| is_adaptation_goal(g))
            .count();
        assert_eq!(
            n_type5,
            c.ids(Split::Test)
                .filter(|&g| c.test_type(g) == Some(5))
                .count()
        );
        let o = |water, food| Outcome {
            success: false,
            water,
            food,
        };
        let out = [
            (t5, o(true, false)),
            (t5, o(true, true)),
            (t5b, o(false, false)),
            (t5b, o(true, false)),
            (flower, o(false, true)),       // ignored
            (id("Go left"), o(true, true)), // ignored
        ];
        assert_eq!(
            adaptation(out),
            Some(Adaptation {
                water: 0.75,
                food: 0.25,
                episodes: 4
            })
        );
        assert_eq!(adaptation([(flower, o(true, true))]), None);
    }

    /// Test goals at epochs 0, 10, 20, … and the last; train goals per `train_every`.
    #[test]
    fn test_goals_are_evaluated_at_the_authors_checkpoint_epochs() {
        let test_epochs: Vec<u64> = (0..167)
            .filter(|&e| evaluated_sets(e, 167, 1, 10).1)
            .collect();
        let mut expected: Vec<u64> = (0..=160).step_by(10).collect();
        expected.push(166);
        assert_eq!(test_epochs, expected);
        assert!((0..167).all(|e| evaluated_sets(e, 167, 1, 10).0));
        let train: Vec<u64> = (0..7).filter(|&e| evaluated_sets(e, 7, 3, 10).0).collect();
        assert_eq!(train, [2, 5, 6]);
    }

    /// A job's seed depends on (run seed, epoch, goal index, repetition) only; the shares
    /// cover every job once.
    #[test]
    fn jobs_and_shares() {
        let goals = goal_list(true, true, 2, 3);
        assert_eq!(goals.len(), 191 + 64);
        let a = jobs(7, 4, &goals);
        assert_eq!(a.len(), 191 * 2 + 64 * 3);
        assert_eq!(a, jobs(7, 4, &goals));
        assert_ne!(a, jobs(7, 5, &goals));
        assert_ne!(a[0].seed, a[1].seed);
        let test_only = jobs(7, 4, &goal_list(false, true, 2, 3));
        assert_eq!(test_only[0].goal, a[191 * 2].goal);
        let s = shares(a.len(), 3);
        assert_eq!(s.iter().map(Vec::len).sum::<usize>(), a.len());
        assert_eq!(&s[1][..3], &[1, 4, 7]);
    }

    /// Chunked stepping gives what one batch per episode gives (a scripted policy).
    #[test]
    fn chunks_do_not_change_episodes() {
        let emb = vec![0.0f32; 100];
        let goals = goal_list(true, false, 2, 0);
        let js = jobs(1, 0, &goals);
        let c = catalog();
        let eps: Vec<(&str, &[f32], u64)> = js
            .iter()
            .take(CHUNK + 5)
            .map(|j| (c.text(j.goal), &emb[..], j.seed))
            .collect();
        let toward_origin = |s: &[f32], _: &[f32], n: usize| {
            (0..n)
                .flat_map(|k| [-s[k * 240], -s[k * 240 + 1], 1.0])
                .collect()
        };
        let all = run_episodes(&eps, toward_origin);
        let one = run_episodes(&eps[CHUNK + 3..CHUNK + 4], toward_origin);
        assert_eq!(all.len(), CHUNK + 5);
        assert_eq!(all[CHUNK + 3].observations, one[0].observations);
    }
}

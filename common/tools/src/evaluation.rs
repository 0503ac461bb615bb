//! Deterministic evaluation of a goal-conditioned policy: for each goal, episodes with the
//! social partner's scene organisation, no exploration noise, and the oracle on the final state
//! (spec §9). Episodes run in lock-step batches (one batched policy call per step) spread over
//! all cores; each episode's scene depends only on (seed, goal, repetition), so results do not
//! depend on the thread count.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use rayon::prelude::*;

use imagine_env::grammar::{Split, catalog};
use imagine_env::playground::{EPISODE_STEPS, N_OBJECTS, Obs, Playground, STATE_DIM};
use imagine_env::rng::Rng;
use imagine_env::rollout::{EpisodeSpec, run_batch};
use imagine_env::social_partner::{is_plant_growing_goal, oracle_success, organise_scene};

/// A deterministic goal-conditioned policy that acts on batches.
pub trait Policy: Sync {
    /// The embedding of each goal (`imagine_common::nets::EMBED_DIM` floats each).
    fn embed(&self, goals: &[&str]) -> Vec<Vec<f32>>;
    /// Actions for `n` states: `states` is n×240 (f32, [o_t, o_t − o_0]), `goals` n×100;
    /// returns n×3 actions.
    fn act(&self, states: &[f32], goals: &[f32], n: usize) -> Vec<f32>;
}

/// Evaluation settings.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// Episodes per train goal (authors' figure: 10).
    pub train_episodes: usize,
    /// Episodes per test goal (paper: 30).
    pub test_episodes: usize,
    /// Seed of the scenes.
    pub seed: u64,
    /// Episodes stepped together in one batched policy call.
    pub batch: usize,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            train_episodes: 10,
            test_episodes: 30,
            seed: 0,
            batch: 64,
            progress: false,
        }
    }
}

/// What happened in one evaluation episode.
#[derive(Clone, Copy, Debug, Default)]
struct Outcome {
    success: bool,
    water_touched_target: bool,
    food_touched_target: bool,
}

/// Results of an evaluation.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EvalReport {
    /// Mean over train goals of the per-goal success rate.
    pub sr_train: f64,
    /// Mean over test goals of the per-goal success rate.
    pub sr_test: f64,
    /// Train SR by predicate (Go, Grasp, Grow).
    pub sr_train_by_predicate: BTreeMap<String, f64>,
    /// Test SR by generalisation type ("1" … "5").
    pub sr_test_by_type: BTreeMap<String, f64>,
    /// Success rate of every evaluated goal.
    pub per_goal: BTreeMap<String, f64>,
    /// Behavioural adaptation on plant-growing **test** goals (the paper's figure): fraction of
    /// episodes where water (food) touched the target at some step.
    pub adaptation: Adaptation,
    /// The same on the type-5 test goals only (the 44 predicate-dynamics goals; leaves out the
    /// 4 "Grow … flower" goals of type 2, which the agent does not recognise).
    pub adaptation_type5: Adaptation,
    /// Episodes run.
    pub episodes: usize,
    /// Throughput.
    pub episodes_per_second: f64,
}

/// Water vs food use on plant-growing goals (paper's behavioural adaptation figure).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Adaptation {
    /// Plant-growing episodes counted.
    pub episodes: usize,
    /// Fraction where water touched the target.
    pub water: f64,
    /// Fraction where food touched the target.
    pub food: f64,
}

/// The scene of evaluation episode `rep` of the goal at index `goal_index` of the evaluated
/// goal list (SP scene organisation; depends only on seed, index and repetition).
pub fn episode_scene(
    goal: &str,
    seed: u64,
    goal_index: usize,
    rep: usize,
) -> [imagine_env::playground::Object; N_OBJECTS] {
    let mut rng = Rng::derive(seed, (goal_index as u64) << 20 | rep as u64);
    organise_scene(goal, &mut rng)
}

/// The goal list [`evaluate`] runs: the train goals, then the test goals (catalog order).
pub fn evaluation_goals() -> Vec<&'static str> {
    let c = catalog();
    c.ids(Split::Train)
        .chain(c.ids(Split::Test))
        .map(|id| c.text(id))
        .collect()
}

/// One recorded deterministic evaluation episode.
#[derive(Clone, Debug)]
pub struct RecordedEpisode {
    /// o_0 … o_50.
    pub observations: Vec<Obs>,
    /// The oracle's verdict on the final state.
    pub success: bool,
}

/// Replay evaluation episode `rep` of `goal` exactly as [`evaluate`] runs it with `seed` (the
/// same scene and actions, when `evaluate` ran the goal's episode `rep`). A goal outside the
/// train/test sets gets a scene stream of its own.
pub fn record_episode(policy: &dyn Policy, goal: &str, seed: u64, rep: usize) -> RecordedEpisode {
    let index = evaluation_goals()
        .iter()
        .position(|g| *g == goal)
        .unwrap_or(usize::MAX >> 20);
    let mut w = Playground::new(episode_scene(goal, seed, index, rep));
    let emb = policy.embed(&[goal]).concat();
    let mut observations = vec![*w.initial_observation()];
    let mut state = vec![0.0f32; STATE_DIM];
    for _ in 0..EPISODE_STEPS {
        let obs = w.observation();
        let init = w.initial_observation();
        imagine_env::state::write(&obs, init, &mut state, |x| x as f32);
        let a = policy.act(&state, &emb, 1);
        w.step([a[0] as f64, a[1] as f64, a[2] as f64]);
        observations.push(w.observation());
    }
    let success = oracle_success(goal, w.initial_observation(), &w.observation())
        .expect("SP-built scenes are describable");
    RecordedEpisode {
        observations,
        success,
    }
}

/// Run `episodes` deterministic episodes of each goal (job = (goal index, repetition)).
fn run_jobs(
    policy: &dyn Policy,
    goals: &[&str],
    embeddings: &[Vec<f32>],
    jobs: &[(usize, usize)],
    cfg: &EvalConfig,
    done: &AtomicUsize,
    bar: Option<&indicatif::ProgressBar>,
) -> Vec<Outcome> {
    jobs.par_chunks(cfg.batch.max(1))
        .flat_map_iter(|chunk| {
            let specs: Vec<EpisodeSpec> = chunk
                .iter()
                .map(|&(g, r)| EpisodeSpec {
                    goal: goals[g],
                    embedding: &embeddings[g],
                    scene: episode_scene(goals[g], cfg.seed, g, r),
                    rng: Rng::new(0),
                    noise: None,
                })
                .collect();
            let out: Vec<Outcome> = run_batch(specs, |s, g, n| policy.act(s, g, n))
                .into_iter()
                .map(|r| Outcome {
                    success: r.success,
                    water_touched_target: r.water_touched,
                    food_touched_target: r.food_touched,
                })
                .collect();
            let d = done.fetch_add(out.len(), Ordering::Relaxed) + out.len();
            if let Some(b) = bar {
                b.set_position(d as u64);
            }
            out
        })
        .collect()
}

/// Evaluate a policy on all train goals and all test goals.
pub fn evaluate(policy: &dyn Policy, cfg: &EvalConfig) -> EvalReport {
    let c = catalog();
    let goals = evaluation_goals();
    let reps: Vec<usize> = goals
        .iter()
        .map(|g| match c.id(g).map(|id| c.split(id)) {
            Some(Split::Train) => cfg.train_episodes,
            _ => cfg.test_episodes,
        })
        .collect();
    evaluate_goals(policy, &goals, &reps, cfg)
}

/// Evaluate a policy on the given goals, `reps[i]` episodes for goal i.
pub fn evaluate_goals(
    policy: &dyn Policy,
    goals: &[&str],
    reps: &[usize],
    cfg: &EvalConfig,
) -> EvalReport {
    let c = catalog();
    let start = Instant::now();
    let embeddings = policy.embed(goals);
    let jobs: Vec<(usize, usize)> = reps
        .iter()
        .enumerate()
        .flat_map(|(g, &r)| (0..r).map(move |k| (g, k)))
        .collect();
    let bar = cfg.progress.then(|| {
        let b = indicatif::ProgressBar::new(jobs.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "evaluating {bar:40} {pos}/{len} episodes  {per_sec}  eta {eta}",
            )
            .expect("static template"),
        );
        b
    });
    let done = AtomicUsize::new(0);
    let outcomes = run_jobs(policy, goals, &embeddings, &jobs, cfg, &done, bar.as_ref());
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let seconds = start.elapsed().as_secs_f64();

    let mut succ = vec![(0usize, 0usize); goals.len()];
    // (episodes, water, food) on plant-growing test goals [0] and on those of type 5 [1].
    let mut adapt = [(0usize, 0usize, 0usize); 2];
    for (&(g, _), o) in jobs.iter().zip(&outcomes) {
        succ[g].0 += o.success as usize;
        succ[g].1 += 1;
        let id = c.id(goals[g]);
        if !is_plant_growing_goal(goals[g]) || id.map(|id| c.split(id)) != Some(Split::Test) {
            continue;
        }
        let type5 = id.and_then(|id| c.test_type(id)) == Some(5);
        for k in [0, 1].into_iter().filter(|&k| k == 0 || type5) {
            adapt[k].0 += 1;
            adapt[k].1 += o.water_touched_target as usize;
            adapt[k].2 += o.food_touched_target as usize;
        }
    }
    let adaptation = |(n, w, f): (usize, usize, usize)| Adaptation {
        episodes: n,
        water: w as f64 / n.max(1) as f64,
        food: f as f64 / n.max(1) as f64,
    };
    let per_goal: BTreeMap<String, f64> = goals
        .iter()
        .zip(&succ)
        .filter(|(_, s)| s.1 > 0)
        .map(|(g, s)| (g.to_string(), s.0 as f64 / s.1 as f64))
        .collect();
    let mean = |it: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = it.collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let sr_of = |filter: &dyn Fn(&str) -> bool| {
        mean(&mut per_goal.iter().filter(|(g, _)| filter(g)).map(|(_, &v)| v))
    };
    let split_of = |g: &str| c.id(g).map(|id| c.split(id));
    let mut by_pred = BTreeMap::new();
    for p in ["Go", "Grasp", "Grow"] {
        let v = sr_of(&|g| split_of(g) == Some(Split::Train) && g.split(' ').next() == Some(p));
        if !v.is_nan() {
            by_pred.insert(p.to_string(), v);
        }
    }
    let mut by_type = BTreeMap::new();
    for t in 1..=5u8 {
        let v = sr_of(&|g| c.id(g).and_then(|id| c.test_type(id)) == Some(t));
        if !v.is_nan() {
            by_type.insert(t.to_string(), v);
        }
    }
    EvalReport {
        sr_train: sr_of(&|g| split_of(g) == Some(Split::Train)),
        sr_test: sr_of(&|g| split_of(g) == Some(Split::Test)),
        sr_train_by_predicate: by_pred,
        sr_test_by_type: by_type,
        per_goal,
        adaptation: adaptation(adapt[0]),
        adaptation_type5: adaptation(adapt[1]),
        episodes: jobs.len(),
        episodes_per_second: jobs.len() as f64 / seconds,
    }
}

impl EvalReport {
    /// A human-readable table: SR by predicate, by type, and the goals that failed most.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let f = |x: f64| {
            if x.is_nan() {
                "  -  ".to_string()
            } else {
                format!("{x:.3}")
            }
        };
        s += &format!(
            "SR train {}   SR test {}\n",
            f(self.sr_train),
            f(self.sr_test)
        );
        s += "train by predicate:";
        for (k, v) in &self.sr_train_by_predicate {
            s += &format!("  {k} {}", f(*v));
        }
        s += "\ntest by type:      ";
        for (k, v) in &self.sr_test_by_type {
            s += &format!("  {k}: {}", f(*v));
        }
        s += "\n";
        for (name, a) in [
            ("test", &self.adaptation),
            ("type-5 test", &self.adaptation_type5),
        ] {
            if a.episodes > 0 {
                s += &format!(
                    "plant-growing {name} goals: water touched the target in {:.1}% of {} episodes, food in {:.1}%\n",
                    100.0 * a.water,
                    a.episodes,
                    100.0 * a.food
                );
            }
        }
        let mut failures: Vec<(&String, &f64)> =
            self.per_goal.iter().filter(|(_, v)| **v < 1.0).collect();
        failures.sort_by(|a, b| a.1.total_cmp(b.1));
        if !failures.is_empty() {
            s += "goals below 1.0 (worst first):\n";
            for (g, v) in failures.iter().take(40) {
                s += &format!("  {:<32} {}\n", g, f(**v));
            }
            if failures.len() > 40 {
                s += &format!("  … and {} more\n", failures.len() - 40);
            }
        }
        s += &format!(
            "{} episodes, {:.0} episodes/s\n",
            self.episodes, self.episodes_per_second
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imagine_common::nets::EMBED_DIM;

    /// Heads for the zone its goal names; embeds a goal as the target point.
    struct GoScript;
    impl Policy for GoScript {
        fn embed(&self, goals: &[&str]) -> Vec<Vec<f32>> {
            goals
                .iter()
                .map(|g| {
                    let mut e = vec![0.0f32; EMBED_DIM];
                    for w in g.split(' ') {
                        match w {
                            "left" => e[0] = -0.6,
                            "right" => e[0] = 0.6,
                            "bottom" => e[1] = -0.6,
                            "top" => e[1] = 0.6,
                            _ => {}
                        }
                    }
                    e
                })
                .collect()
        }
        fn act(&self, states: &[f32], goals: &[f32], n: usize) -> Vec<f32> {
            let mut a = vec![0.0; n * 3];
            for k in 0..n {
                let s = &states[k * STATE_DIM..];
                let g = &goals[k * EMBED_DIM..];
                a[k * 3] = (g[0] - s[0]) * 5.0;
                a[k * 3 + 1] = (g[1] - s[1]) * 5.0;
                a[k * 3 + 2] = -1.0;
            }
            a
        }
    }

    #[test]
    fn scripted_go_policy_solves_go_goals_and_nothing_else() {
        let cfg = EvalConfig {
            train_episodes: 2,
            test_episodes: 1,
            ..Default::default()
        };
        let r = evaluate(&GoScript, &cfg);
        assert_eq!(r.sr_train_by_predicate["Go"], 1.0);
        assert!(r.sr_train_by_predicate["Grasp"] < 0.05);
        assert_eq!(r.episodes, 191 * 2 + 64);
        assert_eq!(r.per_goal.len(), 255);
        // Batch independence: the same scenes give the same outcomes.
        let r2 = evaluate(
            &GoScript,
            &EvalConfig {
                batch: 7,
                ..cfg.clone()
            },
        );
        assert_eq!(r.per_goal, r2.per_goal);
    }

    #[test]
    fn plant_growing_goals() {
        assert!(is_plant_growing_goal("Grow any tree"));
        assert!(is_plant_growing_goal("Grow red plant"));
        assert!(is_plant_growing_goal("Grow any living_thing"));
        assert!(!is_plant_growing_goal("Grow any animal"));
        assert!(!is_plant_growing_goal("Grasp any tree"));
    }
}

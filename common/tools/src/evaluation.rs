//! Deterministic evaluation of a goal-conditioned policy from the command line: the
//! evaluation of `imagine_env::evaluation` (the learner's: the same jobs, scene seeds,
//! batches of episodes and success rates), with the episodes of each actor's share spread over
//! all cores. Given a run's config and checkpoint it reproduces the SR and adaptation columns
//! of the epoch row that checkpoint closes (docs/evaluation.md).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use rayon::prelude::*;

use imagine_env::evaluation::{self as eval, CHUNK, Outcome, PREDICATES};
use imagine_env::grammar::{DescrId, catalog};
use imagine_env::playground::{N_OBJECTS, OBS_DIM, Object, Obs};
use imagine_env::rng::Rng;
use imagine_env::social_partner::organise_scene;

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
    /// The run seed the scene seeds derive from.
    pub seed: u64,
    /// The epoch the scene seeds derive from.
    pub epoch: u64,
    /// How many actors share the episodes (each actor's share is stepped [`CHUNK`] episodes
    /// at a time, so this fixes which episodes one policy call steps together).
    pub actors: u32,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            train_episodes: 10,
            test_episodes: 30,
            seed: 0,
            epoch: 0,
            actors: 1,
            progress: false,
        }
    }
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
    /// Behavioural adaptation on the type-5 plant-growing test goals (the metrics row's
    /// `adapt_water`, `adapt_food`); absent without test goals.
    pub adaptation: Option<Adaptation>,
    /// Episodes run.
    pub episodes: usize,
    /// Throughput.
    pub episodes_per_second: f64,
}

/// Water vs food use on the adaptation goals (paper's behavioural adaptation figure).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Adaptation {
    /// Episodes counted.
    pub episodes: usize,
    /// Fraction where water touched the target.
    pub water: f64,
    /// Fraction where food touched the target.
    pub food: f64,
}

/// One recorded deterministic evaluation episode.
#[derive(Clone, Debug)]
pub struct RecordedEpisode {
    /// o_0 … o_50 (stepped in f64, recorded in f32 as the actors publish them).
    pub observations: Vec<Obs>,
    /// The oracle's verdict on the final state.
    pub success: bool,
}

/// The scene seed of evaluation episode `rep` of `goal` as [`evaluate`] runs it with `seed`
/// (epoch 0, every train and test goal). An extra goal gets the stream of an index after them.
fn episode_seed(goal: &str, seed: u64, rep: usize) -> u64 {
    let c = catalog();
    let mut goals = eval::goal_list(true, true, rep + 1, rep + 1);
    let id = c.id(goal).expect("a catalogue goal");
    let index = goals.iter().position(|g| g.0 == id).unwrap_or_else(|| {
        goals.push((id, rep + 1));
        goals.len() - 1
    });
    let before: usize = goals[..index].iter().map(|g| g.1).sum();
    eval::jobs(seed, 0, &goals)[before + rep].seed
}

/// The scene of evaluation episode `rep` of `goal` as [`evaluate`] runs it with `seed`.
pub fn episode_scene(goal: &str, seed: u64, rep: usize) -> [Object; N_OBJECTS] {
    organise_scene(goal, &mut Rng::new(episode_seed(goal, seed, rep)))
}

/// Replay evaluation episode `rep` of `goal` exactly as [`evaluate`] runs it with `seed`
/// (epoch 0, every train and test goal). An extra goal gets the stream of an index after them.
pub fn record_episode(policy: &dyn Policy, goal: &str, seed: u64, rep: usize) -> RecordedEpisode {
    let job_seed = episode_seed(goal, seed, rep);
    let emb = policy.embed(&[goal]).concat();
    let mut r = eval::run_episodes(&[(goal, &emb, job_seed)], |s, g, n| policy.act(s, g, n));
    let r = r.pop().expect("one episode");
    let observations = r
        .observations
        .iter()
        .map(|o| {
            let mut out: Obs = [0.0; OBS_DIM];
            for (a, b) in out.iter_mut().zip(o) {
                *a = *b as f64;
            }
            out
        })
        .collect();
    RecordedEpisode {
        observations,
        success: r.success,
    }
}

/// Evaluate a policy on all train goals and all test goals.
pub fn evaluate(policy: &dyn Policy, cfg: &EvalConfig) -> EvalReport {
    evaluate_sets(policy, cfg, true, true)
}

/// Evaluate a policy on the train goals and/or the test goals (the goal list the learner's
/// evaluation of the same sets has).
pub fn evaluate_sets(policy: &dyn Policy, cfg: &EvalConfig, train: bool, test: bool) -> EvalReport {
    let goals = eval::goal_list(train, test, cfg.train_episodes, cfg.test_episodes);
    evaluate_ids(policy, &goals, cfg)
}

/// Evaluate a policy on the given catalogue goals, `reps[i]` episodes for goal i.
pub fn evaluate_goals(
    policy: &dyn Policy,
    goals: &[&str],
    reps: &[usize],
    cfg: &EvalConfig,
) -> EvalReport {
    let c = catalog();
    let goals: Vec<(DescrId, usize)> = goals
        .iter()
        .zip(reps)
        .map(|(g, &r)| (c.id(g).unwrap_or_else(|| panic!("{g:?}: not a goal")), r))
        .collect();
    evaluate_ids(policy, &goals, cfg)
}

/// The evaluation of `goals`: the jobs, each actor's share in batches of [`CHUNK`] (the
/// batches run in parallel), then the summary.
fn evaluate_ids(policy: &dyn Policy, goals: &[(DescrId, usize)], cfg: &EvalConfig) -> EvalReport {
    let c = catalog();
    let start = Instant::now();
    let texts: Vec<&str> = goals.iter().map(|g| c.text(g.0)).collect();
    let embeddings: BTreeMap<DescrId, Vec<f32>> = goals
        .iter()
        .map(|g| g.0)
        .zip(policy.embed(&texts))
        .collect();
    let jobs = eval::jobs(cfg.seed, cfg.epoch, goals);
    let batches: Vec<Vec<usize>> = eval::shares(jobs.len(), cfg.actors)
        .into_iter()
        .flat_map(|share| {
            share
                .chunks(CHUNK)
                .map(<[usize]>::to_vec)
                .collect::<Vec<_>>()
        })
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
    let outcomes: Vec<(usize, Outcome)> = batches
        .par_iter()
        .flat_map_iter(|batch| {
            let episodes: Vec<(&str, &[f32], u64)> = batch
                .iter()
                .map(|&k| {
                    let j = jobs[k];
                    (c.text(j.goal), embeddings[&j.goal].as_slice(), j.seed)
                })
                .collect();
            let records = eval::run_episodes(&episodes, |s, g, n| policy.act(s, g, n));
            let d = done.fetch_add(records.len(), Ordering::Relaxed) + records.len();
            if let Some(b) = &bar {
                b.set_position(d as u64);
            }
            batch
                .iter()
                .zip(&records)
                .map(|(&k, r)| (k, Outcome::from(r)))
                .collect::<Vec<_>>()
        })
        .collect();
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let seconds = start.elapsed().as_secs_f64();
    let outcomes: Vec<(DescrId, Outcome)> = outcomes
        .into_iter()
        .map(|(k, o)| (jobs[k].goal, o))
        .collect();
    let summary = eval::summarise(&outcomes);
    let r = &summary.rates;
    let defined = |v: &[f64], names: &mut dyn Iterator<Item = String>| {
        names
            .zip(v)
            .filter(|(_, x)| !x.is_nan())
            .map(|(k, x)| (k, *x))
            .collect::<BTreeMap<String, f64>>()
    };
    EvalReport {
        sr_train: r.train,
        sr_test: r.test,
        sr_train_by_predicate: defined(
            &r.by_predicate,
            &mut PREDICATES.iter().map(|p| p.to_string()),
        ),
        sr_test_by_type: defined(&r.by_type, &mut (1..=5).map(|t: u8| t.to_string())),
        per_goal: r
            .per_goal
            .iter()
            .map(|(g, (s, n))| (c.text(*g).to_string(), *s as f64 / *n as f64))
            .collect(),
        adaptation: summary.adaptation.map(|a| Adaptation {
            episodes: a.episodes,
            water: a.water,
            food: a.food,
        }),
        episodes: jobs.len(),
        episodes_per_second: jobs.len() as f64 / seconds,
    }
}

impl EvalReport {
    /// The columns of a metrics row (`metrics/epochs.csv`) this evaluation measures, by
    /// column name (NaN where the row has an empty cell).
    pub fn row(&self) -> Vec<(String, f64)> {
        let nan = f64::NAN;
        let get = |m: &BTreeMap<String, f64>, k: &str| m.get(k).copied().unwrap_or(nan);
        let mut out = vec![
            ("sr_train".to_string(), self.sr_train),
            ("sr_test".to_string(), self.sr_test),
        ];
        for t in 1..=5 {
            out.push((
                format!("sr_test_type{t}"),
                get(&self.sr_test_by_type, &t.to_string()),
            ));
        }
        for p in PREDICATES {
            let v = get(&self.sr_train_by_predicate, p);
            out.push((format!("sr_train_{}", p.to_lowercase()), v));
        }
        let a = self.adaptation.as_ref();
        out.push(("adapt_water".into(), a.map_or(nan, |a| a.water)));
        out.push(("adapt_food".into(), a.map_or(nan, |a| a.food)));
        out
    }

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
        if let Some(a) = &self.adaptation {
            s += &format!(
                "type-5 plant-growing test goals: water touched the target in {:.1}% of {} episodes, food in {:.1}%\n",
                100.0 * a.water,
                a.episodes,
                100.0 * a.food
            );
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
    use imagine_env::playground::STATE_DIM;
    use imagine_env::social_partner::is_plant_growing_goal;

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
        // Shares independence: the same scenes give the same outcomes whichever actor's
        // batch steps them (this policy treats rows independently).
        let r2 = evaluate(
            &GoScript,
            &EvalConfig {
                actors: 7,
                ..cfg.clone()
            },
        );
        assert_eq!(r.per_goal, r2.per_goal);
        // The row's columns are the report's numbers.
        let row: BTreeMap<String, f64> = r.row().into_iter().collect();
        assert_eq!(row["sr_train_go"], 1.0);
        assert_eq!(row["sr_test"], r.sr_test);
        assert_eq!(row.len(), 12);
        assert!(r.adaptation.is_some());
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

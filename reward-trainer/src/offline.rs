//! The offline reward-function benchmark: collect episodes with the scripted explorer, label the
//! final states with the social partner, train the reward function on the train goals only, and
//! measure F1 per goal on states s_t of held-out episodes (any t, not only the final one).

use std::collections::{BTreeMap, HashSet};
use std::time::Instant;

use burn::prelude::*;
use imagine_common::config::{Architecture, RewardConfig};
use imagine_env::grammar::{DescrId, Split, catalog};
use imagine_env::playground::{EPISODE_STEPS, Obs, STATE_DIM};
use imagine_env::rng::Rng;
use imagine_env::social_partner::describe;
use rayon::prelude::*;

use crate::memory::{Example, MemoryConfig, RewardMemory, f1_per_goal};
use crate::scripted::scripted_episode;
use crate::trainer::RewardTrainer;

/// Settings of an offline run.
#[derive(Clone, Debug)]
pub struct OfflineConfig {
    /// Episodes collected in all.
    pub episodes: usize,
    /// Seed of collection, initialisation and batches.
    pub seed: u64,
    /// MA-R or FA-R.
    pub arch: Architecture,
    /// Fraction of episodes held out for the final evaluation (capped by `eval_episodes_max`).
    pub eval_fraction: f64,
    /// At most this many evaluation episodes.
    pub eval_episodes_max: usize,
    /// States s_t evaluated per evaluation episode (t drawn uniformly in 1..=50, the final state
    /// always included).
    pub eval_steps: usize,
    /// Most recent training states held out for early stopping (the code holds out 120 of the
    /// last epoch; offline, with one big training set, more states give a steadier signal).
    pub early_stop_states: usize,
    /// Reward training settings (memory size, batches, epochs, patience, lr …).
    pub reward: RewardConfig,
    /// Show progress bars.
    pub progress: bool,
}

impl OfflineConfig {
    /// Defaults for `episodes` episodes: code settings for training.
    pub fn new(episodes: usize, seed: u64, arch: Architecture) -> Self {
        OfflineConfig {
            episodes,
            seed,
            arch,
            eval_fraction: 0.2,
            eval_episodes_max: 2000,
            eval_steps: 10,
            early_stop_states: 2000,
            reward: RewardConfig::default(),
            progress: false,
        }
    }
}

/// What the offline benchmark reports (the JSON it writes).
#[derive(Clone, Debug, serde::Serialize)]
pub struct OfflineReport {
    /// Mean F1 over train goals with at least one positive state in the evaluation set.
    pub f1_train: f64,
    /// Mean F1 over test goals with at least one positive state in the evaluation set.
    pub f1_test: f64,
    /// Mean F1 of the test goals of each generalisation type ("1" … "5").
    pub f1_by_type: BTreeMap<String, f64>,
    /// Episodes collected.
    pub episodes: usize,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// "modular" or "flat".
    pub arch: String,
    /// Training / evaluation episodes.
    pub train_episodes: usize,
    /// Evaluation episodes.
    pub eval_episodes: usize,
    /// States evaluated.
    pub eval_states: usize,
    /// Train / test goals that had positives in the evaluation set (the F1 averages' sizes).
    pub goals_evaluated: BTreeMap<String, usize>,
    /// Training epochs run and the one kept.
    pub epochs: usize,
    /// Epoch kept by early stopping.
    pub best_epoch: Option<usize>,
    /// Early-stopping F1 of the kept parameters (final states of held-out training episodes).
    pub early_stop_f1: f64,
    /// Seconds spent collecting / training / evaluating.
    pub phase_seconds: BTreeMap<String, f64>,
    /// F1 of every evaluated goal.
    pub per_goal: BTreeMap<String, f64>,
}

struct Collected {
    first: Obs,
    observations: Vec<Obs>,
}

fn to_state(first: &Obs, o: &Obs) -> [f32; STATE_DIM] {
    let mut s = [0.0f32; STATE_DIM];
    imagine_env::state::write(o, first, &mut s, |x| x as f32);
    s
}

fn bar(n: usize, what: &str, show: bool) -> Option<indicatif::ProgressBar> {
    show.then(|| {
        let b = indicatif::ProgressBar::new(n as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "{what:>10} {{bar:40}} {{pos}}/{{len}} {{per_sec}} eta {{eta}}"
            ))
            .expect("static template"),
        );
        b
    })
}

/// Run the benchmark: collect → label → train → score the held-out episodes → summarise.
pub fn run(cfg: &OfflineConfig) -> OfflineReport {
    let start = Instant::now();
    let mut phases = BTreeMap::new();
    let episodes = collect(cfg);
    let n_eval = ((cfg.episodes as f64 * cfg.eval_fraction) as usize)
        .min(cfg.eval_episodes_max)
        .min(cfg.episodes / 2);
    let n_train = cfg.episodes - n_eval;
    let (train_eps, eval_eps) = episodes.split_at(n_train);
    phases.insert("collect".to_string(), start.elapsed().as_secs_f64());
    let t = Instant::now();
    let (memory, held_out_from) = label(cfg, train_eps);
    let (mut trainer, upd) = train(cfg, &memory, held_out_from);
    phases.insert("train".to_string(), t.elapsed().as_secs_f64());
    let t = Instant::now();
    let (scores, eval_states) = score_held_out(cfg, &mut trainer, eval_eps);
    phases.insert("evaluate".to_string(), t.elapsed().as_secs_f64());
    let s = Summary::of(&scores);
    OfflineReport {
        f1_train: s.mean("train"),
        f1_test: s.mean("test"),
        f1_by_type: s.by_type(),
        episodes: cfg.episodes,
        seconds: start.elapsed().as_secs_f64(),
        arch: match cfg.arch {
            Architecture::Modular => "modular",
            Architecture::Flat => "flat",
        }
        .to_string(),
        train_episodes: n_train,
        eval_episodes: n_eval,
        eval_states,
        goals_evaluated: s.counts(),
        epochs: upd.epochs,
        best_epoch: upd.best_epoch,
        early_stop_f1: upd.best_f1,
        phase_seconds: phases,
        per_goal: s.per_goal,
    }
}

/// Collect the scripted episodes (parallel; each episode has its own seeded stream, so the
/// thread count does not change the data).
fn collect(cfg: &OfflineConfig) -> Vec<Collected> {
    let b = bar(cfg.episodes, "collect", cfg.progress);
    let episodes = (0..cfg.episodes)
        .into_par_iter()
        .map(|i| {
            let mut rng = Rng::derive(cfg.seed, i as u64);
            let e = scripted_episode(&mut rng);
            if let Some(b) = &b {
                b.inc(1);
            }
            Collected {
                first: e.observations[0],
                observations: e.observations,
            }
        })
        .collect();
    if let Some(b) = b {
        b.finish_and_clear();
    }
    episodes
}

/// Label the final states: positives = train descriptions; negatives = the other train goals
/// known by then (known = described at least once before, as the social partner reveals goals
/// one by one). Returns the memory and the first state held out for early stopping.
fn label(cfg: &OfflineConfig, train_eps: &[Collected]) -> (RewardMemory, u64) {
    let mut memory = RewardMemory::new(
        MemoryConfig {
            capacity: cfg.reward.memory.max(train_eps.len()),
            batch_goals: cfg.reward.batch_goals,
            p_positive: cfg.reward.p_positive,
        },
        catalog().strings.len(),
    );
    let mut known: Vec<DescrId> = Vec::new();
    let mut known_set: HashSet<DescrId> = HashSet::new();
    for e in train_eps {
        let last = e.observations.last().expect("51 observations");
        let d = describe(&e.first, last).expect("scripted scenes are describable");
        let pos = d.train_ids();
        let neg: Vec<DescrId> = known.iter().copied().filter(|g| !pos.contains(g)).collect();
        memory.add(&to_state(&e.first, last), &pos, &neg);
        for g in pos {
            if known_set.insert(g) {
                known.push(g);
            }
        }
    }
    let held_out_from = memory
        .next_id()
        .saturating_sub(cfg.early_stop_states.min(train_eps.len() / 5) as u64);
    (memory, held_out_from)
}

/// Train the reward function once on the labelled memory, with progress.
fn train(
    cfg: &OfflineConfig,
    memory: &RewardMemory,
    held_out_from: u64,
) -> (RewardTrainer, crate::trainer::UpdateReport) {
    let device = Device::flex().autodiff();
    let mut rng = Rng::derive(cfg.seed, 1 << 40);
    let model = cfg
        .arch
        .reward_model(cfg.reward.lstm_init, &device, &mut rng)
        .expect("shipped OR weights load");
    let mut trainer = RewardTrainer::new(model, cfg.reward.clone(), device);
    // Offline there is one update over a fixed data set: score early stopping with the current
    // encoder (the code's per-epoch F1 uses embeddings cached before the update, which only
    // makes sense when updates repeat every 1,200 episodes).
    trainer.f1_with_cached_embeddings = false;
    let epochs_bar = bar(cfg.reward.max_epochs, "train", cfg.progress);
    let on_epoch = |epoch: usize, loss: f64, f1: f64| {
        tracing::info!(epoch, loss, early_stop_f1 = f1, "reward training epoch");
        if let Some(b) = &epochs_bar {
            b.set_position(epoch as u64 + 1);
            b.set_message(format!("loss {loss:.4} f1 {f1:.3}"));
        }
    };
    let upd = trainer
        .update(memory, held_out_from, &mut rng, on_epoch)
        .expect("parameters round-trip");
    if let Some(b) = epochs_bar {
        b.finish_and_clear();
    }
    (trainer, upd)
}

/// Score every achievable goal on sampled states s_t of the held-out episodes (the final one
/// and `eval_steps − 1` random t). Returns (goal, F1, positives) and the states evaluated.
fn score_held_out(
    cfg: &OfflineConfig,
    trainer: &mut RewardTrainer,
    eval_eps: &[Collected],
) -> (Vec<(DescrId, f64, usize)>, usize) {
    let c = catalog();
    let mut states: Vec<f32> = Vec::new();
    let mut labels: Vec<Vec<DescrId>> = Vec::new();
    let mut srng = Rng::derive(cfg.seed, 2 << 40);
    for e in eval_eps {
        let mut ts: Vec<usize> = vec![EPISODE_STEPS];
        ts.extend((1..cfg.eval_steps).map(|_| 1 + srng.below(EPISODE_STEPS)));
        for t in ts {
            let o = &e.observations[t];
            states.extend_from_slice(&to_state(&e.first, o));
            let d = describe(&e.first, o).expect("describable");
            labels.push(d.as_slice().to_vec());
        }
    }
    let n = labels.len();
    let goals: Vec<DescrId> = c.ids(Split::Train).chain(c.ids(Split::Test)).collect();
    let emb = trainer.embeddings(&goals);
    let b = bar(goals.len(), "evaluate", cfg.progress);
    let mut scores = Vec::with_capacity(goals.len());
    for (g, e) in goals.iter().zip(&emb) {
        let h: Vec<f32> = std::iter::repeat_n(e.as_slice(), n)
            .flatten()
            .copied()
            .collect();
        let pred: Vec<bool> = trainer
            .probabilities(&states, &h)
            .into_iter()
            .map(imagine_common::nets::binary_reward)
            .collect();
        let examples: Vec<Example> = labels
            .iter()
            .enumerate()
            .map(|(i, l)| Example {
                state: i as u64,
                goal: *g,
                label: l.contains(g),
            })
            .collect();
        let positives = examples.iter().filter(|e| e.label).count();
        let (_, f1) = f1_per_goal(&examples, &pred);
        scores.push((*g, f1, positives));
        if let Some(b) = &b {
            b.inc(1);
        }
    }
    if let Some(b) = b {
        b.finish_and_clear();
    }
    (scores, n)
}

/// F1 per goal and its means by split and test type, over the goals with at least one positive
/// state.
struct Summary {
    per_goal: BTreeMap<String, f64>,
    groups: BTreeMap<String, Vec<f64>>,
}

impl Summary {
    fn of(scores: &[(DescrId, f64, usize)]) -> Summary {
        let c = catalog();
        let mut per_goal = BTreeMap::new();
        let mut groups: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        for &(g, f1, positives) in scores {
            if positives == 0 {
                continue;
            }
            per_goal.insert(c.text(g).to_string(), f1);
            groups
                .entry(c.split(g).name().to_string())
                .or_default()
                .push(f1);
            if let Some(t) = c.test_type(g) {
                groups.entry(format!("type{t}")).or_default().push(f1);
            }
        }
        Summary { per_goal, groups }
    }

    fn mean(&self, k: &str) -> f64 {
        self.groups
            .get(k)
            .map(|v| v.iter().sum::<f64>() / v.len() as f64)
            .unwrap_or(f64::NAN)
    }

    fn by_type(&self) -> BTreeMap<String, f64> {
        (1..=5)
            .filter(|t| self.groups.contains_key(&format!("type{t}")))
            .map(|t| (t.to_string(), self.mean(&format!("type{t}"))))
            .collect()
    }

    fn counts(&self) -> BTreeMap<String, usize> {
        ["train", "test"]
            .iter()
            .map(|k| (k.to_string(), self.groups.get(*k).map_or(0, |v| v.len())))
            .collect()
    }
}

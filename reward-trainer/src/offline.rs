//! The offline reward-function benchmark: collect episodes with the scripted explorer, label the
//! final states with the social partner, train the reward function on the train goals only, and
//! measure F1 per goal on states s_t of held-out episodes (any t, not only the final one).

use std::collections::{BTreeMap, HashSet};
use std::time::Instant;

use burn::prelude::*;
use imagine_common::config::{Architecture, RewardConfig};
use imagine_common::nets::RewardModel;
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

/// Run the benchmark.
pub fn run(cfg: &OfflineConfig) -> OfflineReport {
    let start = Instant::now();
    let c = catalog();
    let mut phases = BTreeMap::new();

    // 1. Collect (parallel; each episode has its own seeded stream, so the thread count does
    // not change the data).
    let b = bar(cfg.episodes, "collect", cfg.progress);
    let episodes: Vec<Collected> = (0..cfg.episodes)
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
    let n_eval = ((cfg.episodes as f64 * cfg.eval_fraction) as usize)
        .min(cfg.eval_episodes_max)
        .min(cfg.episodes / 2);
    let n_train = cfg.episodes - n_eval;
    let (train_eps, eval_eps) = episodes.split_at(n_train);
    phases.insert("collect".to_string(), start.elapsed().as_secs_f64());

    // 2. Label final states: positives = train descriptions; negatives = the other train goals
    // known by then (known = described at least once before, as the social partner reveals
    // goals one by one).
    let t_train = Instant::now();
    let mut memory = RewardMemory::new(
        MemoryConfig {
            capacity: cfg.reward.memory.max(n_train),
            batch_goals: cfg.reward.batch_goals,
            p_positive: cfg.reward.p_positive,
        },
        c.strings.len(),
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
        .saturating_sub(cfg.early_stop_states.min(n_train / 5) as u64);

    // 3. Train.
    let device = Device::flex().autodiff();
    let mut rng = Rng::derive(cfg.seed, 1 << 40);
    let epochs_bar = bar(cfg.reward.max_epochs, "train", cfg.progress);
    let on_epoch = |epoch: usize, loss: f64, f1: f64| {
        tracing::info!(epoch, loss, early_stop_f1 = f1, "reward training epoch");
        if let Some(b) = &epochs_bar {
            b.set_position(epoch as u64 + 1);
            b.set_message(format!("loss {loss:.4} f1 {f1:.3}"));
        }
    };
    let model = cfg
        .arch
        .reward_model(cfg.reward.lstm_init, &device, &mut rng)
        .expect("shipped OR weights load");
    let report = train_and_eval(
        model,
        cfg,
        &memory,
        held_out_from,
        eval_eps,
        &device,
        &mut rng,
        on_epoch,
    );
    if let Some(b) = epochs_bar {
        b.finish_and_clear();
    }
    let (upd, scores, eval_states, t_eval) = report;
    phases.insert(
        "train".to_string(),
        t_train.elapsed().as_secs_f64() - t_eval,
    );
    phases.insert("evaluate".to_string(), t_eval);

    // 4. Aggregate F1 per goal, only over goals with at least one positive state.
    let mut per_goal = BTreeMap::new();
    let mut groups: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for (g, f1, positives) in scores {
        if positives == 0 {
            continue;
        }
        per_goal.insert(c.text(g).to_string(), f1);
        let split = c.split(g);
        groups.entry(split.name().to_string()).or_default().push(f1);
        if let Some(t) = c.test_type(g) {
            groups.entry(format!("type{t}")).or_default().push(f1);
        }
    }
    let mean = |k: &str| {
        groups
            .get(k)
            .map(|v| v.iter().sum::<f64>() / v.len() as f64)
            .unwrap_or(f64::NAN)
    };
    let f1_by_type = (1..=5)
        .filter(|t| groups.contains_key(&format!("type{t}")))
        .map(|t| (t.to_string(), mean(&format!("type{t}"))))
        .collect();
    let goals_evaluated = ["train", "test"]
        .iter()
        .map(|k| (k.to_string(), groups.get(*k).map_or(0, |v| v.len())))
        .collect();
    OfflineReport {
        f1_train: mean("train"),
        f1_test: mean("test"),
        f1_by_type,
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
        goals_evaluated,
        epochs: upd.epochs,
        best_epoch: upd.best_epoch,
        early_stop_f1: upd.best_f1,
        phase_seconds: phases,
        per_goal,
    }
}

/// Train, then score every achievable goal on sampled states of the evaluation episodes.
/// Returns (update report, (goal, F1, positives), states evaluated, evaluation seconds).
#[allow(clippy::too_many_arguments)]
fn train_and_eval(
    model: RewardModel,
    cfg: &OfflineConfig,
    memory: &RewardMemory,
    held_out_from: u64,
    eval_eps: &[Collected],
    device: &Device,
    rng: &mut Rng,
    on_epoch: impl FnMut(usize, f64, f64),
) -> (
    crate::trainer::UpdateReport,
    Vec<(DescrId, f64, usize)>,
    usize,
    f64,
) {
    let mut trainer = RewardTrainer::new(model, cfg.reward.clone(), device.clone());
    // Offline there is one update over a fixed data set: score early stopping with the current
    // encoder (the code's per-epoch F1 uses embeddings cached before the update, which only
    // makes sense when updates repeat every 1,200 episodes).
    trainer.f1_with_cached_embeddings = false;
    let upd = trainer
        .update(memory, held_out_from, rng, on_epoch)
        .expect("parameters round-trip");

    let t = Instant::now();
    let c = catalog();
    // Sampled states with their SP labels.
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
        let mut h = Vec::with_capacity(n * e.len());
        for _ in 0..n {
            h.extend_from_slice(e);
        }
        let probs = trainer.probabilities(&states, &h);
        let examples: Vec<Example> = labels
            .iter()
            .enumerate()
            .map(|(i, l)| Example {
                state: i as u64,
                goal: *g,
                label: l.contains(g),
            })
            .collect();
        let pred: Vec<bool> = probs
            .into_iter()
            .map(imagine_common::nets::binary_reward)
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
    (upd, scores, n, t.elapsed().as_secs_f64())
}

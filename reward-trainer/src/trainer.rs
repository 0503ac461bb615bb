//! Training the learned reward function (spec §8): balanced batches from the reward memory, mean
//! BCE on the OR output, Adam over encoder + cast + per-object network (the OR network is
//! frozen), epochs of 200 batches, F1 on the held-out states after each epoch, stop after 15
//! epochs without improvement, restore the best parameters.

use std::collections::HashMap;

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use imagine_common::config::RewardConfig;
use imagine_common::nets::{
    EMBED_DIM, NetIoError, RewardModel, TrainingState, adam, load_bytes, to_bytes,
};
use imagine_env::grammar::{DescrId, MAX_TOKENS, VOCAB_SIZE, catalog, encode_goal};
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;

use crate::memory::{Example, RewardMemory, f1_per_goal};

/// The best epoch of an update so far: its index, mean F1, parameters and per-goal F1 rows.
type BestEpoch = (usize, f64, Vec<u8>, Vec<(DescrId, f64, usize)>);

/// Mean binary cross-entropy of probabilities `p` against labels `y` (both `[B, 1]`).
fn bce(p: Tensor<2>, y: Tensor<2>) -> Tensor<1> {
    let p = p.clamp(1e-7, 1.0 - 1e-7);
    let ll = y.clone() * p.clone().log() + y.neg().add_scalar(1.0) * p.neg().add_scalar(1.0).log();
    ll.mean().neg()
}

/// One-hot encodings of catalog goals, cached.
#[derive(Default)]
struct GoalCodes(HashMap<DescrId, [f32; MAX_TOKENS * VOCAB_SIZE]>);

impl GoalCodes {
    fn get(&mut self, g: DescrId) -> &[f32] {
        self.0.entry(g).or_insert_with(|| {
            encode_goal(catalog().text(g)).expect("catalog goals are in the vocabulary")
        })
    }
    fn tensor(&mut self, goals: &[DescrId], device: &Device) -> Tensor<3> {
        let mut v = Vec::with_capacity(goals.len() * MAX_TOKENS * VOCAB_SIZE);
        for &g in goals {
            v.extend_from_slice(self.get(g));
        }
        Tensor::from_data(
            TensorData::new(v, [goals.len(), MAX_TOKENS, VOCAB_SIZE]),
            device,
        )
    }
}

/// Outcome of one reward-function update.
#[derive(Clone, Debug, serde::Serialize)]
pub struct UpdateReport {
    /// Training epochs run.
    pub epochs: usize,
    /// Epoch whose parameters were kept (0-based), if any epoch improved.
    pub best_epoch: Option<usize>,
    /// Held-out F1 of the kept parameters (−1 if nothing was held out).
    pub best_f1: f64,
    /// Mean training loss of each epoch.
    pub losses: Vec<f64>,
    /// Held-out F1 after each epoch.
    pub f1s: Vec<f64>,
    /// Per-goal held-out F1 of the kept parameters: (goal id, F1, examples).
    pub per_goal: Vec<(DescrId, f64, usize)>,
}

/// The reward function with its optimiser; the optimiser persists across updates, as in the code.
pub struct RewardTrainer {
    model: RewardModel,
    optimizer: ModuleOptimizer,
    cfg: RewardConfig,
    device: Device,
    codes: GoalCodes,
    /// Use embeddings from the encoder as it was before the update for the per-epoch F1 (the
    /// code's quirk, default) instead of recomputing them with the current encoder.
    pub f1_with_cached_embeddings: bool,
}

impl RewardTrainer {
    /// A trainer for `model` (on an autodiff device) with Adam(lr, betas 0.9/0.999, eps 1e-8).
    pub fn new(model: RewardModel, cfg: RewardConfig, device: Device) -> Self {
        let optimizer = adam();
        RewardTrainer {
            model,
            optimizer,
            cfg,
            device,
            codes: GoalCodes::default(),
            f1_with_cached_embeddings: true,
        }
    }

    /// A trainer with the same parameters and a fresh optimiser: it embeds goals while the
    /// real one trains in the background (free-running) and is dropped afterwards.
    pub fn twin(&self) -> Self {
        let mut t = RewardTrainer::new(self.model.clone(), self.cfg.clone(), self.device.clone());
        t.f1_with_cached_embeddings = self.f1_with_cached_embeddings;
        t
    }

    /// The current model.
    pub fn model(&self) -> &RewardModel {
        &self.model
    }

    /// Embeddings of `goals` under the current encoder (no gradient), `[n][100]`.
    pub fn embeddings(&mut self, goals: &[DescrId]) -> Vec<Vec<f32>> {
        if goals.is_empty() {
            return Vec::new();
        }
        let t = self.codes.tensor(goals, &self.device);
        let h = self.model.encoder().forward(t).detach();
        let v = h.into_data().try_to_vec::<f32>().expect("f32");
        v.chunks(EMBED_DIM).map(|c| c.to_vec()).collect()
    }

    /// Embeddings of arbitrary goal sentences (imagined ones included: they are built from known
    /// words), `[n][100]`; errors name the unknown word.
    pub fn embed_texts(
        &self,
        texts: &[&str],
    ) -> Result<Vec<Vec<f32>>, imagine_env::grammar::EncodeError> {
        if texts.is_empty() {
            return Ok(Vec::new());
        }
        let mut v = Vec::with_capacity(texts.len() * MAX_TOKENS * VOCAB_SIZE);
        for t in texts {
            v.extend_from_slice(&encode_goal(t)?);
        }
        let codes = Tensor::<3>::from_data(
            TensorData::new(v, [texts.len(), MAX_TOKENS, VOCAB_SIZE]),
            &self.device,
        );
        let h = self.model.encoder().forward(codes).detach();
        Ok(h.into_data()
            .try_to_vec::<f32>()
            .expect("f32")
            .chunks(EMBED_DIM)
            .map(|c| c.to_vec())
            .collect())
    }

    /// Reward probabilities for (state, goal embedding) pairs, chunked; runs an inference copy
    /// on the plain device (no autodiff graph).
    pub fn probabilities(&self, states: &[f32], embeddings: &[f32]) -> Vec<f32> {
        let model = self.model.valid();
        let device = self.device.clone().inner();
        let n = states.len() / STATE_DIM;
        let chunk = 8192;
        let mut out = Vec::with_capacity(n);
        for start in (0..n).step_by(chunk) {
            let m = chunk.min(n - start);
            let s = Tensor::<2>::from_data(
                TensorData::new(
                    states[start * STATE_DIM..(start + m) * STATE_DIM].to_vec(),
                    [m, STATE_DIM],
                ),
                &device,
            );
            let h = Tensor::<2>::from_data(
                TensorData::new(
                    embeddings[start * EMBED_DIM..(start + m) * EMBED_DIM].to_vec(),
                    [m, EMBED_DIM],
                ),
                &device,
            );
            let p = model.prob(s, h);
            out.extend(p.into_data().try_to_vec::<f32>().expect("f32"));
        }
        out
    }

    /// Predictions (binary reward, round half to even) for labelled examples.
    fn predict(
        &self,
        memory: &RewardMemory,
        examples: &[Example],
        emb: &HashMap<DescrId, Vec<f32>>,
    ) -> Vec<bool> {
        let mut states = Vec::with_capacity(examples.len() * STATE_DIM);
        let mut h = Vec::with_capacity(examples.len() * EMBED_DIM);
        for e in examples {
            states.extend_from_slice(memory.state(e.state));
            h.extend_from_slice(&emb[&e.goal]);
        }
        self.probabilities(&states, &h)
            .into_iter()
            .map(imagine_common::nets::binary_reward)
            .collect()
    }

    fn embedding_map(&mut self, goals: &[DescrId]) -> HashMap<DescrId, Vec<f32>> {
        goals.iter().copied().zip(self.embeddings(goals)).collect()
    }

    /// One optimisation step on a batch; returns the loss.
    fn step(&mut self, memory: &RewardMemory, batch: &[Example]) -> f64 {
        // Embed each distinct goal once, then gather: the LSTM runs on ≤ 191 goals, not 512.
        let mut uniq: Vec<DescrId> = batch.iter().map(|e| e.goal).collect();
        uniq.sort();
        uniq.dedup();
        let index: HashMap<DescrId, i32> = uniq
            .iter()
            .enumerate()
            .map(|(i, &g)| (g, i as i32))
            .collect();
        let n = batch.len();
        let mut states = Vec::with_capacity(n * STATE_DIM);
        let mut rows = Vec::with_capacity(n);
        let mut labels = Vec::with_capacity(n);
        for e in batch {
            states.extend_from_slice(memory.state(e.state));
            rows.push(index[&e.goal]);
            labels.push(if e.label { 1.0f32 } else { 0.0 });
        }
        let d = &self.device;
        let codes = self.codes.tensor(&uniq, d);
        let h_uniq = self.model.encoder().forward(codes); // [U,100]
        let rows = Tensor::<1, Int>::from_data(TensorData::new(rows, [n]), d);
        let h = h_uniq.select(0, rows); // [n,100]
        let s = Tensor::<2>::from_data(TensorData::new(states, [n, STATE_DIM]), d);
        let y = Tensor::<2>::from_data(TensorData::new(labels, [n, 1]), d);
        let loss = bce(self.model.prob(s, h), y);
        let value = loss.clone().into_scalar::<f32>() as f64;
        let grads = GradientsParams::from_grads(loss.backward(), &self.model);
        self.model = self.optimizer.step(self.cfg.lr, self.model.clone(), grads);
        value
    }

    /// One update (spec §8): states with id ≥ `held_out_from` are held out for F1; up to
    /// `max_epochs` epochs of `batches_per_epoch` batches; keep the parameters of the best
    /// held-out F1 (strict improvement; the first epoch always counts); stop after `patience`
    /// epochs without improvement. `on_epoch` sees (epoch, loss, F1).
    pub fn update(
        &mut self,
        memory: &RewardMemory,
        held_out_from: u64,
        rng: &mut Rng,
        mut on_epoch: impl FnMut(usize, f64, f64),
    ) -> Result<UpdateReport, NetIoError> {
        let held_out = memory.labelled_since(held_out_from);
        let goals: Vec<DescrId> = memory.goals().to_vec();
        let cached = self.embedding_map(&goals);
        // (epoch, F1, parameters, per-goal F1) of the best epoch so far.
        let mut best: Option<BestEpoch> = None;
        let (mut losses, mut f1s) = (Vec::new(), Vec::new());
        let mut since_best = 0;
        for epoch in 0..self.cfg.max_epochs {
            let mut total = 0.0;
            let mut batches = 0;
            for _ in 0..self.cfg.batches_per_epoch {
                let batch = memory.batch(held_out_from, rng);
                if batch.is_empty() {
                    continue;
                }
                total += self.step(memory, &batch);
                batches += 1;
            }
            let loss = total / batches.max(1) as f64;
            let emb = if self.f1_with_cached_embeddings {
                cached.clone()
            } else {
                self.embedding_map(&goals)
            };
            let (per_goal, f1) = if held_out.is_empty() {
                (Vec::new(), -1.0)
            } else {
                let pred = self.predict(memory, &held_out, &emb);
                f1_per_goal(&held_out, &pred)
            };
            losses.push(loss);
            f1s.push(f1);
            on_epoch(epoch, loss, f1);
            if best.as_ref().is_none_or(|b| f1 > b.1) {
                best = Some((epoch, f1, to_bytes(&self.model)?, per_goal));
                since_best = 0;
            } else {
                since_best += 1;
                if since_best >= self.cfg.patience {
                    break;
                }
            }
        }
        let (best_epoch, best_f1, bytes, per_goal) = best.expect("at least one epoch");
        self.model = load_bytes(self.model.clone(), &bytes)?.after_load();
        Ok(UpdateReport {
            epochs: losses.len(),
            best_epoch: Some(best_epoch),
            best_f1,
            losses,
            f1s,
            per_goal,
        })
    }

    /// Parameters as burnpack bytes of the inner network (for broadcasting; the learner's
    /// `RewardModel::load` reads them).
    pub fn model_bytes(&self) -> Result<Vec<u8>, NetIoError> {
        self.model.to_bytes()
    }

    /// Everything a checkpoint needs to continue training exactly: parameters, the Adam state
    /// and the parameter ids it is keyed by.
    pub fn save_state(&self) -> Result<TrainingState, NetIoError> {
        TrainingState::save(&self.model, &self.optimizer)
    }

    /// Continue from a [`TrainingState`] saved by a trainer of the same architecture.
    pub fn restore_state(&mut self, state: &TrainingState) -> Result<(), NetIoError> {
        let (model, optimizer) = state.restore(self.model.clone())?;
        self.model = model.after_load();
        self.optimizer = optimizer;
        Ok(())
    }
}

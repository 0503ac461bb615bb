//! The learner's inference copy of the learned reward function: it answers hindsight's batched
//! questions ([`RewardScorer`]), scores evaluation final states for the zero-shot F1, and
//! embeds goals with the current encoder.

use burn::prelude::*;

use imagine_common::config::RewardConfig;
use imagine_common::nets::{NetIoError, RewardModel, all_finite, binary_reward};
use imagine_common::wire::EMBED_DIM;
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;

use crate::hindsight::{RewardScorer, ScoreQuery};

/// The reward function as the learner uses it (the reward-trainer's architecture: its
/// parameter blobs only load into the same one).
pub struct Scorer {
    /// The network, on the plain device.
    pub net: RewardModel,
    device: Device,
}

impl RewardScorer for Scorer {
    fn score(&mut self, q: &ScoreQuery, out: &mut [bool]) {
        // One batched call per query; the MA-R fast path skips the input's zero columns.
        let p = self.net.score_pairs(&q.states, &q.goals, &q.pairs);
        for (o, p) in out.iter_mut().zip(p) {
            *o = binary_reward(p);
        }
    }
}

impl Scorer {
    /// A scorer of `cfg.arch` (its parameters are replaced by the reward-trainer's).
    pub fn new(cfg: &RewardConfig, device: Device) -> Result<Scorer, NetIoError> {
        let net = cfg
            .arch
            .reward_model(cfg.lstm_init, &device, &mut Rng::new(0))?;
        Ok(Scorer { net, device })
    }

    /// Load the reward-trainer's parameters; bytes that do not load, or parameters that are
    /// not all finite, are refused and the current network is kept.
    pub fn try_load(&mut self, bytes: &[u8]) -> Result<(), String> {
        let net = self.net.clone().load(bytes).map_err(|e| e.to_string())?;
        if !all_finite(&net) {
            return Err("a NaN or infinite parameter".into());
        }
        self.net = net;
        Ok(())
    }

    /// Goal embeddings with the current encoder (catalog sentences).
    pub fn embed(&self, texts: &[&str]) -> Vec<Vec<f32>> {
        self.net
            .embed_texts(texts, &self.device)
            .expect("catalog goals are in the vocabulary")
    }

    /// Binary rewards of every (state, goal) pair, goal-major (entry g·n + i), scored in chunks
    /// of states so memory stays bounded on big evaluations.
    pub fn reward_matrix(&self, states: &[f32], goals: &[f32]) -> Vec<bool> {
        let n = states.len() / STATE_DIM;
        let k = goals.len() / EMBED_DIM;
        let mut out = vec![false; n * k];
        let chunk = (32_768 / k.max(1)).max(1);
        for a in (0..n).step_by(chunk) {
            let b = (a + chunk).min(n);
            let pairs: Vec<(u32, u32)> = (0..b - a)
                .flat_map(|i| (0..k).map(move |j| (i as u32, j as u32)))
                .collect();
            let p = self
                .net
                .score_pairs(&states[a * STATE_DIM..b * STATE_DIM], goals, &pairs);
            for (&(i, j), &v) in pairs.iter().zip(&p) {
                out[j as usize * n + a + i as usize] = binary_reward(v);
            }
        }
        out
    }
}

//! The learned reward function of either architecture (MA-R, the paper's; FA-R, spec §6.5): the
//! one place where `reward.arch` picks the network. The reward-trainer trains it; the learner
//! scores hindsight candidates and evaluation states with an inference copy.

use burn::prelude::*;

use super::encoder::{EMBED_DIM, LanguageEncoder, LanguageEncoderConfig, LstmInit, goals_tensor};
use super::flat::{FlatReward, FlatRewardConfig};
use super::io::{NetIoError, load_bytes, to_bytes};
use super::reward::{RewardNet, RewardNetConfig};
use crate::config::Architecture;
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;

/// A reward function: (state, goal embedding) → probability that the goal holds.
#[derive(Module, Debug)]
// A module: one per process, its variants' sizes are their parameter handles.
#[allow(clippy::large_enum_variant)]
pub enum RewardModel {
    /// MA-R: per-object network and the frozen OR network.
    Modular(RewardNet),
    /// FA-R: attention over the whole state, then an MLP.
    Flat(FlatReward),
}

impl Architecture {
    /// A freshly initialised reward function of this architecture (encoder first, from `rng`).
    pub fn reward_model(
        self,
        lstm_init: LstmInit,
        device: &Device,
        rng: &mut Rng,
    ) -> Result<RewardModel, NetIoError> {
        let encoder = LanguageEncoderConfig::new().with_init(lstm_init);
        Ok(match self {
            Architecture::Modular => RewardModel::Modular(
                RewardNetConfig::new()
                    .with_encoder(encoder)
                    .init(device, rng)?,
            ),
            Architecture::Flat => RewardModel::Flat(
                FlatRewardConfig::new()
                    .with_encoder(encoder)
                    .init(device, rng),
            ),
        })
    }
}

impl RewardModel {
    /// The architecture.
    pub fn arch(&self) -> Architecture {
        match self {
            RewardModel::Modular(_) => Architecture::Modular,
            RewardModel::Flat(_) => Architecture::Flat,
        }
    }

    /// The language encoder inside (shared with the policy through the goal embeddings).
    pub fn encoder(&self) -> &LanguageEncoder {
        match self {
            RewardModel::Modular(m) => &m.encoder,
            RewardModel::Flat(m) => &m.encoder,
        }
    }

    /// Reward probability from states `[B, 240]` and goal embeddings `[B, 100]` → `[B, 1]`.
    pub fn prob(&self, states: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        match self {
            RewardModel::Modular(m) => m.forward_embedding(states, h),
            RewardModel::Flat(m) => m.forward_embedding(states, h),
        }
    }

    /// Embeddings of catalog-vocabulary sentences, one row of 100 floats each; `None` if a word
    /// is not in the vocabulary.
    pub fn embed_texts(&self, texts: &[&str], device: &Device) -> Option<Vec<Vec<f32>>> {
        let x = goals_tensor(texts, device).ok()?;
        Some(
            self.encoder()
                .forward(x)
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32")
                .chunks(EMBED_DIM)
                .map(|c| c.to_vec())
                .collect(),
        )
    }

    /// Reward probabilities of (state row, goal row) pairs: `states` n×240, `goals` k×100
    /// (embeddings). MA-R takes its fast pair path ([`RewardNet::score_pairs`]); FA-R
    /// materialises the pairs. Inference only.
    pub fn score_pairs(&self, states: &[f32], goals: &[f32], pairs: &[(u32, u32)]) -> Vec<f32> {
        match self {
            RewardModel::Modular(n) => n.score_pairs(states, goals, pairs),
            RewardModel::Flat(n) => {
                if pairs.is_empty() {
                    return Vec::new();
                }
                let device = n.cast.weight.val().device();
                let mut s = Vec::with_capacity(pairs.len() * STATE_DIM);
                let mut h = Vec::with_capacity(pairs.len() * EMBED_DIM);
                for &(i, j) in pairs {
                    let (i, j) = (i as usize, j as usize);
                    s.extend_from_slice(&states[i * STATE_DIM..(i + 1) * STATE_DIM]);
                    h.extend_from_slice(&goals[j * EMBED_DIM..(j + 1) * EMBED_DIM]);
                }
                let b = pairs.len();
                let s = Tensor::<2>::from_data(TensorData::new(s, [b, STATE_DIM]), &device);
                let h = Tensor::<2>::from_data(TensorData::new(h, [b, EMBED_DIM]), &device);
                n.forward_embedding(s, h)
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32")
            }
        }
    }

    /// Restore invariants after parameters were loaded or re-tracked (MA-R: the OR network
    /// stays frozen).
    pub fn after_load(self) -> Self {
        match self {
            RewardModel::Modular(m) => RewardModel::Modular(m.freeze_or()),
            f => f,
        }
    }

    /// The parameters as burnpack bytes of the inner network (the `reward.bpk` / broadcast
    /// format, independent of this enum).
    pub fn to_bytes(&self) -> Result<Vec<u8>, NetIoError> {
        match self {
            RewardModel::Modular(m) => to_bytes(m),
            RewardModel::Flat(m) => to_bytes(m),
        }
    }

    /// Load burnpack bytes written by [`RewardModel::to_bytes`] (same architecture).
    pub fn load(self, bytes: &[u8]) -> Result<RewardModel, NetIoError> {
        Ok(match self {
            RewardModel::Modular(m) => RewardModel::Modular(load_bytes(m, bytes)?),
            RewardModel::Flat(m) => RewardModel::Flat(load_bytes(m, bytes)?),
        }
        .after_load())
    }
}

//! Flat-attention variants FA (policy, critic) and FA-R (reward), spec §6.5.
//!
//! **ASSUMPTION**: these are not in the authors' code; the layer choices below are ours, read
//! from the paper's description ("an attention vector cast from g gates the whole scene, then
//! an MLP"). Policy/critic: two hidden layers of 256 (ReLU), matching the MA nets' depth after
//! the sum; FA-R: one hidden layer of 100 (ReLU), sigmoid output, no OR network.

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, tanh};

use super::encoder::{EMBED_DIM, LanguageEncoder, LanguageEncoderConfig};
use super::init::kaiming_linear;
use imagine_env::playground::{ACTION_DIM, STATE_DIM};
use imagine_env::rng::Rng;

/// Configuration of the FA policy / critic (ASSUMPTION, spec §6.5).
#[derive(Config, Debug)]
pub struct FlatConfig {
    /// Hidden width of the MLP.
    #[config(default = 256)]
    pub hidden: usize,
}

/// FA policy (ASSUMPTION): s ⊙ sigmoid(Linear(100 → 240)(g)) → 256 → 256 → 3 tanh.
#[derive(Module, Debug)]
pub struct FlatActor {
    /// Attention cast 100 → 240 (sigmoid).
    pub cast: Linear,
    /// 240 → 256 (ReLU).
    pub l1: Linear,
    /// 256 → 256 (ReLU).
    pub l2: Linear,
    /// 256 → 3 (tanh).
    pub l3: Linear,
}

/// FA critic (ASSUMPTION): [s, a] ⊙ sigmoid(Linear(100 → 243)(g)) → 256 → 256 → 1 linear.
#[derive(Module, Debug)]
pub struct FlatCritic {
    /// Attention cast 100 → 243 (sigmoid).
    pub cast: Linear,
    /// 243 → 256 (ReLU).
    pub l1: Linear,
    /// 256 → 256 (ReLU).
    pub l2: Linear,
    /// 256 → 1 (linear).
    pub l3: Linear,
}

impl FlatConfig {
    /// Build the FA policy (Kaiming-uniform weights, zero biases).
    pub fn init_actor(&self, device: &Device, rng: &mut Rng) -> FlatActor {
        FlatActor {
            cast: kaiming_linear(EMBED_DIM, STATE_DIM, rng, device),
            l1: kaiming_linear(STATE_DIM, self.hidden, rng, device),
            l2: kaiming_linear(self.hidden, self.hidden, rng, device),
            l3: kaiming_linear(self.hidden, ACTION_DIM, rng, device),
        }
    }

    /// Build the FA critic (Kaiming-uniform weights, zero biases).
    pub fn init_critic(&self, device: &Device, rng: &mut Rng) -> FlatCritic {
        let d = STATE_DIM + ACTION_DIM;
        FlatCritic {
            cast: kaiming_linear(EMBED_DIM, d, rng, device),
            l1: kaiming_linear(d, self.hidden, rng, device),
            l2: kaiming_linear(self.hidden, self.hidden, rng, device),
            l3: kaiming_linear(self.hidden, 1, rng, device),
        }
    }
}

impl FlatActor {
    /// Actions: states `[B, 240]`, goal embeddings `[B, 100]` → `[B, 3]` in [−1, 1].
    pub fn forward(&self, states: Tensor<2>, goals: Tensor<2>) -> Tensor<2> {
        let x = states * sigmoid(self.cast.forward(goals)); // [B,240]
        let h = relu(self.l2.forward(relu(self.l1.forward(x)))); // [B,256]
        tanh(self.l3.forward(h)) // [B,3]
    }
}

impl FlatCritic {
    /// Q-values: states `[B, 240]`, actions `[B, 3]`, goal embeddings `[B, 100]` → `[B, 1]`.
    pub fn forward(&self, states: Tensor<2>, actions: Tensor<2>, goals: Tensor<2>) -> Tensor<2> {
        let x = Tensor::cat(vec![states, actions], 1) * sigmoid(self.cast.forward(goals)); // [B,243]
        let h = relu(self.l2.forward(relu(self.l1.forward(x)))); // [B,256]
        self.l3.forward(h) // [B,1]
    }
}

/// Configuration of the FA-R reward model (ASSUMPTION, spec §6.5).
#[derive(Config, Debug)]
pub struct FlatRewardConfig {
    /// Language encoder configuration.
    #[config(default = "LanguageEncoderConfig::new()")]
    pub encoder: LanguageEncoderConfig,
    /// Hidden width of the MLP.
    #[config(default = 100)]
    pub hidden: usize,
}

/// FA-R reward (ASSUMPTION): s ⊙ sigmoid(Linear(100 → 240)(h)) → 100 ReLU → 1 sigmoid, no OR.
#[derive(Module, Debug)]
pub struct FlatReward {
    /// Language encoder.
    pub encoder: LanguageEncoder,
    /// Attention cast 100 → 240 (sigmoid).
    pub cast: Linear,
    /// 240 → 100 (ReLU).
    pub l1: Linear,
    /// 100 → 1 (sigmoid).
    pub l2: Linear,
}

impl FlatRewardConfig {
    /// Build the FA-R model (encoder init per its config; Kaiming-uniform layers).
    pub fn init(&self, device: &Device, rng: &mut Rng) -> FlatReward {
        FlatReward {
            encoder: self.encoder.init(device, rng),
            cast: kaiming_linear(EMBED_DIM, STATE_DIM, rng, device),
            l1: kaiming_linear(STATE_DIM, self.hidden, rng, device),
            l2: kaiming_linear(self.hidden, 1, rng, device),
        }
    }
}

impl FlatReward {
    /// Reward probability: states `[B, 240]`, one-hot goals `[B, 4, 51]` → `[B, 1]`.
    pub fn forward(&self, states: Tensor<2>, goals: Tensor<3>) -> Tensor<2> {
        let h = self.encoder.forward(goals); // [B,100]
        self.forward_embedding(states, h)
    }

    /// Reward probability from embeddings: states `[B, 240]`, `h` `[B, 100]` → `[B, 1]`.
    pub fn forward_embedding(&self, states: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let x = states * sigmoid(self.cast.forward(h)); // [B,240]
        sigmoid(self.l2.forward(relu(self.l1.forward(x)))) // [B,1]
    }
}

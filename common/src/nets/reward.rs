//! Reward function MA-R (spec §6.2): LSTM goal embedding → attention cast → shared per-object
//! network → frozen OR network.

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid};

use super::encoder::{EMBED_DIM, LanguageEncoder, LanguageEncoderConfig};
use super::init::kaiming_linear;
use super::io::{NetIoError, load_bytes};
use super::objects::{OBJ_INPUT_DIM, object_inputs};
use super::or_net::OrNet;
use crate::playground::N_OBJECTS;
use crate::rng::Rng;

/// Configuration of the [`RewardNet`].
#[derive(Config, Debug)]
pub struct RewardNetConfig {
    /// Language encoder configuration.
    #[config(default = "LanguageEncoderConfig::new()")]
    pub encoder: LanguageEncoderConfig,
    /// Hidden width of the shared per-object network ("ff_size").
    #[config(default = 100)]
    pub hidden: usize,
}

/// MA-R reward model with its language encoder; the OR network is frozen.
#[derive(Module, Debug)]
pub struct RewardNet {
    /// Shared language encoder (also feeds the policy and critic, under no-grad).
    pub encoder: LanguageEncoder,
    /// Attention cast 100 → 84 (sigmoid).
    pub cast: Linear,
    /// Per-object 84 → 100 (ReLU).
    pub obj_l1: Linear,
    /// Per-object 100 → 1 (sigmoid).
    pub obj_l2: Linear,
    /// Frozen soft OR 3 → 1.
    pub or_net: OrNet,
}

impl RewardNetConfig {
    /// Build the model on `device`: encoder and Kaiming-uniform layers from `rng`, the shipped
    /// pretrained OR weights, frozen.
    pub fn init(&self, device: &Device, rng: &mut Rng) -> Result<RewardNet, NetIoError> {
        Ok(RewardNet {
            encoder: self.encoder.init(device, rng),
            cast: kaiming_linear(EMBED_DIM, OBJ_INPUT_DIM, rng, device),
            obj_l1: kaiming_linear(OBJ_INPUT_DIM, self.hidden, rng, device),
            obj_l2: kaiming_linear(self.hidden, 1, rng, device),
            or_net: OrNet::pretrained(device)?,
        })
    }
}

impl RewardNet {
    /// Reward probability: states `[B, 240]`, one-hot goals `[B, 4, 51]` → `[B, 1]` in (0.01, 0.99).
    pub fn forward(&self, states: Tensor<2>, goals: Tensor<3>) -> Tensor<2> {
        let h = self.encoder.forward(goals); // [B,100]
        self.forward_embedding(states, h)
    }

    /// Reward probability from goal embeddings: states `[B, 240]`, `h` `[B, 100]` → `[B, 1]`.
    pub fn forward_embedding(&self, states: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        self.or_net.forward(self.per_object(states, h)) // [B,1]
    }

    /// Per-object probabilities r_i: states `[B, 240]`, `h` `[B, 100]` → `[B, 3]` (object order).
    pub fn per_object(&self, states: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let [b, _] = states.dims();
        let alpha = sigmoid(self.cast.forward(h)).unsqueeze_dim::<3>(1); // [B,1,84]
        let x = (object_inputs(states) * alpha).reshape([b * N_OBJECTS, OBJ_INPUT_DIM]); // [B*3,84]
        let r = relu(self.obj_l1.forward(x)); // [B*3,100]
        sigmoid(self.obj_l2.forward(r)).reshape([b, N_OBJECTS]) // [B,3]
    }

    /// Re-freeze the OR network (call after anything that may reset `require_grad`).
    pub fn freeze_or(mut self) -> Self {
        self.or_net = self.or_net.no_grad();
        self
    }

    /// Load burnpack bytes into this model, keeping the OR network frozen.
    pub fn load_bytes(self, bytes: &[u8]) -> Result<Self, NetIoError> {
        Ok(load_bytes(self, bytes)?.freeze_or())
    }
}

/// Binary reward from probabilities: round half to even (0.5 → false), like `torch.round`.
pub fn binary_reward(prob: f32) -> bool {
    prob.round_ties_even() >= 1.0
}

/// Binary rewards for a `[B, 1]` probability tensor (true = goal satisfied).
pub fn binary_rewards(probs: Tensor<2>) -> Vec<bool> {
    probs
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 output")
        .into_iter()
        .map(binary_reward)
        .collect()
}

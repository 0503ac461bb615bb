//! Modular-attention policy (MA, spec §6.3) and critic (spec §6.4).

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, tanh};

use super::encoder::EMBED_DIM;
use super::init::kaiming_linear;
use super::objects::{OBJ_INPUT_DIM, object_inputs};
use imagine_env::playground::{ACTION_DIM, N_OBJECTS};
use imagine_env::rng::Rng;

/// Configuration of the MA [`Actor`].
#[derive(Config, Debug)]
pub struct ActorConfig {
    /// Hidden width.
    #[config(default = 256)]
    pub hidden: usize,
}

/// MA policy: β-gated shared per-object net 84 → 256 → 252, sum, 252 → 256 → 3 tanh.
#[derive(Module, Debug)]
pub struct Actor {
    /// Attention cast 100 → 84 (sigmoid).
    pub cast: Linear,
    /// Per-object 84 → 256 (ReLU).
    pub obj_l1: Linear,
    /// Per-object 256 → 252 (ReLU); 252 = N·84, a code quirk kept on purpose.
    pub obj_l2: Linear,
    /// After the sum: 252 → 256 (ReLU).
    pub l3: Linear,
    /// 256 → 3 (tanh).
    pub l4: Linear,
}

impl ActorConfig {
    /// Build the actor on `device` (Kaiming-uniform weights, zero biases from `rng`).
    pub fn init(&self, device: &Device, rng: &mut Rng) -> Actor {
        let out = N_OBJECTS * OBJ_INPUT_DIM;
        Actor {
            cast: kaiming_linear(EMBED_DIM, OBJ_INPUT_DIM, rng, device),
            obj_l1: kaiming_linear(OBJ_INPUT_DIM, self.hidden, rng, device),
            obj_l2: kaiming_linear(self.hidden, out, rng, device),
            l3: kaiming_linear(out, self.hidden, rng, device),
            l4: kaiming_linear(self.hidden, ACTION_DIM, rng, device),
        }
    }
}

impl Actor {
    /// Actions: states `[B, 240]`, goal embeddings `[B, 100]` → `[B, 3]` in [−1, 1].
    pub fn forward(&self, states: Tensor<2>, goals: Tensor<2>) -> Tensor<2> {
        let [b, _] = states.dims();
        let beta = sigmoid(self.cast.forward(goals)).unsqueeze_dim::<3>(1); // [B,1,84]
        let x = (object_inputs(states) * beta).reshape([b * N_OBJECTS, OBJ_INPUT_DIM]); // [B*3,84]
        let h = relu(self.obj_l2.forward(relu(self.obj_l1.forward(x)))); // [B*3,252]
        let [_, w] = h.dims();
        let s = h.reshape([b, N_OBJECTS, w]).sum_dim(1).squeeze_dim::<2>(1); // [B,252]
        tanh(self.l4.forward(relu(self.l3.forward(s)))) // [B,3]
    }
}

/// Configuration of the MA [`Critic`].
#[derive(Config, Debug)]
pub struct CriticConfig {
    /// Hidden width.
    #[config(default = 256)]
    pub hidden: usize,
}

/// MA critic: action appended to every object's input (87), γ-gated shared net 87 → 256 → 261,
/// sum, 261 → 256 → 1 linear.
#[derive(Module, Debug)]
pub struct Critic {
    /// Attention cast 100 → 87 (sigmoid).
    pub cast: Linear,
    /// Per-object 87 → 256 (ReLU).
    pub obj_l1: Linear,
    /// Per-object 256 → 261 (ReLU); 261 = N·87.
    pub obj_l2: Linear,
    /// After the sum: 261 → 256 (ReLU).
    pub l3: Linear,
    /// 256 → 1 (linear).
    pub l4: Linear,
}

impl CriticConfig {
    /// Build the critic on `device` (Kaiming-uniform weights, zero biases from `rng`).
    pub fn init(&self, device: &Device, rng: &mut Rng) -> Critic {
        let d = OBJ_INPUT_DIM + ACTION_DIM;
        let out = N_OBJECTS * d;
        Critic {
            cast: kaiming_linear(EMBED_DIM, d, rng, device),
            obj_l1: kaiming_linear(d, self.hidden, rng, device),
            obj_l2: kaiming_linear(self.hidden, out, rng, device),
            l3: kaiming_linear(out, self.hidden, rng, device),
            l4: kaiming_linear(self.hidden, 1, rng, device),
        }
    }
}

impl Critic {
    /// Q-values: states `[B, 240]`, actions `[B, 3]`, goal embeddings `[B, 100]` → `[B, 1]`.
    pub fn forward(&self, states: Tensor<2>, actions: Tensor<2>, goals: Tensor<2>) -> Tensor<2> {
        let [b, _] = states.dims();
        let d = OBJ_INPUT_DIM + ACTION_DIM;
        let a = actions
            .unsqueeze_dim::<3>(1)
            .expand([b, N_OBJECTS, ACTION_DIM]); // [B,3,3]
        let x = Tensor::cat(vec![object_inputs(states), a], 2); // [B,3,87]
        let gamma = sigmoid(self.cast.forward(goals)).unsqueeze_dim::<3>(1); // [B,1,87]
        let x = (x * gamma).reshape([b * N_OBJECTS, d]); // [B*3,87]
        let h = relu(self.obj_l2.forward(relu(self.obj_l1.forward(x)))); // [B*3,261]
        let [_, w] = h.dims();
        let s = h.reshape([b, N_OBJECTS, w]).sum_dim(1).squeeze_dim::<2>(1); // [B,261]
        self.l4.forward(relu(self.l3.forward(s))) // [B,1]
    }
}

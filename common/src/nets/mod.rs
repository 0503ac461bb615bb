//! The IMAGINE networks (spec §6), in burn 0.22 (no backend type parameter: every constructor
//! takes the `Device`, so the backend is chosen by the caller; autodiff is a device property).
//!
//! | network | widths | source |
//! |---|---|---|
//! | [`LanguageEncoder`] | LSTM 51 → 100 over 4 steps, output at step 4 | spec §6.1, code |
//! | [`RewardNet`] (MA-R) | cast 100 → 84 sigmoid; per object 84 → 100 ReLU → 1 sigmoid; frozen [`OrNet`] 3 → 16 tanh → 16 tanh → 1 sigmoid, ×0.98 + 0.01 | spec §6.2, code |
//! | [`Actor`] (MA) | cast 100 → 84 sigmoid; per object 84 → 256 → 252 ReLU; sum; 252 → 256 ReLU → 3 tanh | spec §6.3, code |
//! | [`Critic`] (MA) | [x_i, a] = 87; cast 100 → 87 sigmoid; per object 87 → 256 → 261 ReLU; sum; 261 → 256 ReLU → 1 | spec §6.4, code |
//! | [`FlatActor`] (FA) | cast 100 → 240 sigmoid; 240 → 256 → 256 ReLU → 3 tanh | **ASSUMPTION** (§6.5) |
//! | [`FlatCritic`] (FA) | cast 100 → 243 sigmoid; 243 → 256 → 256 ReLU → 1 | **ASSUMPTION** (§6.5) |
//! | [`FlatReward`] (FA-R) | cast 100 → 240 sigmoid; 240 → 100 ReLU → 1 sigmoid, no OR | **ASSUMPTION** (§6.5) |
//!
//! Initialisation: LSTM PyTorch default (U(±0.1) for all weights and both biases; TF-style is
//! an option), Linear layers Kaiming-uniform (bound √(6/fan_in)) with zero biases, OR network
//! pretrained (`imagine-pretrain-or`) and shipped in `common/assets/or_net_3.bpk`. All random
//! draws come from the project's seeded [`imagine_env::rng::Rng`]. No normalisation (spec §6.6).
//! The three objects are folded into the batch dimension, so each shared per-object layer is
//! one matmul over `[B·3, ·]`.

pub mod actor_critic;
pub mod encoder;
pub mod flat;
pub mod init;
pub mod io;
pub mod objects;
pub mod or_net;
pub mod packed;
pub mod policy;
pub mod reward;
mod reward_fused;
pub mod reward_model;

#[cfg(test)]
mod tests;

pub use actor_critic::{Actor, ActorConfig, Critic, CriticConfig};
pub use encoder::{EMBED_DIM, LanguageEncoder, LanguageEncoderConfig, LstmInit, goals_tensor};
pub use flat::{FlatActor, FlatConfig, FlatCritic, FlatReward, FlatRewardConfig};
pub use io::{
    NetIoError, TrainingState, adam, all_finite, flat_params, inference_copy, load_bytes,
    load_file, param_ids, save_file, set_param_ids, to_bytes,
};
pub use objects::{OBJ_INPUT_DIM, object_inputs, object_inputs_host, states_tensor};
pub use or_net::{OrNet, OrNetConfig, OrPretrainConfig, pretrain_or};
pub use policy::{ActorNet, CriticNet, PolicyInputs};
pub use reward::{RewardNet, RewardNetConfig, binary_reward, binary_rewards};
pub use reward_model::RewardModel;

//! The three DDPG loss terms (spec §7.3), as functions of prepared tensors.
//!
//! One update minimises Σ_k L_k, where L_k is logical worker k's mean loss over its own n_k
//! transitions (the original sums the workers' gradients with MPI Allreduce). Over the
//! concatenated batch that is one weighted sum with per-row weight w = 1/n_k, which is what
//! every loss below computes.

use burn::prelude::*;

use imagine_common::nets::{ActorNet, CriticNet, PolicyInputs};
use imagine_env::playground::ACTION_DIM;

/// The critic's regression target y = clamp(r + γ·Q'(s', π'(s', g), g), −clip, 0), no terminal
/// mask (IMAGINE: clip = 1/(1 − γ) = 50). `next` are s' with the same goals; `rewards` `[B]`
/// (0 or −1). Target networks, on the plain device: `[B]`.
pub fn target_y(
    target_actor: &ActorNet,
    target_critic: &CriticNet,
    next: &PolicyInputs,
    rewards: Tensor<1>,
    gamma: f64,
    clip: f64,
) -> Tensor<1> {
    let [n] = rewards.dims();
    let a2 = target_actor.forward(next);
    let q2 = target_critic.forward(next, a2).reshape([n]);
    (rewards + q2.mul_scalar(gamma)).clamp(-clip, 0.0)
}

/// Critic loss Σ_k mean_k (y − Q(s, a, g))² with the per-row weights `w` `[B, 1]`; returns the
/// loss and Q `[B, 1]`.
pub fn critic_loss(
    critic: &CriticNet,
    x: &PolicyInputs,
    actions: Tensor<2>,
    y: Tensor<2>,
    w: Tensor<2>,
) -> (Tensor<1>, Tensor<2>) {
    let q = critic.forward(x, actions);
    let d = y - q.clone();
    ((d.clone() * d * w).sum(), q)
}

/// Actor loss Σ_k [−mean_k Q(s, π(s, g), g) + action_l2 · mean_k over rows and dimensions
/// π(s, g)²] with the per-row weights `w` `[B, 1]`. `critic` is the pre-update critic; the
/// gradient flows through it to the actions (a `no_grad` copy computes no weight gradients).
pub fn actor_loss(
    actor: &ActorNet,
    critic: &CriticNet,
    x: &PolicyInputs,
    w: Tensor<2>,
    action_l2: f64,
) -> Tensor<1> {
    let pi = actor.forward(x);
    let q_pi = critic.forward(x, pi.clone());
    let l2 = (pi.clone() * pi)
        .sum_dim(1)
        .mul_scalar(action_l2 / ACTION_DIM as f64);
    ((l2 - q_pi) * w).sum()
}

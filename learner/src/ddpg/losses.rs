//! The three DDPG loss terms (spec §7.3): the one home of each, in the two forms the update
//! runs.
//!
//! One update minimises Σ_k L_k, where L_k is logical worker k's mean loss over its own n_k
//! transitions (the original sums the workers' gradients with MPI Allreduce). Over the
//! concatenated batch that is one weighted sum with per-row weight w = 1/n_k, which is what
//! every term below computes.
//!
//! - **Tensor form** ([`target_y`], [`critic_loss`], [`actor_loss`]): burn tensors,
//!   differentiated by burn autodiff. The path of every device but the CPU's default, and the
//!   reference the host kernels are tested against.
//! - **Row form** ([`row`]): one transition's term and its derivatives, written out. The default
//!   CPU update (`host_step.rs`, over the host kernels) calls these and nothing else for the
//!   losses.
//!
//! Changing a term means changing both forms here; `tests` checks, on random inputs, that each
//! row form's value and derivatives equal the tensor form's value and autodiff gradients, so
//! the two cannot drift apart silently.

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
    target_terms(rewards, q2, gamma, clip)
}

/// y from the rewards `[B]` and the target critic's Q'(s', π'(s')) `[B]`: `[B]`.
fn target_terms(rewards: Tensor<1>, q_next: Tensor<1>, gamma: f64, clip: f64) -> Tensor<1> {
    (rewards + q_next.mul_scalar(gamma)).clamp(-clip, 0.0)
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
    (critic_terms(y, q.clone(), w), q)
}

/// Σ w (y − Q)² from y, Q and w, each `[B, 1]`: `[1]`.
fn critic_terms(y: Tensor<2>, q: Tensor<2>, w: Tensor<2>) -> Tensor<1> {
    let d = y - q;
    (d.clone() * d * w).sum()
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
    actor_terms(pi, q_pi, w, action_l2)
}

/// Σ w [action_l2/3 · Σ_j π_j² − Q(s, π)] from π `[B, 3]`, Q(s, π) `[B, 1]` and w `[B, 1]`:
/// `[1]`.
fn actor_terms(pi: Tensor<2>, q_pi: Tensor<2>, w: Tensor<2>, action_l2: f64) -> Tensor<1> {
    let l2 = (pi.clone() * pi)
        .sum_dim(1)
        .mul_scalar(action_l2 / ACTION_DIM as f64);
    ((l2 - q_pi) * w).sum()
}

/// The same three terms for one transition, with the derivatives the host update
/// back-propagates (f32, the host kernels' precision).
pub mod row {
    /// y = clamp(r + γ·q', −clip, 0), q' = Q'(s', π'(s')) (tensor form: [`super::target_y`]).
    #[inline]
    pub fn target(r: f32, q_next: f32, gamma: f32, clip: f32) -> f32 {
        (r + gamma * q_next).clamp(-clip, 0.0)
    }

    /// One transition's critic term w (y − Q)² and its derivative in Q, −2 w (y − Q) (tensor
    /// form: [`super::critic_loss`]).
    #[inline]
    pub fn critic(w: f32, y: f32, q: f32) -> (f32, f32) {
        let d = y - q;
        (w * d * d, -2.0 * w * d)
    }

    /// The actor term's action coefficient c = action_l2 / 3 (the mean over the action's
    /// dimensions).
    pub fn action_coefficient(action_l2: f64) -> f32 {
        (action_l2 / super::ACTION_DIM as f64) as f32
    }

    /// One transition's actor term w (c · Σ_j π_j² − Q(s, π)) (tensor form:
    /// [`super::actor_loss`]); `c` from [`action_coefficient`].
    #[inline]
    pub fn actor(w: f32, pi: &[f32], q_pi: f32, c: f32) -> f32 {
        let l2: f32 = pi.iter().map(|p| p * p).sum();
        w * (c * l2 - q_pi)
    }

    /// The actor term's derivative in Q(s, π): −w.
    #[inline]
    pub fn actor_d_q(w: f32) -> f32 {
        -w
    }

    /// The actor term's direct derivative in π_j (its action penalty): 2 c w π_j.
    #[inline]
    pub fn actor_d_pi(w: f32, pi_j: f32, c: f32) -> f32 {
        2.0 * c * w * pi_j
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;
    use imagine_env::rng::Rng;

    const B: usize = 64;

    fn random(rng: &mut Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n)
            .map(|_| lo + (hi - lo) * rng.uniform() as f32)
            .collect()
    }

    fn t2(v: &[f32], cols: usize, dev: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v.to_vec(), [v.len() / cols, cols]), dev)
    }

    fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// |a − b| ≤ 1e-5 · (1 + |b|): the forms compute the same expression, the tensor sum
    /// in its own order.
    fn close(what: &str, a: f32, b: f32) {
        assert!(
            (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
            "{what}: row form {a}, tensor form {b}"
        );
    }

    /// Weights 1/n_k of three workers, rows in worker order.
    fn weights() -> Vec<f32> {
        let sizes = [20, 30, 14];
        assert_eq!(sizes.iter().sum::<usize>(), B);
        sizes
            .iter()
            .flat_map(|&n| std::iter::repeat_n(1.0 / n as f32, n))
            .collect()
    }

    #[test]
    fn the_row_target_is_the_tensor_target() {
        let dev = Device::flex();
        let mut rng = Rng::new(11);
        // Rewards 0 or −1; Q' over the clamp's whole range and beyond it on both sides.
        let r: Vec<f32> = (0..B).map(|i| -((i % 2) as f32)).collect();
        let q2 = random(&mut rng, B, -70.0, 5.0);
        let (gamma, clip) = (0.98, 50.0);
        let r_t = Tensor::<1>::from_data(TensorData::new(r.clone(), [B]), &dev);
        let q2_t = Tensor::<1>::from_data(TensorData::new(q2.clone(), [B]), &dev);
        let y = vals(target_terms(r_t, q2_t, gamma, clip));
        for i in 0..B {
            let yr = row::target(r[i], q2[i], gamma as f32, clip as f32);
            close(&format!("y[{i}]"), yr, y[i]);
        }
        assert!(
            y.contains(&0.0) && y.contains(&-50.0),
            "both clamps reached"
        );
    }

    #[test]
    fn the_row_critic_term_and_its_derivative_are_the_tensor_forms() {
        let dev = Device::flex().autodiff();
        let mut rng = Rng::new(12);
        let (y, q, w) = (
            random(&mut rng, B, -50.0, 0.0),
            random(&mut rng, B, -50.0, 1.0),
            weights(),
        );
        let q_t = t2(&q, 1, &dev).require_grad();
        let loss = critic_terms(t2(&y, 1, &dev), q_t.clone(), t2(&w, 1, &dev));
        let total = vals(loss.clone())[0];
        let grads = loss.backward();
        let dq = vals(q_t.grad(&grads).expect("Q has a gradient"));
        let mut sum = 0.0f64;
        for i in 0..B {
            let (term, d) = row::critic(w[i], y[i], q[i]);
            sum += term as f64;
            close(&format!("dL/dQ[{i}]"), d, dq[i]);
        }
        close("critic loss", sum as f32, total);
    }

    #[test]
    fn the_row_actor_term_and_its_derivatives_are_the_tensor_forms() {
        let dev = Device::flex().autodiff();
        let mut rng = Rng::new(13);
        let pi = random(&mut rng, B * ACTION_DIM, -1.0, 1.0);
        let q = random(&mut rng, B, -50.0, 1.0);
        let w = weights();
        // The paper's action_l2 (1.0) scaled up so the penalty's share is not lost in Q.
        let action_l2 = 3.7;
        let pi_t = t2(&pi, ACTION_DIM, &dev).require_grad();
        let q_t = t2(&q, 1, &dev).require_grad();
        let loss = actor_terms(pi_t.clone(), q_t.clone(), t2(&w, 1, &dev), action_l2);
        let total = vals(loss.clone())[0];
        let grads = loss.backward();
        let dpi = vals(pi_t.grad(&grads).expect("π has a gradient"));
        let dq = vals(q_t.grad(&grads).expect("Q has a gradient"));
        let c = row::action_coefficient(action_l2);
        let mut sum = 0.0f64;
        for i in 0..B {
            let p = &pi[i * ACTION_DIM..(i + 1) * ACTION_DIM];
            sum += row::actor(w[i], p, q[i], c) as f64;
            close(&format!("dL/dQ[{i}]"), row::actor_d_q(w[i]), dq[i]);
            for (j, &pj) in p.iter().enumerate() {
                let k = i * ACTION_DIM + j;
                close(
                    &format!("dL/dπ[{i}, {j}]"),
                    row::actor_d_pi(w[i], pj, c),
                    dpi[k],
                );
            }
        }
        close("actor loss", sum as f32, total);
    }
}

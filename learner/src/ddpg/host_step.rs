//! One DDPG update of the MA networks on the host kernels of [`super::host`]: the same losses
//! as [`super::losses`] (target, critic, actor through the pre-update critic), differentiated
//! by hand, then burn's Adam steps. Chosen by [`super::UpdateOptions::host_kernels`] on the CPU
//! when every state and next state has zero Δ one-hot and Δ RGB blocks (always true of
//! Playground transitions); otherwise the burn path runs.

use std::sync::Arc;
use std::time::Instant;

use imagine_common::config::PolicyConfig;
use imagine_common::nets::packed::{N_SHARED, pack_states};
use imagine_common::nets::{ActorNet, CriticNet};
use imagine_env::playground::ACTION_DIM;

use super::host::{Grads, HostInputs, HostNet, ObjPart, actor_grads, critic_grads, with_actions};
use super::{Batch, CriticSide, UpdateStats, both, concat, ms};

/// One update's transitions in the packed host layout.
pub(crate) struct HostBatch {
    shared: Vec<f32>,
    obj: Vec<f32>,
    shared2: Vec<f32>,
    obj2: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    goals: Vec<f32>,
    /// Per-row weight 1/n_k.
    w: Vec<f32>,
}

impl HostBatch {
    /// Pack the workers' batches (the caller checked the zero blocks).
    pub(crate) fn new(batches: &[Batch]) -> HostBatch {
        let (shared, obj) = pack_states(&concat(batches, |b| b.states));
        let (shared2, obj2) = pack_states(&concat(batches, |b| b.next_states));
        let mut w = Vec::new();
        for b in batches {
            w.extend(std::iter::repeat_n(1.0 / b.len() as f32, b.len()));
        }
        HostBatch {
            shared,
            obj,
            shared2,
            obj2,
            actions: concat(batches, |b| b.actions),
            rewards: concat(batches, |b| b.rewards),
            goals: concat(batches, |b| b.goals),
            w,
        }
    }

    fn x(&self) -> HostInputs<'_> {
        HostInputs {
            obj: &self.obj,
            goals: &self.goals,
        }
    }
}

fn tanh_all(v: &mut [f32]) {
    for x in v {
        *x = x.tanh();
    }
}

/// y = clamp(r + γ·Q'(s', π'(s', g), g), −clip, 0) with the target networks.
fn targets(ta: &HostNet, tc: &HostNet, hb: &HostBatch, config: &PolicyConfig) -> Vec<f32> {
    let x2 = HostInputs {
        obj: &hb.obj2,
        goals: &hb.goals,
    };
    let ap = ta.obj_part(&x2);
    let mut pi2 = ta.forward(&ap, &hb.shared2).out;
    tanh_all(&mut pi2);
    let cp = tc.obj_part(&x2);
    let q2 = tc.forward(&cp, &with_actions(&hb.shared2, &pi2)).out;
    let (gamma, clip) = (config.gamma as f32, config.clip_return() as f32);
    hb.rewards
        .iter()
        .zip(&q2)
        .map(|(r, q)| (r + gamma * q).clamp(-clip, 0.0))
        .collect()
}

/// The critic side: targets, then the critic loss Σ w (y − Q)² and its gradients. Returns
/// (mean y, target ms, loss, mean Q, critic ms, gradients).
pub(crate) fn critic_side(
    (ta, tc): (&HostNet, &HostNet),
    critic: (&HostNet, &ObjPart),
    hb: &HostBatch,
    config: &PolicyConfig,
) -> (CriticSide, Grads) {
    let s = Instant::now();
    let y = targets(ta, tc, hb, config);
    let n = y.len();
    let mean_y = y.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let s2 = Instant::now();
    let (net, part) = critic;
    let sa = with_actions(&hb.shared, &hb.actions);
    let f = net.forward(part, &sa);
    let (mut loss, mut sum_q) = (0.0f64, 0.0f64);
    let dq: Vec<f32> = (0..n)
        .map(|i| {
            let d = y[i] - f.out[i];
            loss += (hb.w[i] * d * d) as f64;
            sum_q += f.out[i] as f64;
            -2.0 * hb.w[i] * d
        })
        .collect();
    let g = net.param_grads(&hb.x(), &sa, part, &f, &dq);
    (
        (
            mean_y,
            ms(s, s2),
            loss,
            sum_q / n as f64,
            ms(s2, Instant::now()),
        ),
        g,
    )
}

/// The actor side: Σ w [action_l2/3 · Σ_j π_j² − Q(s, π)] through the pre-update critic
/// (gradient to the actions only) and the actor's gradients. Returns (loss, gradients).
pub(crate) fn actor_side(
    actor: &HostNet,
    critic: (&HostNet, &ObjPart),
    hb: &HostBatch,
    config: &PolicyConfig,
) -> (f64, Grads) {
    let x = hb.x();
    let ap = actor.obj_part(&x);
    let af = actor.forward(&ap, &hb.shared);
    let mut pi = af.out.clone();
    tanh_all(&mut pi);
    let (net, part) = critic;
    let fq = net.forward(part, &with_actions(&hb.shared, &pi));
    let c = (config.action_l2 / ACTION_DIM as f64) as f32;
    let n = hb.w.len();
    let mut loss = 0.0f64;
    for i in 0..n {
        let l2: f32 = pi[i * ACTION_DIM..(i + 1) * ACTION_DIM]
            .iter()
            .map(|p| p * p)
            .sum();
        loss += (hb.w[i] * (c * l2 - fq.out[i])) as f64;
    }
    let dq: Vec<f32> = hb.w.iter().map(|w| -w).collect();
    let ds = net.input_grad(part, &fq, &dq);
    let ns = N_SHARED + ACTION_DIM;
    let mut dz4 = vec![0.0; n * ACTION_DIM];
    for i in 0..n {
        for j in 0..ACTION_DIM {
            let p = pi[i * ACTION_DIM + j];
            let dpi = ds[i * ns + N_SHARED + j] + 2.0 * c * hb.w[i] * p;
            dz4[i * ACTION_DIM + j] = dpi * (1.0 - p * p);
        }
    }
    (loss, actor.param_grads(&x, &hb.shared, &ap, &af, &dz4))
}

/// Host copies of the target actor and critic.
pub(crate) struct HostTargets {
    pub actor: HostNet,
    pub critic: HostNet,
}

/// The networks' host copies and the critic's object part, shared by both sides.
pub(crate) struct HostNets {
    pub actor: HostNet,
    pub critic: HostNet,
    pub targets: Arc<HostTargets>,
    pub critic_part: ObjPart,
}

impl super::Ddpg {
    /// The host copies of the four MA networks (the targets' from the cache when they have
    /// not changed), or None for FA.
    pub(crate) fn host_nets(&mut self, hb: &HostBatch) -> Option<HostNets> {
        let (
            ActorNet::Modular(a),
            CriticNet::Modular(c),
            ActorNet::Modular(ta),
            CriticNet::Modular(tc),
        ) = (
            &self.actor,
            &self.critic,
            &self.target_actor,
            &self.target_critic,
        )
        else {
            return None;
        };
        let targets = self
            .host_targets
            .get_or_insert_with(|| {
                Arc::new(HostTargets {
                    actor: HostNet::actor(ta),
                    critic: HostNet::critic(tc),
                })
            })
            .clone();
        let critic = HostNet::critic(c);
        let critic_part = critic.obj_part(&hb.x());
        Some(HostNets {
            actor: HostNet::actor(a),
            critic,
            targets,
            critic_part,
        })
    }

    /// Register host gradients for the main networks' parameters: (critic, actor).
    #[cfg(test)]
    pub(crate) fn host_grads(
        &self,
        nets: &HostNets,
        (gc, ga): (Grads, Grads),
    ) -> (burn::optim::GradientsParams, burn::optim::GradientsParams) {
        let (ActorNet::Modular(a), CriticNet::Modular(c)) = (&self.actor, &self.critic) else {
            unreachable!("host nets exist only for MA")
        };
        (
            critic_grads(&nets.critic, gc, c, &self.plain),
            actor_grads(&nets.actor, ga, a, &self.plain),
        )
    }

    /// [`super::Ddpg::update`] on the host kernels; None (nothing done) for FA.
    pub(crate) fn update_host(&mut self, batches: &[Batch]) -> Option<UpdateStats> {
        let t0 = Instant::now();
        let hb = HostBatch::new(batches);
        let nets = self.host_nets(&hb)?;
        let t1 = Instant::now();
        let super::Ddpg {
            config,
            options,
            actor,
            critic,
            opt_actor,
            opt_critic,
            plain,
            ..
        } = self;
        let (config, plain, nets, hb) = (&*config, &*plain, &nets, &hb);
        let part = (&nets.critic, &nets.critic_part);
        // Each side ends with its own Adam step, as on the burn path.
        let critic_step = move || {
            let targets = (&nets.targets.actor, &nets.targets.critic);
            let (cs, g) = critic_side(targets, part, hb, config);
            let CriticNet::Modular(c) = &*critic else {
                unreachable!("host nets exist only for MA")
            };
            let gp = critic_grads(&nets.critic, g, c, plain);
            *critic = opt_critic.step(config.lr_critic, critic.clone(), gp);
            cs
        };
        let actor_step = move || {
            let s = Instant::now();
            let (loss, g) = actor_side(&nets.actor, part, hb, config);
            let ActorNet::Modular(a) = &*actor else {
                unreachable!("host nets exist only for MA")
            };
            let gp = actor_grads(&nets.actor, g, a, plain);
            *actor = opt_actor.step(config.lr_actor, actor.clone(), gp);
            (loss, ms(s, Instant::now()))
        };
        let (cs, actor) = both(options.concurrent_steps, critic_step, actor_step);
        Some(UpdateStats::of(cs, actor, t0, t1))
    }
}

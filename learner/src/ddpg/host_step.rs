//! One DDPG update of the MA networks on the host kernels of [`super::host`]: the loss terms
//! and their derivatives are [`super::losses::row`]'s (target, critic, actor through the
//! pre-update critic: the same terms as the burn path's), the networks' backward passes
//! written out in `host.rs`, then burn's Adam steps. Chosen by [`super::UpdateOptions::host_kernels`] on the CPU
//! when every state and next state has zero Δ one-hot and Δ RGB blocks (always true of
//! Playground transitions) and every object's type block is one-hot (also always true);
//! otherwise the burn path runs.
//!
//! Gradient shards ([`super::UpdateOptions::grad_shards`], default 1, i.e. none; the learner's
//! `learner.grad_shards`, default 6): the transitions are split into consecutive shards, each packed and computed
//! (both sides, forward and backward) by one thread with its gemm calls on that thread, as
//! many at once as there are shard threads; each network's shard gradients are then added in
//! shard order and stepped by Adam. The paper's 6 MPI workers summed their gradients the same
//! way. The order of the sums is fixed by the shard count, so the thread count changes the
//! speed and never the bits (tested); a different shard count rounds differently (tested over
//! a 20-update trajectory). What they gain and where: docs/ddpg.md §6; the figures:
//! docs/results.md#ddpg-shards-2026-12-16.

use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use imagine_common::config::PolicyConfig;
use imagine_common::nets::packed::{N_SHARED, pack_states, split_types};
use imagine_common::nets::{ActorNet, CriticNet};
use imagine_env::playground::ACTION_DIM;

use super::host::{
    Grads, HostInputs, HostNet, ObjPart, actor_grads, critic_grads, serial_gemm, with_actions,
};
use super::losses::row;
use super::{Batch, CriticSide, UpdateStats, both, concat, ms};

/// One update's transitions in the packed host layout: per state the shared columns, each
/// object row's type index and its dense columns ([`HostInputs`]).
pub(crate) struct HostBatch {
    shared: Vec<f32>,
    types: Vec<u32>,
    obj: Vec<f32>,
    shared2: Vec<f32>,
    types2: Vec<u32>,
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
        let n = batches.iter().map(|b| b.len()).sum();
        HostBatch::rows(batches, 0..n)
    }

    /// Pack transitions `r` of the workers' batches laid end to end, each row weighted 1/n_k
    /// by the size of its worker's batch. The caller checked that the type blocks are one-hot.
    pub(crate) fn rows(batches: &[Batch], r: Range<usize>) -> HostBatch {
        let mut pieces = Vec::with_capacity(batches.len());
        let mut w = Vec::with_capacity(r.len());
        let mut start = 0;
        for b in batches {
            let n = b.len();
            let (lo, hi) = (r.start.max(start), r.end.min(start + n));
            if lo < hi {
                pieces.push(b.rows(lo - start..hi - start));
                w.extend(std::iter::repeat_n(1.0 / n as f32, hi - lo));
            }
            start += n;
        }
        let pack = |states: Vec<f32>| {
            let (shared, obj) = pack_states(&states);
            let (types, dense) = split_types(&obj).expect("the caller checked the type blocks");
            (shared, types, dense)
        };
        let (shared, types, obj) = pack(concat(&pieces, |b| b.states));
        let (shared2, types2, obj2) = pack(concat(&pieces, |b| b.next_states));
        HostBatch {
            shared,
            types,
            obj,
            shared2,
            types2,
            obj2,
            actions: concat(&pieces, |b| b.actions),
            rewards: concat(&pieces, |b| b.rewards),
            goals: concat(&pieces, |b| b.goals),
            w,
        }
    }

    /// The number of transitions.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.w.len()
    }

    pub(crate) fn x(&self) -> HostInputs<'_> {
        HostInputs {
            types: &self.types,
            dense: &self.obj,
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
        types: &hb.types2,
        dense: &hb.obj2,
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
        .map(|(&r, &q)| row::target(r, q, gamma, clip))
        .collect()
}

/// The critic side's figures for some transitions: sums, so that shards add up.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct CriticSums {
    /// Σ y.
    pub sum_y: f64,
    /// Σ w (y − Q)².
    pub loss: f64,
    /// Σ Q.
    pub sum_q: f64,
    pub target_ms: f64,
    pub critic_ms: f64,
}

impl CriticSums {
    fn add(&mut self, o: CriticSums) {
        self.sum_y += o.sum_y;
        self.loss += o.loss;
        self.sum_q += o.sum_q;
        self.target_ms += o.target_ms;
        self.critic_ms += o.critic_ms;
    }

    /// As the update's statistics for `n` transitions: (mean y, target ms, loss, mean Q,
    /// critic ms).
    pub(crate) fn side(&self, n: usize) -> CriticSide {
        let n = n as f64;
        let s = self;
        (s.sum_y / n, s.target_ms, s.loss, s.sum_q / n, s.critic_ms)
    }
}

/// The critic side: targets, then the critic loss Σ w (y − Q)² and its gradients.
pub(crate) fn critic_side(
    (ta, tc): (&HostNet, &HostNet),
    critic: (&HostNet, &ObjPart),
    hb: &HostBatch,
    config: &PolicyConfig,
) -> (CriticSums, Grads) {
    let s = Instant::now();
    let y = targets(ta, tc, hb, config);
    let n = y.len();
    let sum_y = y.iter().map(|&v| v as f64).sum::<f64>();
    let s2 = Instant::now();
    let (net, part) = critic;
    let sa = with_actions(&hb.shared, &hb.actions);
    let f = net.forward(part, &sa);
    let (mut loss, mut sum_q) = (0.0f64, 0.0f64);
    let dq: Vec<f32> = (0..n)
        .map(|i| {
            let (term, dq) = row::critic(hb.w[i], y[i], f.out[i]);
            loss += term as f64;
            sum_q += f.out[i] as f64;
            dq
        })
        .collect();
    let g = net.param_grads(&hb.x(), &sa, part, &f, &dq);
    let sums = CriticSums {
        sum_y,
        loss,
        sum_q,
        target_ms: ms(s, s2),
        critic_ms: ms(s2, Instant::now()),
    };
    (sums, g)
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
    let c = row::action_coefficient(config.action_l2);
    let n = hb.w.len();
    let mut loss = 0.0f64;
    for i in 0..n {
        let pi_i = &pi[i * ACTION_DIM..(i + 1) * ACTION_DIM];
        loss += row::actor(hb.w[i], pi_i, fq.out[i], c) as f64;
    }
    let dq: Vec<f32> = hb.w.iter().map(|&w| row::actor_d_q(w)).collect();
    let ds = net.input_grad(part, &fq, &dq);
    let ns = N_SHARED + ACTION_DIM;
    let mut dz4 = vec![0.0; n * ACTION_DIM];
    for i in 0..n {
        for j in 0..ACTION_DIM {
            let p = pi[i * ACTION_DIM + j];
            let dpi = ds[i * ns + N_SHARED + j] + row::actor_d_pi(hb.w[i], p, c);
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

/// The networks' host copies, read by every shard.
pub(crate) struct HostNets {
    pub actor: HostNet,
    pub critic: HostNet,
    pub targets: Arc<HostTargets>,
}

/// What one gradient shard computes: both sides' losses and gradients for its transitions.
struct ShardOut {
    critic: CriticSums,
    gc: Grads,
    actor_loss: f64,
    actor_ms: f64,
    ga: Grads,
}

/// Both sides of the update for the transitions `hb`, one after the other on this thread.
fn shard(nets: &HostNets, hb: &HostBatch, config: &PolicyConfig) -> ShardOut {
    let part = nets.critic.obj_part(&hb.x());
    let critic = (&nets.critic, &part);
    let targets = (&nets.targets.actor, &nets.targets.critic);
    let (sums, gc) = critic_side(targets, critic, hb, config);
    let s = Instant::now();
    let (actor_loss, ga) = actor_side(&nets.actor, critic, hb, config);
    ShardOut {
        critic: sums,
        gc,
        actor_loss,
        actor_ms: ms(s, Instant::now()),
        ga,
    }
}

/// Sample range of shard `i` of `shards` over `n` transitions: as equal as integers allow,
/// fixed by (n, shards) alone.
fn shard_rows(i: usize, shards: usize, n: usize) -> Range<usize> {
    i * n / shards..(i + 1) * n / shards
}

/// Every shard of the workers' batches (`n` transitions in all), packed and computed by up
/// to `threads` threads (each takes the next shard not yet taken; its gemm calls stay on it),
/// in shard order. Adding them up in that order makes the update depend on the shard count
/// and never on the thread count.
fn sharded(
    nets: &HostNets,
    (batches, n): (&[Batch], usize),
    config: &PolicyConfig,
    (shards, threads): (usize, usize),
) -> Vec<ShardOut> {
    let shards = shards.min(n).max(1);
    let outs: Vec<Mutex<Option<ShardOut>>> = (0..shards).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let work = || {
        serial_gemm(|| {
            loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= shards {
                    break;
                }
                let hb = HostBatch::rows(batches, shard_rows(i, shards, n));
                let out = shard(nets, &hb, config);
                *outs[i].lock().expect("a shard worker panicked") = Some(out);
            }
        })
    };
    std::thread::scope(|sc| {
        for _ in 1..threads.min(shards) {
            sc.spawn(work);
        }
        work();
    });
    outs.into_iter()
        .map(|m| {
            let out = m.into_inner().expect("a shard worker panicked");
            out.expect("every shard computed")
        })
        .collect()
}

/// The sum of the shards' gradients, added in shard order.
fn sum_in_order(mut parts: impl Iterator<Item = Grads>) -> Grads {
    let mut total = parts.next().expect("at least one shard");
    for g in parts {
        total.add(g);
    }
    total
}

impl super::Ddpg {
    /// The host copies of the four MA networks (the targets' from the cache when they have
    /// not changed), or None for FA.
    pub(crate) fn host_nets(&mut self) -> Option<HostNets> {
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
        Some(HostNets {
            actor: HostNet::actor(a),
            critic: HostNet::critic(c),
            targets,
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
    ///
    /// With one gradient shard (`options.grad_shards`) the critic side and the actor side run
    /// as two steps, on two threads with `concurrent_steps`, both reading the critic's
    /// attention computed once; with more, every shard computes both sides for its
    /// transitions ([`sharded`]) and then the two Adam steps run, at once with
    /// `concurrent_steps`.
    pub(crate) fn update_host(&mut self, batches: &[Batch]) -> Option<UpdateStats> {
        let t0 = Instant::now();
        let nets = self.host_nets()?;
        let n = batches.iter().map(|b| b.len()).sum();
        // Unsharded, the batch is packed here (the prepare phase); sharded, by each shard.
        let hb = (self.options.grad_shards <= 1).then(|| HostBatch::new(batches));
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
        let (config, plain, nets) = (&*config, &*plain, &nets);
        let mut critic_adam = move |g: Grads| {
            let CriticNet::Modular(c) = &*critic else {
                unreachable!("host nets exist only for MA")
            };
            let gp = critic_grads(&nets.critic, g, c, plain);
            *critic = opt_critic.step(config.lr_critic, critic.clone(), gp);
        };
        let mut actor_adam = move |g: Grads| {
            let ActorNet::Modular(a) = &*actor else {
                unreachable!("host nets exist only for MA")
            };
            let gp = actor_grads(&nets.actor, g, a, plain);
            *actor = opt_actor.step(config.lr_actor, actor.clone(), gp);
        };
        let Some(hb) = hb else {
            let split = (options.grad_shards, options.shard_threads);
            let outs = sharded(nets, (batches, n), config, split);
            let mut sums = CriticSums::default();
            let (mut actor_loss, mut actor_ms) = (0.0, 0.0);
            let (mut gc, mut ga) = (Vec::new(), Vec::new());
            for o in outs {
                sums.add(o.critic);
                actor_loss += o.actor_loss;
                actor_ms += o.actor_ms;
                gc.push(o.gc);
                ga.push(o.ga);
            }
            // Each side adds up its shards' gradients before its Adam step.
            let critic_step = move || critic_adam(sum_in_order(gc.into_iter()));
            let actor_step = move || actor_adam(sum_in_order(ga.into_iter()));
            both(options.concurrent_steps, critic_step, actor_step);
            let actor = (actor_loss, actor_ms);
            return Some(UpdateStats::of(sums.side(n), actor, t0, t1));
        };
        let hb = &hb;
        let part = nets.critic.obj_part(&hb.x());
        let part = (&nets.critic, &part);
        // Each side ends with its own Adam step, as on the burn path.
        let critic_step = move || {
            let targets = (&nets.targets.actor, &nets.targets.critic);
            let (sums, g) = critic_side(targets, part, hb, config);
            critic_adam(g);
            sums.side(n)
        };
        let actor_step = move || {
            let s = Instant::now();
            let (loss, g) = actor_side(&nets.actor, part, hb, config);
            actor_adam(g);
            (loss, ms(s, Instant::now()))
        };
        let (cs, actor) = both(options.concurrent_steps, critic_step, actor_step);
        Some(UpdateStats::of(cs, actor, t0, t1))
    }
}

//! DDPG learner (spec §7.1–7.3): actor, critic, their targets, two Adam optimisers.
//!
//! One [`Ddpg::update`] takes the batches of the logical workers (6 × 256 in IMAGINE) and
//! minimises Σ_k L_k (the loss terms are in [`losses`]):
//! * target  y = clamp(r + γ·Q'(s', π'(s', g), g), −1/(1−γ), 0), no terminal mask;
//! * critic  Σ_k mean_k (y − Q(s, a, g))²;
//! * actor   Σ_k [−mean_k Q(s, π(s, g), g) + action_l2 · mean_k over rows and dims π(s, g)²];
//! * both from the same batch and the pre-update networks, so the two steps touch disjoint
//!   parameters and can run in either order or at once;
//! * [`Ddpg::soft_update`]: target ← polyak · target + (1 − polyak) · main (once per cycle).
//!
//! Speed (design: docs/ddpg.md; figures: docs/results.md#ddpg-engineering): the target networks
//! live on the plain (non-autodiff) device; the critic used in the actor loss is a `no_grad` copy
//! (the gradient still flows to the actions, but no critic weight gradients are computed); the MA
//! networks take the packed fast path (`imagine_common::nets::packed`) when its precondition holds;
//! the critic side (targets + critic step) runs on a second thread while this one does the actor
//! step; and on the CPU the MA update can be computed by the host kernels of [`host`] (the same
//! function written out around gemm calls, burn's Adam for the steps; the learner's
//! `learner.host_kernels`, on by default), burn autodiff staying the reference and the path of
//! every other device; the host kernels can split the batch into gradient shards computed on all
//! cores (`learner.grad_shards`, 6 in the learner's config; `UpdateOptions` defaults to 1).

mod host;
mod host_step;
#[cfg(test)]
mod host_tests;
pub mod losses;
mod state;
pub mod synthetic;
#[cfg(test)]
mod tests;

use std::time::Instant;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;

use imagine_common::config::PolicyConfig;
use imagine_common::nets::packed::{types_are_one_hot, zero_blocks_are_zero};
use imagine_common::nets::{ActorNet, CriticNet, EMBED_DIM, NetIoError, PolicyInputs, adam};
use imagine_env::playground::{ACTION_DIM, STATE_DIM};
use imagine_env::rng::Rng;

pub use state::{DdpgError, DdpgState};

/// Implementation switches: every combination computes the same update up to float rounding.
/// [`UpdateOptions::for_device`] picks them per device (the learner's `learner.host_kernels`
/// and `learner.grad_shards` then override two); the bench times each. Defaults: all on
/// (measured wins, docs/results.md#ddpg-engineering; concurrent steps give the identical update,
/// bit for bit; design: docs/ddpg.md).
/// The actor loss always runs through a `no_grad` critic copy (no critic weight gradients,
/// which the actor step never uses; `tests.rs` checks that it changes no value or gradient).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UpdateOptions {
    /// MA only: the packed fast path (zero columns skipped, shared first-layer part once per sample).
    pub fast_inputs: bool,
    /// Run the critic side (targets + critic step) on a second thread, concurrently with the
    /// actor step.
    pub concurrent_steps: bool,
    /// MA only: forward and backward written out around gemm calls on the host
    /// ([`host`]), burn's Adam for the steps; implies the packed inputs and the frozen critic.
    pub host_kernels: bool,
    /// With the host kernels: split each update's transitions into this many consecutive
    /// shards whose gradients are computed independently (each on one thread) and added in
    /// shard order. 1 = one pass over the whole batch (the two sides as two steps). The
    /// result depends on this count (float sums in another order), never on `shard_threads`.
    pub grad_shards: usize,
    /// Threads that compute the shards (1 = this thread alone).
    pub shard_threads: usize,
}

impl Default for UpdateOptions {
    fn default() -> Self {
        UpdateOptions {
            fast_inputs: true,
            concurrent_steps: true,
            host_kernels: true,
            grad_shards: 1,
            shard_threads: 1,
        }
    }
}

impl UpdateOptions {
    /// The switches for `device`: all on for the `flex` CPU device (the defaults); on any other
    /// device the plain generic path: no packed inputs (their win is fewer CPU flops, while a
    /// GPU is bound by kernel launches and the packing is host work) and no second thread
    /// (a GPU runtime orders its work on its own queue).
    pub fn for_device(device: &Device) -> UpdateOptions {
        if imagine_common::compute::is_flex(device) {
            UpdateOptions::default()
        } else {
            UpdateOptions {
                fast_inputs: false,
                concurrent_steps: false,
                host_kernels: false,
                ..UpdateOptions::default()
            }
        }
    }
}

/// One logical worker's transitions, row-major flat slices (n rows).
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a> {
    /// s_t, `[n × 240]`.
    pub states: &'a [f32],
    /// a_t, `[n × 3]`.
    pub actions: &'a [f32],
    /// r_t, `[n]`.
    pub rewards: &'a [f32],
    /// s_{t+1}, `[n × 240]`.
    pub next_states: &'a [f32],
    /// Goal embeddings, `[n × 100]`.
    pub goals: &'a [f32],
}

impl<'a> Batch<'a> {
    /// Number of transitions; panics (a caller bug) if the slices disagree.
    pub fn len(&self) -> usize {
        let n = self.rewards.len();
        let ok = self.states.len() == n * STATE_DIM
            && self.next_states.len() == n * STATE_DIM
            && self.actions.len() == n * ACTION_DIM
            && self.goals.len() == n * EMBED_DIM;
        assert!(
            ok,
            "a batch of {n} rewards needs [n × {STATE_DIM}] states and next states, \
             [n × {ACTION_DIM}] actions, [n × {EMBED_DIM}] goals"
        );
        n
    }

    /// Rows `r` of this batch.
    pub(crate) fn rows(&self, r: std::ops::Range<usize>) -> Batch<'a> {
        let of = |d: usize| r.start * d..r.end * d;
        Batch {
            states: &self.states[of(STATE_DIM)],
            actions: &self.actions[of(ACTION_DIM)],
            rewards: &self.rewards[r.clone()],
            next_states: &self.next_states[of(STATE_DIM)],
            goals: &self.goals[of(EMBED_DIM)],
        }
    }

    /// True when the batch has no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// One update's transitions as host rows, logical worker after worker (n rows each): the
/// buffers hindsight writes into and [`Ddpg::update`] reads.
#[derive(Clone, Debug, PartialEq)]
pub struct Transitions {
    /// Rows per worker.
    pub per_worker: usize,
    /// s_t, `[W·n × 240]`.
    pub states: Vec<f32>,
    /// a_t, `[W·n × 3]`.
    pub actions: Vec<f32>,
    /// r_t, `[W·n]`.
    pub rewards: Vec<f32>,
    /// s_{t+1}, `[W·n × 240]`.
    pub next_states: Vec<f32>,
    /// Goal embeddings, `[W·n × 100]`.
    pub goals: Vec<f32>,
}

/// One worker's rows of [`Transitions`], to be written.
pub struct BatchMut<'a> {
    /// s_t, `[n × 240]`.
    pub states: &'a mut [f32],
    /// a_t, `[n × 3]`.
    pub actions: &'a mut [f32],
    /// r_t, `[n]`.
    pub rewards: &'a mut [f32],
    /// s_{t+1}, `[n × 240]`.
    pub next_states: &'a mut [f32],
    /// Goal embeddings, `[n × 100]`.
    pub goals: &'a mut [f32],
}

impl Transitions {
    /// Zeroed rows for `workers` workers of `n` transitions.
    pub fn new(workers: usize, n: usize) -> Transitions {
        let rows = workers * n;
        Transitions {
            per_worker: n,
            states: vec![0.0; rows * STATE_DIM],
            actions: vec![0.0; rows * ACTION_DIM],
            rewards: vec![0.0; rows],
            next_states: vec![0.0; rows * STATE_DIM],
            goals: vec![0.0; rows * EMBED_DIM],
        }
    }

    /// Worker `w`'s rows, to be written.
    pub fn worker_mut(&mut self, w: usize) -> BatchMut<'_> {
        let n = self.per_worker;
        let r = |d: usize| w * n * d..(w + 1) * n * d;
        BatchMut {
            states: &mut self.states[r(STATE_DIM)],
            actions: &mut self.actions[r(ACTION_DIM)],
            rewards: &mut self.rewards[r(1)],
            next_states: &mut self.next_states[r(STATE_DIM)],
            goals: &mut self.goals[r(EMBED_DIM)],
        }
    }

    /// Every worker's batch.
    pub fn batches(&self) -> Vec<Batch<'_>> {
        let n = self.per_worker;
        let workers = self.rewards.len().checked_div(n).unwrap_or(0);
        let r = |w: usize, d: usize| w * n * d..(w + 1) * n * d;
        (0..workers)
            .map(|w| Batch {
                states: &self.states[r(w, STATE_DIM)],
                actions: &self.actions[r(w, ACTION_DIM)],
                rewards: &self.rewards[r(w, 1)],
                next_states: &self.next_states[r(w, STATE_DIM)],
                goals: &self.goals[r(w, EMBED_DIM)],
            })
            .collect()
    }
}

/// Wall-clock time of the phases of one update, in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseTimes {
    /// Host-side concatenation and tensor creation.
    pub prepare_ms: f64,
    /// Target actor + target critic forward and the clamp.
    pub target_ms: f64,
    /// Actor forward through the critic, backward, Adam step (with gradient shards: the
    /// shards' forward and backward added up, no Adam step).
    pub actor_ms: f64,
    /// Critic forward, backward, Adam step (with gradient shards, as `actor_ms`).
    pub critic_ms: f64,
    /// The whole update. With `concurrent_steps` the critic side and the actor step overlap,
    /// so this is less than the sum of the phases.
    pub total_ms: f64,
}

/// Statistics of one update (losses are the minimised objectives Σ_k L_k, computed with the
/// pre-update networks).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Σ_k mean_k (y − Q(s, a))².
    pub critic_loss: f64,
    /// Σ_k [−mean_k Q(s, π(s)) + action_l2 · mean_k π²].
    pub actor_loss: f64,
    /// Mean of Q(s, a) over all rows.
    pub mean_q: f64,
    /// Mean of the clamped target y over all rows.
    pub mean_target: f64,
    /// Phase timings.
    pub times: PhaseTimes,
}

impl UpdateStats {
    /// From the critic side's and the actor side's results (actor loss, actor ms), the update
    /// having started at `t0` and its preparation ended at `t1`.
    fn of(
        (mean_target, target_ms, critic_loss, mean_q, critic_ms): CriticSide,
        (actor_loss, actor_ms): (f64, f64),
        t0: Instant,
        t1: Instant,
    ) -> UpdateStats {
        UpdateStats {
            critic_loss,
            actor_loss,
            mean_q,
            mean_target,
            times: PhaseTimes {
                prepare_ms: ms(t0, t1),
                target_ms,
                actor_ms,
                critic_ms,
                total_ms: ms(t0, Instant::now()),
            },
        }
    }
}

/// All float parameters of a module, flattened, in visiting order.
pub(crate) struct Collect(pub(crate) Vec<Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let t = p.val();
        let n = t.dims().iter().product::<usize>();
        self.0.push(t.reshape([n]));
    }
}

/// target ← polyak·target + (1−polyak)·source, parameter by parameter in visiting order.
struct Polyak {
    src: std::vec::IntoIter<Tensor<1>>,
    polyak: f64,
}

impl ModuleMapper for Polyak {
    fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let src = self.src.next().expect("same architecture");
        let polyak = self.polyak;
        p.map(|t| {
            let s: Tensor<D> = src.reshape(t.dims());
            t.mul_scalar(polyak) + s.mul_scalar(1.0 - polyak)
        })
    }
}

/// The DDPG learner of `policy.arch` (MA or FA).
#[derive(Clone)]
pub struct Ddpg {
    /// Hyperparameters (the run's `[policy]` section).
    pub config: PolicyConfig,
    /// Implementation switches (benchmarks only).
    pub options: UpdateOptions,
    actor: ActorNet,
    critic: CriticNet,
    /// Targets on the plain (non-autodiff) device.
    target_actor: ActorNet,
    target_critic: CriticNet,
    opt_actor: ModuleOptimizer,
    opt_critic: ModuleOptimizer,
    device: Device,
    plain: Device,
    /// Host copies of the targets for the host kernels; they change only at the soft update
    /// (once per cycle), which clears this.
    host_targets: Option<std::sync::Arc<host_step::HostTargets>>,
}

/// One update's tensors on the training device.
struct Prepared {
    x: PolicyInputs,
    a: Tensor<2>,
    /// Per-row weight 1/n_k, `[B, 1]`.
    w: Tensor<2>,
    total: usize,
    goals: Vec<f32>,
}

/// What the critic side of an update returns: (mean target, target ms, critic loss, mean Q,
/// critic ms).
type CriticSide = (f64, f64, f64, f64, f64);

fn concat<'a>(batches: &[Batch<'a>], f: impl Fn(&Batch<'a>) -> &'a [f32]) -> Vec<f32> {
    let mut v = Vec::with_capacity(batches.iter().map(|b| f(b).len()).sum());
    for b in batches {
        v.extend_from_slice(f(b));
    }
    v
}

fn tensor2(v: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")[0] as f64
}

/// Can the host kernels take these states: zero Δ one-hot and Δ RGB blocks, one-hot types
/// (both always true of Playground states)?
fn host_ready(states: &[f32]) -> bool {
    zero_blocks_are_zero(states) && types_are_one_hot(states)
}

fn ms(a: Instant, b: Instant) -> f64 {
    (b - a).as_secs_f64() * 1e3
}

/// y for host transitions `(rewards, next states, goals)` with the target networks on `plain`.
fn targets_of(
    (target_actor, target_critic): (&ActorNet, &CriticNet),
    config: &PolicyConfig,
    fast: bool,
    plain: &Device,
    (rewards, next_states, goals): (&[f32], &[f32], &[f32]),
) -> Vec<f32> {
    let next = PolicyInputs::new(config.arch, next_states, goals, fast, plain);
    let n = rewards.len();
    let r = Tensor::<1>::from_data(TensorData::new(rewards.to_vec(), [n]), plain);
    let (gamma, clip) = (config.gamma, config.clip_return());
    losses::target_y(target_actor, target_critic, &next, r, gamma, clip)
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 tensor")
}

/// Run `a` on a second thread while this one runs `b`, or one after the other.
fn both<A: Send, B>(
    concurrent: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B,
) -> (A, B) {
    if concurrent {
        std::thread::scope(|sc| {
            let h = sc.spawn(a);
            let rb = b();
            (h.join().expect("critic thread panicked"), rb)
        })
    } else {
        let ra = a();
        (ra, b())
    }
}

/// Free the autodiff graphs nothing refers to any more. Each Adam step marks the new
/// parameters as requiring gradients, and burn registers a graph for each of them in a
/// process-wide table that only the end of a backward pass sweeps. The host kernels run no
/// backward pass, so every update left its 20 parameter graphs behind (issue 21). A backward
/// pass on a one-float tensor runs that sweep, a tiny fraction of an update's time (both
/// measured: docs/results.md#learner-memory-2026-12-24).
fn free_orphaned_graphs(device: &Device) {
    let probe = Tensor::<1>::zeros([1], device).require_grad();
    drop(probe.sum().backward());
}

impl Ddpg {
    /// Fresh networks from `rng` on `plain` (its autodiff version is used for training); the
    /// targets start as copies. The implementation switches are
    /// [`UpdateOptions::for_device`] of `plain`.
    pub fn new(config: &PolicyConfig, plain: Device, rng: &mut Rng) -> Self {
        let device = plain.clone().autodiff();
        let (actor, critic) = config.arch.actor_critic(&device, rng);
        Ddpg {
            config: config.clone(),
            options: UpdateOptions::for_device(&plain),
            target_actor: actor.valid(),
            target_critic: critic.valid(),
            actor,
            critic,
            opt_actor: adam(),
            opt_critic: adam(),
            device,
            plain,
            host_targets: None,
        }
    }

    /// The training (autodiff) device.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The main actor (autodiff device).
    pub fn actor(&self) -> &ActorNet {
        &self.actor
    }

    /// The main critic (autodiff device).
    pub fn critic(&self) -> &CriticNet {
        &self.critic
    }

    /// Prepared inputs for the training device (tests and tools).
    pub fn prepare(&self, states: &[f32], goals: &[f32]) -> PolicyInputs {
        PolicyInputs::new(
            self.config.arch,
            states,
            goals,
            self.options.fast_inputs,
            &self.device,
        )
    }

    /// The clamped targets y for one set of transitions (host vectors), with the current targets.
    pub fn targets(&self, rewards: &[f32], next_states: &[f32], goals: &[f32]) -> Vec<f32> {
        targets_of(
            (&self.target_actor, &self.target_critic),
            &self.config,
            self.options.fast_inputs,
            &self.plain,
            (rewards, next_states, goals),
        )
    }

    /// Concatenate the workers' batches and build the tensors of both steps.
    fn prepare_batches(&self, batches: &[Batch]) -> Prepared {
        let sizes: Vec<usize> = batches.iter().map(|b| b.len()).collect();
        let total: usize = sizes.iter().sum();
        assert!(total > 0, "update needs at least one transition");
        let states = concat(batches, |b| b.states);
        let actions = concat(batches, |b| b.actions);
        let goals = concat(batches, |b| b.goals);
        let mut weights = Vec::with_capacity(total);
        for &n in &sizes {
            weights.extend(std::iter::repeat_n(1.0 / n as f32, n));
        }
        let dev = &self.device;
        Prepared {
            x: self.prepare(&states, &goals),
            a: tensor2(actions, [total, ACTION_DIM], dev),
            w: tensor2(weights, [total, 1], dev),
            total,
            goals,
        }
    }

    /// One DDPG update on the workers' batches: minimises Σ_k L_k (one backward and one Adam
    /// step per network; both losses from the pre-update networks). Panics if a batch's slices
    /// disagree in length or there is no transition at all.
    pub fn update(&mut self, batches: &[Batch]) -> UpdateStats {
        if self.options.host_kernels
            && batches
                .iter()
                .all(|b| [b.states, b.next_states].iter().all(|s| host_ready(s)))
            && let Some(stats) = self.update_host(batches)
        {
            free_orphaned_graphs(&self.device);
            return stats;
        }
        let t0 = Instant::now();
        let p = self.prepare_batches(batches);
        let t1 = Instant::now();
        // The actor loss goes through the pre-update critic (a no_grad copy: no critic weight
        // gradients), so the two steps touch disjoint parameters.
        let through = self.critic.clone().no_grad();
        let Ddpg {
            config,
            options,
            actor,
            critic,
            target_actor,
            target_critic,
            opt_actor,
            opt_critic,
            device,
            plain,
            ..
        } = self;
        let (config, fast, plain, device, p) =
            (&*config, options.fast_inputs, &*plain, &*device, &p);
        let targets = (&*target_actor, &*target_critic);
        let critic_side = move || -> CriticSide {
            let s = Instant::now();
            let rewards = concat(batches, |b| b.rewards);
            let next_states = concat(batches, |b| b.next_states);
            let y = targets_of(
                targets,
                config,
                fast,
                plain,
                (&rewards, &next_states, &p.goals),
            );
            let mean = y.iter().map(|&v| v as f64).sum::<f64>() / p.total as f64;
            let y = tensor2(y, [p.total, 1], device);
            let s2 = Instant::now();
            let (loss, q) = losses::critic_loss(critic, &p.x, p.a.clone(), y, p.w.clone());
            let (cl, mq) = (scalar(loss.clone()), scalar(q.mean().detach()));
            let mut grads = loss.backward();
            let g = GradientsParams::from_module(&mut grads, &*critic);
            drop(grads);
            *critic = opt_critic.step(config.lr_critic, critic.clone(), g);
            (mean, ms(s, s2), cl, mq, ms(s2, Instant::now()))
        };
        let actor_side = move || -> (f64, f64) {
            let s = Instant::now();
            let loss = losses::actor_loss(actor, &through, &p.x, p.w.clone(), config.action_l2);
            let al = scalar(loss.clone());
            let mut grads = loss.backward();
            let g = GradientsParams::from_module(&mut grads, &*actor);
            drop(grads);
            *actor = opt_actor.step(config.lr_actor, actor.clone(), g);
            (al, ms(s, Instant::now()))
        };
        let (cs, actor) = both(options.concurrent_steps, critic_side, actor_side);
        UpdateStats::of(cs, actor, t0, t1)
    }

    /// Polyak averaging of both targets: target ← polyak·target + (1−polyak)·main.
    pub fn soft_update(&mut self) {
        self.host_targets = None;
        let p = self.config.polyak;
        let mut ca = Collect(Vec::new());
        self.actor.valid().visit(&mut ca);
        self.target_actor = self.target_actor.clone().map(&mut Polyak {
            src: ca.0.into_iter(),
            polyak: p,
        });
        let mut cc = Collect(Vec::new());
        self.critic.valid().visit(&mut cc);
        self.target_critic = self.target_critic.clone().map(&mut Polyak {
            src: cc.0.into_iter(),
            polyak: p,
        });
    }

    /// The main actor's parameters as burnpack bytes (for broadcasting to the actors).
    pub fn actor_bytes(&self) -> Result<Vec<u8>, NetIoError> {
        self.actor.to_bytes()
    }
}

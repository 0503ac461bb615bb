//! DDPG learner (spec §7.1–7.3): actor, critic, their targets, two Adam optimisers.
//!
//! One [`Ddpg::update`] takes the batches of the logical workers (6 × 256 in IMAGINE) and
//! minimises Σ_k L_k, where L_k is worker k's mean loss over its own transitions (the original
//! code sums the workers' gradients with MPI Allreduce). It is computed as a single forward and
//! backward over B = Σ n_k rows with per-sample weights 1/n_k, which is the same objective.
//!
//! * target  y = clamp(r + γ·Q'(s', π'(s', g), g), −1/(1−γ), 0), no terminal mask;
//! * critic  Σ_k mean_k (y − Q(s, a, g))²;
//! * actor   Σ_k [−mean_k Q(s, π(s, g), g) + action_l2 · mean_k over rows and dims π(s, g)²];
//! * both from the same batch and the pre-update networks; actor step, then critic step;
//! * [`Ddpg::soft_update`]: target ← polyak · target + (1 − polyak) · main (once per cycle).
//!
//! Speed (see docs/ddpg.md): the target networks live on the plain (non-autodiff) device; the
//! critic used in the actor loss is a `no_grad` copy (the gradient still flows to the actions,
//! but no critic weight gradients are computed); and the MA networks run a fast path that skips
//! the always-zero Δ one-hot / Δ RGB input columns and computes the object-independent part of
//! the first layer (body, Δbody, action) once per sample instead of once per object. The fast
//! path is only taken when those columns really are zero in the batch (checked on the host);
//! otherwise the reference `Actor::forward` / `Critic::forward` are used.

use std::ops::Range;
use std::time::Instant;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Bytes;
use burn::tensor::activation::{relu, sigmoid, tanh};

use imagine_common::nets::{
    Actor, ActorConfig, Critic, CriticConfig, EMBED_DIM, FlatActor, FlatConfig, FlatCritic,
    NetIoError, OBJ_INPUT_DIM, load_bytes, param_ids, set_param_ids, states_tensor, to_bytes,
};
use imagine_env::grammar::N_TYPES;
use imagine_env::playground::{
    ACTION_DIM, BODY_DIM, N_OBJECTS, OBJ_DIM, OBS_DIM, OFF_GRASPED, OFF_POS, OFF_RGB, STATE_DIM,
    obj_offset,
};
use imagine_env::rng::Rng;

/// DDPG hyperparameters (spec §7.1).
#[derive(Clone, Debug, PartialEq)]
pub struct DdpgConfig {
    /// Actor Adam learning rate.
    pub lr_actor: f64,
    /// Critic Adam learning rate.
    pub lr_critic: f64,
    /// Discount γ.
    pub gamma: f64,
    /// Return clip: targets are clamped to [−clip_return, 0]. IMAGINE: 1/(1−γ) = 50.
    pub clip_return: f64,
    /// Weight of mean(π²) in the actor loss.
    pub action_l2: f64,
    /// Polyak coefficient: target ← polyak·target + (1−polyak)·main.
    pub polyak: f64,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        let gamma = 0.98;
        DdpgConfig {
            lr_actor: 1e-3,
            lr_critic: 1e-3,
            gamma,
            clip_return: 1.0 / (1.0 - gamma),
            action_l2: 1.0,
            polyak: 0.95,
        }
    }
}

/// Implementation switches, for benchmarking and ablation only: every combination computes the
/// same update up to float rounding. Defaults: all on (measured wins; concurrent steps give
/// the identical update, bit for bit, and −22 % wall time on an idle 2-core machine; see
/// docs/ddpg.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UpdateOptions {
    /// Use a `no_grad` critic copy in the actor loss (no critic weight gradients).
    pub freeze_critic_in_actor: bool,
    /// MA only: the packed fast path (zero columns skipped, shared first-layer part once per sample).
    pub fast_inputs: bool,
    /// Run target + critic step on a second thread, concurrently with the actor step.
    pub concurrent_steps: bool,
}

impl Default for UpdateOptions {
    fn default() -> Self {
        UpdateOptions {
            freeze_critic_in_actor: true,
            fast_inputs: true,
            concurrent_steps: true,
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

impl Batch<'_> {
    /// Number of transitions; panics (a caller bug) if the slices disagree.
    pub fn len(&self) -> usize {
        let n = self.rewards.len();
        assert_eq!(
            self.states.len(),
            n * STATE_DIM,
            "states must be [n × {STATE_DIM}]"
        );
        assert_eq!(
            self.next_states.len(),
            n * STATE_DIM,
            "next states must be [n × {STATE_DIM}]"
        );
        assert_eq!(
            self.actions.len(),
            n * ACTION_DIM,
            "actions must be [n × {ACTION_DIM}]"
        );
        assert_eq!(
            self.goals.len(),
            n * EMBED_DIM,
            "goals must be [n × {EMBED_DIM}]"
        );
        n
    }

    /// True when the batch has no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// Wall-clock time of the phases of one update, in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseTimes {
    /// Host-side concatenation and tensor creation.
    pub prepare_ms: f64,
    /// Target actor + target critic forward and the clamp.
    pub target_ms: f64,
    /// Actor forward through the critic, backward, Adam step.
    pub actor_ms: f64,
    /// Critic forward, backward, Adam step.
    pub critic_ms: f64,
    /// The whole update. With `concurrent_steps` (target + critic) ∥ actor overlap, so this is
    /// less than the sum of the phases.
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

/// Errors of [`Ddpg::load_bytes`].
#[derive(Debug)]
pub enum DdpgError {
    /// The container is malformed (magic, version, lengths, architecture).
    Format(String),
    /// A network record did not load.
    Net(NetIoError),
    /// An optimiser record did not load.
    Optim(String),
}

impl std::fmt::Display for DdpgError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DdpgError::Format(m) => write!(f, "DDPG state: {m}"),
            DdpgError::Net(e) => write!(f, "DDPG state: {e}"),
            DdpgError::Optim(m) => write!(f, "DDPG state: optimiser record: {m}"),
        }
    }
}

impl std::error::Error for DdpgError {}

impl From<NetIoError> for DdpgError {
    fn from(e: NetIoError) -> Self {
        DdpgError::Net(e)
    }
}

/// An actor/critic architecture: how to build it and run it on a prepared batch.
pub trait Arch: Sized + 'static {
    /// Policy network.
    type Actor: Module + Clone + Send + Sync;
    /// Critic network.
    type Critic: Module + Clone + Send + Sync;
    /// States and goals prepared as tensors for this architecture.
    type Inputs: Clone + Send + Sync;
    /// Short name stored in saved states.
    const NAME: &'static str;
    /// Build fresh networks.
    fn init(device: &Device, rng: &mut Rng) -> (Self::Actor, Self::Critic);
    /// Prepare `[B × 240]` states and `[B × 100]` goals on `device`.
    fn prepare(states: &[f32], goals: &[f32], fast: bool, device: &Device) -> Self::Inputs;
    /// π(s, g), `[B, 3]`.
    fn actor(actor: &Self::Actor, x: &Self::Inputs) -> Tensor<2>;
    /// Q(s, a, g), `[B, 1]`.
    fn critic(critic: &Self::Critic, x: &Self::Inputs, actions: Tensor<2>) -> Tensor<2>;
}

/// Modular-attention (MA) actor and critic, spec §6.3–6.4.
pub struct MaArch;

/// Flat (FA) actor and critic, spec §6.5.
pub struct FlatArch;

/// MA inputs: packed (fast path) or the full states (reference path).
#[derive(Clone, Debug)]
pub enum MaInputs {
    /// Fast path: body/Δbody `[B, 6]`, per-object non-zero columns `[B·3, 43]`, goals `[B, 100]`.
    Packed {
        /// Body and Δbody.
        shared: Tensor<2>,
        /// Object i's 39 features, Δpos, Δsize, Δgrasped.
        obj: Tensor<2>,
        /// Goal embeddings.
        goals: Tensor<2>,
    },
    /// Reference path: states `[B, 240]`, goals `[B, 100]`.
    Full {
        /// States.
        states: Tensor<2>,
        /// Goal embeddings.
        goals: Tensor<2>,
    },
}

/// Columns of the 84-wide per-object input that can be non-zero: body, Δbody, obj_i (39),
/// Δpos, Δsize, Δgrasped. Δ one-hot type (32) and Δ RGB (3) never change within an episode.
const ACTOR_COLS: [Range<usize>; 3] = [
    0..2 * BODY_DIM + OBJ_DIM,
    2 * BODY_DIM + OBJ_DIM + OFF_POS..2 * BODY_DIM + OBJ_DIM + OFF_RGB,
    2 * BODY_DIM + OBJ_DIM + OFF_GRASPED..OBJ_INPUT_DIM,
];
/// Per-object part of the input: the columns of [`ACTOR_COLS`] after body/Δbody.
const N_OBJ_COLS: usize = OBJ_DIM + (OFF_RGB - OFF_POS) + (OBJ_DIM - OFF_GRASPED);
/// Object-independent part: body, Δbody.
const N_SHARED: usize = 2 * BODY_DIM;

/// Does every state have zero Δ one-hot and Δ RGB blocks (so the fast path is exact)?
fn zero_blocks_are_zero(states: &[f32]) -> bool {
    states.chunks_exact(STATE_DIM).all(|s| {
        (0..N_OBJECTS).all(|i| {
            let d = &s[OBS_DIM + obj_offset(i)..OBS_DIM + obj_offset(i) + OBJ_DIM];
            d[..N_TYPES].iter().all(|&v| v == 0.0)
                && d[OFF_RGB..OFF_GRASPED].iter().all(|&v| v == 0.0)
        })
    })
}

fn pack_states(states: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let b = states.len() / STATE_DIM;
    let mut shared = Vec::with_capacity(b * N_SHARED);
    let mut obj = Vec::with_capacity(b * N_OBJECTS * N_OBJ_COLS);
    for s in states.chunks_exact(STATE_DIM) {
        shared.extend_from_slice(&s[0..BODY_DIM]);
        shared.extend_from_slice(&s[OBS_DIM..OBS_DIM + BODY_DIM]);
        for i in 0..N_OBJECTS {
            let o = obj_offset(i);
            obj.extend_from_slice(&s[o..o + OBJ_DIM]);
            let d = OBS_DIM + o;
            obj.extend_from_slice(&s[d + OFF_POS..d + OFF_RGB]);
            obj.extend_from_slice(&s[d + OFF_GRASPED..d + OBJ_DIM]);
        }
    }
    (shared, obj)
}

fn tensor2(v: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// Columns `ranges` of `w` (`[r, c]`), concatenated in order.
fn cols(w: &Tensor<2>, ranges: &[Range<usize>]) -> Tensor<2> {
    let [r, _] = w.dims();
    Tensor::cat(
        ranges
            .iter()
            .map(|c| w.clone().slice([0..r, c.clone()]))
            .collect(),
        1,
    )
}

/// Rows `ranges` of `w` (`[r, c]`), concatenated in order.
fn rows(w: &Tensor<2>, ranges: &[Range<usize>]) -> Tensor<2> {
    let [_, c] = w.dims();
    Tensor::cat(
        ranges
            .iter()
            .map(|r| w.clone().slice([r.clone(), 0..c]))
            .collect(),
        0,
    )
}

/// Entries `ranges` of `v`, concatenated in order.
fn elems(v: &Tensor<1>, ranges: &[Range<usize>]) -> Tensor<1> {
    Tensor::cat(
        ranges
            .iter()
            .map(|r| v.clone().slice([r.clone()]))
            .collect(),
        0,
    )
}

fn weight(l: &Linear) -> Tensor<2> {
    l.weight.val()
}

fn bias(l: &Linear) -> Tensor<1> {
    l.bias.as_ref().expect("IMAGINE layers have biases").val()
}

/// The packed MA body shared by actor and critic, from the per-object first layer on:
/// `cast_cols` / `l1_rows` give the non-zero input columns, shared part first (`n_shared`).
#[allow(clippy::too_many_arguments)]
fn ma_packed_trunk(
    cast: &Linear,
    obj_l1: &Linear,
    obj_l2: &Linear,
    ranges: &[Range<usize>],
    n_shared: usize,
    shared: Tensor<2>,
    obj: &Tensor<2>,
    goals: &Tensor<2>,
) -> Tensor<2> {
    let [b, _] = goals.dims();
    let n_in: usize = ranges.iter().map(|r| r.len()).sum();
    let n_obj = n_in - n_shared;
    // Attention restricted to the non-zero columns: [B, n_in].
    let att = sigmoid(
        goals.clone().matmul(cols(&weight(cast), ranges))
            + elems(&bias(cast), ranges).unsqueeze_dim(0),
    );
    let att_s = att.clone().slice([0..b, 0..n_shared]);
    let att_o = att.slice([0..b, n_shared..n_in]).unsqueeze_dim::<3>(1); // [B,1,n_obj]
    let w1 = rows(&weight(obj_l1), ranges); // [n_in, H]
    let [_, h] = w1.dims();
    let w1s = w1.clone().slice([0..n_shared, 0..h]);
    let w1o = w1.slice([n_shared..n_in, 0..h]);
    // Object-independent part once per sample, per-object part once per (sample, object).
    let s = (shared * att_s).matmul(w1s) + bias(obj_l1).unsqueeze_dim(0); // [B,H]
    let o = (obj.clone().reshape([b, N_OBJECTS, n_obj]) * att_o)
        .reshape([b * N_OBJECTS, n_obj])
        .matmul(w1o); // [B*3,H]
    let h1 =
        relu(o.reshape([b, N_OBJECTS, h]) + s.unsqueeze_dim::<3>(1)).reshape([b * N_OBJECTS, h]);
    let h2 = relu(obj_l2.forward(h1));
    let [_, w] = h2.dims();
    h2.reshape([b, N_OBJECTS, w]).sum_dim(1).squeeze_dim::<2>(1) // [B, w]
}

impl Arch for MaArch {
    type Actor = Actor;
    type Critic = Critic;
    type Inputs = MaInputs;
    const NAME: &'static str = "ma";

    fn init(device: &Device, rng: &mut Rng) -> (Actor, Critic) {
        let a = ActorConfig::new().init(device, rng);
        let c = CriticConfig::new().init(device, rng);
        (a, c)
    }

    fn prepare(states: &[f32], goals: &[f32], fast: bool, device: &Device) -> MaInputs {
        let b = states.len() / STATE_DIM;
        let goals = tensor2(goals.to_vec(), [b, EMBED_DIM], device);
        if fast && zero_blocks_are_zero(states) {
            let (shared, obj) = pack_states(states);
            MaInputs::Packed {
                shared: tensor2(shared, [b, N_SHARED], device),
                obj: tensor2(obj, [b * N_OBJECTS, N_OBJ_COLS], device),
                goals,
            }
        } else {
            MaInputs::Full {
                states: states_tensor(states, device),
                goals,
            }
        }
    }

    fn actor(a: &Actor, x: &MaInputs) -> Tensor<2> {
        match x {
            MaInputs::Full { states, goals } => a.forward(states.clone(), goals.clone()),
            MaInputs::Packed { shared, obj, goals } => {
                let s = ma_packed_trunk(
                    &a.cast,
                    &a.obj_l1,
                    &a.obj_l2,
                    &ACTOR_COLS,
                    N_SHARED,
                    shared.clone(),
                    obj,
                    goals,
                );
                tanh(a.l4.forward(relu(a.l3.forward(s))))
            }
        }
    }

    fn critic(c: &Critic, x: &MaInputs, actions: Tensor<2>) -> Tensor<2> {
        match x {
            MaInputs::Full { states, goals } => c.forward(states.clone(), actions, goals.clone()),
            MaInputs::Packed { shared, obj, goals } => {
                // Critic input x_i = [84 per-object columns, action 3]: the action is shared.
                let a0 = OBJ_INPUT_DIM;
                let ranges = [
                    0..N_SHARED,
                    a0..a0 + ACTION_DIM,
                    N_SHARED..ACTOR_COLS[0].end,
                    ACTOR_COLS[1].clone(),
                    ACTOR_COLS[2].clone(),
                ];
                let shared = Tensor::cat(vec![shared.clone(), actions], 1); // [B, 9]
                let s = ma_packed_trunk(
                    &c.cast,
                    &c.obj_l1,
                    &c.obj_l2,
                    &ranges,
                    N_SHARED + ACTION_DIM,
                    shared,
                    obj,
                    goals,
                );
                c.l4.forward(relu(c.l3.forward(s)))
            }
        }
    }
}

impl Arch for FlatArch {
    type Actor = FlatActor;
    type Critic = FlatCritic;
    type Inputs = (Tensor<2>, Tensor<2>);
    const NAME: &'static str = "flat";

    fn init(device: &Device, rng: &mut Rng) -> (FlatActor, FlatCritic) {
        let cfg = FlatConfig::new();
        let a = cfg.init_actor(device, rng);
        let c = cfg.init_critic(device, rng);
        (a, c)
    }

    fn prepare(states: &[f32], goals: &[f32], _fast: bool, device: &Device) -> Self::Inputs {
        let b = states.len() / STATE_DIM;
        (
            states_tensor(states, device),
            tensor2(goals.to_vec(), [b, EMBED_DIM], device),
        )
    }

    fn actor(a: &FlatActor, x: &Self::Inputs) -> Tensor<2> {
        a.forward(x.0.clone(), x.1.clone())
    }

    fn critic(c: &FlatCritic, x: &Self::Inputs, actions: Tensor<2>) -> Tensor<2> {
        c.forward(x.0.clone(), actions, x.1.clone())
    }
}

/// All float parameters of a module, flattened, in visiting order.
struct Collect(Vec<Tensor<1>>);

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

/// The DDPG learner over architecture `A` (MA: [`MaArch`], flat: [`FlatArch`]).
pub struct Ddpg<A: Arch> {
    /// Hyperparameters.
    pub config: DdpgConfig,
    /// Implementation switches (benchmarks only).
    pub options: UpdateOptions,
    actor: A::Actor,
    critic: A::Critic,
    /// Targets on the plain (non-autodiff) device.
    target_actor: A::Actor,
    target_critic: A::Critic,
    opt_actor: burn::optim::ModuleOptimizer,
    opt_critic: burn::optim::ModuleOptimizer,
    device: Device,
    plain: Device,
}

/// Clamped targets y = clamp(r + γ·Q'(s', π'(s'), g), −clip_return, 0) on the plain device.
#[allow(clippy::too_many_arguments)]
fn compute_targets<A: Arch>(
    target_actor: &A::Actor,
    target_critic: &A::Critic,
    config: &DdpgConfig,
    fast: bool,
    plain: &Device,
    rewards: &[f32],
    next_states: &[f32],
    goals: &[f32],
) -> Vec<f32> {
    let n = rewards.len();
    let x2 = A::prepare(next_states, goals, fast, plain);
    let a2 = A::actor(target_actor, &x2);
    let q2 = A::critic(target_critic, &x2, a2).reshape([n]);
    let r = Tensor::<1>::from_data(TensorData::new(rewards.to_vec(), [n]), plain);
    let y = (r + q2.mul_scalar(config.gamma)).clamp(-config.clip_return, 0.0);
    y.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

fn actor_loss_of<A: Arch>(
    actor: &A::Actor,
    critic: &A::Critic,
    config: &DdpgConfig,
    options: UpdateOptions,
    p: &Prepared<A>,
) -> Tensor<1> {
    let critic = if options.freeze_critic_in_actor {
        critic.clone().no_grad()
    } else {
        critic.clone()
    };
    let pi = A::actor(actor, &p.x);
    let q_pi = A::critic(&critic, &p.x, pi.clone());
    let l2 = (pi.clone() * pi)
        .sum_dim(1)
        .mul_scalar(config.action_l2 / ACTION_DIM as f64);
    ((l2 - q_pi) * p.w.clone()).sum()
}

fn critic_loss_of<A: Arch>(
    critic: &A::Critic,
    p: &Prepared<A>,
    y: Tensor<2>,
) -> (Tensor<1>, Tensor<2>) {
    let q = A::critic(critic, &p.x, p.a.clone());
    let d = y - q.clone();
    ((d.clone() * d * p.w.clone()).sum(), q)
}

/// Actor loss through `critic` (pre-update), backward, one Adam step of `actor`.
fn actor_step_on<A: Arch>(
    actor: &mut A::Actor,
    opt: &mut burn::optim::ModuleOptimizer,
    critic: &A::Critic,
    config: &DdpgConfig,
    options: UpdateOptions,
    p: &Prepared<A>,
) -> f64 {
    let loss = actor_loss_of::<A>(actor, critic, config, options, p);
    let v = scalar(loss.clone());
    let mut grads = loss.backward();
    let g = GradientsParams::from_module(&mut grads, &*actor);
    drop(grads);
    *actor = opt.step(config.lr_actor, actor.clone(), g);
    v
}

/// Critic loss against `y`, backward, one Adam step of `critic`; (loss, mean Q).
fn critic_step_on<A: Arch>(
    critic: &mut A::Critic,
    opt: &mut burn::optim::ModuleOptimizer,
    config: &DdpgConfig,
    p: &Prepared<A>,
    y: Tensor<2>,
) -> (f64, f64) {
    let (loss, q) = critic_loss_of::<A>(critic, p, y);
    let v = scalar(loss.clone());
    let mean_q = scalar(q.mean().detach());
    let mut grads = loss.backward();
    let g = GradientsParams::from_module(&mut grads, &*critic);
    drop(grads);
    *critic = opt.step(config.lr_critic, critic.clone(), g);
    (v, mean_q)
}

/// One update's tensors on the training device.
struct Prepared<A: Arch> {
    x: A::Inputs,
    a: Tensor<2>,
    /// Per-row weight 1/n_k, `[B, 1]`.
    w: Tensor<2>,
    total: usize,
    goals: Vec<f32>,
}

impl<A: Arch> Clone for Ddpg<A> {
    fn clone(&self) -> Self {
        Ddpg {
            config: self.config.clone(),
            options: self.options,
            actor: self.actor.clone(),
            critic: self.critic.clone(),
            target_actor: self.target_actor.clone(),
            target_critic: self.target_critic.clone(),
            opt_actor: self.opt_actor.clone(),
            opt_critic: self.opt_critic.clone(),
            device: self.device.clone(),
            plain: self.plain.clone(),
        }
    }
}

const MAGIC: &[u8; 8] = b"IMDDPG\0\x01";

fn adam() -> burn::optim::ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .init()
}

fn concat<'a>(batches: &[Batch<'a>], f: impl Fn(&Batch<'a>) -> &'a [f32]) -> Vec<f32> {
    let mut v = Vec::with_capacity(batches.iter().map(|b| f(b).len()).sum());
    for b in batches {
        v.extend_from_slice(f(b));
    }
    v
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")[0] as f64
}

impl<A: Arch> Ddpg<A> {
    /// Fresh networks from `rng` on the flex CPU backend; targets start as copies.
    pub fn new(config: DdpgConfig, rng: &mut Rng) -> Self {
        Self::with_device(config, Device::flex(), rng)
    }

    /// Fresh networks on `plain` (its autodiff version is used for training).
    pub fn with_device(config: DdpgConfig, plain: Device, rng: &mut Rng) -> Self {
        let device = plain.clone().autodiff();
        let (actor, critic) = A::init(&device, rng);
        Ddpg {
            config,
            options: UpdateOptions::default(),
            target_actor: actor.valid(),
            target_critic: critic.valid(),
            actor,
            critic,
            opt_actor: adam(),
            opt_critic: adam(),
            device,
            plain,
        }
    }

    /// The training (autodiff) device.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The main actor (autodiff device).
    pub fn actor(&self) -> &A::Actor {
        &self.actor
    }

    /// The main critic (autodiff device).
    pub fn critic(&self) -> &A::Critic {
        &self.critic
    }

    /// The target actor (plain device).
    pub fn target_actor(&self) -> &A::Actor {
        &self.target_actor
    }

    /// The target critic (plain device).
    pub fn target_critic(&self) -> &A::Critic {
        &self.target_critic
    }

    /// Prepared inputs for the training device (tests and tools).
    pub fn prepare(&self, states: &[f32], goals: &[f32]) -> A::Inputs {
        A::prepare(states, goals, self.options.fast_inputs, &self.device)
    }

    /// The clamped targets y for one set of transitions (host vectors), with the current targets.
    pub fn targets(&self, rewards: &[f32], next_states: &[f32], goals: &[f32]) -> Vec<f32> {
        compute_targets::<A>(
            &self.target_actor,
            &self.target_critic,
            &self.config,
            self.options.fast_inputs,
            &self.plain,
            rewards,
            next_states,
            goals,
        )
    }

    /// Concatenate the workers' batches, build the tensors and the clamped targets.
    fn prepare_batches(&self, batches: &[Batch]) -> Prepared<A> {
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
            x: A::prepare(&states, &goals, self.options.fast_inputs, dev),
            a: tensor2(actions, [total, ACTION_DIM], dev),
            w: tensor2(weights, [total, 1], dev),
            total,
            goals,
        }
    }

    /// Targets y `[B, 1]` on the training device and their mean.
    fn target_tensor(&self, batches: &[Batch], p: &Prepared<A>) -> (Tensor<2>, f64) {
        let rewards = concat(batches, |b| b.rewards);
        let next_states = concat(batches, |b| b.next_states);
        let y = self.targets(&rewards, &next_states, &p.goals);
        let mean = y.iter().map(|&v| v as f64).sum::<f64>() / p.total as f64;
        (tensor2(y, [p.total, 1], &self.device), mean)
    }

    /// Σ_k [−mean_k Q(s, π(s)) + action_l2 · mean_k π²] as a weighted sum over all rows.
    #[cfg(test)]
    fn actor_loss(&self, p: &Prepared<A>) -> Tensor<1> {
        actor_loss_of::<A>(&self.actor, &self.critic, &self.config, self.options, p)
    }

    /// Σ_k mean_k (y − Q(s, a))² as a weighted sum over all rows, and Q `[B, 1]`.
    #[cfg(test)]
    fn critic_loss(&self, p: &Prepared<A>, y: Tensor<2>) -> (Tensor<1>, Tensor<2>) {
        critic_loss_of::<A>(&self.critic, p, y)
    }

    fn actor_step(&mut self, p: &Prepared<A>) -> f64 {
        let critic = self.critic.clone();
        actor_step_on::<A>(
            &mut self.actor,
            &mut self.opt_actor,
            &critic,
            &self.config,
            self.options,
            p,
        )
    }

    fn critic_step(&mut self, p: &Prepared<A>, y: Tensor<2>) -> (f64, f64) {
        critic_step_on::<A>(&mut self.critic, &mut self.opt_critic, &self.config, p, y)
    }

    /// One DDPG update on the workers' batches: minimises Σ_k L_k (one backward and one Adam
    /// step per network; both losses from the pre-update networks, the actor step first).
    /// Panics if a batch's slices disagree in length or there is no transition at all.
    pub fn update(&mut self, batches: &[Batch]) -> UpdateStats {
        let t0 = Instant::now();
        let p = self.prepare_batches(batches);
        let t1 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        let (actor_loss, critic_loss, mean_q, mean_target, times);
        if self.options.concurrent_steps {
            // The critic step needs only the target networks and the (pre-update) critic, the
            // actor step only the actor and the pre-update critic: run target + critic step on
            // a second thread while this one does the actor step. flex runs element-wise ops
            // on the calling thread, so this fills the core that gemm alone leaves idle. Same
            // update as the sequential order (the steps touch disjoint parameters).
            let critic_before = self.critic.clone();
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
            } = self;
            let (config, options, plain, device) = (&*config, *options, &*plain, &*device);
            let (ta, tc) = (&*target_actor, &*target_critic);
            let p = &p;
            let ((y_mean, tms, cl, mq, cms), (al, ams)) = std::thread::scope(|sc| {
                let h = sc.spawn(move || {
                    let s = Instant::now();
                    let rewards = concat(batches, |b| b.rewards);
                    let next_states = concat(batches, |b| b.next_states);
                    let y = compute_targets::<A>(
                        ta,
                        tc,
                        config,
                        options.fast_inputs,
                        plain,
                        &rewards,
                        &next_states,
                        &p.goals,
                    );
                    let mean = y.iter().map(|&v| v as f64).sum::<f64>() / p.total as f64;
                    let y = tensor2(y, [p.total, 1], device);
                    let s2 = Instant::now();
                    let (cl, mq) = critic_step_on::<A>(critic, opt_critic, config, p, y);
                    (mean, ms(s, s2), cl, mq, ms(s2, Instant::now()))
                });
                let s = Instant::now();
                let al = actor_step_on::<A>(actor, opt_actor, &critic_before, config, options, p);
                let ams = ms(s, Instant::now());
                (h.join().expect("critic thread panicked"), (al, ams))
            });
            (actor_loss, critic_loss, mean_q, mean_target) = (al, cl, mq, y_mean);
            times = PhaseTimes {
                prepare_ms: ms(t0, t1),
                target_ms: tms,
                actor_ms: ams,
                critic_ms: cms,
                total_ms: ms(t0, Instant::now()),
            };
        } else {
            let (y, mt) = self.target_tensor(batches, &p);
            let t2 = Instant::now();
            actor_loss = self.actor_step(&p);
            let t3 = Instant::now();
            (critic_loss, mean_q) = self.critic_step(&p, y);
            let t4 = Instant::now();
            mean_target = mt;
            times = PhaseTimes {
                prepare_ms: ms(t0, t1),
                target_ms: ms(t1, t2),
                actor_ms: ms(t2, t3),
                critic_ms: ms(t3, t4),
                total_ms: ms(t0, t4),
            };
        }
        UpdateStats {
            critic_loss,
            actor_loss,
            mean_q,
            mean_target,
            times,
        }
    }

    /// Polyak averaging of both targets: target ← polyak·target + (1−polyak)·main.
    pub fn soft_update(&mut self) {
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
        to_bytes(&self.actor)
    }

    /// The full learner state: config, networks, targets, optimiser states.
    pub fn to_bytes(&self) -> Result<Vec<u8>, DdpgError> {
        let optim = |o: &burn::optim::ModuleOptimizer| {
            o.into_bytes()
                .map(|b| b.to_vec())
                .map_err(|e| DdpgError::Optim(e.to_string()))
        };
        let ids = |v: Vec<u64>| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let c = &self.config;
        let cfg: Vec<u8> = [
            c.lr_actor,
            c.lr_critic,
            c.gamma,
            c.clip_return,
            c.action_l2,
            c.polyak,
        ]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
        let sections: Vec<Vec<u8>> = vec![
            A::NAME.as_bytes().to_vec(),
            cfg,
            to_bytes(&self.actor)?,
            to_bytes(&self.critic)?,
            to_bytes(&self.target_actor)?,
            to_bytes(&self.target_critic)?,
            optim(&self.opt_actor)?,
            optim(&self.opt_critic)?,
            ids(param_ids(&self.actor)),
            ids(param_ids(&self.critic)),
        ];
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&(sections.len() as u64).to_le_bytes());
        for s in sections {
            out.extend_from_slice(&(s.len() as u64).to_le_bytes());
            out.extend_from_slice(&s);
        }
        Ok(out)
    }

    /// Restore a learner saved by [`Ddpg::to_bytes`] (same architecture), on the flex backend.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, DdpgError> {
        Self::from_bytes_on(bytes, Device::flex())
    }

    /// Restore a learner saved by [`Ddpg::to_bytes`] on `plain`.
    pub fn from_bytes_on(bytes: &[u8], plain: Device) -> Result<Self, DdpgError> {
        let fmt = |m: &str| DdpgError::Format(m.to_string());
        let rest = bytes
            .strip_prefix(MAGIC.as_slice())
            .ok_or_else(|| fmt("bad magic or version"))?;
        let mut sections = Vec::new();
        let mut p = rest;
        let take_u64 = |p: &mut &[u8]| -> Result<u64, DdpgError> {
            if p.len() < 8 {
                return Err(fmt("truncated"));
            }
            let (h, t) = p.split_at(8);
            *p = t;
            Ok(u64::from_le_bytes(h.try_into().expect("8 bytes")))
        };
        let n = take_u64(&mut p)?;
        if n != 10 {
            return Err(fmt("wrong number of sections"));
        }
        for _ in 0..n {
            let len = take_u64(&mut p)? as usize;
            if p.len() < len {
                return Err(fmt("truncated section"));
            }
            let (h, t) = p.split_at(len);
            sections.push(h);
            p = t;
        }
        if !p.is_empty() {
            return Err(fmt("trailing bytes"));
        }
        if sections[0] != A::NAME.as_bytes() {
            return Err(fmt("architecture mismatch"));
        }
        if sections[1].len() != 48 {
            return Err(fmt("bad config section"));
        }
        let f: Vec<f64> = sections[1]
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        let config = DdpgConfig {
            lr_actor: f[0],
            lr_critic: f[1],
            gamma: f[2],
            clip_return: f[3],
            action_l2: f[4],
            polyak: f[5],
        };
        let ids = |s: &[u8], want: usize| -> Result<Vec<u64>, DdpgError> {
            if s.len() != want * 8 {
                return Err(fmt("bad parameter id section"));
            }
            Ok(s.chunks_exact(8)
                .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect())
        };
        let optim = |s: &[u8]| -> Result<burn::optim::ModuleOptimizer, DdpgError> {
            let owned = s.to_vec();
            std::panic::catch_unwind(move || adam().from_bytes(Bytes::from_bytes_vec(owned)))
                .map_err(|_| DdpgError::Optim("reader panicked on malformed bytes".into()))?
                .map_err(|e| DdpgError::Optim(e.to_string()))
        };
        let mut fresh = Self::with_device(config, plain, &mut Rng::new(0));
        let actor = load_bytes(fresh.actor.clone(), sections[2])?;
        let critic = load_bytes(fresh.critic.clone(), sections[3])?;
        let ia = ids(sections[8], param_ids(&actor).len())?;
        let ic = ids(sections[9], param_ids(&critic).len())?;
        fresh.actor = set_param_ids(actor, ia);
        fresh.critic = set_param_ids(critic, ic);
        fresh.target_actor = load_bytes(fresh.target_actor, sections[4])?;
        fresh.target_critic = load_bytes(fresh.target_critic, sections[5])?;
        fresh.opt_actor = optim(sections[6])?;
        fresh.opt_critic = optim(sections[7])?;
        Ok(fresh)
    }
}

#[cfg(test)]
mod tests;

pub mod synthetic;

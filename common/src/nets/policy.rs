//! The policy and critic of either architecture (MA, the paper's; FA, spec §6.5): the one place
//! where `policy.arch` picks the networks. The learner trains these, the actors and the tools
//! run [`ActorNet::act`].
//!
//! Batches are prepared once per update into [`PolicyInputs`]: for MA the packed fast path
//! ([`super::packed`]) when its precondition holds, else the full states.

use burn::prelude::*;
use burn::tensor::activation::{relu, tanh};

use super::actor_critic::{Actor, ActorConfig, Critic, CriticConfig};
use super::encoder::EMBED_DIM;
use super::flat::{FlatActor, FlatConfig, FlatCritic};
use super::io::{NetIoError, load_bytes, to_bytes};
use super::objects::states_tensor;
use super::packed::{
    ACTOR_COLS, N_OBJ_COLS, N_SHARED, Packed, Trunk, critic_ranges, pack_states,
    zero_blocks_are_zero,
};
use crate::config::Architecture;
use imagine_env::playground::{ACTION_DIM, N_OBJECTS, STATE_DIM};
use imagine_env::rng::Rng;

/// A policy network: π(s, g) → action in [−1, 1]³.
#[derive(Module, Debug)]
pub enum ActorNet {
    /// Modular attention (MA).
    Modular(Actor),
    /// Flat attention (FA).
    Flat(FlatActor),
}

/// A critic network: Q(s, a, g).
#[derive(Module, Debug)]
pub enum CriticNet {
    /// Modular attention (MA).
    Modular(Critic),
    /// Flat attention (FA).
    Flat(FlatCritic),
}

/// A batch of states and goals prepared on a device for [`ActorNet::forward`] /
/// [`CriticNet::forward`].
#[derive(Clone, Debug)]
// One value per batch, built and consumed in place: boxing the packed variant would only add
// an allocation.
#[allow(clippy::large_enum_variant)]
pub enum PolicyInputs {
    /// MA fast path: packed columns (exact only when Δ one-hot and Δ RGB are zero).
    Packed(Packed),
    /// Reference path (FA, or MA with `fast = false` or non-zero Δ blocks): states `[B, 240]`,
    /// goals `[B, 100]`.
    Full {
        /// States.
        states: Tensor<2>,
        /// Goal embeddings.
        goals: Tensor<2>,
    },
}

fn tensor2(v: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

impl PolicyInputs {
    /// Prepare row-major `[B × 240]` states and `[B × 100]` goals on `device`; the MA packed
    /// path is used when `fast` and its precondition holds on these states.
    pub fn new(
        arch: Architecture,
        states: &[f32],
        goals: &[f32],
        fast: bool,
        device: &Device,
    ) -> PolicyInputs {
        let b = states.len() / STATE_DIM;
        let g = tensor2(goals.to_vec(), [b, EMBED_DIM], device);
        if arch == Architecture::Modular && fast && zero_blocks_are_zero(states) {
            let (shared, obj) = pack_states(states);
            PolicyInputs::Packed(Packed {
                shared: tensor2(shared, [b, N_SHARED], device),
                obj: tensor2(obj, [b * N_OBJECTS, N_OBJ_COLS], device),
                goals: g,
            })
        } else {
            PolicyInputs::Full {
                states: states_tensor(states, device),
                goals: g,
            }
        }
    }
}

impl Architecture {
    /// A freshly initialised actor and critic (actor first, from the same `rng`).
    pub fn actor_critic(self, device: &Device, rng: &mut Rng) -> (ActorNet, CriticNet) {
        match self {
            Architecture::Modular => {
                let a = ActorConfig::new().init(device, rng);
                let c = CriticConfig::new().init(device, rng);
                (ActorNet::Modular(a), CriticNet::Modular(c))
            }
            Architecture::Flat => {
                let cfg = FlatConfig::new();
                let a = cfg.init_actor(device, rng);
                let c = cfg.init_critic(device, rng);
                (ActorNet::Flat(a), CriticNet::Flat(c))
            }
        }
    }

    /// A policy network to load broadcast parameters into (its initial values do not matter).
    pub fn policy(self, device: &Device) -> ActorNet {
        self.actor_critic(device, &mut Rng::new(0)).0
    }
}

impl ActorNet {
    /// The architecture.
    pub fn arch(&self) -> Architecture {
        match self {
            ActorNet::Modular(_) => Architecture::Modular,
            ActorNet::Flat(_) => Architecture::Flat,
        }
    }

    /// π(s, g): prepared inputs → `[B, 3]`.
    pub fn forward(&self, x: &PolicyInputs) -> Tensor<2> {
        match (self, x) {
            (ActorNet::Modular(a), PolicyInputs::Packed(p)) => {
                let trunk = Trunk {
                    cast: &a.cast,
                    obj_l1: &a.obj_l1,
                    obj_l2: &a.obj_l2,
                };
                let s = trunk.forward(&ACTOR_COLS, N_SHARED, p.shared.clone(), &p.obj, &p.goals);
                tanh(a.l4.forward(relu(a.l3.forward(s))))
            }
            (ActorNet::Modular(a), PolicyInputs::Full { states, goals }) => {
                a.forward(states.clone(), goals.clone())
            }
            (ActorNet::Flat(a), PolicyInputs::Full { states, goals }) => {
                a.forward(states.clone(), goals.clone())
            }
            (ActorNet::Flat(_), PolicyInputs::Packed(_)) => {
                unreachable!("FA inputs are never packed (PolicyInputs::new)")
            }
        }
    }

    /// Deterministic actions for row-major states n×240 and goals n×100 → n×3 (reference path).
    pub fn act(&self, states: &[f32], goals: &[f32], device: &Device) -> Vec<f32> {
        let x = PolicyInputs::new(self.arch(), states, goals, false, device);
        self.forward(&x)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 actions")
    }

    /// The parameters as burnpack bytes of the inner network (the format `actor.bpk` and the
    /// broadcast use, independent of this enum).
    pub fn to_bytes(&self) -> Result<Vec<u8>, NetIoError> {
        match self {
            ActorNet::Modular(m) => to_bytes(m),
            ActorNet::Flat(m) => to_bytes(m),
        }
    }

    /// Load burnpack bytes written by [`ActorNet::to_bytes`] (same architecture).
    pub fn load(self, bytes: &[u8]) -> Result<ActorNet, NetIoError> {
        Ok(match self {
            ActorNet::Modular(m) => ActorNet::Modular(load_bytes(m, bytes)?),
            ActorNet::Flat(m) => ActorNet::Flat(load_bytes(m, bytes)?),
        })
    }
}

impl CriticNet {
    /// Q(s, a, g): prepared inputs and actions `[B, 3]` → `[B, 1]`.
    pub fn forward(&self, x: &PolicyInputs, actions: Tensor<2>) -> Tensor<2> {
        match (self, x) {
            (CriticNet::Modular(c), PolicyInputs::Packed(p)) => {
                let trunk = Trunk {
                    cast: &c.cast,
                    obj_l1: &c.obj_l1,
                    obj_l2: &c.obj_l2,
                };
                let shared = Tensor::cat(vec![p.shared.clone(), actions], 1); // [B, 9]
                let s = trunk.forward(
                    &critic_ranges(),
                    N_SHARED + ACTION_DIM,
                    shared,
                    &p.obj,
                    &p.goals,
                );
                c.l4.forward(relu(c.l3.forward(s)))
            }
            (CriticNet::Modular(c), PolicyInputs::Full { states, goals }) => {
                c.forward(states.clone(), actions, goals.clone())
            }
            (CriticNet::Flat(c), PolicyInputs::Full { states, goals }) => {
                c.forward(states.clone(), actions, goals.clone())
            }
            (CriticNet::Flat(_), PolicyInputs::Packed(_)) => {
                unreachable!("FA inputs are never packed (PolicyInputs::new)")
            }
        }
    }

    /// The parameters as burnpack bytes of the inner network.
    pub fn to_bytes(&self) -> Result<Vec<u8>, NetIoError> {
        match self {
            CriticNet::Modular(m) => to_bytes(m),
            CriticNet::Flat(m) => to_bytes(m),
        }
    }

    /// Load burnpack bytes written by [`CriticNet::to_bytes`] (same architecture).
    pub fn load(self, bytes: &[u8]) -> Result<CriticNet, NetIoError> {
        Ok(match self {
            CriticNet::Modular(m) => CriticNet::Modular(load_bytes(m, bytes)?),
            CriticNet::Flat(m) => CriticNet::Flat(load_bytes(m, bytes)?),
        })
    }
}

//! The actor's inference copy of the policy, in either architecture.

use burn::prelude::*;
use imagine_common::config::Architecture;
use imagine_common::nets::{
    Actor, ActorConfig, FlatActor, FlatConfig, NetIoError, load_bytes, states_tensor,
};
use imagine_common::wire::EMBED_DIM;
use imagine_env::rng::Rng;

/// A policy network on the plain (inference) device.
pub enum PolicyNet {
    /// Modular attention (MA).
    Modular(Actor),
    /// Flat attention (FA).
    Flat(FlatActor),
}

impl PolicyNet {
    /// A freshly initialised network of the architecture (its parameters are replaced by the
    /// learner's before it acts).
    pub fn new(arch: Architecture, device: &Device) -> PolicyNet {
        let mut rng = Rng::new(0);
        match arch {
            Architecture::Modular => PolicyNet::Modular(ActorConfig::new().init(device, &mut rng)),
            Architecture::Flat => PolicyNet::Flat(FlatConfig::new().init_actor(device, &mut rng)),
        }
    }

    /// Load burnpack parameters broadcast by the learner.
    pub fn load(self, bytes: &[u8]) -> Result<PolicyNet, NetIoError> {
        Ok(match self {
            PolicyNet::Modular(m) => PolicyNet::Modular(load_bytes(m, bytes)?),
            PolicyNet::Flat(m) => PolicyNet::Flat(load_bytes(m, bytes)?),
        })
    }

    /// Deterministic actions: states n×240, goals n×100 → n×3.
    pub fn act(&self, states: &[f32], goals: &[f32], n: usize, device: &Device) -> Vec<f32> {
        let s = states_tensor(states, device);
        let g = Tensor::<2>::from_data(TensorData::new(goals.to_vec(), [n, EMBED_DIM]), device);
        let a = match self {
            PolicyNet::Modular(m) => m.forward(s, g),
            PolicyNet::Flat(m) => m.forward(s, g),
        };
        a.into_data().try_to_vec::<f32>().expect("f32 actions")
    }
}

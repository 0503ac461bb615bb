//! The DDPG learner's state for checkpoints, through serde: the `[policy]` config it was trained
//! with, the networks and targets, the two optimisers with the parameter ids they are keyed by.

use serde::{Deserialize, Serialize};

use imagine_common::config::PolicyConfig;
use imagine_common::nets::{NetIoError, TrainingState, load_bytes, to_bytes};
use imagine_env::rng::Rng;

use super::Ddpg;

/// Why a saved DDPG state does not load.
#[derive(Debug, thiserror::Error)]
pub enum DdpgError {
    /// The state was trained with other `[policy]` values (architecture, learning rates, …).
    #[error("DDPG state: trained with other [policy] settings ({0})")]
    Config(String),
    /// A network or optimiser record did not load.
    #[error("DDPG state: {0}")]
    Net(#[from] NetIoError),
}

/// Everything [`Ddpg`] needs to continue exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DdpgState {
    /// The `[policy]` section it was trained with.
    pub config: PolicyConfig,
    /// Actor parameters and Adam state.
    pub actor: TrainingState,
    /// Critic parameters and Adam state.
    pub critic: TrainingState,
    /// Target actor parameters.
    pub target_actor: Vec<u8>,
    /// Target critic parameters.
    pub target_critic: Vec<u8>,
}

/// Inside the learner's checkpoint; a file of its own only in tests.
impl imagine_common::wire::Checkpointed for DdpgState {}

impl Ddpg {
    /// The full learner state.
    pub fn state(&self) -> Result<DdpgState, NetIoError> {
        Ok(DdpgState {
            config: self.config.clone(),
            actor: TrainingState::save(&self.actor, &self.opt_actor)?,
            critic: TrainingState::save(&self.critic, &self.opt_critic)?,
            target_actor: to_bytes(&self.target_actor)?,
            target_critic: to_bytes(&self.target_critic)?,
        })
    }

    /// Restore a learner saved by [`Ddpg::state`] on `plain`; `config` is the run's `[policy]`
    /// section, which must be the one the state was trained with.
    pub fn from_state(
        state: &DdpgState,
        config: &PolicyConfig,
        plain: burn::prelude::Device,
    ) -> Result<Ddpg, DdpgError> {
        if &state.config != config {
            return Err(DdpgError::Config(first_difference(&state.config, config)));
        }
        let mut fresh = Ddpg::new(config, plain, &mut Rng::new(0));
        (fresh.actor, fresh.opt_actor) = state.actor.restore(fresh.actor.clone())?;
        (fresh.critic, fresh.opt_critic) = state.critic.restore(fresh.critic.clone())?;
        fresh.target_actor = load_bytes(fresh.target_actor, &state.target_actor)?;
        fresh.target_critic = load_bytes(fresh.target_critic, &state.target_critic)?;
        Ok(fresh)
    }
}

/// The first `[policy]` key whose value differs, as "key: saved → now".
fn first_difference(saved: &PolicyConfig, now: &PolicyConfig) -> String {
    let (a, b) = (
        toml::Value::try_from(saved).expect("config serialises"),
        toml::Value::try_from(now).expect("config serialises"),
    );
    let (Some(a), Some(b)) = (a.as_table(), b.as_table()) else {
        return "unreadable".into();
    };
    a.iter().find(|(k, v)| b.get(*k) != Some(v)).map_or_else(
        || "unknown key".into(),
        |(k, v)| {
            format!(
                "policy.{k}: {v} saved, {} now",
                b.get(k).map_or("missing".into(), |x| x.to_string())
            )
        },
    )
}

//! Building our burn modules from PyTorch-layout tensors (the authors' checkpoint, already
//! remapped to our layout by [`crate::authors_checkpoint`]), an inference [`Policy`] over the
//! burn [`Actor`] + [`LanguageEncoder`], and our own checkpoint directory format.
//!
//! PyTorch keeps a linear weight as `[out, in]`; burn's [`Linear`] as `[in, out]`, so every
//! weight is transposed. The LSTM's stacked `[400, ·]` weights and biases hold the four gates in
//! PyTorch order (input, forget, cell, output), 100 rows each; `*_ih_*` goes to each gate's
//! `input_transform`, `*_hh_*` to its `hidden_transform` (the two biases add, as in PyTorch).
//!
//! Our checkpoint format ([`load_checkpoint_dir`], [`save_checkpoint_dir`]): a directory with
//! burnpack files written by [`imagine_common::nets::io::save_file`]: `actor.bpk` (an [`Actor`]) and either
//! `encoder.bpk` (a [`LanguageEncoder`]) or `reward.bpk` (a [`RewardNet`], whose encoder is
//! used); `encoder.bpk` wins when both exist.

use std::path::{Path, PathBuf};

use burn::nn::Linear;
use burn::prelude::*;

use crate::authors_checkpoint::{AuthorsCheckpoint, ImportError, Tensors};
use crate::evaluation::Policy;
use imagine_common::nets::actor_critic::{Actor, ActorConfig};
use imagine_common::nets::encoder::{
    EMBED_DIM, LanguageEncoder, LanguageEncoderConfig, goals_tensor,
};
use imagine_common::nets::init::linear_from;
use imagine_common::nets::io::{NetIoError, load_file, save_file};
use imagine_common::nets::objects::{OBJ_INPUT_DIM, states_tensor};
use imagine_common::nets::or_net::OrNet;
use imagine_common::nets::reward::{RewardNet, RewardNetConfig};
use imagine_env::grammar::VOCAB_SIZE;
use imagine_env::playground::{ACTION_DIM, N_OBJECTS, STATE_DIM};
use imagine_env::rng::Rng;

/// Why modules could not be built or loaded.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// A tensor the module needs is absent from the tensor map.
    #[error("{net}: tensor {name:?} is missing")]
    Missing {
        /// Which network (e.g. "actor").
        net: &'static str,
        /// PyTorch tensor name.
        name: String,
    },
    /// A tensor has the wrong shape.
    #[error("{net}: tensor {name:?} has shape {found:?}, expected {expected:?}")]
    Shape {
        /// Which network.
        net: &'static str,
        /// PyTorch tensor name.
        name: String,
        /// Expected shape (PyTorch order).
        expected: Vec<usize>,
        /// Found shape.
        found: Vec<usize>,
    },
    /// Reading the authors' checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] ImportError),
    /// A burnpack file of our own format could not be read or written.
    #[error("{}: {}", .0.display(), .1)]
    Net(PathBuf, NetIoError),
    /// A checkpoint directory lacks a required file.
    #[error("{}: no {}", .0.display(), .1)]
    NoFile(PathBuf, &'static str),
}

/// A checked tensor of the map: its row-major data.
fn get<'a>(
    t: &'a Tensors,
    net: &'static str,
    name: &str,
    shape: &[usize],
) -> Result<&'a [f32], BuildError> {
    let x = t.get(name).ok_or_else(|| BuildError::Missing {
        net,
        name: name.to_string(),
    })?;
    if x.shape != shape || x.data.len() != shape.iter().product::<usize>() {
        return Err(BuildError::Shape {
            net,
            name: name.to_string(),
            expected: shape.to_vec(),
            found: x.shape.clone(),
        });
    }
    Ok(&x.data)
}

/// Rows `rows` of a row-major `[r, c]` PyTorch weight, transposed to burn's `[c, rows.len()]`.
fn transposed_rows(
    w: &[f32],
    c: usize,
    rows: std::ops::Range<usize>,
    device: &Device,
) -> Tensor<2> {
    let n = rows.len();
    let mut v = vec![0.0f32; c * n];
    for (j, r) in rows.enumerate() {
        for i in 0..c {
            v[i * n + j] = w[r * c + i];
        }
    }
    Tensor::from_data(TensorData::new(v, [c, n]), device)
}

fn vector(v: &[f32], device: &Device) -> Tensor<1> {
    Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), device)
}

/// A burn `Linear` from the PyTorch tensors `{prefix}.weight` `[d_out, d_in]` and
/// `{prefix}.bias` `[d_out]`.
pub fn linear_from_torch(
    t: &Tensors,
    net: &'static str,
    prefix: &str,
    d_in: usize,
    d_out: usize,
    device: &Device,
) -> Result<Linear, BuildError> {
    let w = get(t, net, &format!("{prefix}.weight"), &[d_out, d_in])?;
    let b = get(t, net, &format!("{prefix}.bias"), &[d_out])?;
    Ok(linear_from(
        transposed_rows(w, d_in, 0..d_out, device),
        Some(vector(b, device)),
    ))
}

/// The language encoder from `lstm.{weight,bias}_{ih,hh}_l0` (output at step 4, our default).
pub fn encoder_from_torch(t: &Tensors, device: &Device) -> Result<LanguageEncoder, BuildError> {
    let (di, h) = (VOCAB_SIZE, EMBED_DIM);
    let net = "reward function (LSTM)";
    let w_ih = get(t, net, "lstm.weight_ih_l0", &[4 * h, di])?;
    let w_hh = get(t, net, "lstm.weight_hh_l0", &[4 * h, h])?;
    let b_ih = get(t, net, "lstm.bias_ih_l0", &[4 * h])?;
    let b_hh = get(t, net, "lstm.bias_hh_l0", &[4 * h])?;
    let mut enc = LanguageEncoderConfig::new().init(device, &mut Rng::new(0));
    let lstm = &mut enc.lstm;
    // PyTorch row blocks: 0 input, 1 forget, 2 cell (g), 3 output.
    let gates = [
        (0, &mut lstm.input_gate),
        (1, lstm.forget_gate.as_mut().expect("forget gate")),
        (2, &mut lstm.cell_gate),
        (3, &mut lstm.output_gate),
    ];
    for (k, gate) in gates {
        let rows = k * h..(k + 1) * h;
        gate.input_transform = linear_from(
            transposed_rows(w_ih, di, rows.clone(), device),
            Some(vector(&b_ih[rows.clone()], device)),
        );
        gate.hidden_transform = linear_from(
            transposed_rows(w_hh, h, rows.clone(), device),
            Some(vector(&b_hh[rows], device)),
        );
    }
    Ok(enc)
}

/// The frozen OR network from `or_model.fc{1,2,3}`.
pub fn or_net_from_torch(t: &Tensors, device: &Device) -> Result<OrNet, BuildError> {
    let net = "reward function (OR net)";
    Ok(OrNet {
        l1: linear_from_torch(t, net, "or_model.fc1", N_OBJECTS, 16, device)?,
        l2: linear_from_torch(t, net, "or_model.fc2", 16, 16, device)?,
        l3: linear_from_torch(t, net, "or_model.fc3", 16, 1, device)?,
    }
    .no_grad())
}

/// The reward function (encoder, cast, per-object net, frozen OR net) from the reward tensors.
pub fn reward_from_torch(t: &Tensors, device: &Device) -> Result<RewardNet, BuildError> {
    let net = "reward function";
    Ok(RewardNet {
        encoder: encoder_from_torch(t, device)?,
        cast: linear_from_torch(
            t,
            net,
            "fc_cast.fc_layers.0",
            EMBED_DIM,
            OBJ_INPUT_DIM,
            device,
        )?,
        obj_l1: linear_from_torch(t, net, "fc_reward.fc_layers.0", OBJ_INPUT_DIM, 100, device)?,
        obj_l2: linear_from_torch(t, net, "fc_reward.fc_layers.1", 100, 1, device)?,
        or_net: or_net_from_torch(t, device)?,
    })
}

/// The MA actor from the actor tensors.
pub fn actor_from_torch(t: &Tensors, device: &Device) -> Result<Actor, BuildError> {
    let net = "actor";
    let w = N_OBJECTS * OBJ_INPUT_DIM;
    Ok(Actor {
        cast: linear_from_torch(
            t,
            net,
            "fc_cast.fc_layers.0",
            EMBED_DIM,
            OBJ_INPUT_DIM,
            device,
        )?,
        obj_l1: linear_from_torch(t, net, "fc_actor.fc_layers.0", OBJ_INPUT_DIM, 256, device)?,
        obj_l2: linear_from_torch(t, net, "fc_actor.fc_layers.1", 256, w, device)?,
        l3: linear_from_torch(t, net, "fc_pi.fc_layers.0", w, 256, device)?,
        l4: linear_from_torch(t, net, "fc_pi.fc_layers.1", 256, ACTION_DIM, device)?,
    })
}

/// The authors' trained agent as our burn modules.
#[derive(Debug)]
pub struct AuthorsAgent {
    /// Policy.
    pub actor: Actor,
    /// Reward function (its encoder is the policy's goal encoder).
    pub reward: RewardNet,
}

impl AuthorsAgent {
    /// Build the modules from a loaded (remapped) checkpoint.
    pub fn from_checkpoint(ck: &AuthorsCheckpoint, device: &Device) -> Result<Self, BuildError> {
        Ok(AuthorsAgent {
            actor: actor_from_torch(&ck.actor, device)?,
            reward: reward_from_torch(&ck.reward, device)?,
        })
    }

    /// Load the checkpoint directory and build the modules.
    pub fn load(dir: &Path, device: &Device) -> Result<Self, BuildError> {
        Self::from_checkpoint(&AuthorsCheckpoint::load(dir)?, device)
    }

    /// An inference policy over the actor and the reward function's encoder.
    pub fn policy(&self, device: &Device) -> BurnPolicy {
        BurnPolicy::new(
            self.actor.clone(),
            self.reward.encoder.clone(),
            device.clone(),
        )
    }
}

/// Write a checkpoint directory in our format: `actor.bpk` and `reward.bpk`.
pub fn save_checkpoint_dir(
    actor: &Actor,
    reward: &RewardNet,
    dir: &Path,
) -> Result<(), BuildError> {
    std::fs::create_dir_all(dir).map_err(|e| BuildError::Net(dir.to_path_buf(), e.into()))?;
    for (name, r) in [
        ("actor.bpk", save_file(actor, dir.join("actor.bpk"))),
        ("reward.bpk", save_file(reward, dir.join("reward.bpk"))),
    ] {
        r.map_err(|e| BuildError::Net(dir.join(name), e))?;
    }
    Ok(())
}

/// Load a checkpoint directory of our format (see the module docs) as an inference policy.
pub fn load_checkpoint_dir(dir: &Path, device: &Device) -> Result<BurnPolicy, BuildError> {
    let mut rng = Rng::new(0);
    let actor_path = dir.join("actor.bpk");
    if !actor_path.is_file() {
        return Err(BuildError::NoFile(dir.to_path_buf(), "actor.bpk"));
    }
    let actor = load_file(ActorConfig::new().init(device, &mut rng), &actor_path)
        .map_err(|e| BuildError::Net(actor_path.clone(), e))?;
    let enc_path = dir.join("encoder.bpk");
    let rew_path = dir.join("reward.bpk");
    let encoder = if enc_path.is_file() {
        load_file(
            LanguageEncoderConfig::new().init(device, &mut rng),
            &enc_path,
        )
        .map_err(|e| BuildError::Net(enc_path.clone(), e))?
    } else if rew_path.is_file() {
        let fresh = RewardNetConfig::new()
            .init(device, &mut rng)
            .map_err(|e| BuildError::Net(rew_path.clone(), e))?;
        load_file(fresh, &rew_path)
            .map_err(|e| BuildError::Net(rew_path.clone(), e))?
            .encoder
    } else {
        return Err(BuildError::NoFile(
            dir.to_path_buf(),
            "encoder.bpk or reward.bpk",
        ));
    };
    Ok(BurnPolicy::new(actor, encoder, device.clone()))
}

/// A run's inference networks as its actors use them: the policy network of the run's
/// architecture loaded from `actor.bpk` (the bytes the learner broadcasts) and acting through
/// the actors' call, goals embedded by the checkpoint's encoder.
pub struct RunPolicy {
    actor: imagine_common::nets::ActorNet,
    goals: BurnPolicy,
}

impl RunPolicy {
    /// Load `actor.bpk` and the encoder of a run's checkpoint directory (see
    /// [`load_checkpoint_dir`]) for a policy of architecture `arch`.
    pub fn load(
        dir: &Path,
        arch: imagine_common::config::Architecture,
        device: &Device,
    ) -> Result<RunPolicy, BuildError> {
        let goals = load_checkpoint_dir(dir, device)?;
        let path = dir.join("actor.bpk");
        let bytes = std::fs::read(&path).map_err(|e| BuildError::Net(path.clone(), e.into()))?;
        let actor = arch
            .policy(device)
            .load(&bytes)
            .map_err(|e| BuildError::Net(path, e))?;
        Ok(RunPolicy { actor, goals })
    }
}

impl Policy for RunPolicy {
    fn embed(&self, goals: &[&str]) -> Vec<Vec<f32>> {
        self.goals.embed(goals)
    }

    fn act(&self, states: &[f32], goals: &[f32], _n: usize) -> Vec<f32> {
        self.actor.act(states, goals, &self.goals.device)
    }
}

/// A deterministic [`Policy`] over our burn [`Actor`] and [`LanguageEncoder`]: inference copies
/// (no autodiff), one batched forward per step.
#[derive(Debug)]
pub struct BurnPolicy {
    /// Policy network.
    pub actor: Actor,
    /// Goal encoder.
    pub encoder: LanguageEncoder,
    device: Device,
}

impl BurnPolicy {
    /// Wrap the modules; they are moved to inference (`valid()`) copies.
    pub fn new(actor: Actor, encoder: LanguageEncoder, device: Device) -> Self {
        BurnPolicy {
            actor: actor.valid(),
            encoder: encoder.valid(),
            device,
        }
    }

    /// The device the modules live on.
    pub fn device(&self) -> &Device {
        &self.device
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 output")
}

impl Policy for BurnPolicy {
    fn embed(&self, goals: &[&str]) -> Vec<Vec<f32>> {
        if goals.is_empty() {
            return Vec::new();
        }
        let x = goals_tensor(goals, &self.device).expect("goals of the grammar");
        to_vec(self.encoder.forward(x))
            .chunks_exact(EMBED_DIM)
            .map(|c| c.to_vec())
            .collect()
    }

    fn act(&self, states: &[f32], goals: &[f32], n: usize) -> Vec<f32> {
        assert_eq!(states.len(), n * STATE_DIM);
        assert_eq!(goals.len(), n * EMBED_DIM);
        let s = states_tensor(states, &self.device);
        let g = Tensor::<2>::from_data(
            TensorData::new(goals.to_vec(), [n, EMBED_DIM]),
            &self.device,
        );
        to_vec(self.actor.forward(s, g))
    }
}

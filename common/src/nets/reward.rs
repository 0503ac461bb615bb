//! Reward function MA-R (spec §6.2): LSTM goal embedding → attention cast → shared per-object
//! network → frozen OR network.

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid};

use super::encoder::{EMBED_DIM, LanguageEncoder, LanguageEncoderConfig};
use super::init::kaiming_linear;
use super::io::{NetIoError, load_bytes};
use super::objects::{OBJ_INPUT_DIM, object_inputs};
use super::or_net::OrNet;
use imagine_env::playground::{N_OBJECTS, STATE_DIM};
use imagine_env::rng::Rng;

/// Configuration of the [`RewardNet`].
#[derive(Config, Debug)]
pub struct RewardNetConfig {
    /// Language encoder configuration.
    #[config(default = "LanguageEncoderConfig::new()")]
    pub encoder: LanguageEncoderConfig,
    /// Hidden width of the shared per-object network ("ff_size").
    #[config(default = 100)]
    pub hidden: usize,
}

/// MA-R reward model with its language encoder; the OR network is frozen.
#[derive(Module, Debug)]
pub struct RewardNet {
    /// Shared language encoder (also feeds the policy and critic, under no-grad).
    pub encoder: LanguageEncoder,
    /// Attention cast 100 → 84 (sigmoid).
    pub cast: Linear,
    /// Per-object 84 → 100 (ReLU).
    pub obj_l1: Linear,
    /// Per-object 100 → 1 (sigmoid).
    pub obj_l2: Linear,
    /// Frozen soft OR 3 → 1.
    pub or_net: OrNet,
}

impl RewardNetConfig {
    /// Build the model on `device`: encoder and Kaiming-uniform layers from `rng`, the shipped
    /// pretrained OR weights, frozen.
    pub fn init(&self, device: &Device, rng: &mut Rng) -> Result<RewardNet, NetIoError> {
        Ok(RewardNet {
            encoder: self.encoder.init(device, rng),
            cast: kaiming_linear(EMBED_DIM, OBJ_INPUT_DIM, rng, device),
            obj_l1: kaiming_linear(OBJ_INPUT_DIM, self.hidden, rng, device),
            obj_l2: kaiming_linear(self.hidden, 1, rng, device),
            or_net: OrNet::pretrained(device)?,
        })
    }
}

impl RewardNet {
    /// Reward probability: states `[B, 240]`, one-hot goals `[B, 4, 51]` → `[B, 1]` in (0.01, 0.99).
    pub fn forward(&self, states: Tensor<2>, goals: Tensor<3>) -> Tensor<2> {
        let h = self.encoder.forward(goals); // [B,100]
        self.forward_embedding(states, h)
    }

    /// Reward probability from goal embeddings: states `[B, 240]`, `h` `[B, 100]` → `[B, 1]`.
    pub fn forward_embedding(&self, states: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        self.or_net.forward(self.per_object(states, h)) // [B,1]
    }

    /// Per-object probabilities r_i: states `[B, 240]`, `h` `[B, 100]` → `[B, 3]` (object order).
    pub fn per_object(&self, states: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let [b, _] = states.dims();
        let alpha = sigmoid(self.cast.forward(h)).unsqueeze_dim::<3>(1); // [B,1,84]
        let x = (object_inputs(states) * alpha).reshape([b * N_OBJECTS, OBJ_INPUT_DIM]); // [B*3,84]
        let r = relu(self.obj_l1.forward(x)); // [B*3,100]
        sigmoid(self.obj_l2.forward(r)).reshape([b, N_OBJECTS]) // [B,3]
    }

    /// Re-freeze the OR network (call after anything that may reset `require_grad`).
    pub fn freeze_or(mut self) -> Self {
        self.or_net = self.or_net.no_grad();
        self
    }

    /// Load burnpack bytes into this model, keeping the OR network frozen.
    pub fn load_bytes(self, bytes: &[u8]) -> Result<Self, NetIoError> {
        Ok(load_bytes(self, bytes)?.freeze_or())
    }
}

/// Binary reward from probabilities: round half to even (0.5 → false), like `torch.round`.
pub fn binary_reward(prob: f32) -> bool {
    prob.round_ties_even() >= 1.0
}

/// Binary rewards for a `[B, 1]` probability tensor (true = goal satisfied).
pub fn binary_rewards(probs: Tensor<2>) -> Vec<bool> {
    probs
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 output")
        .into_iter()
        .map(binary_reward)
        .collect()
}

/// Columns of the 84-float per-object input that can be non-zero besides the type one-hot:
/// body, Δbody, position, size, RGB, grasped, Δposition, Δsize, Δgrasped. The Δ one-hot
/// (45..77) and Δ RGB (80..83) are always zero within an episode.
pub(crate) const DENSE_COLS: [usize; 17] =
    [0, 1, 2, 3, 4, 5, 38, 39, 40, 41, 42, 43, 44, 77, 78, 79, 83];
/// Start of the type one-hot in the per-object input.
pub(crate) const TYPE_COL: usize = 6;

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

/// Per state and object the 17 dense inputs (`[n·3, 17]`) and the type index (`[n·3]`), or
/// `None` when a state breaks the invariants the fast paths rely on (exactly one type bit set,
/// to 1; zero Δ one-hot and Δ RGB).
fn pair_inputs(states: &[f32]) -> Option<(Vec<f32>, Vec<usize>)> {
    let n = states.len() / STATE_DIM;
    let mut dense = vec![0.0f32; n * N_OBJECTS * DENSE_COLS.len()];
    let mut types = vec![0usize; n * N_OBJECTS];
    let x = super::objects::object_inputs_host(states);
    for r in 0..n * N_OBJECTS {
        let xi = &x[r * OBJ_INPUT_DIM..(r + 1) * OBJ_INPUT_DIM];
        let mut hot = (0..32).filter(|&t| xi[TYPE_COL + t] != 0.0);
        let (Some(t), None) = (hot.next(), hot.next()) else {
            return None;
        };
        let zero_deltas = xi[45..77].iter().chain(&xi[80..83]).all(|&v| v == 0.0);
        if xi[TYPE_COL + t] != 1.0 || !zero_deltas {
            return None;
        }
        types[r] = t;
        for (d, &c) in DENSE_COLS.iter().enumerate() {
            dense[r * DENSE_COLS.len() + d] = xi[c];
        }
    }
    Some((dense, types))
}

impl RewardNet {
    /// Reward probabilities of many (state, goal) pairs, for hindsight scoring: `states` n×240,
    /// `goals` k×100 (embeddings), `pairs` (state row, goal row) → one probability per pair.
    ///
    /// Same function as [`RewardNet::forward_embedding`] (up to float rounding), far fewer
    /// flops and bytes: the attention is cast once per goal, the always-zero Δ one-hot and
    /// Δ RGB columns are skipped, the one-hot type block becomes a row gather, and each pair is
    /// computed on the host in one fused pass ([`super::reward_fused`], on up to 4 threads).
    /// States that break those invariants fall back to the reference computation. Inference
    /// only (no autodiff graph). The fused host pass is the CPU (`flex`) path; a model on any
    /// other device (a GPU) runs [`RewardNet::score_pairs_tensor`] there instead.
    pub fn score_pairs(&self, states: &[f32], goals: &[f32], pairs: &[(u32, u32)]) -> Vec<f32> {
        if !crate::compute::is_flex(&self.cast.weight.val().device()) {
            return self.score_pairs_tensor(states, goals, pairs);
        }
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(4));
        self.score_pairs_on(states, goals, pairs, threads)
    }

    /// [`RewardNet::score_pairs`] on `threads` threads (the same values for any number).
    pub fn score_pairs_on(
        &self,
        states: &[f32],
        goals: &[f32],
        pairs: &[(u32, u32)],
        threads: usize,
    ) -> Vec<f32> {
        if pairs.is_empty() {
            return Vec::new();
        }
        let Some((dense, types)) = pair_inputs(states) else {
            return self.score_pairs_reference(states, goals, pairs);
        };
        let alpha = self.attention(goals);
        let inputs = super::reward_fused::FusedInputs {
            dense: &dense,
            types: &types,
            alpha: &alpha,
        };
        super::reward_fused::score(&self.fused_weights(), &inputs, pairs, threads)
    }

    /// The attention of every goal row, `[k, 84]` row-major on the host.
    fn attention(&self, goals: &[f32]) -> Vec<f32> {
        let k = goals.len() / EMBED_DIM;
        let device = self.cast.weight.val().device();
        let g = Tensor::<2>::from_data(TensorData::new(goals.to_vec(), [k, EMBED_DIM]), &device);
        host(sigmoid(self.cast.forward(g)))
    }

    /// The weights of the fused host path ([`super::reward_fused`]), copied from the device.
    fn fused_weights(&self) -> super::reward_fused::FusedWeights {
        let w1 = host(self.obj_l1.weight.val()); // [84,100] (burn: [in, out])
        let hidden = self.obj_l1.weight.val().dims()[1];
        let blocks = super::reward_fused::blocks;
        let row = |c: usize| blocks(&w1[c * hidden..(c + 1) * hidden]);
        let w_dense = DENSE_COLS.iter().flat_map(|&c| row(c)).collect();
        let w_type = (TYPE_COL..TYPE_COL + 32).flat_map(row).collect();
        let bias = |l: &Linear, n: usize| l.bias.as_ref().map_or(vec![0.0; n], |b| host(b.val()));
        let or = &self.or_net;
        // A `[rows, 16]` weight (burn: [in, out]) as rows of 16.
        fn rows<const R: usize>(v: Vec<f32>) -> [[f32; 16]; R] {
            std::array::from_fn(|r| v[r * 16..(r + 1) * 16].try_into().expect("16 wide"))
        }
        let v16 = |v: Vec<f32>| -> [f32; 16] { v.try_into().expect("16 values") };
        super::reward_fused::FusedWeights {
            w_dense,
            w_type,
            b1: blocks(&bias(&self.obj_l1, hidden)),
            w2: blocks(&host(self.obj_l2.weight.val())),
            b2: bias(&self.obj_l2, 1)[0],
            or1: (rows(host(or.l1.weight.val())), v16(bias(&or.l1, 16))),
            or2: (rows(host(or.l2.weight.val())), v16(bias(&or.l2, 16))),
            or3: (v16(host(or.l3.weight.val())), bias(&or.l3, 1)[0]),
        }
    }

    /// The tensor formulation of [`RewardNet::score_pairs`] (one gather and matmul over every
    /// pair-object row, on the model's device): what a GPU runs; on the CPU the fused host
    /// pass is faster.
    pub fn score_pairs_tensor(
        &self,
        states: &[f32],
        goals: &[f32],
        pairs: &[(u32, u32)],
    ) -> Vec<f32> {
        let p = pairs.len();
        if p == 0 {
            return Vec::new();
        }
        let Some((dense, types)) = pair_inputs(states) else {
            return self.score_pairs_reference(states, goals, pairs);
        };
        let device = self.cast.weight.val().device();
        let alpha = self.attention(goals);
        let nd = DENSE_COLS.len();
        let rows = p * N_OBJECTS;
        let mut a = vec![0.0f32; rows * nd];
        let mut ty = vec![0i32; rows];
        let mut coef = vec![0.0f32; rows];
        for (q, &(i, j)) in pairs.iter().enumerate() {
            let al = &alpha[j as usize * OBJ_INPUT_DIM..(j as usize + 1) * OBJ_INPUT_DIM];
            for o in 0..N_OBJECTS {
                let r = q * N_OBJECTS + o;
                let src = i as usize * N_OBJECTS + o;
                let xd = &dense[src * nd..(src + 1) * nd];
                for (d, &c) in DENSE_COLS.iter().enumerate() {
                    a[r * nd + d] = xd[d] * al[c];
                }
                ty[r] = types[src] as i32;
                coef[r] = al[TYPE_COL + types[src]];
            }
        }
        let w1 = self.obj_l1.weight.val(); // [84,100] (burn: [in, out])
        let hidden = w1.dims()[1];
        let dense_idx = Tensor::<1, Int>::from_data(
            TensorData::new(
                DENSE_COLS.iter().map(|&c| c as i32).collect::<Vec<_>>(),
                [nd],
            ),
            &device,
        );
        let w_dense = w1.clone().select(0, dense_idx); // [17,100]
        let w_type = w1.slice([TYPE_COL..TYPE_COL + 32, 0..hidden]); // [32,100]
        let a = Tensor::<2>::from_data(TensorData::new(a, [rows, nd]), &device);
        let ty = Tensor::<1, Int>::from_data(TensorData::new(ty, [rows]), &device);
        let coef = Tensor::<2>::from_data(TensorData::new(coef, [rows, 1]), &device);
        let mut pre = a.matmul(w_dense) + w_type.select(0, ty) * coef; // [rows,100]
        if let Some(b) = &self.obj_l1.bias {
            pre = pre + b.val().unsqueeze_dim::<2>(0);
        }
        let r = sigmoid(self.obj_l2.forward(relu(pre))).reshape([p, N_OBJECTS]); // [P,3]
        host(self.or_net.forward(r))
    }

    /// The reference computation of [`RewardNet::score_pairs`]: materialise every pair.
    pub fn score_pairs_reference(
        &self,
        states: &[f32],
        goals: &[f32],
        pairs: &[(u32, u32)],
    ) -> Vec<f32> {
        let device = self.cast.weight.val().device();
        let p = pairs.len();
        let mut s = Vec::with_capacity(p * STATE_DIM);
        let mut g = Vec::with_capacity(p * EMBED_DIM);
        for &(i, j) in pairs {
            s.extend_from_slice(&states[i as usize * STATE_DIM..(i as usize + 1) * STATE_DIM]);
            g.extend_from_slice(&goals[j as usize * EMBED_DIM..(j as usize + 1) * EMBED_DIM]);
        }
        let s = Tensor::<2>::from_data(TensorData::new(s, [p, STATE_DIM]), &device);
        let g = Tensor::<2>::from_data(TensorData::new(g, [p, EMBED_DIM]), &device);
        host(self.forward_embedding(s, g))
    }
}

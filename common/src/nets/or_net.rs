//! The frozen OR network (spec §6.2) and its pretraining recipe.
//!
//! `OrNet`: Linear(n → 16) tanh → Linear(16 → 16) tanh → Linear(16 → 1) sigmoid → ×0.98 + 0.01,
//! a soft OR of n per-object probabilities. The reward model loads the shipped weights
//! (`common/assets/or_net_3.bpk`, produced by the `imagine-pretrain-or` binary) and freezes them.

use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, tanh};

use super::init::torch_default_linear;
use super::io::{NetIoError, load_bytes};
use burn::nn::Linear;
use imagine_env::rng::Rng;

/// The shipped 3-input OR weights (burnpack), see [`OrNet::pretrained`].
pub const OR_NET_3_BYTES: &[u8] = include_bytes!("../../assets/or_net_3.bpk");

/// Configuration of the [`OrNet`].
#[derive(Config, Debug)]
pub struct OrNetConfig {
    /// Number of inputs (objects).
    #[config(default = 3)]
    pub n_inputs: usize,
    /// Hidden width.
    #[config(default = 16)]
    pub hidden: usize,
}

/// Soft-OR network over per-object probabilities.
#[derive(Module, Debug)]
pub struct OrNet {
    /// n → 16.
    pub l1: Linear,
    /// 16 → 16.
    pub l2: Linear,
    /// 16 → 1.
    pub l3: Linear,
}

impl OrNetConfig {
    /// Fresh OR network with PyTorch's default `nn.Linear` init (for pretraining).
    pub fn init(&self, device: &Device, rng: &mut Rng) -> OrNet {
        OrNet {
            l1: torch_default_linear(self.n_inputs, self.hidden, rng, device),
            l2: torch_default_linear(self.hidden, self.hidden, rng, device),
            l3: torch_default_linear(self.hidden, 1, rng, device),
        }
    }
}

impl OrNet {
    /// `[B, n]` probabilities → `[B, 1]` soft OR in (0.01, 0.99).
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let h = tanh(self.l1.forward(x)); // [B,16]
        let h = tanh(self.l2.forward(h)); // [B,16]
        sigmoid(self.l3.forward(h))
            .mul_scalar(0.98)
            .add_scalar(0.01) // [B,1]
    }

    /// The shipped, pretrained 3-input OR network on `device`, frozen (`no_grad`).
    pub fn pretrained(device: &Device) -> Result<OrNet, NetIoError> {
        let fresh = OrNetConfig::new().init(device, &mut Rng::new(0));
        Ok(load_bytes(fresh, OR_NET_3_BYTES)?.no_grad())
    }
}

/// The OR pretraining recipe of spec §6.2 (defaults = the recipe, for n = 3).
#[derive(Config, Debug)]
pub struct OrPretrainConfig {
    /// Number of inputs.
    #[config(default = 3)]
    pub n_inputs: usize,
    /// Total points (half positives, half negatives).
    #[config(default = 500_000)]
    pub n_points: usize,
    /// Minibatch size.
    #[config(default = 64)]
    pub batch_size: usize,
    /// Initial Adam learning rate.
    #[config(default = 0.005)]
    pub lr: f64,
    /// Adam L2 weight decay (PyTorch `weight_decay`, added to the gradient).
    #[config(default = 1e-3)]
    pub weight_decay: f32,
    /// StepLR step size in epochs.
    #[config(default = 8)]
    pub lr_step: usize,
    /// StepLR factor.
    #[config(default = 0.1)]
    pub lr_gamma: f64,
    /// Number of epochs.
    #[config(default = 15)]
    pub epochs: usize,
    /// Seed of the data, the shuffling and the initialisation.
    #[config(default = 0)]
    pub seed: u64,
}

/// Balanced OR data: positives uniform in [0,1]^n with max > 0.5, negatives uniform in
/// [0,0.5]^n. Returns (inputs row-major `[n_points, n]`, labels).
pub fn or_dataset(n: usize, n_points: usize, rng: &mut Rng) -> (Vec<f32>, Vec<f32>) {
    let mut x = Vec::with_capacity(n_points * n);
    let mut y = Vec::with_capacity(n_points);
    for i in 0..n_points {
        let pos = i % 2 == 0;
        loop {
            let p: Vec<f32> = (0..n)
                .map(|_| if pos { rng.uniform() } else { 0.5 * rng.uniform() } as f32)
                .collect();
            if !pos || p.iter().any(|&v| v > 0.5) {
                x.extend_from_slice(&p);
                break;
            }
        }
        y.push(if pos { 1.0 } else { 0.0 });
    }
    (x, y)
}

/// Mean binary cross-entropy of probabilities `p` `[B,1]` against labels `y` `[B,1]`.
pub fn bce(p: Tensor<2>, y: Tensor<2>) -> Tensor<1> {
    let p = p.clamp(1e-7, 1.0 - 1e-7);
    let ll =
        y.clone() * p.clone().log() + (y.neg().add_scalar(1.0)) * p.neg().add_scalar(1.0).log();
    ll.mean().neg()
}

/// Train an OR network with the recipe; `device` must be an autodiff device. `on_epoch` gets
/// (epoch, learning rate, mean training loss).
pub fn pretrain_or(
    cfg: &OrPretrainConfig,
    device: &Device,
    mut on_epoch: impl FnMut(usize, f64, f64),
) -> OrNet {
    let mut rng = Rng::new(cfg.seed);
    let n = cfg.n_inputs;
    let mut net = OrNetConfig::new().with_n_inputs(n).init(device, &mut rng);
    let (x, y) = or_dataset(n, cfg.n_points, &mut rng);
    let mut opt = AdamConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(Some(WeightDecayConfig::new(cfg.weight_decay)))
        .init();
    let mut order: Vec<usize> = (0..cfg.n_points).collect();
    for epoch in 0..cfg.epochs {
        let lr = cfg.lr * cfg.lr_gamma.powi((epoch / cfg.lr_step) as i32);
        rng.shuffle(&mut order);
        let (mut sum, mut count) = (0.0f64, 0usize);
        for chunk in order.chunks(cfg.batch_size) {
            let b = chunk.len();
            let mut xb = Vec::with_capacity(b * n);
            let mut yb = Vec::with_capacity(b);
            for &i in chunk {
                xb.extend_from_slice(&x[i * n..(i + 1) * n]);
                yb.push(y[i]);
            }
            let xt = Tensor::<2>::from_data(TensorData::new(xb, [b, n]), device);
            let yt = Tensor::<2>::from_data(TensorData::new(yb, [b, 1]), device);
            let loss = bce(net.forward(xt), yt);
            sum += loss.clone().into_scalar::<f32>() as f64 * b as f64;
            count += b;
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = opt.step(lr, net, grads);
        }
        on_epoch(epoch, lr, sum / count as f64);
    }
    net
}

/// The spec §6.2 reference points of the shipped 3-input OR weights: (input, value).
pub const OR_REFERENCE: [([f32; 3], f32); 10] = [
    ([0.0, 0.0, 0.0], 0.010),
    ([0.4, 0.4, 0.4], 0.033),
    ([0.45, 0.45, 0.45], 0.25),
    ([0.49, 0.49, 0.49], 0.72),
    ([0.5, 0.5, 0.5], 0.81),
    ([0.51, 0.0, 0.0], 0.55),
    ([0.55, 0.1, 0.1], 0.83),
    ([0.6, 0.0, 0.0], 0.987),
    ([0.0, 0.0, 1.0], 0.99),
    ([1.0, 1.0, 1.0], 0.99),
];

/// Evaluate `net` on [`OR_REFERENCE`]'s inputs: one value per reference point.
pub fn or_reference_values(net: &OrNet, device: &Device) -> Vec<f32> {
    let xs: Vec<f32> = OR_REFERENCE.iter().flat_map(|(x, _)| *x).collect();
    let x = Tensor::<2>::from_data(TensorData::new(xs, [OR_REFERENCE.len(), 3]), device);
    net.forward(x)
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 output")
}

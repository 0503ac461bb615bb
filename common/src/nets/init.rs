//! Weight initialisers drawn from the project's own seeded [`Rng`], so that network
//! initialisation is reproducible and independent of burn's global RNG (which parallel tests
//! would otherwise share).

use burn::module::Param;
use burn::nn::Linear;
use burn::prelude::*;

use imagine_env::rng::Rng;

/// A tensor of `shape` with entries drawn i.i.d. from U(−bound, bound).
pub(crate) fn uniform<const D: usize>(
    shape: [usize; D],
    bound: f64,
    rng: &mut Rng,
    device: &Device,
) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.range(-bound, bound) as f32).collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// A `Linear` (burn's row layout: weight `[d_in, d_out]`) built from explicit tensors.
pub fn linear_from(weight: Tensor<2>, bias: Option<Tensor<1>>) -> Linear {
    Linear {
        weight: Param::from_tensor(weight),
        bias: bias.map(Param::from_tensor),
    }
}

/// PyTorch `kaiming_uniform_` defaults (a = 0, leaky_relu gain √2): weight U(±√(6/fan_in)),
/// zero bias (spec §6.2, last bullet; also the policy and critic).
pub(crate) fn kaiming_linear(d_in: usize, d_out: usize, rng: &mut Rng, device: &Device) -> Linear {
    let bound = (6.0 / d_in as f64).sqrt();
    linear_from(
        uniform([d_in, d_out], bound, rng, device),
        Some(Tensor::zeros([d_out], device)),
    )
}

/// PyTorch's default `nn.Linear` init: weight and bias U(±1/√fan_in) (used for the OR network).
pub(crate) fn torch_default_linear(
    d_in: usize,
    d_out: usize,
    rng: &mut Rng,
    device: &Device,
) -> Linear {
    let bound = 1.0 / (d_in as f64).sqrt();
    linear_from(
        uniform([d_in, d_out], bound, rng, device),
        Some(uniform([d_out], bound, rng, device)),
    )
}

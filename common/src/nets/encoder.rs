//! Language encoder (spec §6.1): one-layer LSTM 51 → 100 over the 4×51 zero-padded one-hot goal.
//!
//! Gate layout and biases: burn's [`Lstm`] keeps, per gate (input, forget, output, cell), two
//! `Linear`s, one on the input and one on the hidden state, **each with its own bias**. So the
//! pre-activation is `x·W_ix + b_ix + h·W_ih + b_ih`, exactly PyTorch's `b_ih + b_hh`
//! semantics, and the PyTorch default init (every weight and both biases U(±1/√100)) gives the
//! same distribution of the summed bias (a sum of two U(±0.1)) as in the authors' code. The
//! gate nonlinearities are PyTorch's (sigmoid gates, tanh cell and output), with no
//! forget-bias offset unless the TF-style init is chosen.

use burn::nn::{Initializer, Lstm, LstmConfig};
use burn::prelude::*;

use super::init::{linear_from, uniform};
use imagine_env::grammar::{EncodeError, MAX_TOKENS, VOCAB_SIZE, encode_goal};
use imagine_env::rng::Rng;

/// Width of the goal embedding (LSTM hidden size).
pub const EMBED_DIM: usize = 100;

/// How the LSTM parameters are initialised.
#[derive(Config, Debug, Copy, PartialEq)]
pub enum LstmInit {
    /// PyTorch default **[code]**: all weights and both bias vectors U(±1/√hidden), no forget offset.
    Torch,
    /// TF BasicLSTMCell as in the paper: weights U(±0.1), zero biases, forget-gate bias +1.0
    /// (put on the input-side bias; the hidden-side bias stays zero).
    Tf,
}

/// Configuration of the [`LanguageEncoder`].
#[derive(Config, Debug)]
pub struct LanguageEncoderConfig {
    /// Input width (vocabulary size, pad included).
    #[config(default = "VOCAB_SIZE")]
    pub d_input: usize,
    /// Hidden size = embedding width.
    #[config(default = "EMBED_DIM")]
    pub d_hidden: usize,
    /// Parameter initialisation scheme.
    #[config(default = "LstmInit::Torch")]
    pub init: LstmInit,
    /// Take the output at each goal's true last token instead of at step 4 (the code's
    /// behaviour, default `false`, runs the LSTM over the zero padding too).
    #[config(default = false)]
    pub true_last_token: bool,
}

/// One-layer LSTM goal encoder.
#[derive(Module, Debug)]
pub struct LanguageEncoder {
    /// burn LSTM, batch-first, zero initial state.
    pub lstm: Lstm,
    /// See [`LanguageEncoderConfig::true_last_token`].
    pub true_last_token: bool,
}

impl LanguageEncoderConfig {
    /// Build the encoder on `device`, drawing the parameters from `rng`.
    pub fn init(&self, device: &Device, rng: &mut Rng) -> LanguageEncoder {
        // Zero init is cheap; every Linear is replaced below.
        let mut lstm = LstmConfig::new(self.d_input, self.d_hidden, true)
            .with_initializer(Initializer::Zeros)
            .init(device);
        let (di, dh) = (self.d_input, self.d_hidden);
        let gates = [
            (&mut lstm.input_gate, false),
            (lstm.forget_gate.as_mut().expect("forget gate"), true),
            (&mut lstm.output_gate, false),
            (&mut lstm.cell_gate, false),
        ];
        for (gate, is_forget) in gates {
            match self.init {
                LstmInit::Torch => {
                    let k = 1.0 / (dh as f64).sqrt();
                    gate.input_transform = linear_from(
                        uniform([di, dh], k, rng, device),
                        Some(uniform([dh], k, rng, device)),
                    );
                    gate.hidden_transform = linear_from(
                        uniform([dh, dh], k, rng, device),
                        Some(uniform([dh], k, rng, device)),
                    );
                }
                LstmInit::Tf => {
                    let fb = if is_forget { 1.0 } else { 0.0 };
                    gate.input_transform = linear_from(
                        uniform([di, dh], 0.1, rng, device),
                        Some(Tensor::full([dh], fb, device)),
                    );
                    gate.hidden_transform = linear_from(
                        uniform([dh, dh], 0.1, rng, device),
                        Some(Tensor::zeros([dh], device)),
                    );
                }
            }
        }
        LanguageEncoder {
            lstm,
            true_last_token: self.true_last_token,
        }
    }
}

impl LanguageEncoder {
    /// Goal embeddings: `[B, 4, 51]` one-hot goals → `[B, 100]`.
    pub fn forward(&self, goals: Tensor<3>) -> Tensor<2> {
        let [b, _t, _] = goals.dims();
        // out: [B, T, H]; state.hidden: [B, H] = out[:, T-1, :]
        let (out, state) = self.lstm.forward(goals.clone(), None);
        if !self.true_last_token {
            return state.hidden;
        }
        // burn's Lstm has no mask: the final state is that of the padded last step, so gather
        // the output at each row's true last token (rows are zero after the last word).
        let h = self.lstm.d_hidden;
        let len: Tensor<3, Int> = goals.sum_dim(2).greater_elem(0.0).int().sum_dim(1); // [B,1,1]
        let idx = len.sub_scalar(1).clamp_min(0).expand([b, 1, h]); // [B,1,H]
        out.gather(1, idx).squeeze_dim::<2>(1) // [B,H]
    }

    /// Embed goal strings: `goals.len()` strings → `[B, 100]`.
    pub fn encode(&self, goals: &[&str], device: &Device) -> Result<Tensor<2>, EncodeError> {
        Ok(self.forward(goals_tensor(goals, device)?))
    }
}

/// Stack goal strings into the `[B, 4, 51]` zero-padded one-hot tensor.
pub fn goals_tensor(goals: &[&str], device: &Device) -> Result<Tensor<3>, EncodeError> {
    let mut v = Vec::with_capacity(goals.len() * MAX_TOKENS * VOCAB_SIZE);
    for g in goals {
        v.extend_from_slice(&encode_goal(g)?);
    }
    Ok(Tensor::from_data(
        TensorData::new(v, [goals.len(), MAX_TOKENS, VOCAB_SIZE]),
        device,
    ))
}

//! Hindsight scoring of MA-R on the host, fused: every (state, goal) pair's three per-object
//! probabilities and its OR, computed row by row in registers and L1, with no per-pair array
//! and no allocation per row.
//!
//! Why it is fast (issue 12, item 5): the attention α_g depends only on the goal, and the
//! per-object first layer is linear, so a pair-object row's pre-activation is
//! `Σ_d (x_d α_g,d) W₁[d] + α_g,type W₁[type] + b₁` over the 17 columns that can be non-zero
//! besides the type one-hot. W₁'s 17 dense rows (6.8 KB) stay in L1 for the whole query; a row
//! costs 17 × 100 multiply-adds, a ReLU and a 100-long dot product, instead of the tensor
//! path's six passes over a `[pairs × 3, 100]` array (92 MB for 50 candidates × 1,536
//! transitions). The OR network (3 → 16 → 16 → 1, tanh) runs on the same row. Same function as
//! [`super::reward::RewardNet::forward_embedding`] up to float rounding (the sums run in
//! another order): tested against the reference to 1e-5 in probability.

use super::reward::{DENSE_COLS, TYPE_COL};
use imagine_env::playground::N_OBJECTS;

/// Dense columns per object row.
const ND: usize = DENSE_COLS.len();
/// Width of the OR network's hidden layers.
pub(crate) const OR_H: usize = 16;

/// The weights the fused path reads, copied to the host once per query.
pub(crate) struct FusedWeights {
    /// W₁'s dense rows in blocks of [`B`] hidden units: `[ND][NB]`.
    pub w_dense: Vec<[f32; B]>,
    /// W₁'s type rows in blocks: `[32][NB]`.
    pub w_type: Vec<[f32; B]>,
    /// b₁ (zeros when the layer has no bias) in blocks: `[NB]`.
    pub b1: Vec<[f32; B]>,
    /// The second per-object layer in blocks: `[NB]`.
    pub w2: Vec<[f32; B]>,
    /// Bias of the second per-object layer.
    pub b2: f32,
    /// OR layer 1, `[3][16]`, and its bias.
    pub or1: ([[f32; OR_H]; N_OBJECTS], [f32; OR_H]),
    /// OR layer 2, `[16][16]` (input-major), and its bias.
    pub or2: ([[f32; OR_H]; OR_H], [f32; OR_H]),
    /// OR layer 3, `[16]`, and its bias.
    pub or3: ([f32; OR_H], f32),
}

/// The inputs of a query, prepared: per state and object the 17 dense inputs and the type.
pub(crate) struct FusedInputs<'a> {
    /// `[n·3, ND]` row-major.
    pub dense: &'a [f32],
    /// `[n·3]`.
    pub types: &'a [usize],
    /// The attention of every goal row, `[k, 84]` row-major.
    pub alpha: &'a [f32],
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// tanh in f32 as the rational minimax approximation Eigen and XLA use (odd degree-13 over
/// even degree-6 polynomial, inputs clamped to ±7.9053 where it reaches ±1), branch-free so
/// the OR layer's 16 units vectorise; within 5e-7 of the exact tanh (tested).
#[inline(always)]
fn tanh_fast(x: f32) -> f32 {
    let x = x.clamp(-7.905_311, 7.905_311);
    let x2 = x * x;
    let mut p = x2 * -2.760_768_5e-16 + 2.000_188e-13;
    p = x2 * p + -8.604_672e-11;
    p = x2 * p + 5.122_297e-8;
    p = x2 * p + 1.485_722_4e-5;
    p = x2 * p + 6.372_619_3e-4;
    p = x2 * p + 4.893_524_6e-3;
    p *= x;
    let mut q = x2 * 1.198_258_4e-6 + 1.185_347_1e-4;
    q = x2 * q + 2.268_434_6e-3;
    q = x2 * q + 4.893_525e-3;
    if x.abs() < 4e-4 { x } else { p / q }
}

/// Hidden units per register block: one AVX-512 register, two AVX2 ones.
pub(crate) const B: usize = 16;
/// Register blocks of the hidden layer: 7 × 16 = 112 ≥ 100 units (the padding units have
/// zero weights and add relu(0)·0 = 0). All seven accumulate at once, so the multiply-adds of
/// one input column are independent and the loop runs at the FMA units' throughput, not at
/// their latency.
pub(crate) const NB: usize = 7;

/// `a · b + c`, fused into one instruction where the caller is compiled with FMA (`F`).
#[inline(always)]
fn madd<const F: bool>(a: f32, b: f32, c: f32) -> f32 {
    if F { a.mul_add(b, c) } else { a * b + c }
}

/// One pair: the per-object probabilities, then the soft OR (`F`: multiply-adds fused).
// Index loops over fixed-size arrays: the form the compiler turns into one vector op per block.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn score_one<const F: bool>(w: &FusedWeights, x: &FusedInputs, i: usize, j: usize) -> f32 {
    let al = &x.alpha[j * 84..(j + 1) * 84];
    let b1: &[[f32; B]; NB] = w.b1.as_slice().try_into().unwrap();
    let w2: &[[f32; B]; NB] = w.w2.as_slice().try_into().unwrap();
    let mut r = [0.0f32; N_OBJECTS];
    for (o, r) in r.iter_mut().enumerate() {
        let src = i * N_OBJECTS + o;
        let t = x.types[src];
        let coef = al[TYPE_COL + t];
        let xd = &x.dense[src * ND..(src + 1) * ND];
        let wt: &[[f32; B]; NB] = w.w_type[t * NB..(t + 1) * NB].try_into().unwrap();
        let mut acc = [[0.0f32; B]; NB];
        for k in 0..NB {
            for u in 0..B {
                acc[k][u] = madd::<F>(coef, wt[k][u], b1[k][u]);
            }
        }
        for d in 0..ND {
            let a = xd[d] * al[DENSE_COLS[d]];
            let wd: &[[f32; B]; NB] = w.w_dense[d * NB..(d + 1) * NB].try_into().unwrap();
            for k in 0..NB {
                for u in 0..B {
                    acc[k][u] = madd::<F>(a, wd[k][u], acc[k][u]);
                }
            }
        }
        let mut tot = [0.0f32; B];
        for k in 0..NB {
            for u in 0..B {
                tot[u] = madd::<F>(acc[k][u].max(0.0), w2[k][u], tot[u]);
            }
        }
        *r = sigmoid(tot.iter().sum::<f32>() + w.b2);
    }
    let mut h1 = w.or1.1;
    for (o, &r) in r.iter().enumerate() {
        for u in 0..OR_H {
            h1[u] = madd::<F>(r, w.or1.0[o][u], h1[u]);
        }
    }
    let mut h2 = w.or2.1;
    for v in 0..OR_H {
        let h = tanh_fast(h1[v]);
        for u in 0..OR_H {
            h2[u] = madd::<F>(h, w.or2.0[v][u], h2[u]);
        }
    }
    let mut out = [0.0f32; OR_H];
    for u in 0..OR_H {
        out[u] = tanh_fast(h2[u]) * w.or3.0[u];
    }
    sigmoid(out.iter().sum::<f32>() + w.or3.1) * 0.98 + 0.01
}

#[inline(always)]
fn score_range<const F: bool>(w: &FusedWeights, x: &FusedInputs, p: &[(u32, u32)], o: &mut [f32]) {
    for (o, &(i, j)) in o.iter_mut().zip(p) {
        *o = score_one::<F>(w, x, i as usize, j as usize);
    }
}

/// The same loop compiled for AVX-512.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn score_range_avx512(w: &FusedWeights, x: &FusedInputs, p: &[(u32, u32)], o: &mut [f32]) {
    score_range::<true>(w, x, p, o)
}

/// The same loop compiled for AVX2 + FMA (the same results as AVX-512: same operations).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn score_range_avx2(w: &FusedWeights, x: &FusedInputs, p: &[(u32, u32)], o: &mut [f32]) {
    score_range::<true>(w, x, p, o)
}

/// The widest of the loops above that the CPU runs (checked at run time).
fn score_range_best(w: &FusedWeights, x: &FusedInputs, pairs: &[(u32, u32)], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if cfg!(feature = "avx512") && std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has the features the function is compiled for (checked here).
            return unsafe { score_range_avx512(w, x, pairs, out) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { score_range_avx2(w, x, pairs, out) };
        }
    }
    score_range::<false>(w, x, pairs, out)
}

/// A vector of at most `NB · B` values cut into [`NB`] blocks of [`B`], padded with zeros.
pub(crate) fn blocks(v: &[f32]) -> Vec<[f32; B]> {
    assert!(v.len() <= NB * B, "a hidden layer wider than {}", NB * B);
    let mut out = vec![[0.0; B]; NB];
    for (k, c) in v.chunks(B).enumerate() {
        out[k][..c.len()].copy_from_slice(c);
    }
    out
}

/// Probabilities of every pair, on `threads` threads (this one and `threads − 1` scoped
/// helpers; 1: this thread only). The pairs go out in chunks of [`CHUNK_PAIRS`] to whichever
/// thread is free, so a thread that the OS starts late or runs on a busy core delays the call
/// by about one chunk, not by half the query: with fixed halves the call was slower inside the
/// learner than alone, with chunks it ran at its speed alone (docs/results.md#compute-2026-12-15;
/// the cause of the delays was not pinned down). Each pair is scored on its own, so the values do
/// not depend on the split.
pub(crate) fn score(
    w: &FusedWeights,
    x: &FusedInputs,
    pairs: &[(u32, u32)],
    threads: usize,
) -> Vec<f32> {
    let mut out = vec![0.0f32; pairs.len()];
    let threads = threads.clamp(1, 16).min(pairs.len().div_ceil(CHUNK_PAIRS));
    if threads <= 1 {
        score_range_best(w, x, pairs, &mut out);
        return out;
    }
    let work = std::sync::Mutex::new(pairs.chunks(CHUNK_PAIRS).zip(out.chunks_mut(CHUNK_PAIRS)));
    let drain = || {
        loop {
            // The lock is held only to take the next chunk, never while scoring.
            let next = work.lock().unwrap_or_else(|e| e.into_inner()).next();
            let Some((p, o)) = next else { break };
            score_range_best(w, x, p, o);
        }
    };
    std::thread::scope(|s| {
        for _ in 1..threads {
            s.spawn(drain);
        }
        drain();
    });
    out
}

/// Pairs per unit of work of [`score`] (one update's query of 78,336 pairs has 39; its time:
/// docs/results.md#compute-2026-12-15).
const CHUNK_PAIRS: usize = 2048;

#[cfg(test)]
mod tests {
    use super::tanh_fast;

    #[test]
    fn tanh_fast_is_within_5e_7_of_tanh() {
        let worst = (-200_000..=200_000)
            .map(|i| i as f32 * 1e-4)
            .map(|x| (tanh_fast(x) as f64 - (x as f64).tanh()).abs())
            .fold(0.0, f64::max);
        assert!(worst < 5e-7, "max error {worst}");
    }
}

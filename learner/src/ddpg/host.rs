//! The MA update computed on the host (issue 12, item 4): forward and backward of the packed
//! actor and critic written out layer by layer around `gemm` calls (the crate burn's flex
//! device multiplies with), the gradients then handed to burn's Adam. Same function as the
//! burn path with `fast_inputs` and the frozen critic, tested against burn autodiff (every
//! gradient within 1e-4 of its largest entry, `host_tests.rs`).
//!
//! Why (docs/ddpg.md §5): with gemm's AVX-512 kernels much of a B = 1536 update was burn around its
//! microkernels (profile: docs/results.md#ddpg-avx512-2026-12-15) — a fresh tensor per op, copies
//! to contiguous layout, zero-filled buffers, one pass over memory per element-wise op. Here:
//! - the per-object layers run in blocks of [`BLOCK_ROWS`] rows, each gemm followed at once by
//!   one fused pass (bias, ReLU and the sum over objects forward; the broadcast, the ReLU mask
//!   and the sums backward) while its output is in L2, and the weight gradients accumulate over
//!   the blocks, so no whole-batch array of per-object gradients exists;
//! - gemm's outputs are not zero-filled first ([`Filling`]);
//! - a ReLU mask is a bit mask, not a branch ([`keep`]);
//! - the fused passes are compiled for AVX-512 and AVX2 as well and chosen at run time (same
//!   operations, so the same results);
//! - the critic's attention and gated object columns are computed once for the critic step and
//!   the actor step, which both go through the same pre-update critic;
//! - the one-hot type block (32 of an object's 43 packed columns) is read as a row index: its
//!   part of the first layer, att_type · W₁[type], is one scaled row added in the fused pass,
//!   and backward one scaled row added to W₁[type]'s gradient and one dot product for the
//!   attention gradient, instead of three products with k = 43 (−7.6 % of the update's
//!   FLOPs; the same function, summed in another order).
//!
//! Layout: row-major `f32`; rows are samples, or (sample, object) pairs in sample-major order.
//! A network's parameters are read from its burn module once per update ([`HostNet::actor`],
//! [`HostNet::critic`]); the packed columns are those of [`imagine_common::nets::packed`]
//! (Δ one-hot and Δ RGB skipped; their weight and attention gradients are zero, as on the burn
//! path).

use std::ops::Range;

use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::prelude::*;

use imagine_common::nets::packed::{ACTOR_COLS, N_SHARED, critic_ranges};
use imagine_common::nets::{Actor, Critic, EMBED_DIM};
use imagine_env::grammar::N_TYPES;
use imagine_env::playground::{ACTION_DIM, N_OBJECTS};

/// Object rows of a block: the per-object layers run block by block so that each block's
/// products are still in L2 when the fused pass after the gemm reads them (the whole-batch
/// arrays, 4.7 MB each at B = 1536, came back from memory: docs/ddpg.md §5; what the passes
/// cost: docs/results.md#ddpg-host-kernels-2026-12-15), and the backward pass needs no
/// whole-batch array of per-object gradients.
const BLOCK_ROWS: usize = 3 * 128;

thread_local! {
    /// Set while this thread computes a gradient shard ([`serial_gemm`]).
    static SERIAL_GEMM: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Run `f` with this thread's gemm calls on this thread alone (gemm splits only the output,
/// never the inner dimension, so the results are the same either way).
pub(crate) fn serial_gemm<R>(f: impl FnOnce() -> R) -> R {
    let before = SERIAL_GEMM.replace(true);
    let r = f();
    SERIAL_GEMM.set(before);
    r
}

/// C (`m × n`, row-major at `c`) = A·B, or C + A·B with `acc`; A is `m × k` with strides
/// `(a_rs, a_cs)` (row, column), B is `k × n` with strides `(b_rs, b_cs)`.
///
/// # Safety
/// `c` must be valid for writes of `m·n` floats, and for reads of them with `acc`. Without
/// `acc` gemm sets its alpha to zero and never reads C, so C may be uninitialised.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_raw(
    c: *mut f32,
    (m, n, k): (usize, usize, usize),
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
    acc: bool,
) {
    assert!(m > 0 && n > 0 && k > 0, "gemm of an empty matrix");
    assert!(a.len() > (m - 1) * a_rs + (k - 1) * a_cs, "gemm lhs");
    assert!(b.len() > (k - 1) * b_rs + (n - 1) * b_cs, "gemm rhs");
    // Split over gemm's rayon threads only when the pool has several (the learner gives it half
    // the cores; the other half runs the other step) and this thread is not one of the
    // gradient shards' workers, which have a core each.
    let par = if rayon::current_num_threads() > 1 && !SERIAL_GEMM.get() {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the asserts keep every index the strides reach inside A and B; C is the caller's.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c,
            1,
            n as isize,
            acc,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// C = A·B (or C + A·B with `acc`) into a slice.
fn gemm_into(
    c: &mut [f32],
    mnk: (usize, usize, usize),
    a: (&[f32], (usize, usize)),
    b: (&[f32], (usize, usize)),
    acc: bool,
) {
    assert!(c.len() >= mnk.0 * mnk.1, "gemm output");
    // SAFETY: C is an initialised slice of at least m·n floats.
    unsafe { gemm_raw(c.as_mut_ptr(), mnk, a.0, a.1, b.0, b.1, acc) }
}

/// Row-major strides of a matrix with `cols` columns, and of its transpose.
fn rm(cols: usize) -> (usize, usize) {
    (cols, 1)
}
fn tr(cols: usize) -> (usize, usize) {
    (1, cols)
}

/// A whole-batch buffer that gemm fills block by block before anything reads it: not
/// zero-filled first (a memset per output was a visible share of an update's profile:
/// docs/results.md#ddpg-host-kernels-2026-12-15).
struct Filling {
    buf: Vec<std::mem::MaybeUninit<f32>>,
}

impl Filling {
    fn new(n: usize) -> Filling {
        let mut buf = Vec::with_capacity(n);
        // SAFETY: MaybeUninit needs no initialisation.
        unsafe { buf.set_len(n) };
        Filling { buf }
    }

    /// Entries `off..off + m·n` ← A·B.
    fn product(
        &mut self,
        off: usize,
        mnk: (usize, usize, usize),
        a: (&[f32], (usize, usize)),
        b: (&[f32], (usize, usize)),
    ) -> &mut [f32] {
        let len = mnk.0 * mnk.1;
        assert!(off + len <= self.buf.len(), "block inside the buffer");
        let c = self.buf[off..].as_mut_ptr().cast::<f32>();
        // SAFETY: room for m·n floats at `c`; without `acc` gemm writes them all and reads none,
        // after which they are initialised and may be borrowed as floats.
        unsafe {
            gemm_raw(c, mnk, a.0, a.1, b.0, b.1, false);
            std::slice::from_raw_parts_mut(c, len)
        }
    }

    /// The buffer, once every block was written by [`Filling::product`].
    fn done(self, written: usize) -> Vec<f32> {
        assert_eq!(written, self.buf.len(), "every entry written");
        let mut b = std::mem::ManuallyDrop::new(self.buf);
        // SAFETY: all entries were initialised by gemm (checked count); same allocation.
        unsafe { Vec::from_raw_parts(b.as_mut_ptr().cast::<f32>(), b.len(), b.capacity()) }
    }
}

/// A (`m × k`) · B (`k × n`), both row-major, as a new matrix.
fn mm(a: &[f32], m: usize, k: usize, b: &[f32], n: usize) -> Vec<f32> {
    let mut c = Filling::new(m * n);
    c.product(0, (m, n, k), (a, rm(k)), (b, rm(n)));
    c.done(m * n)
}

/// Aᵀ·B with A `k × m` and B `k × n` row-major (a weight gradient: inputs ᵀ · output grads).
fn mm_tn(a: &[f32], k: usize, m: usize, b: &[f32], n: usize) -> Vec<f32> {
    let mut c = Filling::new(m * n);
    c.product(0, (m, n, k), (a, tr(m)), (b, rm(n)));
    c.done(m * n)
}

/// A·Bᵀ with A `m × k` and B `n × k` row-major (an input gradient: output grads · Wᵀ).
fn mm_nt(a: &[f32], m: usize, k: usize, b: &[f32], n: usize) -> Vec<f32> {
    let mut c = Filling::new(m * n);
    c.product(0, (m, n, k), (a, rm(k)), (b, tr(k)));
    c.done(m * n)
}

/// `g` where the ReLU output `h` is positive, else 0: a bit mask, not a branch (ReLU signs are
/// unpredictable, and a branch per entry cost a quarter of the update).
#[inline(always)]
fn keep(g: f32, h: f32) -> f32 {
    f32::from_bits(g.to_bits() & ((h > 0.0) as u32).wrapping_neg())
}

/// Adds object row `r` (of sample `r / N_OBJECTS`) to the per-sample sums `sums`, which hold
/// the samples before it: the first object's row starts its sample's sum (no zero-filled
/// whole-batch array to read back; the same additions in the same order).
#[inline(always)]
fn add_object_row(sums: &mut Vec<f32>, row: &[f32], r: usize) {
    if r.is_multiple_of(N_OBJECTS) {
        sums.extend_from_slice(row);
    } else {
        let n = sums.len();
        for (a, v) in sums[n - row.len()..].iter_mut().zip(row) {
            *a += v;
        }
    }
}

/// Σ a·b in 16 interleaved partial sums added up in a fixed order: the same bits in every
/// build of the fused passes, and vectorisable (a single running sum is not).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 16;
    let mut acc = [0.0f32; L];
    let (ac, bc) = (a.chunks_exact(L), b.chunks_exact(L));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for j in 0..L {
            acc[j] += x[j] * y[j];
        }
    }
    for (j, (x, y)) in ar.iter().zip(br).enumerate() {
        acc[j] += x * y;
    }
    acc.iter().sum()
}

/// Column sums of a row-major matrix with `n` columns.
#[inline(always)]
fn col_sums(x: &[f32], n: usize) -> Vec<f32> {
    let mut s = vec![0.0; n];
    for row in x.chunks_exact(n) {
        for (a, v) in s.iter_mut().zip(row) {
            *a += v;
        }
    }
    s
}

/// x ← x + bias row by row.
#[inline(always)]
fn bias_add(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            *v += b;
        }
    }
}

/// x ← relu(x + bias) row by row.
#[inline(always)]
fn bias_relu(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            *v = (*v + b).max(0.0);
        }
    }
}

/// g ← g where the layer's output `h` (after ReLU) is positive, else 0.
#[inline(always)]
fn relu_mask(g: &mut [f32], h: &[f32]) {
    for (g, h) in g.iter_mut().zip(h) {
        *g = keep(*g, *h);
    }
}

/// Which build of the fused passes the CPU runs.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Simd {
    #[cfg(target_arch = "x86_64")]
    Avx512,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    Generic,
}

/// The widest build of the fused passes this CPU has (checked once).
fn simd() -> Simd {
    static HAS: std::sync::OnceLock<Simd> = std::sync::OnceLock::new();
    *HAS.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
            let avx512 = is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("avx512vl");
            if avx2 && avx512 && cfg!(feature = "avx512") {
                return Simd::Avx512;
            }
            if avx2 {
                return Simd::Avx2;
            }
        }
        Simd::Generic
    })
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

fn host(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 weights")
}

fn host1(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 biases")
}

fn weight(l: &Linear) -> Vec<f32> {
    host(l.weight.val())
}

fn bias(l: &Linear) -> Vec<f32> {
    host1(l.bias.as_ref().expect("IMAGINE layers have biases").val())
}

/// An MA network's parameters on the host, the attention and first layer restricted to the
/// packed columns (`ranges`, the first `ns` object-independent).
pub(crate) struct HostNet {
    ranges: Vec<Range<usize>>,
    /// Full input width of the cast and first layer (84 actor, 87 critic).
    n_full: usize,
    ns: usize,
    /// Object columns: the one-hot type block ([`N_TYPES`]) and the `no − N_TYPES` dense ones.
    no: usize,
    h: usize,
    w: usize,
    h3: usize,
    out: usize,
    p: PackedParams,
}

/// An MA network's parameters, or their gradients, in the packed layout.
pub(crate) struct PackedParams {
    /// Attention cast, `[100, ns + no]`, and its bias.
    wc: Vec<f32>,
    bc: Vec<f32>,
    /// First per-object layer: shared rows `[ns, h]`, object rows `[no, h]` (the type rows
    /// first), bias `[h]`.
    w1s: Vec<f32>,
    w1o: Vec<f32>,
    b1: Vec<f32>,
    /// Second per-object layer `[h, w]`, head layers `[w, h3]`, `[h3, out]`.
    w2: Vec<f32>,
    b2: Vec<f32>,
    w3: Vec<f32>,
    b3: Vec<f32>,
    w4: Vec<f32>,
    b4: Vec<f32>,
}

/// Parameter gradients in the packed layout of a [`HostNet`].
pub(crate) type Grads = PackedParams;

impl PackedParams {
    fn fields_mut(&mut self) -> [&mut Vec<f32>; 11] {
        let p = self;
        [
            &mut p.wc, &mut p.bc, &mut p.w1s, &mut p.w1o, &mut p.b1, &mut p.w2, &mut p.b2,
            &mut p.w3, &mut p.b3, &mut p.w4, &mut p.b4,
        ]
    }

    /// self ← self + other, entry by entry (gradients of two shards of one batch).
    pub(crate) fn add(&mut self, mut other: PackedParams) {
        for (a, b) in self.fields_mut().into_iter().zip(other.fields_mut()) {
            assert_eq!(a.len(), b.len(), "gradients of the same network");
            for (x, y) in a.iter_mut().zip(b.iter()) {
                *x += y;
            }
        }
    }
}

/// The layers of an MA actor or critic.
struct Layers<'a> {
    cast: &'a Linear,
    obj_l1: &'a Linear,
    obj_l2: &'a Linear,
    l3: &'a Linear,
    l4: &'a Linear,
}

impl<'a> Layers<'a> {
    fn actor(a: &'a Actor) -> Layers<'a> {
        Layers {
            cast: &a.cast,
            obj_l1: &a.obj_l1,
            obj_l2: &a.obj_l2,
            l3: &a.l3,
            l4: &a.l4,
        }
    }

    fn critic(c: &'a Critic) -> Layers<'a> {
        Layers {
            cast: &c.cast,
            obj_l1: &c.obj_l1,
            obj_l2: &c.obj_l2,
            l3: &c.l3,
            l4: &c.l4,
        }
    }
}

impl HostNet {
    /// The actor's parameters (packed columns [`ACTOR_COLS`]).
    pub(crate) fn actor(a: &Actor) -> HostNet {
        HostNet::of(&Layers::actor(a), ACTOR_COLS.to_vec(), N_SHARED)
    }

    /// The critic's parameters (packed columns [`critic_ranges`]: body, Δbody, action first).
    pub(crate) fn critic(c: &Critic) -> HostNet {
        HostNet::of(
            &Layers::critic(c),
            critic_ranges().to_vec(),
            N_SHARED + ACTION_DIM,
        )
    }

    fn of(l: &Layers, ranges: Vec<Range<usize>>, ns: usize) -> HostNet {
        let [_, n_full] = l.cast.weight.val().dims();
        let [_, h] = l.obj_l1.weight.val().dims();
        let [_, w] = l.obj_l2.weight.val().dims();
        let [_, h3] = l.l3.weight.val().dims();
        let [_, out] = l.l4.weight.val().dims();
        let n_in: usize = ranges.iter().map(|r| r.len()).sum();
        let cast = weight(l.cast);
        let mut wc = Vec::with_capacity(EMBED_DIM * n_in);
        for row in cast.chunks_exact(n_full) {
            for r in &ranges {
                wc.extend_from_slice(&row[r.clone()]);
            }
        }
        let cast_b = bias(l.cast);
        let bc: Vec<f32> = ranges
            .iter()
            .flat_map(|r| cast_b[r.clone()].to_vec())
            .collect();
        let l1 = weight(l.obj_l1);
        let mut w1 = Vec::with_capacity(n_in * h);
        for r in &ranges {
            w1.extend_from_slice(&l1[r.start * h..r.end * h]);
        }
        let w1o = w1.split_off(ns * h);
        HostNet {
            n_full,
            ns,
            no: n_in - ns,
            h,
            w,
            h3,
            out,
            p: PackedParams {
                wc,
                bc,
                w1s: w1,
                w1o,
                b1: bias(l.obj_l1),
                w2: weight(l.obj_l2),
                b2: bias(l.obj_l2),
                w3: weight(l.l3),
                b3: bias(l.l3),
                w4: weight(l.l4),
                b4: bias(l.l4),
            },
            ranges,
        }
    }

    fn n_in(&self) -> usize {
        self.ns + self.no
    }

    /// Dense (not one-hot) object columns.
    fn nd(&self) -> usize {
        self.no - N_TYPES
    }
}

/// The per-object packed inputs of `b` samples: each object row's type index `[b·3]`, its
/// dense columns `[b·3, 11]` (the packed object columns after the one-hot block) and the goal
/// embeddings `[b, 100]` (the shared columns are passed on their own: the critic's end with
/// the action).
#[derive(Clone, Copy)]
pub(crate) struct HostInputs<'a> {
    pub types: &'a [u32],
    pub dense: &'a [f32],
    pub goals: &'a [f32],
}

impl HostInputs<'_> {
    fn rows(&self) -> usize {
        self.goals.len() / EMBED_DIM
    }
}

/// What depends only on the goals and the object columns: attention `[b, n_in]`, the gated
/// dense object columns `[b·3, no − 32]`, and per object row its type and the type column's
/// attention (its gated one-hot entry).
pub(crate) struct ObjPart {
    att: Vec<f32>,
    xo: Vec<f32>,
    ty: Vec<u32>,
    ta: Vec<f32>,
}

/// The activations a backward pass needs.
pub(crate) struct Forward {
    /// Gated shared columns `[b, ns]`.
    xs: Vec<f32>,
    /// After ReLU: `[b·3, h]`, `[b·3, w]`, head `[b, h3]`.
    h1: Vec<f32>,
    h2: Vec<f32>,
    t: Vec<f32>,
    h3: Vec<f32>,
    /// The last layer's output (before tanh for the actor) `[b, out]`.
    pub out: Vec<f32>,
}

/// What a backward pass computes besides the gradient of the first layer's pre-activation.
struct Back {
    /// Σ over objects of the first layer's pre-activation gradient, `[b, h]`.
    ds: Vec<f32>,
    /// With parameter gradients: l4, l3, obj_l2 (weights, biases), the first layer's object
    /// rows, and the attention gradient of the object columns `[b, no]`.
    params: Option<ParamGrads>,
}

/// A network's parameter gradients from [`HostNet`]'s backward pass: l4, l3, obj_l2 (weights,
/// biases), the first layer's object rows, and the attention gradient of the object columns.
type ParamGrads = ([Vec<f32>; 6], Vec<f32>, Vec<f32>);

impl HostNet {
    /// Attention and the gated object columns.
    pub(crate) fn obj_part(&self, x: &HostInputs) -> ObjPart {
        let (b, n_in, nd) = (x.rows(), self.n_in(), self.nd());
        let mut att = mm(x.goals, b, EMBED_DIM, &self.p.wc, n_in);
        for row in att.chunks_exact_mut(n_in) {
            for (v, c) in row.iter_mut().zip(&self.p.bc) {
                *v = sigmoid(*v + c);
            }
        }
        let rows = b * N_OBJECTS;
        assert_eq!(x.types.len(), rows, "a type per object row");
        let (mut xo, mut ta) = (Vec::with_capacity(rows * nd), Vec::with_capacity(rows));
        for (k, (src, &t)) in x.dense.chunks_exact(nd).zip(x.types).enumerate() {
            let a = &att[(k / N_OBJECTS) * n_in + self.ns..(k / N_OBJECTS + 1) * n_in];
            ta.push(a[t as usize]);
            xo.extend(src.iter().zip(&a[N_TYPES..]).map(|(s, a)| s * a));
        }
        ObjPart {
            att,
            xo,
            ty: x.types.to_vec(),
            ta,
        }
    }

    /// The first layer's rows of type `t`.
    #[inline(always)]
    fn w1_type(&self, t: u32) -> &[f32] {
        let h = self.h;
        &self.p.w1o[t as usize * h..(t as usize + 1) * h]
    }

    /// The rest of the forward pass: `shared` `[b, ns]` (the critic's ends with the action).
    pub(crate) fn forward(&self, p: &ObjPart, shared: &[f32]) -> Forward {
        match simd() {
            // SAFETY: simd() checked the CPU's features.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe { self.forward_avx512(p, shared) },
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => unsafe { self.forward_avx2(p, shared) },
            Simd::Generic => self.forward_impl(p, shared),
        }
    }

    /// [`HostNet::forward`] compiled for AVX-512: the same operations (no contraction into
    /// FMA), so the same results, in 16-wide instead of 4-wide vectors.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
    unsafe fn forward_avx512(&self, p: &ObjPart, shared: &[f32]) -> Forward {
        self.forward_impl(p, shared)
    }

    /// [`HostNet::forward`] compiled for AVX2 (same results, see `forward_avx512`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_avx2(&self, p: &ObjPart, shared: &[f32]) -> Forward {
        self.forward_impl(p, shared)
    }

    #[inline(always)]
    fn forward_impl(&self, p: &ObjPart, shared: &[f32]) -> Forward {
        let (ns, nd, n_in, h, w) = (self.ns, self.nd(), self.n_in(), self.h, self.w);
        let b = shared.len() / ns;
        let mut xs = Vec::with_capacity(b * ns);
        for (k, s) in shared.chunks_exact(ns).enumerate() {
            xs.extend(
                s.iter()
                    .zip(&p.att[k * n_in..k * n_in + ns])
                    .map(|(s, a)| s * a),
            );
        }
        // The shared part of the first layer once per sample, added to each object's row.
        let mut s = mm(&xs, b, ns, &self.p.w1s, h);
        bias_add(&mut s, &self.p.b1);
        let rows = b * N_OBJECTS;
        let (mut h1, mut h2) = (Filling::new(rows * h), Filling::new(rows * w));
        let mut t = Vec::with_capacity(b * w);
        for r0 in (0..rows).step_by(BLOCK_ROWS) {
            let nr = BLOCK_ROWS.min(rows - r0);
            let x = &p.xo[r0 * nd..(r0 + nr) * nd];
            let w1d = &self.p.w1o[N_TYPES * h..];
            let h1b = h1.product(r0 * h, (nr, h, nd), (x, rm(nd)), (w1d, rm(h)));
            // The type's scaled row and the shared part, then ReLU, in one pass.
            for (k, row) in h1b.chunks_exact_mut(h).enumerate() {
                let (r, sk) = (r0 + k, (r0 + k) / N_OBJECTS);
                let (a, wt) = (p.ta[r], self.w1_type(p.ty[r]));
                for ((v, c), wt) in row.iter_mut().zip(&s[sk * h..(sk + 1) * h]).zip(wt) {
                    *v = (*v + a * wt + c).max(0.0);
                }
            }
            let h1b = &*h1b;
            let h2b = h2.product(r0 * w, (nr, w, h), (h1b, rm(h)), (&self.p.w2, rm(w)));
            // Bias, ReLU and the sum over objects in one pass.
            for (k, row) in h2b.chunks_exact_mut(w).enumerate() {
                for (v, c) in row.iter_mut().zip(&self.p.b2) {
                    *v = (*v + c).max(0.0);
                }
                add_object_row(&mut t, row, r0 + k);
            }
        }
        let (h1, h2) = (h1.done(rows * h), h2.done(rows * w));
        assert_eq!(t.len(), b * w, "every sample summed");
        let mut h3 = mm(&t, b, w, &self.p.w3, self.h3);
        bias_relu(&mut h3, &self.p.b3);
        let mut out = mm(&h3, b, self.h3, &self.p.w4, self.out);
        bias_add(&mut out, &self.p.b4);
        Forward {
            xs,
            h1,
            h2,
            t,
            h3,
            out,
        }
    }

    /// Back from the output gradient `dout` `[b, out]` through the head and, block by block,
    /// the per-object layers; with `obj` (the dense object columns) also every parameter
    /// gradient but the attention's and the shared rows'.
    fn backward(&self, p: &ObjPart, f: &Forward, dout: &[f32], obj: Option<&[f32]>) -> Back {
        match simd() {
            // SAFETY: simd() checked the CPU's features.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe { self.backward_avx512(p, f, dout, obj) },
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => unsafe { self.backward_avx2(p, f, dout, obj) },
            Simd::Generic => self.backward_impl(p, f, dout, obj),
        }
    }

    /// [`HostNet::backward`] compiled for AVX-512 (same results, see `forward_avx512`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
    unsafe fn backward_avx512(
        &self,
        p: &ObjPart,
        f: &Forward,
        dout: &[f32],
        obj: Option<&[f32]>,
    ) -> Back {
        self.backward_impl(p, f, dout, obj)
    }

    /// [`HostNet::backward`] compiled for AVX2 (same results, see `forward_avx512`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn backward_avx2(
        &self,
        p: &ObjPart,
        f: &Forward,
        dout: &[f32],
        obj: Option<&[f32]>,
    ) -> Back {
        self.backward_impl(p, f, dout, obj)
    }

    #[inline(always)]
    fn backward_impl(&self, p: &ObjPart, f: &Forward, dout: &[f32], obj: Option<&[f32]>) -> Back {
        let (no, nd, h, w, h3, out) = (self.no, self.nd(), self.h, self.w, self.h3, self.out);
        let b = dout.len() / out;
        let rows = b * N_OBJECTS;
        let mut dz3 = mm_nt(dout, b, out, &self.p.w4, h3);
        relu_mask(&mut dz3, &f.h3);
        let dt = mm_nt(&dz3, b, h3, &self.p.w3, w);
        let mut ds = Vec::with_capacity(b * h);
        let weights = obj.is_some();
        let (mut dw2, mut db2, mut dw1o) = (vec![0.0; h * w], vec![0.0; w], vec![0.0; no * h]);
        let mut datt = vec![0.0; if weights { b * no } else { 0 }];
        let mut dz2 = vec![0.0; BLOCK_ROWS * w];
        let mut dz1 = vec![0.0; BLOCK_ROWS * h];
        let mut dxo = vec![0.0; BLOCK_ROWS * nd];
        for r0 in (0..rows).step_by(BLOCK_ROWS) {
            let nr = BLOCK_ROWS.min(rows - r0);
            let (dz2b, dz1b) = (&mut dz2[..nr * w], &mut dz1[..nr * h]);
            // The broadcast to the objects and the ReLU mask (and b2's sums) in one pass.
            let h2b = &f.h2[r0 * w..(r0 + nr) * w];
            for (k, (g, hk)) in dz2b
                .chunks_exact_mut(w)
                .zip(h2b.chunks_exact(w))
                .enumerate()
            {
                let sk = (r0 + k) / N_OBJECTS;
                for ((g, d), hv) in g.iter_mut().zip(&dt[sk * w..(sk + 1) * w]).zip(hk) {
                    *g = keep(*d, *hv);
                }
                if weights {
                    for (a, g) in db2.iter_mut().zip(&*g) {
                        *a += g;
                    }
                }
            }
            let h1b = &f.h1[r0 * h..(r0 + nr) * h];
            if weights {
                gemm_into(&mut dw2, (h, w, nr), (h1b, tr(h)), (dz2b, rm(w)), true);
            }
            gemm_into(dz1b, (nr, h, w), (dz2b, rm(w)), (&self.p.w2, tr(w)), false);
            // The ReLU mask and the sum over objects in one pass.
            for (k, (g, hk)) in dz1b
                .chunks_exact_mut(h)
                .zip(h1b.chunks_exact(h))
                .enumerate()
            {
                for (g, hv) in g.iter_mut().zip(hk) {
                    *g = keep(*g, *hv);
                }
                add_object_row(&mut ds, g, r0 + k);
            }
            if let Some(obj) = obj {
                let xob = &p.xo[r0 * nd..(r0 + nr) * nd];
                let w1d = &self.p.w1o[N_TYPES * h..];
                let dw1d = &mut dw1o[N_TYPES * h..];
                gemm_into(dw1d, (nd, h, nr), (xob, tr(nd)), (dz1b, rm(h)), true);
                // d att_o = Σ over objects of d(x ⊙ att) ⊙ x: dense columns by a product, the
                // type column (x = 1) by a dot product; the other type columns get 0.
                let dxob = &mut dxo[..nr * nd];
                gemm_into(dxob, (nr, nd, h), (dz1b, rm(h)), (w1d, tr(h)), false);
                let ob = &obj[r0 * nd..(r0 + nr) * nd];
                for (k, ((g, o), dz)) in dxob
                    .chunks_exact(nd)
                    .zip(ob.chunks_exact(nd))
                    .zip(dz1b.chunks_exact(h))
                    .enumerate()
                {
                    let (r, sk) = (r0 + k, (r0 + k) / N_OBJECTS);
                    let t = p.ty[r] as usize;
                    let da = &mut datt[sk * no..(sk + 1) * no];
                    da[t] += dot(dz, self.w1_type(p.ty[r]));
                    for ((a, g), o) in da[N_TYPES..].iter_mut().zip(g).zip(o) {
                        *a += g * o;
                    }
                    let a = p.ta[r];
                    for (gw, d) in dw1o[t * h..(t + 1) * h].iter_mut().zip(dz) {
                        *gw += a * d;
                    }
                }
            }
        }
        assert_eq!(ds.len(), b * h, "every sample summed");
        let params = weights.then(|| {
            let head = [
                mm_tn(&f.h3, b, h3, dout, out),
                col_sums(dout, out),
                mm_tn(&f.t, b, w, &dz3, h3),
                col_sums(&dz3, h3),
                dw2,
                db2,
            ];
            (head, dw1o, datt)
        });
        Back { ds, params }
    }

    /// Gradient of the shared inputs (`[b, ns]`) for `dout`, no parameter gradients: the
    /// critic's gradient with respect to the action in the actor loss.
    pub(crate) fn input_grad(&self, p: &ObjPart, f: &Forward, dout: &[f32]) -> Vec<f32> {
        let (ns, n_in, h) = (self.ns, self.n_in(), self.h);
        let ds = self.backward(p, f, dout, None).ds;
        let b = ds.len() / h;
        let mut dx = mm_nt(&ds, b, h, &self.p.w1s, ns);
        for (k, row) in dx.chunks_exact_mut(ns).enumerate() {
            for (g, a) in row.iter_mut().zip(&p.att[k * n_in..k * n_in + ns]) {
                *g *= a;
            }
        }
        dx
    }

    /// All parameter gradients for `dout`.
    pub(crate) fn param_grads(
        &self,
        x: &HostInputs,
        shared: &[f32],
        p: &ObjPart,
        f: &Forward,
        dout: &[f32],
    ) -> Grads {
        let (ns, no, n_in, h) = (self.ns, self.no, self.n_in(), self.h);
        let Back { ds, params } = self.backward(p, f, dout, Some(x.dense));
        let ([w4, b4, w3, b3, w2, b2], w1o, datt_o) = params.expect("asked for");
        let b = ds.len() / h;
        let w1s = mm_tn(&f.xs, b, ns, &ds, h);
        let b1 = col_sums(&ds, h);
        // Attention: d att = d(x ⊙ att) ⊙ x, then through the sigmoid.
        let dxs = mm_nt(&ds, b, h, &self.p.w1s, ns);
        let mut dzc = Vec::with_capacity(b * n_in);
        for k in 0..b {
            let a = &p.att[k * n_in..(k + 1) * n_in];
            let gated = dxs[k * ns..(k + 1) * ns]
                .iter()
                .zip(&shared[k * ns..])
                .map(|(g, s)| g * s)
                .chain(datt_o[k * no..(k + 1) * no].iter().copied());
            dzc.extend(gated.zip(a).map(|(g, a)| g * a * (1.0 - a)));
        }
        Grads {
            wc: mm_tn(x.goals, b, EMBED_DIM, &dzc, n_in),
            bc: col_sums(&dzc, n_in),
            w1s,
            w1o,
            b1,
            w2,
            b2,
            w3,
            b3,
            w4,
            b4,
        }
    }

    /// The gradients in the full layout of the burn module (zero for the skipped columns),
    /// registered for `layers`' parameters on `device` (the plain device, as autodiff's own
    /// gradients are).
    fn register(&self, g: Grads, l: &Layers, device: &Device) -> GradientsParams {
        let (n_full, h) = (self.n_full, self.h);
        // Packed column → full column.
        let full: Vec<usize> = self.ranges.iter().flat_map(|r| r.clone()).collect();
        let n_in = full.len();
        let mut wc = vec![0.0; EMBED_DIM * n_full];
        for (r, row) in g.wc.chunks_exact(n_in).enumerate() {
            for (p, v) in row.iter().enumerate() {
                wc[r * n_full + full[p]] = *v;
            }
        }
        let mut bc = vec![0.0; n_full];
        for (p, v) in g.bc.iter().enumerate() {
            bc[full[p]] = *v;
        }
        let mut w1 = vec![0.0; n_full * h];
        for (p, row) in g
            .w1s
            .chunks_exact(h)
            .chain(g.w1o.chunks_exact(h))
            .enumerate()
        {
            w1[full[p] * h..(full[p] + 1) * h].copy_from_slice(row);
        }
        let mut gp = GradientsParams::new();
        let mut put = |l: &Linear, wv: Vec<f32>, bv: Vec<f32>| {
            let [i, o] = l.weight.val().dims();
            gp.register(
                l.weight.id,
                Tensor::<2>::from_data(TensorData::new(wv, [i, o]), device),
            );
            let bp = l.bias.as_ref().expect("IMAGINE layers have biases");
            gp.register(
                bp.id,
                Tensor::<1>::from_data(TensorData::new(bv, [o]), device),
            );
        };
        put(l.cast, wc, bc);
        put(l.obj_l1, w1, g.b1);
        put(l.obj_l2, g.w2, g.b2);
        put(l.l3, g.w3, g.b3);
        put(l.l4, g.w4, g.b4);
        gp
    }
}

/// Register actor gradients for `a`'s parameters.
pub(crate) fn actor_grads(net: &HostNet, g: Grads, a: &Actor, device: &Device) -> GradientsParams {
    net.register(g, &Layers::actor(a), device)
}

/// Register critic gradients for `c`'s parameters.
pub(crate) fn critic_grads(
    net: &HostNet,
    g: Grads,
    c: &Critic,
    device: &Device,
) -> GradientsParams {
    net.register(g, &Layers::critic(c), device)
}

/// `[b, 6]` body/Δbody followed by the actions `[b, 3]` per row: the critic's shared inputs.
pub(crate) fn with_actions(shared: &[f32], actions: &[f32]) -> Vec<f32> {
    let mut v = Vec::with_capacity(shared.len() + actions.len());
    for (s, a) in shared
        .chunks_exact(N_SHARED)
        .zip(actions.chunks_exact(ACTION_DIM))
    {
        v.extend_from_slice(s);
        v.extend_from_slice(a);
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use imagine_common::nets::ActorConfig;
    use imagine_common::nets::packed::{N_OBJ_COLS, pack_states, split_types};
    use imagine_env::rng::Rng;

    /// The host kernels run the family the build and the CPU allow, and the one a test run
    /// expects (`IMAGINE_EXPECT_KERNELS=avx2` in `.ci/run`'s pass without the `avx512`
    /// feature: proof that it exercises the AVX2 kernels even on an AVX-512 CPU).
    #[test]
    fn the_kernel_family_is_the_builds_and_the_cpus() {
        let ours = match simd() {
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => "avx512",
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => "avx2",
            Simd::Generic => "generic",
        };
        assert_eq!(ours, imagine_common::compute::cpu_kernels());
        assert_eq!(
            imagine_common::compute::AVX512_KERNELS,
            cfg!(feature = "avx512"),
            "the learner's and imagine-common's avx512 features agree"
        );
        if let Ok(want) = std::env::var("IMAGINE_EXPECT_KERNELS") {
            assert_eq!(ours, want, "IMAGINE_EXPECT_KERNELS");
        }
    }

    /// The AVX-512 and AVX2 builds of the fused passes compute the very same floats as the
    /// generic one.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn simd_builds_give_the_same_bits() {
        let has512 = simd() == Simd::Avx512;
        if simd() == Simd::Generic {
            eprintln!("neither AVX-512 nor AVX2 on this CPU: nothing to compare");
            return;
        }
        let mut rng = Rng::new(4);
        // 200 samples: one full block and a partial one.
        let o = crate::ddpg::synthetic::OwnedBatch::random(200, &mut rng);
        let a = ActorConfig::new().init(&Device::flex(), &mut rng);
        let net = HostNet::actor(&a);
        let (shared, obj) = pack_states(&o.s);
        assert_eq!(obj.len(), 200 * N_OBJECTS * N_OBJ_COLS);
        let (types, obj) = split_types(&obj).expect("synthetic types are one-hot");
        let x = HostInputs {
            types: &types,
            dense: &obj,
            goals: &o.g,
        };
        let p = net.obj_part(&x);
        let generic = net.forward_impl(&p, &shared);
        let dout: Vec<f32> = (0..200 * ACTION_DIM)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let bg = net.backward_impl(&p, &generic, &dout, Some(&obj));
        // SAFETY: simd() checked the CPU (AVX2 is part of both non-generic builds).
        let mut builds = vec![unsafe {
            (
                net.forward_avx2(&p, &shared),
                net.backward_avx2(&p, &generic, &dout, Some(&obj)),
            )
        }];
        if has512 {
            // SAFETY: as above, AVX-512 checked.
            builds.push(unsafe {
                (
                    net.forward_avx512(&p, &shared),
                    net.backward_avx512(&p, &generic, &dout, Some(&obj)),
                )
            });
        } else {
            eprintln!("no AVX-512 on this CPU: only the AVX2 build compared");
        }
        for (fast, bf) in builds {
            assert_eq!(
                (&generic.h1, &generic.h2, &generic.out),
                (&fast.h1, &fast.h2, &fast.out)
            );
            assert_eq!(bg.ds, bf.ds);
            assert_eq!(bg.params, bf.params);
        }
    }
}

//! The packed fast path of the MA actor and critic (training and batch inference): the same
//! function as [`Actor::forward`](super::Actor::forward) / [`Critic::forward`](super::Critic::forward)
//! up to float rounding, with fewer flops.
//!
//! - Within an episode the Δ one-hot type (32 columns) and Δ RGB (3) blocks of every object are
//!   zero (o_t − o_0 of attributes that never change), so those input columns are skipped: the
//!   per-object input shrinks from 84 to 49 columns (43 per object + 6 shared).
//! - Body and Δbody (and, for the critic, the action) are the same for the three objects, so
//!   their part of the first per-object layer is computed once per sample, not once per object.
//!
//! The path is only exact when those blocks really are zero, so [`zero_blocks_are_zero`] is
//! checked on the host before packing; callers fall back to the reference forward otherwise.

use std::ops::Range;

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid};

use super::objects::OBJ_INPUT_DIM;
use imagine_env::grammar::N_TYPES;
use imagine_env::playground::{
    ACTION_DIM, BODY_DIM, N_OBJECTS, OBJ_DIM, OBS_DIM, OFF_GRASPED, OFF_POS, OFF_RGB, STATE_DIM,
    obj_offset,
};

/// Columns of the 84-wide per-object input that can be non-zero: body, Δbody, obj_i (39),
/// Δpos, Δsize, Δgrasped. Δ one-hot type (32) and Δ RGB (3) never change within an episode.
pub const ACTOR_COLS: [Range<usize>; 3] = [
    0..2 * BODY_DIM + OBJ_DIM,
    2 * BODY_DIM + OBJ_DIM + OFF_POS..2 * BODY_DIM + OBJ_DIM + OFF_RGB,
    2 * BODY_DIM + OBJ_DIM + OFF_GRASPED..OBJ_INPUT_DIM,
];
/// Per-object part of the packed input: the columns of [`ACTOR_COLS`] after body/Δbody.
pub const N_OBJ_COLS: usize = OBJ_DIM + (OFF_RGB - OFF_POS) + (OBJ_DIM - OFF_GRASPED);
/// Object-independent part: body, Δbody.
pub const N_SHARED: usize = 2 * BODY_DIM;

/// Does every state have zero Δ one-hot and Δ RGB blocks (so the packed path is exact)?
pub fn zero_blocks_are_zero(states: &[f32]) -> bool {
    states.chunks_exact(STATE_DIM).all(|s| {
        (0..N_OBJECTS).all(|i| {
            let d = &s[OBS_DIM + obj_offset(i)..OBS_DIM + obj_offset(i) + OBJ_DIM];
            d[..N_TYPES].iter().all(|&v| v == 0.0)
                && d[OFF_RGB..OFF_GRASPED].iter().all(|&v| v == 0.0)
        })
    })
}

/// Is every object's type block (the first [`N_TYPES`] of its features) exactly one-hot, in
/// every state? Always true of Playground states; the learner's host kernels then read the
/// block as a row index ([`split_types`]) instead of multiplying by it.
pub fn types_are_one_hot(states: &[f32]) -> bool {
    states.chunks_exact(STATE_DIM).all(|s| {
        (0..N_OBJECTS).all(|i| {
            let mut ones = 0;
            for &v in &s[obj_offset(i)..obj_offset(i) + N_TYPES] {
                if v == 1.0 {
                    ones += 1;
                } else if v != 0.0 {
                    return false;
                }
            }
            ones == 1
        })
    })
}

/// Packed object columns `[R, 43]` ([`pack_states`]) → (each row's type index, the other
/// [`N_OBJ_COLS`] − [`N_TYPES`] columns `[R, 11]`), or None when a row's type block is not
/// exactly one-hot. The type block comes first in the packed columns.
pub fn split_types(obj: &[f32]) -> Option<(Vec<u32>, Vec<f32>)> {
    let rows = obj.len() / N_OBJ_COLS;
    let mut types = Vec::with_capacity(rows);
    let mut dense = Vec::with_capacity(rows * (N_OBJ_COLS - N_TYPES));
    for row in obj.chunks_exact(N_OBJ_COLS) {
        let (t, rest) = row.split_at(N_TYPES);
        let hot = t.iter().position(|&v| v == 1.0)?;
        let others_zero = t.iter().enumerate().all(|(j, &v)| j == hot || v == 0.0);
        if !others_zero {
            return None;
        }
        types.push(hot as u32);
        dense.extend_from_slice(rest);
    }
    Some((types, dense))
}

/// Row-major `[B, 240]` states → (body/Δbody `[B, 6]`, per-object columns `[B·3, 43]`).
pub fn pack_states(states: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let b = states.len() / STATE_DIM;
    let mut shared = Vec::with_capacity(b * N_SHARED);
    let mut obj = Vec::with_capacity(b * N_OBJECTS * N_OBJ_COLS);
    for s in states.chunks_exact(STATE_DIM) {
        shared.extend_from_slice(&s[0..BODY_DIM]);
        shared.extend_from_slice(&s[OBS_DIM..OBS_DIM + BODY_DIM]);
        for i in 0..N_OBJECTS {
            let o = obj_offset(i);
            obj.extend_from_slice(&s[o..o + OBJ_DIM]);
            let d = OBS_DIM + o;
            obj.extend_from_slice(&s[d + OFF_POS..d + OFF_RGB]);
            obj.extend_from_slice(&s[d + OFF_GRASPED..d + OBJ_DIM]);
        }
    }
    (shared, obj)
}

/// Packed inputs on a device: body/Δbody `[B, 6]`, per-object columns `[B·3, 43]`, goals `[B, 100]`.
#[derive(Clone, Debug)]
pub struct Packed {
    /// Body and Δbody.
    pub shared: Tensor<2>,
    /// Object i's 39 features, Δpos, Δsize, Δgrasped.
    pub obj: Tensor<2>,
    /// Goal embeddings.
    pub goals: Tensor<2>,
}

/// Columns `ranges` of `w` (`[r, c]`), concatenated in order.
fn cols(w: &Tensor<2>, ranges: &[Range<usize>]) -> Tensor<2> {
    let [r, _] = w.dims();
    Tensor::cat(
        ranges
            .iter()
            .map(|c| w.clone().slice([0..r, c.clone()]))
            .collect(),
        1,
    )
}

/// Rows `ranges` of `w` (`[r, c]`), concatenated in order.
fn rows(w: &Tensor<2>, ranges: &[Range<usize>]) -> Tensor<2> {
    let [_, c] = w.dims();
    Tensor::cat(
        ranges
            .iter()
            .map(|r| w.clone().slice([r.clone(), 0..c]))
            .collect(),
        0,
    )
}

/// Entries `ranges` of `v`, concatenated in order.
fn elems(v: &Tensor<1>, ranges: &[Range<usize>]) -> Tensor<1> {
    Tensor::cat(
        ranges
            .iter()
            .map(|r| v.clone().slice([r.clone()]))
            .collect(),
        0,
    )
}

fn weight(l: &Linear) -> Tensor<2> {
    l.weight.val()
}

fn bias(l: &Linear) -> Tensor<1> {
    l.bias.as_ref().expect("IMAGINE layers have biases").val()
}

/// The layers of the shared per-object body of an MA network.
pub struct Trunk<'a> {
    /// Attention cast (goal → per-column gate).
    pub cast: &'a Linear,
    /// Per-object first layer.
    pub obj_l1: &'a Linear,
    /// Per-object second layer.
    pub obj_l2: &'a Linear,
}

impl Trunk<'_> {
    /// The packed MA body shared by actor and critic, from the gated input to the sum over
    /// objects: `ranges` are the non-zero input columns, the first `n_shared` of them
    /// object-independent (`shared` `[B, n_shared]`); `obj` `[B·3, n_obj]` → `[B, width]`.
    pub fn forward(
        &self,
        ranges: &[Range<usize>],
        n_shared: usize,
        shared: Tensor<2>,
        obj: &Tensor<2>,
        goals: &Tensor<2>,
    ) -> Tensor<2> {
        let [b, _] = goals.dims();
        let n_in: usize = ranges.iter().map(|r| r.len()).sum();
        let n_obj = n_in - n_shared;
        // Attention restricted to the non-zero columns: [B, n_in].
        let att = sigmoid(
            goals.clone().matmul(cols(&weight(self.cast), ranges))
                + elems(&bias(self.cast), ranges).unsqueeze_dim(0),
        );
        let att_s = att.clone().slice([0..b, 0..n_shared]);
        let att_o = att.slice([0..b, n_shared..n_in]).unsqueeze_dim::<3>(1); // [B,1,n_obj]
        let w1 = rows(&weight(self.obj_l1), ranges); // [n_in, H]
        let [_, h] = w1.dims();
        let w1s = w1.clone().slice([0..n_shared, 0..h]);
        let w1o = w1.slice([n_shared..n_in, 0..h]);
        // Object-independent part once per sample, per-object part once per (sample, object).
        let s = (shared * att_s).matmul(w1s) + bias(self.obj_l1).unsqueeze_dim(0); // [B,H]
        let o = (obj.clone().reshape([b, N_OBJECTS, n_obj]) * att_o)
            .reshape([b * N_OBJECTS, n_obj])
            .matmul(w1o); // [B*3,H]
        let h1 = relu(o.reshape([b, N_OBJECTS, h]) + s.unsqueeze_dim::<3>(1))
            .reshape([b * N_OBJECTS, h]);
        let h2 = relu(self.obj_l2.forward(h1));
        let [_, w] = h2.dims();
        h2.reshape([b, N_OBJECTS, w]).sum_dim(1).squeeze_dim::<2>(1) // [B, w]
    }
}

/// The critic's packed column ranges: its input is [84 per-object columns, action 3] and the
/// action is shared by the objects, so it joins body/Δbody in the shared part.
pub fn critic_ranges() -> [Range<usize>; 5] {
    let a0 = OBJ_INPUT_DIM;
    [
        0..N_SHARED,
        a0..a0 + ACTION_DIM,
        N_SHARED..ACTOR_COLS[0].end,
        ACTOR_COLS[1].clone(),
        ACTOR_COLS[2].clone(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two states whose objects have types 3, 0, 31 and 7, 7, 12, other entries 0.25 · column.
    fn states() -> Vec<f32> {
        let mut s = vec![0.0; 2 * STATE_DIM];
        for (row, types) in s.chunks_exact_mut(STATE_DIM).zip([[3, 0, 31], [7, 7, 12]]) {
            for (j, v) in row.iter_mut().enumerate() {
                *v = 0.25 * j as f32;
            }
            for (i, t) in types.into_iter().enumerate() {
                let o = obj_offset(i);
                row[o..o + N_TYPES].fill(0.0);
                row[o + t] = 1.0;
                let d = OBS_DIM + o;
                row[d..d + N_TYPES].fill(0.0);
                row[d + OFF_RGB..d + OFF_GRASPED].fill(0.0);
            }
        }
        s
    }

    #[test]
    fn split_types_reads_the_one_hot_block_as_an_index() {
        let s = states();
        assert!(types_are_one_hot(&s) && zero_blocks_are_zero(&s));
        let (_, obj) = pack_states(&s);
        let (types, dense) = split_types(&obj).expect("one-hot");
        assert_eq!(types, [3, 0, 31, 7, 7, 12]);
        let rest: Vec<f32> = obj
            .chunks_exact(N_OBJ_COLS)
            .flat_map(|r| r[N_TYPES..].to_vec())
            .collect();
        assert_eq!(dense, rest);
    }

    #[test]
    fn blocks_that_are_not_one_hot_are_refused() {
        let o = obj_offset(2);
        for (what, change) in [("two types", 1.0f32), ("a fraction", 0.5), ("no type", 0.0)] {
            let mut s = states();
            // Object 2 of the second state has type 12.
            let t = STATE_DIM + o;
            if change == 0.0 {
                s[t + 12] = 0.0;
            } else {
                s[t + 4] = change;
            }
            assert!(!types_are_one_hot(&s), "{what}");
            let (_, obj) = pack_states(&s);
            assert!(split_types(&obj).is_none(), "{what}");
        }
    }
}

//! Per-object inputs (spec §6 notation): x_i = [body(3), Δbody(3), obj_i(39), Δobj_i(39)] = 84.

use burn::prelude::*;

use imagine_env::playground::{BODY_DIM, N_OBJECTS, OBJ_DIM, OBS_DIM, STATE_DIM, obj_offset};

/// Width of one object's input x_i.
pub const OBJ_INPUT_DIM: usize = 2 * BODY_DIM + 2 * OBJ_DIM;

/// `[B, 240]` states → `[B, 3, 84]` per-object inputs (four slices and one concatenation).
pub fn object_inputs(states: Tensor<2>) -> Tensor<3> {
    let [b, d] = states.dims();
    assert_eq!(d, STATE_DIM, "states must be [B, {STATE_DIM}]");
    let n = N_OBJECTS;
    let body = states.clone().slice([0..b, 0..BODY_DIM]); // [B,3]
    let dbody = states.clone().slice([0..b, OBS_DIM..OBS_DIM + BODY_DIM]); // [B,3]
    let body = Tensor::cat(vec![body, dbody], 1) // [B,6]
        .unsqueeze_dim::<3>(1)
        .expand([b, n, 2 * BODY_DIM]); // [B,3,6]
    let objs = states
        .clone()
        .slice([0..b, BODY_DIM..OBS_DIM])
        .reshape([b, n, OBJ_DIM]); // [B,3,39]
    let dobjs = states
        .slice([0..b, OBS_DIM + BODY_DIM..STATE_DIM])
        .reshape([b, n, OBJ_DIM]); // [B,3,39]
    Tensor::cat(vec![body, objs, dobjs], 2) // [B,3,84]
}

/// Host-side version of [`object_inputs`]: row-major `[B, 240]` → row-major `[B, 3, 84]`.
pub fn object_inputs_host(states: &[f32]) -> Vec<f32> {
    assert_eq!(
        states.len() % STATE_DIM,
        0,
        "states must be a multiple of {STATE_DIM}"
    );
    let b = states.len() / STATE_DIM;
    let mut out = Vec::with_capacity(b * N_OBJECTS * OBJ_INPUT_DIM);
    for s in states.chunks_exact(STATE_DIM) {
        for i in 0..N_OBJECTS {
            let o = obj_offset(i);
            out.extend_from_slice(&s[0..BODY_DIM]);
            out.extend_from_slice(&s[OBS_DIM..OBS_DIM + BODY_DIM]);
            out.extend_from_slice(&s[o..o + OBJ_DIM]);
            out.extend_from_slice(&s[OBS_DIM + o..OBS_DIM + o + OBJ_DIM]);
        }
    }
    out
}

/// Row-major `[B, 240]` host states → a `[B, 240]` tensor on `device`.
pub fn states_tensor(states: &[f32], device: &Device) -> Tensor<2> {
    assert_eq!(
        states.len() % STATE_DIM,
        0,
        "states must be a multiple of {STATE_DIM}"
    );
    let b = states.len() / STATE_DIM;
    Tensor::from_data(TensorData::new(states.to_vec(), [b, STATE_DIM]), device)
}

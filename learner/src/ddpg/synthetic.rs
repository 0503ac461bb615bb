//! Synthetic transitions for the DDPG tests and benchmark: uniform values in [−1, 1], with a
//! one-hot type block per object and the Δ one-hot and Δ RGB blocks zero, as in real
//! Playground states (so the fast input paths apply).

use imagine_common::nets::EMBED_DIM;
use imagine_env::grammar::N_TYPES;
use imagine_env::playground::{
    ACTION_DIM, N_OBJECTS, OBS_DIM, OFF_GRASPED, OFF_RGB, STATE_DIM, obj_offset,
};
use imagine_env::rng::Rng;

use super::Batch;

/// Host-side owned transitions of one logical worker, for building [`Batch`]es.
#[derive(Clone)]
pub struct OwnedBatch {
    /// s_t, n × 240.
    pub s: Vec<f32>,
    /// a_t, n × 3.
    pub a: Vec<f32>,
    /// r_t ∈ {0, −1}, n.
    pub r: Vec<f32>,
    /// s_{t+1}, n × 240.
    pub s2: Vec<f32>,
    /// Goal embeddings, n × 100.
    pub g: Vec<f32>,
}

fn uniform(n: usize, rng: &mut Rng) -> Vec<f32> {
    (0..n).map(|_| rng.range(-1.0, 1.0) as f32).collect()
}

fn states(n: usize, rng: &mut Rng) -> Vec<f32> {
    let mut s = uniform(n * STATE_DIM, rng);
    for row in s.chunks_exact_mut(STATE_DIM) {
        for i in 0..N_OBJECTS {
            let o = obj_offset(i);
            let t = rng.below(N_TYPES);
            row[o..o + N_TYPES].fill(0.0);
            row[o + t] = 1.0;
            let d = OBS_DIM + o;
            row[d..d + N_TYPES].fill(0.0);
            row[d + OFF_RGB..d + OFF_GRASPED].fill(0.0);
        }
    }
    s
}

impl OwnedBatch {
    /// `n` random transitions.
    pub fn random(n: usize, rng: &mut Rng) -> OwnedBatch {
        OwnedBatch {
            s: states(n, rng),
            a: uniform(n * ACTION_DIM, rng),
            r: (0..n)
                .map(|_| if rng.bernoulli(0.5) { 0.0 } else { -1.0 })
                .collect(),
            s2: states(n, rng),
            g: uniform(n * EMBED_DIM, rng),
        }
    }

    /// Borrow as a [`Batch`].
    pub fn batch(&self) -> Batch<'_> {
        Batch {
            states: &self.s,
            actions: &self.a,
            rewards: &self.r,
            next_states: &self.s2,
            goals: &self.g,
        }
    }
}

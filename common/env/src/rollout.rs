//! Batched rollouts: many episodes stepped in lock-step, one batched policy forward per step,
//! with the code's exploration when asked (Gaussian noise 0.2 on every action dimension, then
//! with probability 0.3 a uniform random action; the noisy action is stored unclipped and the
//! environment clips it). Used by the actors for training and evaluation episodes and by the
//! evaluation harness.

use crate::playground::{
    ACTION_DIM, EPISODE_STEPS, N_OBJECTS, OBS_DIM, Object, Obs, Playground, STATE_DIM,
};
use crate::rng::Rng;
use crate::social_partner::{Descriptions, describe, oracle_success, organise_scene};

/// Exploration noise of a training episode.
#[derive(Clone, Copy, Debug)]
pub struct Noise {
    /// Gaussian std added to each action dimension (code `noise_eps` 0.2).
    pub gaussian: f64,
    /// Per-step probability of a uniform random action (code `random_eps` 0.3).
    pub random: f64,
}

/// One episode to run.
pub struct EpisodeSpec<'a> {
    /// Goal sentence (the oracle judges the final state against it).
    pub goal: &'a str,
    /// Goal embedding the policy gets.
    pub embedding: &'a [f32],
    /// The scene.
    pub scene: [Object; N_OBJECTS],
    /// The noise stream.
    pub rng: Rng,
    /// Exploration, or `None` for a deterministic episode.
    pub noise: Option<Noise>,
}

impl<'a> EpisodeSpec<'a> {
    /// A training or evaluation episode as the actors run it: the social partner organises the
    /// scene for `goal` from `seed`, and the same stream then draws the noise.
    pub fn seeded(goal: &'a str, embedding: &'a [f32], seed: u64, noise: Option<Noise>) -> Self {
        let mut rng = Rng::new(seed);
        let scene = organise_scene(goal, &mut rng);
        EpisodeSpec {
            goal,
            embedding,
            scene,
            rng,
            noise,
        }
    }
}

/// What happened in one episode.
pub struct EpisodeRecord {
    /// o_0 … o_T in f32.
    pub observations: Vec<[f32; OBS_DIM]>,
    /// The actions as stored (noisy, unclipped).
    pub actions: Vec<[f32; ACTION_DIM]>,
    /// The social partner's descriptions of the final state.
    pub descriptions: Descriptions,
    /// Oracle success of the goal on the final state.
    pub success: bool,
    /// A water (food) object touched object 0 (the goal object) at some step.
    pub water_touched: bool,
    /// See `water_touched`.
    pub food_touched: bool,
}

fn to_f32(o: &Obs) -> [f32; OBS_DIM] {
    let mut out = [0.0f32; OBS_DIM];
    for (a, b) in out.iter_mut().zip(o) {
        *a = *b as f32;
    }
    out
}

fn touches(w: &Playground, a: usize, b: usize) -> bool {
    let (oa, ob) = (&w.objects()[a], &w.objects()[b]);
    let dx = oa.pos[0] - ob.pos[0];
    let dy = oa.pos[1] - ob.pos[1];
    (dx * dx + dy * dy).sqrt() < (oa.size + ob.size) / 2.0
}

/// Run the episodes together; `act(states n×240, goals n×d, n) -> n×3` (d: the embedding width, 100).
pub fn run_batch(
    episodes: Vec<EpisodeSpec<'_>>,
    mut act: impl FnMut(&[f32], &[f32], usize) -> Vec<f32>,
) -> Vec<EpisodeRecord> {
    let n = episodes.len();
    let mut worlds: Vec<Playground> = episodes.iter().map(|e| Playground::new(e.scene)).collect();
    let mut episodes = episodes;
    let mut goals = Vec::with_capacity(episodes.iter().map(|e| e.embedding.len()).sum());
    for e in &episodes {
        goals.extend_from_slice(e.embedding);
    }
    let mut records: Vec<EpisodeRecord> = worlds
        .iter()
        .map(|w| EpisodeRecord {
            observations: vec![to_f32(w.initial_observation())],
            actions: Vec::with_capacity(EPISODE_STEPS),
            descriptions: Descriptions::default(),
            success: false,
            water_touched: false,
            food_touched: false,
        })
        .collect();
    let mut states = vec![0.0f32; n * STATE_DIM];
    let mut obs: Obs = [0.0; OBS_DIM];
    for _ in 0..EPISODE_STEPS {
        for (k, w) in worlds.iter().enumerate() {
            w.observe(&mut obs);
            let init = w.initial_observation();
            let s = &mut states[k * STATE_DIM..(k + 1) * STATE_DIM];
            crate::state::write(&obs, init, s, |x| x as f32);
        }
        let actions = act(&states, &goals, n);
        for k in 0..n {
            let mut a = [
                actions[k * 3] as f64,
                actions[k * 3 + 1] as f64,
                actions[k * 3 + 2] as f64,
            ];
            if let Some(noise) = episodes[k].noise {
                let r = &mut episodes[k].rng;
                for x in a.iter_mut() {
                    *x += noise.gaussian * r.normal();
                }
                if r.bernoulli(noise.random) {
                    a = [r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-1.0, 1.0)];
                }
            }
            let w = &mut worlds[k];
            w.step(a);
            w.observe(&mut obs);
            let rec = &mut records[k];
            rec.observations.push(to_f32(&obs));
            rec.actions.push([a[0] as f32, a[1] as f32, a[2] as f32]);
            for j in 1..N_OBJECTS {
                let ty = w.objects()[j].ty;
                if ty.is_supply() && touches(w, 0, j) {
                    if ty.is_water() {
                        rec.water_touched = true;
                    } else {
                        rec.food_touched = true;
                    }
                }
            }
        }
    }
    for (k, w) in worlds.iter().enumerate() {
        let last = w.observation();
        let first = w.initial_observation();
        records[k].descriptions = describe(first, &last).expect("SP-built scenes are describable");
        records[k].success = oracle_success(episodes[k].goal, first, &last).expect("describable");
    }
    records
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_stored_unclipped_and_seeds_fix_everything() {
        let emb = vec![0.0f32; 100];
        let spec = |seed, noise| EpisodeSpec::seeded("Grasp any cat", &emb, seed, noise);
        let noise = Some(Noise {
            gaussian: 0.2,
            random: 0.3,
        });
        let zero = |_: &[f32], _: &[f32], n: usize| vec![0.99f32; n * 3];
        let a = run_batch(vec![spec(1, noise), spec(2, None)], zero);
        let b = run_batch(vec![spec(1, noise)], zero);
        assert_eq!(
            a[0].observations, b[0].observations,
            "same seed, same episode"
        );
        assert_eq!(a[0].actions.len(), 50);
        assert_eq!(a[0].observations.len(), 51);
        assert!(a[0].actions.iter().any(|x| x[0] > 1.0), "stored unclipped");
        assert!(
            a[1].actions.iter().all(|x| *x == [0.99, 0.99, 0.99]),
            "no noise when exploiting"
        );
        let cat = &a[0].observations[0][3..3 + 32];
        assert_eq!(cat[6], 1.0, "the SP put a cat first");
    }
}

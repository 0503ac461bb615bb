//! The full state the networks see (spec §1.8): s_t = [o_t, o_t − o_0], 240 floats, built from
//! the 120-float observation o_t and the episode's first observation o_0. Everything that builds
//! a state calls [`write`], so the layout is stated once.
//!
//! The subtraction happens in the precision of the observations: the environment's f64
//! observations are subtracted in f64 and rounded afterwards, an f32 episode message in f32 —
//! exactly as each caller did before the builder was shared, so no stored value changed.

use std::ops::Sub;

use crate::playground::{MOVING, N_MOVING, OBS_DIM, Obs, STATE_DIM};

/// Write s = [o, o − o0] into `out[..240]`, converting each entry with `cast` after the
/// subtraction.
pub fn write<T, U>(o: &[T], o0: &[T], out: &mut [U], cast: impl Fn(T) -> U)
where
    T: Copy + Sub<Output = T>,
{
    assert!(
        o.len() == OBS_DIM && o0.len() == OBS_DIM && out.len() >= STATE_DIM,
        "a state is [o, o − o0]: o and o0 have {OBS_DIM} entries, the output {STATE_DIM}"
    );
    for k in 0..OBS_DIM {
        out[k] = cast(o[k]);
        out[OBS_DIM + k] = cast(o[k] - o0[k]);
    }
}

/// Bring a state that [`write`] wrote earlier in the episode up to o_t, given only the entries a
/// step can change (`moving[j]` is o_t at [`MOVING`]`[j]`, from
/// [`crate::playground::Playground::observe_moving`]): the same values [`write`] would give, at a
/// sixteenth of the writes (`updating_the_moving_entries_equals_writing_the_whole_state`).
#[inline]
pub fn update_moving<U>(
    moving: &[f64; N_MOVING],
    o0: &Obs,
    out: &mut [U],
    cast: impl Fn(f64) -> U,
) {
    assert!(out.len() >= STATE_DIM, "a state has {STATE_DIM} entries");
    for (j, &k) in MOVING.iter().enumerate() {
        out[k] = cast(moving[j]);
        out[OBS_DIM + k] = cast(moving[j] - o0[k]);
    }
}

/// s_T of an episode given as f32 observations o_0 … o_T: the state the reward function scores.
pub fn final_state(observations: &[[f32; OBS_DIM]]) -> [f32; STATE_DIM] {
    let mut s = [0.0f32; STATE_DIM];
    let first = observations.first().expect("an episode has o_0");
    let last = observations.last().expect("an episode has o_0");
    write(last, first, &mut s, |x| x);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_second_half_is_the_difference_to_the_first_observation() {
        let o0: Vec<f64> = (0..OBS_DIM).map(|k| k as f64 * 0.1).collect();
        let o: Vec<f64> = (0..OBS_DIM).map(|k| k as f64 * 0.3 + 1e-9).collect();
        let mut s = [0.0f32; STATE_DIM];
        write(&o, &o0, &mut s, |x| x as f32);
        for k in 0..OBS_DIM {
            assert_eq!(s[k], o[k] as f32);
            // Rounded after the f64 subtraction, not subtracted after rounding.
            assert_eq!(s[OBS_DIM + k], (o[k] - o0[k]) as f32);
        }
        let obs = [[1.0f32; OBS_DIM], [0.5f32; OBS_DIM], [3.0f32; OBS_DIM]];
        let s = final_state(&obs);
        assert!(s[..OBS_DIM].iter().all(|&v| v == 3.0));
        assert!(s[OBS_DIM..].iter().all(|&v| v == 2.0));
    }

    #[test]
    fn updating_the_moving_entries_equals_writing_the_whole_state() {
        use crate::playground::Playground;
        use crate::rng::Rng;
        use crate::social_partner::organise_scene;
        let goals = crate::grammar::catalog().train();
        let mut rng = Rng::new(3);
        let (mut whole, mut updated) = ([0.0f32; STATE_DIM], [0.0f32; STATE_DIM]);
        let mut moving = [0.0; N_MOVING];
        let mut changed = 0;
        for (e, goal) in goals.iter().enumerate().take(60) {
            let mut pg = Playground::new(organise_scene(goal, &mut rng));
            let o0 = *pg.initial_observation();
            write(&o0, &o0, &mut updated, |x| x as f32);
            for t in 0..50 {
                // Grasp object 0 and carry it onto object 1 (growth), or wander.
                let to = pg.objects()[if t < 20 { 0 } else { 1 }].pos;
                let a = pg.agent();
                pg.step(if e % 2 == 0 {
                    [(to[0] - a[0]) * 7.0, (to[1] - a[1]) * 7.0, 1.0]
                } else {
                    [
                        rng.range(-1.0, 1.0),
                        rng.range(-1.0, 1.0),
                        rng.range(-1.0, 1.0),
                    ]
                });
                write(&pg.observation(), &o0, &mut whole, |x| x as f32);
                pg.observe_moving(&mut moving);
                update_moving(&moving, &o0, &mut updated, |x| x as f32);
                assert_eq!(
                    whole.map(f32::to_bits),
                    updated.map(f32::to_bits),
                    "episode {e}, step {t}"
                );
                changed += MOVING
                    .iter()
                    .filter(|&&k| whole[OBS_DIM + k] != 0.0)
                    .count();
            }
        }
        assert!(
            changed > 10_000,
            "the episodes move things ({changed} changed entries)"
        );
    }
}

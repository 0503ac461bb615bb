//! A scripted exploration policy for collecting reward-function data offline.
//!
//! The paper trained its offline reward function on trajectories of a pretrained policy. We have
//! no such policy at this stage, so each episode follows one of a few plans chosen at random,
//! with action noise, in a scene the social partner organised for a random train goal: go to a
//! point and stay, grasp an object and carry it somewhere (released or not), bring a supply to
//! another object (living thing or furniture), bring a living thing onto a supply, or act at
//! random. This gives every kind of outcome the descriptions cover.

use imagine_env::grammar::catalog;
use imagine_env::playground::{
    EPISODE_STEPS, N_OBJECTS, OBS_DIM, OFF_POS, Obs, Playground, obj_offset,
};
use imagine_env::rng::Rng;
use imagine_env::social_partner::organise_scene;

/// What the scripted agent tries in one episode.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Plan {
    Go([f64; 2]),
    Carry {
        object: usize,
        to: [f64; 2],
        release: bool,
    },
    Bring {
        object: usize,
        onto: usize,
        release: bool,
    },
    Random,
}

/// One recorded episode: o_0 … o_T.
pub struct Episode {
    /// The observations, 51 of them.
    pub observations: Vec<Obs>,
}

fn toward(from: [f64; 2], to: [f64; 2], rng: &mut Rng, noise: f64) -> [f64; 2] {
    let mut a = |d: f64| (d / 0.15 + noise * rng.normal()).clamp(-1.0, 1.0);
    [a(to[0] - from[0]), a(to[1] - from[1])]
}

fn pos_of(o: &Obs, i: usize) -> [f64; 2] {
    let b = obj_offset(i) + OFF_POS;
    [o[b], o[b + 1]]
}

fn pick_plan(pg: &Playground, rng: &mut Rng) -> Plan {
    let objs = pg.objects();
    let point = |rng: &mut Rng| [rng.range(-1.2, 1.2), rng.range(-1.2, 1.2)];
    match rng.below(10) {
        0 | 1 => Plan::Go(point(rng)),
        2 | 3 => Plan::Carry {
            object: rng.below(N_OBJECTS),
            to: point(rng),
            release: rng.bernoulli(0.4),
        },
        4..=7 => {
            // Prefer bringing a supply to another object; else a living thing onto a supply.
            let supplies: Vec<usize> = (0..N_OBJECTS).filter(|&i| objs[i].ty.is_supply()).collect();
            if supplies.is_empty() {
                let a = rng.below(N_OBJECTS);
                let b = (a + 1 + rng.below(N_OBJECTS - 1)) % N_OBJECTS;
                return Plan::Bring {
                    object: a,
                    onto: b,
                    release: rng.bernoulli(0.5),
                };
            }
            let s = *rng.choose(&supplies);
            let others: Vec<usize> = (0..N_OBJECTS).filter(|&i| i != s).collect();
            let o = *rng.choose(&others);
            if rng.bernoulli(0.7) {
                Plan::Bring {
                    object: s,
                    onto: o,
                    release: rng.bernoulli(0.5),
                }
            } else {
                Plan::Bring {
                    object: o,
                    onto: s,
                    release: rng.bernoulli(0.5),
                }
            }
        }
        _ => Plan::Random,
    }
}

/// Run one scripted episode in a scene organised for a random train goal.
pub fn scripted_episode(rng: &mut Rng) -> Episode {
    let goals = catalog().train();
    let goal = &goals[rng.below(goals.len())];
    let mut pg = Playground::new(organise_scene(goal, rng));
    let plan = pick_plan(&pg, rng);
    let noise = rng.range(0.0, 0.6);
    let stop_at = rng.below(EPISODE_STEPS + 1).max(10); // the plan may end early, then idle
    let mut observations = Vec::with_capacity(EPISODE_STEPS + 1);
    let mut o = [0.0; OBS_DIM];
    pg.observe(&mut o);
    observations.push(o);
    let mut phase_grabbed = false;
    for t in 0..EPISODE_STEPS {
        let agent = [o[0], o[1]];
        let a: [f64; 3] = if t >= stop_at {
            [0.3 * rng.normal(), 0.3 * rng.normal(), o[2]]
        } else {
            match plan {
                Plan::Go(p) => {
                    let m = toward(agent, p, rng, noise);
                    [m[0], m[1], rng.range(-1.0, 1.0)]
                }
                Plan::Carry {
                    object, release, ..
                }
                | Plan::Bring {
                    object, release, ..
                } if !phase_grabbed || pg.objects()[object].grasped => {
                    // First reach the object with the gripper closed, then move it to its
                    // destination; a dropped object ends the plan (random actions after).
                    let held = pg.objects()[object].grasped;
                    phase_grabbed |= held;
                    let target = match (held, plan) {
                        (false, _) => pos_of(&o, object),
                        (true, Plan::Carry { to, .. }) => to,
                        (true, Plan::Bring { onto, .. }) => pos_of(&o, onto),
                        _ => unreachable!("only carry plans reach here"),
                    };
                    let m = toward(agent, target, rng, noise);
                    let arrived = held
                        && (target[0] - agent[0]).abs() < 0.05
                        && (target[1] - agent[1]).abs() < 0.05;
                    [m[0], m[1], if arrived && release { -1.0 } else { 1.0 }]
                }
                Plan::Random | Plan::Carry { .. } | Plan::Bring { .. } => [
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ],
            }
        };
        pg.step(a);
        pg.observe(&mut o);
        observations.push(o);
    }
    Episode { observations }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imagine_env::grammar::{Split, catalog};
    use imagine_env::social_partner::describe;

    #[test]
    fn scripted_episodes_reach_every_kind_of_outcome() {
        let mut rng = Rng::new(0);
        let c = catalog();
        let (mut go, mut grasp, mut grow_animal, mut grow_plant, mut extra) = (0, 0, 0, 0, 0);
        let mut train_seen = std::collections::HashSet::new();
        let n = 3000;
        for _ in 0..n {
            let e = scripted_episode(&mut rng);
            assert_eq!(e.observations.len(), 51);
            let d = describe(&e.observations[0], e.observations.last().unwrap()).unwrap();
            let s: Vec<&str> = d.as_slice().iter().map(|&id| c.text(id)).collect();
            go += s.iter().any(|x| x.starts_with("Go ")) as usize;
            grasp += s.iter().any(|x| x.starts_with("Grasp ")) as usize;
            grow_animal += s.contains(&"Grow any animal") as usize;
            grow_plant += s.contains(&"Grow any plant") as usize;
            extra += (d.of_split(Split::Extra).count() > 0) as usize;
            train_seen.extend(d.of_split(Split::Train));
        }
        let p = |k: usize| k as f64 / n as f64;
        eprintln!(
            "go {} grasp {} grow-animal {} grow-plant {} extra {} train goals {}",
            p(go),
            p(grasp),
            p(grow_animal),
            p(grow_plant),
            p(extra),
            train_seen.len()
        );
        assert!(p(go) > 0.9);
        assert!(p(grasp) > 0.2, "grasp {}", p(grasp));
        assert!(p(grow_animal) > 0.05, "grow animal {}", p(grow_animal));
        assert!(p(grow_plant) > 0.03, "grow plant {}", p(grow_plant));
        assert!(p(extra) > 0.02, "supply on furniture {}", p(extra));
        assert!(
            train_seen.len() > 170,
            "train goals reached: {}",
            train_seen.len()
        );
    }
}

//! Tests of the replay shards, the modular buffer, batch sampling and hindsight.

use std::collections::HashSet;

use imagine_common::config::PolicyConfig;
use imagine_common::config::{HindsightConfig, HindsightState, RandomGoalScoring};
use imagine_common::wire::{EMBED_DIM, EpisodeMsg, RANDOM_GOAL};
use imagine_env::playground::{
    ACTION_DIM, EPISODE_STEPS, N_OBJECTS, OBS_DIM, OFF_GRASPED, OFF_POS, OFF_RGB, OFF_SIZE,
    Playground, STATE_DIM, obj_offset, sample_scene,
};
use imagine_env::rng::Rng;

use crate::hindsight::*;
use crate::replay::*;

/// A real Playground episode with noisy random actions (some outside [−1, 1]).
fn played_msg(rng: &mut Rng, goal_id: i32) -> Box<EpisodeMsg> {
    let mut pg = Playground::new(sample_scene(&[], rng));
    let mut m = Box::new(EpisodeMsg::zeroed());
    let mut o = [0.0f64; OBS_DIM];
    pg.observe(&mut o);
    m.observations[0] = o.map(|x| x as f32);
    for t in 0..EPISODE_STEPS {
        let a = [
            rng.range(-1.3, 1.3),
            rng.range(-1.3, 1.3),
            rng.range(-1.3, 1.3),
        ];
        pg.step(a);
        pg.observe(&mut o);
        m.observations[t + 1] = o.map(|x| x as f32);
        m.actions[t] = a.map(|x| x as f32);
    }
    for e in m.goal_embedding.iter_mut() {
        *e = rng.normal() as f32;
    }
    m.goal_id = goal_id;
    m
}

/// A synthetic episode with valid static features and random dynamic ones; agent x of every
/// observation encodes `tag` so tests can recognise it.
fn synthetic_msg(rng: &mut Rng, goal_id: i32, tag: u32) -> Box<EpisodeMsg> {
    let mut m = Box::new(EpisodeMsg::zeroed());
    let types: [usize; N_OBJECTS] = std::array::from_fn(|_| rng.below(32));
    let rgb: [[f32; 3]; N_OBJECTS] =
        std::array::from_fn(|_| std::array::from_fn(|_| rng.uniform() as f32));
    for t in 0..=EPISODE_STEPS {
        let o = &mut m.observations[t];
        o[0] = tag as f32 + 0.001 * t as f32;
        o[1] = rng.range(-1.2, 1.2) as f32;
        o[2] = if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
        for i in 0..N_OBJECTS {
            let b = obj_offset(i);
            o[b + types[i]] = 1.0;
            o[b + OFF_POS] = rng.range(-1.2, 1.2) as f32;
            o[b + OFF_POS + 1] = rng.range(-1.2, 1.2) as f32;
            o[b + OFF_SIZE] = rng.range(0.2, 0.34) as f32;
            o[b + OFF_RGB..b + OFF_RGB + 3].copy_from_slice(&rgb[i]);
            o[b + OFF_GRASPED] = if rng.bernoulli(0.1) { 1.0 } else { -1.0 };
        }
    }
    for t in 0..EPISODE_STEPS {
        m.actions[t] = std::array::from_fn(|_| rng.range(-1.5, 1.5) as f32);
    }
    for (k, e) in m.goal_embedding.iter_mut().enumerate() {
        *e = if k == 0 {
            1000.0 + goal_id as f32
        } else {
            rng.normal() as f32
        };
    }
    m.goal_id = goal_id;
    m
}

fn bits(xs: &[f32]) -> Vec<u32> {
    xs.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn storage_round_trip_is_bit_exact() {
    let mut rng = Rng::new(1);
    let mut shard = ReplayShard::new(8);
    let msgs: Vec<_> = (0..5).map(|g| played_msg(&mut rng, g)).collect();
    for m in &msgs {
        shard.add_episode(m, &[]).unwrap();
    }
    let mut want = [0f32; STATE_DIM];
    let mut got = [0f32; STATE_DIM];
    for (e, m) in msgs.iter().enumerate() {
        let e = e as u64;
        let mut moved = false;
        for t in 0..=EPISODE_STEPS {
            state_from_msg(m, t, &mut want);
            shard.write_state(e, t, &mut got);
            assert_eq!(bits(&want), bits(&got), "episode {e} t {t}");
            moved |= got[OBS_DIM..].iter().any(|&d| d != 0.0);
        }
        assert!(moved, "the Δ half was exercised");
        for t in 0..EPISODE_STEPS {
            assert_eq!(bits(shard.action(e, t)), bits(&m.actions[t]));
        }
        assert_eq!(bits(shard.goal_embedding(e)), bits(&m.goal_embedding));
        assert_eq!(shard.goal_id(e), m.goal_id);
    }
    // Batch materialisation: s_t, a_t, s_{t+1}.
    let refs: Vec<TransitionRef> = (0..20)
        .map(|k| TransitionRef {
            shard: 0,
            episode: (k % 5) as u64,
            t: (k * 7 % 50) as u8,
            goal_id: 0,
            use_stored_embedding: true,
        })
        .collect();
    let shards = [shard];
    let mut s = vec![0f32; refs.len() * STATE_DIM];
    let mut s2 = s.clone();
    let mut a = vec![0f32; refs.len() * ACTION_DIM];
    materialise(&shards, &refs, &mut s, &mut a, &mut s2);
    for (i, r) in refs.iter().enumerate() {
        let m = &msgs[r.episode as usize];
        state_from_msg(m, r.t as usize, &mut want);
        assert_eq!(bits(&s[i * STATE_DIM..(i + 1) * STATE_DIM]), bits(&want));
        state_from_msg(m, r.t as usize + 1, &mut want);
        assert_eq!(bits(&s2[i * STATE_DIM..(i + 1) * STATE_DIM]), bits(&want));
        assert_eq!(bits(&a[i * 3..i * 3 + 3]), bits(&m.actions[r.t as usize]));
    }
}

#[test]
fn rejects_episodes_the_compact_format_cannot_hold() {
    let mut rng = Rng::new(2);
    let mut shard = ReplayShard::new(4);
    let zero = EpisodeMsg::zeroed();
    assert_eq!(
        shard.add_episode(&zero, &[]),
        Err(ReplayError::NotOneHot { t: 0, object: 0 })
    );
    let mut m = played_msg(&mut rng, 0);
    m.observations[7][obj_offset(1) + OFF_RGB] += 0.25;
    assert_eq!(
        shard.add_episode(&m, &[]),
        Err(ReplayError::StaticChanged { t: 7, object: 1 })
    );
    assert!(shard.is_empty());
}

#[test]
fn fifo_eviction_cleans_the_goal_lists() {
    let mut rng = Rng::new(3);
    let cap = 5;
    let mut shard = ReplayShard::new(cap);
    let msgs: Vec<_> = (0..12)
        .map(|e| synthetic_msg(&mut rng, e % 3, e as u32))
        .collect();
    // Episode e reaches goal e % 4, goal 7 twice when e is even (duplicates kept).
    let reached = |e: usize| -> Vec<u32> {
        let mut r = vec![(e % 4) as u32];
        if e.is_multiple_of(2) {
            r.extend([7, 7]);
        }
        r
    };
    for (e, m) in msgs.iter().enumerate() {
        assert_eq!(shard.add_episode(m, &reached(e)).unwrap(), e as u64);
        assert_eq!(shard.len(), (e + 1).min(cap));
        let oldest = shard.oldest();
        for g in 0..8u32 {
            let list: Vec<u64> = shard.goal_list(g).collect();
            let mut expect = vec![];
            for ep in oldest as usize..=e {
                for &x in &reached(ep) {
                    if x == g {
                        expect.push(ep as u64);
                    }
                }
            }
            assert_eq!(list, expect, "goal {g} after episode {e}");
        }
    }
    assert_eq!(shard.oldest(), 7);
    assert!(!shard.contains(6) && shard.contains(7) && shard.contains(11) && !shard.contains(12));
    assert_eq!(shard.non_empty_goals(), vec![0, 1, 2, 3, 7]);
    // Overwritten slots hold the new episodes.
    let mut want = [0f32; STATE_DIM];
    let mut got = [0f32; STATE_DIM];
    for e in 7..12u64 {
        for t in [0, 13, 50] {
            state_from_msg(&msgs[e as usize], t, &mut want);
            shard.write_state(e, t, &mut got);
            assert_eq!(bits(&want), bits(&got));
        }
        assert_eq!(shard.goal_id(e), (e % 3) as i32);
    }
    // Sampling only returns held episodes.
    let mut r = Rng::new(4);
    for tr in shard.sample(0, 256, &mut r) {
        assert!(shard.contains(tr.episode));
    }
}

#[test]
fn serialisation_round_trip() {
    let mut rng = Rng::new(5);
    let mut shard = ReplayShard::new(6);
    for e in 0..9u32 {
        let m = synthetic_msg(&mut rng, e as i32 - 1, e);
        shard.add_episode(&m, &[e % 3, 5, 5]).unwrap();
    }
    let bytes = shard.to_bytes();
    let back = ReplayShard::from_bytes(&bytes).unwrap();
    assert_eq!(back, shard);
    let mut s1 = [0f32; STATE_DIM];
    let mut s2 = [0f32; STATE_DIM];
    for e in 3..9 {
        shard.write_state(e, 20, &mut s1);
        back.write_state(e, 20, &mut s2);
        assert_eq!(bits(&s1), bits(&s2));
    }
    // The restored shard goes on identically.
    let (mut a, mut b) = (shard.clone(), back);
    let m = synthetic_msg(&mut rng, 2, 99);
    a.add_episode(&m, &[1]).unwrap();
    b.add_episode(&m, &[1]).unwrap();
    assert_eq!(a, b);
    assert_eq!(
        a.sample(0, 256, &mut Rng::new(9)),
        b.sample(0, 256, &mut Rng::new(9))
    );
    // Corruption and truncation are rejected.
    let mut bad = bytes.clone();
    bad[100] ^= 1;
    assert!(ReplayShard::from_bytes(&bad).is_err());
    assert!(ReplayShard::from_bytes(&bytes[..bytes.len() - 1]).is_err());
    assert!(
        ReplayShard::from_bytes(&ReplayShard::new(3).to_bytes())
            .unwrap()
            .is_empty()
    );
}

#[test]
fn sampling_is_uniform_over_goal_lists() {
    let mut rng = Rng::new(6);
    let mut shard = ReplayShard::new(200);
    // Episode 0 alone under goal 3; episodes 1..=100 under goal 8; episodes 101..=120 nowhere.
    shard
        .add_episode(&synthetic_msg(&mut rng, 0, 0), &[3])
        .unwrap();
    for e in 1..=100 {
        shard
            .add_episode(&synthetic_msg(&mut rng, 1, e), &[8])
            .unwrap();
    }
    for e in 101..=120 {
        shard
            .add_episode(&synthetic_msg(&mut rng, 2, e), &[])
            .unwrap();
    }
    let mut r = Rng::new(7);
    let (mut lone, mut total) = (0usize, 0usize);
    let mut t_counts = [0usize; EPISODE_STEPS];
    let mut seen = HashSet::new();
    for _ in 0..200 {
        let b = shard.sample(2, PolicyConfig::default().batch_per_worker, &mut r);
        assert_eq!(b.len(), PolicyConfig::default().batch_per_worker);
        for tr in &b {
            assert_eq!(tr.shard, 2);
            assert!(
                tr.episode <= 100,
                "episode {} is listed nowhere",
                tr.episode
            );
            assert!(tr.use_stored_embedding);
            assert_eq!(tr.goal_id, shard.goal_id(tr.episode));
            lone += (tr.episode == 0) as usize;
            total += 1;
            t_counts[tr.t as usize] += 1;
            seen.insert(tr.episode);
        }
    }
    let p = lone as f64 / total as f64;
    // 51,200 picks: the standard error of p is 0.0022.
    assert!((p - 0.5).abs() < 0.015, "goal with 1 episode got {p}");
    assert_eq!(seen.len(), 101, "every listed episode is reachable");
    let mean_t = total as f64 / EPISODE_STEPS as f64;
    assert!(
        t_counts
            .iter()
            .all(|&c| (c as f64 - mean_t).abs() < 0.15 * mean_t)
    );

    // All lists empty: uniform over the held episodes.
    let mut empty = ReplayShard::new(10);
    for e in 0..25 {
        empty
            .add_episode(&synthetic_msg(&mut rng, 0, e), &[])
            .unwrap();
    }
    let mut counts = [0usize; 25];
    for _ in 0..100 {
        for tr in empty.sample(0, PolicyConfig::default().batch_per_worker, &mut r) {
            counts[tr.episode as usize] += 1;
        }
    }
    assert!(counts[..15].iter().all(|&c| c == 0));
    assert!(
        counts[15..]
            .iter()
            .all(|&c| (c as f64 - 2560.0).abs() < 300.0),
        "{counts:?}"
    );
    assert!(
        ReplayShard::new(4)
            .sample(0, PolicyConfig::default().batch_per_worker, &mut r)
            .is_empty()
    );
}

// ---------------------------------------------------------------------------------------------
// Hindsight

/// Goal embeddings whose first entry is the goal id.
fn embeddings(n: usize, rng: &mut Rng) -> Vec<Vec<f32>> {
    (0..n)
        .map(|g| {
            (0..EMBED_DIM)
                .map(|k| {
                    if k == 0 {
                        g as f32
                    } else {
                        rng.normal() as f32
                    }
                })
                .collect()
        })
        .collect()
}

/// A deterministic pseudo-random verdict on (state, goal embedding), true with probability
/// `num / 1000`.
fn verdict(state: &[f32], goal: &[f32], num: u64) -> bool {
    let mut h: u64 = 0x9E37_79B9_7F4A_7C15;
    for &x in state.iter().chain(goal) {
        h = (h ^ x.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h ^= h >> 29;
    h % 1000 < num
}

struct Fixture {
    shards: Vec<ReplayShard>,
    emb: Vec<Vec<f32>>,
    imagined: Vec<bool>,
}

impl Fixture {
    fn new(n_known: usize, n_imagined: usize, seed: u64) -> Fixture {
        let mut rng = Rng::new(seed);
        let n = n_known + n_imagined;
        let mut shards = vec![ReplayShard::new(100), ReplayShard::new(100)];
        for (s, sh) in shards.iter_mut().enumerate() {
            for e in 0..40u32 {
                let g = if n == 0 {
                    RANDOM_GOAL
                } else {
                    (e as usize % n) as i32
                };
                let m = synthetic_msg(&mut rng, g, 1000 * s as u32 + e);
                let reached: Vec<u32> = if n == 0 {
                    vec![]
                } else {
                    vec![(e as usize % n) as u32]
                };
                sh.add_episode(&m, &reached).unwrap();
            }
        }
        let imagined = (0..n).map(|g| g >= n_known).collect();
        Fixture {
            shards,
            emb: embeddings(n, &mut rng),
            imagined,
        }
    }
    fn memory(&self) -> GoalMemory<'_> {
        GoalMemory::new(
            self.emb.iter().map(|e| e.as_slice()).collect(),
            &self.imagined,
        )
    }
    fn batch(&self, rng: &mut Rng) -> Vec<TransitionRef> {
        // Half from each shard, as two workers' halves would never mix; fine for the test.
        let mut b = self.shards[0].sample(0, 128, rng);
        b.extend(self.shards[1].sample(1, 128, rng));
        b
    }
}

/// A scorer from a verdict function; counts its calls.
fn scripted<'a>(
    calls: &'a mut usize,
    f: impl Fn(&[f32], &[f32]) -> bool + 'a,
) -> impl FnMut(&ScoreQuery, &mut [bool]) + 'a {
    move |q: &ScoreQuery, out: &mut [bool]| {
        *calls += 1;
        assert_eq!(out.len(), q.pairs.len());
        for (o, &(i, j)) in out.iter_mut().zip(&q.pairs) {
            *o = f(q.state(i as usize), q.goal(j as usize));
        }
    }
}

fn check_batch(
    fx: &Fixture,
    batch: &[TransitionRef],
    out: &RelabelledBatch,
    f: &dyn Fn(&[f32], &[f32]) -> bool,
) {
    let n = batch.len();
    assert_eq!(out.transitions.len(), n);
    let cands: HashSet<u32> = out.candidates.iter().copied().collect();
    let mut s = [0f32; STATE_DIM];
    let (mut p, mut ng, mut o) = (0, 0, 0);
    for r in &out.transitions {
        let src = batch[r.batch_index as usize];
        assert_eq!(
            (r.transition.shard, r.transition.episode, r.transition.t),
            (src.shard, src.episode, src.t)
        );
        fx.shards[src.shard as usize].write_state(src.episode, src.t as usize, &mut s);
        match r.label {
            Label::Positive | Label::Negative => {
                let g = r.transition.goal_id as u32;
                assert!(cands.contains(&g), "relabelled goal {g} is a candidate");
                assert!(!r.transition.use_stored_embedding);
                let pos = r.label == Label::Positive;
                assert_eq!(
                    f(&s, &fx.emb[g as usize]),
                    pos,
                    "the scorer agrees with the label"
                );
                assert_eq!(r.reward, if pos { 0.0 } else { -1.0 });
                if pos { p += 1 } else { ng += 1 }
            }
            Label::Original => {
                assert_eq!(r.transition, src);
                assert!(r.reward == 0.0 || r.reward == -1.0);
                o += 1;
            }
        }
    }
    assert_eq!((p, ng, o), (out.n_positive, out.n_negative, out.n_original));
}

#[test]
fn hindsight_positives_negatives_and_rewards() {
    let fx = Fixture::new(60, 20, 10);
    let mem = fx.memory();
    let cfg = HindsightConfig::default();
    let f = |s: &[f32], g: &[f32]| verdict(s, g, 20);
    for seed in 0..6u64 {
        let mut rng = Rng::new(100 + seed);
        let batch = fx.batch(&mut rng);
        let mut calls = 0;
        let out = {
            let mut scorer = scripted(&mut calls, f);
            relabel(
                &fx.shards,
                &batch,
                &mem,
                seed % 2 == 0,
                &cfg,
                &mut scorer,
                &mut rng,
            )
        };
        assert_eq!(calls, 1, "one scorer call per batch");
        assert_eq!(out.candidates.len(), 50);
        // Rows with at least one positive candidate, in batch order.
        let mut s = [0f32; STATE_DIM];
        let with_pos: Vec<usize> = (0..batch.len())
            .filter(|&i| {
                let b = batch[i];
                fx.shards[b.shard as usize].write_state(b.episode, b.t as usize, &mut s);
                out.candidates.iter().any(|&c| f(&s, &fx.emb[c as usize]))
            })
            .collect();
        assert!(
            with_pos.len() > 100 && with_pos.len() < 256,
            "{}",
            with_pos.len()
        );
        assert_eq!(out.n_positive, with_pos.len().min(128));
        let mut pos_idx: Vec<usize> = out
            .transitions
            .iter()
            .filter(|t| t.label == Label::Positive)
            .map(|t| t.batch_index as usize)
            .collect();
        pos_idx.sort();
        assert_eq!(
            pos_idx,
            with_pos[..out.n_positive],
            "greedy scan in batch order"
        );
        assert_eq!(out.n_negative, 256 - out.n_positive, "plenty of negatives");
        assert_eq!(out.n_original, 0);
        assert!((out.positive_ratio() - out.n_positive as f64 / 256.0).abs() < 1e-12);
        check_batch(&fx, &batch, &out, &f);
        // Shuffled: not in construction order (positives first).
        assert!(
            out.transitions[..out.n_positive]
                .iter()
                .any(|t| t.label != Label::Positive)
        );
    }
}

#[test]
fn hindsight_fill_rules_when_negatives_run_out() {
    let fx = Fixture::new(30, 0, 11);
    let mem = fx.memory();
    let cfg = HindsightConfig::default();
    let mut rng = Rng::new(12);
    let batch = fx.batch(&mut rng);

    // Every candidate positive for every transition: 128 positives (rows 0..127), no
    // negatives, then rows 128..255 with their original goal and learned reward (0 here).
    let all = |_: &[f32], _: &[f32]| true;
    let mut calls = 0;
    let out = relabel(
        &fx.shards,
        &batch,
        &mem,
        false,
        &cfg,
        &mut scripted(&mut calls, all),
        &mut rng,
    );
    assert_eq!(
        (out.n_positive, out.n_negative, out.n_original),
        (128, 0, 128)
    );
    let mut orig: Vec<usize> = out
        .transitions
        .iter()
        .filter(|t| t.label == Label::Original)
        .map(|t| t.batch_index as usize)
        .collect();
    orig.sort();
    assert_eq!(orig, (128..256).collect::<Vec<_>>());
    assert!(
        out.transitions
            .iter()
            .filter(|t| t.label == Label::Original)
            .all(|t| t.reward == 0.0 && t.transition.use_stored_embedding)
    );
    check_batch(&fx, &batch, &out, &all);

    // Rows of shard 1 (the second half) accept everything, shard 0 rows nothing except their
    // original goal embedding (a goal row equal to a candidate: same verdict). Positives = 128
    // from shard 1 rows; negatives from shard 0 rows (128), no fill.
    let split = |s: &[f32], _: &[f32]| s[0] >= 1000.0;
    let out = relabel(
        &fx.shards,
        &batch,
        &mem,
        false,
        &cfg,
        &mut scripted(&mut calls, split),
        &mut rng,
    );
    assert_eq!(
        (out.n_positive, out.n_negative, out.n_original),
        (128, 128, 0)
    );
    check_batch(&fx, &batch, &out, &split);

    // Mixed: transitions whose t is even accept everything, odd ones nothing. Positives are the
    // first 128 even rows (or all of them), negatives all odd rows, then the remaining rows,
    // (even rows beyond the cap, all-positive, never negative) fill with their original goals.
    let even_t = |s: &[f32], _: &[f32]| ((s[0] * 1000.0).round() as i64 % 1000) % 2 == 0;
    let out = relabel(
        &fx.shards,
        &batch,
        &mem,
        false,
        &cfg,
        &mut scripted(&mut calls, even_t),
        &mut rng,
    );
    let n_even = batch.iter().filter(|b| b.t % 2 == 0).count();
    assert_eq!(out.n_positive, n_even.min(128));
    assert_eq!(out.n_negative, 256 - n_even);
    assert_eq!(out.n_original, n_even - out.n_positive);
    check_batch(&fx, &batch, &out, &even_t);
    assert_eq!(calls, 3);
}

#[test]
fn hindsight_with_empty_memory_keeps_the_stored_goals() {
    let fx = Fixture::new(0, 0, 13);
    let mem = fx.memory();
    let mut rng = Rng::new(14);
    let batch = fx.batch(&mut rng);
    assert!(batch.iter().all(|b| b.goal_id == RANDOM_GOAL));
    let plan = HindsightPlan::new(
        &fx.shards,
        &batch,
        &mem,
        false,
        &HindsightConfig::default(),
        &mut rng,
    );
    assert!(plan.candidates().is_empty());
    let q = plan.query();
    assert_eq!(q.pairs.len(), 256);
    // Scored with the stored (random) embedding since nothing is cached.
    for (i, &(si, gj)) in q.pairs.iter().enumerate() {
        assert_eq!(si as usize, i);
        let b = batch[i];
        assert_eq!(
            q.goal(gj as usize),
            fx.shards[b.shard as usize].goal_embedding(b.episode)
        );
    }
    let scores: Vec<bool> = (0..256).map(|i| i % 3 == 0).collect();
    let out = plan.finish(&scores, &HindsightConfig::default(), &mut rng);
    assert_eq!(
        (out.n_positive, out.n_negative, out.n_original),
        (0, 0, 256)
    );
    for t in &out.transitions {
        let i = t.batch_index as usize;
        assert_eq!(t.transition, batch[i]);
        assert_eq!(t.reward, if i.is_multiple_of(3) { 0.0 } else { -1.0 });
    }
    let idx: HashSet<u16> = out.transitions.iter().map(|t| t.batch_index).collect();
    assert_eq!(idx.len(), 256);
}

#[test]
fn original_goal_scoring_and_the_random_goal_quirk() {
    let fx = Fixture::new(12, 3, 15);
    let mem = fx.memory();
    let mut rng = Rng::new(16);
    let mut batch = fx.batch(&mut rng);
    for b in batch.iter_mut().step_by(4) {
        b.goal_id = RANDOM_GOAL;
    }
    for (random_goal, score_state) in [
        (RandomGoalScoring::LastCached, HindsightState::Before),
        (RandomGoalScoring::Stored, HindsightState::After),
    ] {
        let cfg = HindsightConfig {
            random_goal,
            score_state,
            ..HindsightConfig::default()
        };
        let plan = HindsightPlan::new(&fx.shards, &batch, &mem, true, &cfg, &mut rng);
        let q = plan.query();
        let k = plan.candidates().len();
        assert_eq!(k, 15);
        assert_eq!(q.pairs.len(), 256 * (k + 1));
        let mut s = [0f32; STATE_DIM];
        for (i, b) in batch.iter().enumerate() {
            let sh = &fx.shards[b.shard as usize];
            let off = if score_state == HindsightState::After {
                1
            } else {
                0
            };
            sh.write_state(b.episode, b.t as usize + off, &mut s);
            assert_eq!(bits(q.state(i)), bits(&s));
            for j in 0..k {
                assert_eq!(q.pairs[i * k + j], (i as u32, j as u32));
                assert_eq!(q.goal(j), fx.emb[plan.candidates()[j] as usize].as_slice());
            }
            let (si, gj) = q.pairs[256 * k + i];
            assert_eq!(si as usize, i);
            let want: &[f32] = match (b.goal_id, random_goal) {
                (RANDOM_GOAL, RandomGoalScoring::LastCached) => fx.emb.last().unwrap(),
                (RANDOM_GOAL, RandomGoalScoring::Stored) => sh.goal_embedding(b.episode),
                (g, _) => &fx.emb[g as usize],
            };
            assert_eq!(q.goal(gj as usize), want);
        }
        // Original goals ≥ 0 share their rows (dedup by id).
        let extra = if random_goal == RandomGoalScoring::Stored {
            64
        } else {
            0
        };
        assert_eq!(q.n_goals(), k + extra);
    }
}

#[test]
fn candidate_list_counts_before_and_after_onset() {
    let mut rng = Rng::new(17);
    let cases = [
        // (known, imagined, active, expected imagined, expected known)
        (5, 3, true, 3, 5),
        (60, 3, true, 3, 47),
        (60, 100, true, 25, 25),
        (20, 40, true, 25, 20),
        (60, 100, false, 0, 50),
        (5, 3, false, 0, 5),
        (1, 1, true, 1, 1),
        (1, 2, true, 1, 1),
        (0, 0, true, 0, 0),
    ];
    for (nk, ni, active, ei, ek) in cases {
        let emb = embeddings(nk + ni, &mut rng);
        let imagined: Vec<bool> = (0..nk + ni).map(|g| g >= nk).collect();
        let mem = GoalMemory::new(emb.iter().map(|e| e.as_slice()).collect(), &imagined);
        for _ in 0..20 {
            let c = candidate_goals(&mem, active, &HindsightConfig::default(), &mut rng);
            let got_i = c.iter().filter(|&&g| imagined[g as usize]).count();
            let got_k = c.len() - got_i;
            assert_eq!(
                (got_i, got_k),
                (ei, ek),
                "case {nk} known {ni} imagined active {active}"
            );
            assert!(
                c[..got_i].iter().all(|&g| imagined[g as usize]),
                "imagined first"
            );
            assert_eq!(
                c.iter().collect::<HashSet<_>>().len(),
                c.len(),
                "without replacement"
            );
        }
    }
    // Every known goal gets drawn over time (uniform without replacement, not a prefix).
    let emb = embeddings(80, &mut rng);
    let mem = GoalMemory::new(emb.iter().map(|e| e.as_slice()).collect(), &[false; 80]);
    let mut seen = HashSet::new();
    for _ in 0..20 {
        seen.extend(candidate_goals(
            &mem,
            true,
            &HindsightConfig::default(),
            &mut rng,
        ));
    }
    assert_eq!(seen.len(), 80);
}

#[test]
fn training_batch_takes_current_or_stored_embeddings() {
    let fx = Fixture::new(20, 0, 18);
    let mem = fx.memory();
    let mut rng = Rng::new(19);
    let batch = fx.batch(&mut rng);
    // Accept iff the goal's id (entry 0 of its embedding) is even: positives and negatives.
    let f = |_: &[f32], g: &[f32]| (g[0] as i64) % 2 == 0 && g[0] < 900.0;
    let mut calls = 0;
    let out = relabel(
        &fx.shards,
        &batch,
        &mem,
        false,
        &HindsightConfig::default(),
        &mut scripted(&mut calls, f),
        &mut rng,
    );
    let n = out.transitions.len();
    let mut rows = crate::ddpg::Transitions::new(1, n);
    materialise_training_batch(&fx.shards, &out, &mem, rows.worker_mut(0));
    let crate::ddpg::Transitions {
        actions: a,
        rewards: r,
        next_states: s2,
        goals: g,
        ..
    } = rows;
    let mut want = [0f32; STATE_DIM];
    for (i, t) in out.transitions.iter().enumerate() {
        let tr = t.transition;
        let sh = &fx.shards[tr.shard as usize];
        let e: &[f32] = if tr.use_stored_embedding {
            sh.goal_embedding(tr.episode)
        } else {
            &fx.emb[tr.goal_id as usize]
        };
        assert_eq!(&g[i * EMBED_DIM..(i + 1) * EMBED_DIM], e);
        assert_eq!(r[i], t.reward);
        sh.write_state(tr.episode, tr.t as usize + 1, &mut want);
        assert_eq!(bits(&s2[i * STATE_DIM..(i + 1) * STATE_DIM]), bits(&want));
        assert_eq!(&a[i * 3..i * 3 + 3], sh.action(tr.episode, tr.t as usize));
    }
    assert_eq!(out.n_positive, 128);
}

#[test]
fn cycle_acceptance_on_final_states() {
    let mut rng = Rng::new(20);
    // 70 known, 60 imagined goals; 3 workers × 2 episodes.
    let emb = embeddings(130, &mut rng);
    let imagined: Vec<bool> = (0..130).map(|g| g >= 70).collect();
    let mem = GoalMemory::new(emb.iter().map(|e| e.as_slice()).collect(), &imagined);
    let msgs: Vec<_> = (0..6).map(|e| synthetic_msg(&mut rng, 0, e)).collect();
    let sp: Vec<Vec<u32>> = (0..6).map(|e| vec![e as u32, e as u32, 9]).collect();
    // Accept a goal iff its id is a multiple of 3.
    let f = |_: &[f32], g: &[f32]| (g[0] as u32).is_multiple_of(3);

    for sp_available in [true, false] {
        let eps: Vec<CycleEpisode> = (0..6)
            .map(|e| CycleEpisode {
                worker: e / 2,
                msg: &msgs[e],
                sp_reached: sp_available.then_some(sp[e].as_slice()),
            })
            .collect();
        let mut worker_rngs: Vec<Rng> = (0..3).map(|w| Rng::derive(21, w)).collect();
        let mut calls = 0;
        let mut seen_states = vec![];
        let reached = {
            let mut scorer = |q: &ScoreQuery, out: &mut [bool]| {
                calls += 1;
                for i in 0..q.n_states() {
                    seen_states.push(bits(q.state(i)));
                }
                for (o, &(_, j)) in out.iter_mut().zip(&q.pairs) {
                    *o = f(&[], q.goal(j as usize));
                }
            };
            cycle_reached_goals(&eps, &mem, 50, &mut rng, &mut worker_rngs, &mut scorer)
        };
        assert_eq!(calls, 1);
        let mut want = [0f32; STATE_DIM];
        for (e, m) in msgs.iter().enumerate() {
            state_from_msg(m, EPISODE_STEPS, &mut want);
            assert_eq!(seen_states[e], bits(&want), "scored on s_T");
        }
        // The imagined part: the same 50-goal sample for a worker's two episodes, accepted ones.
        let mut known_parts = vec![];
        for (e, r) in reached.iter().enumerate() {
            let split = r
                .iter()
                .position(|&g| imagined[g as usize])
                .unwrap_or(r.len());
            let (a, b) = r.split_at(split);
            assert!(b.iter().all(|&g| imagined[g as usize] && g % 3 == 0));
            assert!(!b.is_empty());
            if e % 2 == 1 {
                let prev = &reached[e - 1];
                let ps = prev.iter().position(|&g| imagined[g as usize]).unwrap();
                assert_eq!(&prev[ps..], b, "same imagined sample within a worker");
            }
            if sp_available {
                assert_eq!(a, sp[e].as_slice(), "SP ids first, duplicates kept");
            } else {
                assert!(a.iter().all(|&g| !imagined[g as usize] && g % 3 == 0));
                known_parts.push(a.to_vec());
            }
        }
        if !sp_available {
            assert!(
                known_parts.windows(2).all(|w| w[0] == w[1]),
                "one known sample per cycle"
            );
            // 50 of 70 known, a third accepted: around 17.
            let n = known_parts[0].len();
            assert!((8..=24).contains(&n), "{n}");
        }
    }
}

#[test]
fn memory_budget_of_a_paper_run() {
    // 4,103 bytes per episode vs 48,960 + 600 + 400 for the code's raw f32 layout.
    assert_eq!(
        BYTES_PER_EPISODE,
        51 * 15 * 4 + 50 * 3 * 4 + 100 * 4 + 4 + 3 + 36
    );
    assert_eq!(BYTES_PER_EPISODE, 4103);
    let shard = ReplayShard::new(PolicyConfig::default().buffer_episodes);
    assert_eq!(
        shard.heap_bytes(),
        PolicyConfig::default().buffer_episodes * BYTES_PER_EPISODE
    );
    // 100k episodes: 6 shards × 16,700 episodes, storage reserved for 20,000 each, each episode
    // listed under 100 goals on average (a generous bound: SP ids + up to 50 imagined).
    let est = estimated_run_bytes(6, PolicyConfig::default().buffer_episodes, 16_700, 100);
    assert!(est < 600_000_000, "{est} bytes");
    assert!(est < 2_000_000_000);
    // The estimate matches a measured shard.
    let mut rng = Rng::new(22);
    let mut sh = ReplayShard::new(300);
    let m = synthetic_msg(&mut rng, 0, 0);
    let reached: Vec<u32> = (0..100).collect();
    for _ in 0..300 {
        sh.add_episode(&m, &reached).unwrap();
    }
    let measured = sh.heap_bytes();
    let predicted = estimated_run_bytes(1, 300, 300, 100);
    assert!(
        measured >= predicted && (measured as f64) < 1.3 * predicted as f64,
        "{measured} vs {predicted}"
    );
}

fn assert_send<T: Send>() {}

#[test]
fn shards_are_send() {
    assert_send::<ReplayShard>();
    assert_send::<RelabelledBatch>();
    assert_send::<HindsightPlan>();
}

/// One update's six worker plans scored as one merged query give every plan the decisions of
/// its own query, with the real (fused) reward scorer on real Playground states, in one call.
#[test]
fn merged_hindsight_query_scores_like_one_query_per_worker() {
    let mut rng = Rng::new(41);
    let workers = 6;
    let mut shards: Vec<ReplayShard> = (0..workers).map(|_| ReplayShard::new(20)).collect();
    for (w, sh) in shards.iter_mut().enumerate() {
        for e in 0..8 {
            let m = played_msg(&mut rng, (w * 8 + e) as i32 % 30);
            sh.add_episode(&m, &[(e % 30) as u32]).unwrap();
        }
    }
    let emb = embeddings(30, &mut rng);
    let imagined: Vec<bool> = (0..30).map(|g| g >= 24).collect();
    let memory = GoalMemory::new(emb.iter().map(|e| e.as_slice()).collect(), &imagined);
    let cfg = HindsightConfig::default();
    let plans: Vec<HindsightPlan> = (0..workers)
        .map(|w| {
            let refs = shards[w].sample(w as u16, 64, &mut rng);
            HindsightPlan::new(&shards, &refs, &memory, true, &cfg, &mut rng)
        })
        .collect();
    let reward = imagine_common::config::RewardConfig::default();
    let mut scorer = crate::scorer::Scorer::new(&reward, burn::prelude::Device::flex()).unwrap();
    let one_each: Vec<Vec<bool>> = plans
        .iter()
        .map(|p| {
            let mut out = vec![false; p.query().pairs.len()];
            scorer.score(p.query(), &mut out);
            out
        })
        .collect();
    let merged = score_plans(&plans, &mut scorer);
    assert_eq!(merged, one_each);
    let accepted: usize = merged.iter().flatten().filter(|&&s| s).count();
    let pairs: usize = merged.iter().map(Vec::len).sum();
    assert!(
        0 < accepted && accepted < pairs,
        "both decisions occur: {accepted} of {pairs}"
    );
    let mut calls = 0;
    let scripted_scores = score_plans(&plans, &mut scripted(&mut calls, |s, g| verdict(s, g, 300)));
    assert_eq!(calls, 1, "one scorer call for all workers");
    for (p, s) in plans.iter().zip(&scripted_scores) {
        let q = p.query();
        let own: Vec<bool> = q
            .pairs
            .iter()
            .map(|&(i, j)| verdict(q.state(i as usize), q.goal(j as usize), 300))
            .collect();
        assert_eq!(s, &own, "scores split back to their own plan");
    }
}

//! Hindsight scoring at paper scale: one update's query of 6 workers × 256 transitions × 50
//! candidate goals (76,800 pairs, plus one pair per transition for its original goal) through
//! the learned MA-R reward function, by the fused host path (`RewardNet::score_pairs`, what the
//! learner runs) and by the tensor path it replaced (`score_pairs_tensor`), on the same
//! inputs; prints both times, their ratio, the largest probability difference and how many
//! accept/reject decisions differ; and the fused path on the same pairs split into six
//! per-worker queries (what the learner ran before it merged them into one call).
//!
//! Run: `cargo bench -p imagine-learner --bench hindsight_scoring [-- --device D]`
//! (`cargo test --benches` runs a tiny smoke pass); with `--device` it also times the same
//! query on that device (the tensor path, what the learner runs off the CPU) against the
//! CPU's. Inputs: s_t of 1,536 transitions of real Playground episodes
//! (noisy random-ish policy), 58 goal rows = the encoder's embeddings of train goals, a reward
//! network with fresh random weights whose second per-object layer is scaled by 6 so that
//! both decisions are frequent (the accepted count is printed): a disagreement between the
//! paths would show in the decisions.

use std::time::Instant;

use burn::prelude::*;
use imagine_common::config::Architecture;
use imagine_common::nets::{LstmInit, RewardModel, binary_reward};
use imagine_env::grammar::catalog;
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;
use imagine_learner::replay::{noisy_playground_episodes, state_from_msg};

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let (transitions, candidates, iters) = if full { (1536, 50, 10) } else { (64, 5, 1) };
    let device = Device::flex();
    let RewardModel::Modular(mut net) = Architecture::Modular
        .reward_model(LstmInit::Torch, &device, &mut Rng::new(3))
        .expect("reward model")
    else {
        unreachable!("MA-R")
    };
    let w2 = net.obj_l2.weight.val();
    net.obj_l2.weight = burn::module::Param::from_tensor(w2.mul_scalar(6.0));
    let model = RewardModel::Modular(net);
    let msgs = noisy_playground_episodes(64);
    let mut states = vec![0.0f32; transitions * STATE_DIM];
    for (i, s) in states.chunks_mut(STATE_DIM).enumerate() {
        state_from_msg(&msgs[i % msgs.len()], 1 + (i * 7) % 49, s);
    }
    let texts: Vec<&str> = catalog()
        .train()
        .iter()
        .take(candidates + 8)
        .map(|g| g.as_str())
        .collect();
    let goals: Vec<f32> = model.embed_texts(&texts, &device).expect("goals").concat();
    let mut pairs: Vec<(u32, u32)> = (0..transitions as u32)
        .flat_map(|i| (0..candidates as u32).map(move |j| (i, j)))
        .collect();
    pairs.extend((0..transitions as u32).map(|i| (i, candidates as u32 + i % 8)));
    let RewardModel::Modular(net) = &model else {
        unreachable!()
    };
    let time = |f: &dyn Fn() -> Vec<f32>| {
        let out = f(); // warm-up
        let mut best = f64::INFINITY;
        for _ in 0..iters {
            let t = Instant::now();
            std::hint::black_box(f());
            best = best.min(t.elapsed().as_secs_f64());
        }
        (out, best * 1e3)
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(4));
    let (fused, t_fused) = time(&|| net.score_pairs(&states, &goals, &pairs));
    let (one, t_one) = time(&|| net.score_pairs_on(&states, &goals, &pairs, 1));
    assert_eq!(one, fused, "the thread count changed a value");
    // The same pairs as six per-worker queries (one per 256 transitions), as the learner
    // scored them before it merged the workers' queries into one call.
    let per_worker = transitions.div_ceil(6);
    // Per worker: its states, its pairs (state rows shifted), and the merged query's values of
    // those pairs, which its own query must reproduce.
    type WorkerQuery = (Vec<f32>, Vec<(u32, u32)>, Vec<f32>);
    let split: Vec<WorkerQuery> = (0..transitions)
        .step_by(per_worker)
        .map(|a| {
            let b = (a + per_worker).min(transitions);
            let own = |i: u32| (a..b).contains(&(i as usize));
            let mine = || pairs.iter().zip(&fused).filter(|((i, _), _)| own(*i));
            (
                states[a * STATE_DIM..b * STATE_DIM].to_vec(),
                mine().map(|(&(i, j), _)| (i - a as u32, j)).collect(),
                mine().map(|(_, &p)| p).collect(),
            )
        })
        .collect();
    let (by_worker, t_split) = time(&|| {
        split
            .iter()
            .flat_map(|(s, p, _)| net.score_pairs(s, &goals, p))
            .collect()
    });
    let expected: Vec<f32> = split
        .iter()
        .flat_map(|(_, _, v)| v.iter().copied())
        .collect();
    assert_eq!(by_worker, expected, "per-worker queries changed a value");
    let (tensor, t_tensor) = time(&|| net.score_pairs_tensor(&states, &goals, &pairs));
    let (max_diff, differ) = compare(&fused, &tensor);
    let accepted = fused.iter().filter(|p| binary_reward(**p)).count();
    println!("hindsight scoring benchmark (MA-R, one update's query)");
    println!(
        "method: {transitions} transitions x {candidates} candidates + {transitions} original-goal pairs = {} pairs; \
         min wall clock of {iters} calls after a warm-up",
        pairs.len()
    );
    println!(
        "fused {t_one:.1} ms on 1 thread, {t_fused:.1} ms on {threads}; tensor {t_tensor:.1} ms ({:.1}x slower \
         than fused on {threads}); max |p_fused - p_tensor| {max_diff:.2e}; decisions differing {differ} of {} \
         ({accepted} accepted)",
        t_tensor / t_fused,
        pairs.len()
    );
    println!(
        "as {} per-worker queries of {per_worker} transitions: {t_split:.1} ms on {threads} threads \
         ({:.2}x the merged query's time)",
        split.len(),
        t_split / t_fused
    );
    assert!(
        max_diff < 1e-5,
        "fused and tensor paths disagree by {max_diff}"
    );
    // `--device D`: the same network on another device, scored by what the learner runs there.
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--device") {
        let (spec, dev) = imagine_common::compute::bench_device(&args);
        let on_dev = net.clone().to_device(&dev);
        let (p, t) = time(&|| on_dev.score_pairs(&states, &goals, &pairs));
        let (diff, differ) = compare(&p, &fused);
        println!(
            "on {spec}: {t:.1} ms; max |p - p_cpu| {diff:.2e}; decisions differing {differ} of {}",
            pairs.len()
        );
    }
}

/// The largest probability difference of two scorings and how many decisions differ.
fn compare(a: &[f32], b: &[f32]) -> (f32, usize) {
    let pairs = || a.iter().zip(b);
    let max_diff = pairs().map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    let differ = pairs()
        .filter(|(x, y)| binary_reward(**x) != binary_reward(**y))
        .count();
    (max_diff, differ)
}

//! Bookkeeping time per update for 6 workers, network scoring excluded: sampling 6 × 256
//! transitions, building the score query (s_t materialisation included), merging the six
//! workers' queries into one, the positive/negative scan, and materialising the training batch;
//! also the cost of storing an episode. With the learner's allocator settings.
//!
//! Run: `cargo bench -p imagine-learner --bench hindsight_bookkeeping` (`cargo test --benches`
//! runs a tiny smoke pass).

use std::time::Instant;

use imagine_common::config::HindsightConfig;
use imagine_common::config::PolicyConfig;
use imagine_common::wire::EMBED_DIM;
use imagine_env::rng::Rng;
use imagine_learner::hindsight::{
    GoalMemory, HindsightPlan, ScoreQuery, materialise_training_batch, score_plans,
};
use imagine_learner::replay::{ReplayShard, noisy_playground_episodes};

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let (per_shard, iters) = if full { (4000, 50) } else { (50, 2) };
    let tuned = imagine_learner::tune_allocator();
    let mut rng = Rng::new(23);
    let n_goals = 200;
    let emb: Vec<Vec<f32>> = (0..n_goals)
        .map(|_| (0..EMBED_DIM).map(|_| rng.normal() as f32).collect())
        .collect();
    let imagined: Vec<bool> = (0..n_goals).map(|g| g >= 120).collect();
    let mem = GoalMemory::new(emb.iter().map(|e| e.as_slice()).collect(), &imagined);
    // 64 real Playground episodes (random-ish policy), reused to fill the shards.
    let mut msgs = noisy_playground_episodes(64);
    for (k, m) in msgs.iter_mut().enumerate() {
        m.goal_id = (k % n_goals) as i32;
    }
    let mut shards: Vec<ReplayShard> = (0..6)
        .map(|_| ReplayShard::new(PolicyConfig::default().buffer_episodes))
        .collect();
    let t0 = Instant::now();
    for (s, sh) in shards.iter_mut().enumerate() {
        for e in 0..per_shard {
            let reached: Vec<u32> = (0..20)
                .map(|k| ((e * 7 + k * 13 + s) % n_goals) as u32)
                .collect();
            sh.add_episode(&msgs[e % msgs.len()], &reached)
                .expect("valid episode");
        }
    }
    let store = t0.elapsed().as_secs_f64() / (6 * per_shard) as f64;
    let cfg = HindsightConfig::default();
    let n = PolicyConfig::default().batch_per_worker;
    let mut rows = imagine_learner::ddpg::Transitions::new(1, n);
    let mut refs = Vec::with_capacity(n);
    let (mut t_sample, mut t_plan, mut t_merge, mut t_finish, mut t_mat) =
        (0.0, 0.0, 0.0, 0.0, 0.0);
    // A stand-in verdict: every 7th pair positive (the network is not what is measured).
    let mut stand_in = |q: &ScoreQuery, out: &mut [bool]| {
        for (k, o) in out.iter_mut().enumerate().take(q.pairs.len()) {
            *o = k % 7 == 0;
        }
    };
    for _ in 0..iters {
        // As the learner's update: plan every worker, one merged scorer call, then finish each.
        let mut plans = Vec::with_capacity(shards.len());
        for (w, sh) in shards.iter().enumerate() {
            let t = Instant::now();
            sh.sample_into(w as u16, n, &mut rng, &mut refs);
            t_sample += t.elapsed().as_secs_f64();
            let t = Instant::now();
            plans.push(HindsightPlan::new(
                &shards, &refs, &mem, true, &cfg, &mut rng,
            ));
            t_plan += t.elapsed().as_secs_f64();
        }
        let t = Instant::now();
        let scores = score_plans(&plans, &mut stand_in);
        t_merge += t.elapsed().as_secs_f64();
        for (plan, scores) in plans.iter().zip(&scores) {
            let t = Instant::now();
            let out = plan.finish(scores, &cfg, &mut rng);
            t_finish += t.elapsed().as_secs_f64();
            let t = Instant::now();
            materialise_training_batch(&shards, &out, &mem, rows.worker_mut(0));
            t_mat += t.elapsed().as_secs_f64();
        }
    }
    let per = |x: f64| x / iters as f64 * 1e3;
    println!("hindsight bookkeeping benchmark (single thread, network scoring excluded)");
    println!(
        "method: 6 shards x {per_shard} episodes (real Playground episodes), {n_goals} goals (80 imagined), \
         20 list entries per episode, 50 candidates; {iters} updates of 6 x 256, wall clock, allocator tuned: {tuned}"
    );
    println!(
        "store {:.1} us/episode; per update: sample {:.2} ms, plan {:.2} ms, merge {:.2} ms \
         (concatenating the 6 queries, splitting the scores), finish {:.2} ms, materialise {:.2} ms, \
         total {:.2} ms",
        store * 1e6,
        per(t_sample),
        per(t_plan),
        per(t_merge),
        per(t_finish),
        per(t_mat),
        per(t_sample + t_plan + t_merge + t_finish + t_mat)
    );
}

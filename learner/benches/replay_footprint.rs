//! Memory of the learner's replay at the size of a full run: 6 shards filled with the paper's
//! 100,200 episodes (167 epochs × 600; 16,700 per shard), each with 20 modular-buffer goals,
//! from real Playground episodes. Prints the resident memory it adds (VmRSS before/after), the
//! bytes per episode, and the time and size of the replay part of a checkpoint.
//!
//! Run: `cargo bench -p imagine-learner --bench replay_footprint` (`cargo test --benches` runs
//! a tiny smoke pass).

use std::time::Instant;

use imagine_common::config::PolicyConfig;
use imagine_common::logging::resident_mib;
use imagine_learner::replay::{ReplayShard, noisy_playground_episodes};

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let per_shard = if full { 16_700 } else { 200 };
    let msgs = noisy_playground_episodes(256);
    let before = resident_mib().map_or(f64::NAN, |m| m.0);
    let t = Instant::now();
    let mut shards: Vec<ReplayShard> = (0..6)
        .map(|_| ReplayShard::new(PolicyConfig::default().buffer_episodes))
        .collect();
    for (s, sh) in shards.iter_mut().enumerate() {
        for e in 0..per_shard {
            let reached: Vec<u32> = (0..20)
                .map(|k| ((e * 7 + k * 13 + s) % 250) as u32)
                .collect();
            sh.add_episode(&msgs[(e + s) % msgs.len()], &reached)
                .expect("valid episode");
        }
    }
    let fill = t.elapsed().as_secs_f64();
    let after = resident_mib().map_or(f64::NAN, |m| m.0);
    let episodes = 6 * per_shard;
    let t = Instant::now();
    let bytes: usize = shards.iter().map(|s| s.to_bytes().len()).sum();
    let ser = t.elapsed().as_secs_f64();
    println!("replay footprint benchmark");
    println!(
        "method: 6 shards x {per_shard} episodes ({episodes} in all) from 256 real Playground \
         episodes, 20 goals each; resident memory from /proc/self/status before and after filling"
    );
    println!(
        "resident {before:.0} MiB -> {after:.0} MiB: +{:.0} MiB, {:.0} bytes per episode; \
         filled in {fill:.2} s",
        after - before,
        (after - before) * 1024.0 * 1024.0 / episodes as f64
    );
    println!(
        "checkpoint of the replay: {:.0} MiB serialised in {ser:.2} s",
        bytes as f64 / 1024.0 / 1024.0
    );
}

//! One reward-training epoch: 200 batches of 512 (goal, state) examples from a reward memory
//! filled with scripted episodes, MA-R on the CPU (flex; `-- --device D` for another), Adam. Prints the method and the time
//! per epoch and per batch (median of several epochs after a warm-up).
//!
//! Run: `cargo bench -p imagine-reward-trainer --bench reward_epoch` (`cargo test --benches`
//! runs a tiny smoke pass).

use std::time::Instant;

use imagine_common::config::RewardConfig;
use imagine_common::nets::RewardNetConfig;
use imagine_env::grammar::{DescrId, catalog};
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;
use imagine_env::social_partner::describe;
use imagine_reward_trainer::memory::{MemoryConfig, RewardMemory};
use imagine_reward_trainer::scripted::scripted_episode;
use imagine_reward_trainer::trainer::RewardTrainer;

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let (episodes, batches, epochs) = if full { (5000, 200, 5) } else { (200, 2, 1) };
    let mut rng = Rng::new(0);
    let mut memory = RewardMemory::new(MemoryConfig::default(), catalog().strings.len());
    let mut known: Vec<DescrId> = Vec::new();
    for _ in 0..episodes {
        let e = scripted_episode(&mut rng);
        let (first, last) = (&e.observations[0], e.observations.last().unwrap());
        let d = describe(first, last).unwrap();
        let pos = d.train_ids();
        let neg: Vec<DescrId> = known.iter().copied().filter(|g| !pos.contains(g)).collect();
        let mut s = [0.0f32; STATE_DIM];
        imagine_env::state::write(last, first, &mut s, |x| x as f32);
        memory.add(&s, &pos, &neg);
        for g in pos {
            if !known.contains(&g) {
                known.push(g);
            }
        }
    }
    // `--device D` (cpu, cuda[:N], wgpu[:N], wgpu-cpu): where the reward function trains.
    let args: Vec<String> = std::env::args().collect();
    let (spec, device) = imagine_common::compute::bench_device(&args);
    let device = device.autodiff();
    let model = imagine_common::nets::RewardModel::Modular(
        RewardNetConfig::new()
            .init(&device, &mut Rng::new(1))
            .unwrap(),
    );
    let cfg = RewardConfig {
        batches_per_epoch: batches,
        max_epochs: 1,
        patience: 1,
        ..RewardConfig::default()
    };
    let mut trainer = RewardTrainer::new(model, cfg, device);
    let held = memory.next_id() - 100.min(memory.next_id());
    let mut times = Vec::new();
    for e in 0..epochs + 1 {
        let t = Instant::now();
        trainer
            .update(&memory, held, &mut rng, |_, _, _| {})
            .unwrap();
        if e > 0 || !full {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    let med = times[times.len() / 2];
    println!(
        "reward-training epoch benchmark (MA-R on {spec}, RAYON_NUM_THREADS={})",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into())
    );
    println!(
        "method: memory of {episodes} scripted final states ({} goals known); one epoch = {batches} \
         batches of 512 goals (balanced, p_positive 0.2) = forward + BCE + backward + Adam each, \
         plus the held-out F1 on 100 states; {} timed epochs after 1 warm-up, median",
        known.len(),
        times.len()
    );
    println!(
        "per epoch: {:.2} s (min {:.2}, max {:.2}); per batch: {:.1} ms",
        med,
        times[0],
        times[times.len() - 1],
        med / batches as f64 * 1e3
    );
}

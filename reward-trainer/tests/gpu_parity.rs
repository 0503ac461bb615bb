//! Parity of the reward-trainer's GPU code path with the CPU one, without a GPU: one
//! reward-training batch (BCE loss, backward, Adam step) and the held-out predictions after
//! it, on `flex` (`reward.device = "cpu"`) and on wgpu's software adapter (`"wgpu-cpu"`,
//! Mesa's lavapipe), from the same parameters, memory and batch.
//!
//! Run: `cargo test --release --features wgpu -p imagine-reward-trainer --test gpu_parity`
//! (needs `libvulkan1` and `mesa-vulkan-drivers`; `.ci/gpu_parity.sh` installs them). On a
//! machine with a GPU, `IMAGINE_PARITY_DEVICE=wgpu` compares flex with it instead (the device
//! check's `parity` phase, deploy/device_check.sh).
//!
//! Tolerance: as in `learner/tests/gpu_parity.rs`: f32 on both devices with different
//! summation orders (LSTM, matmuls, the BCE mean) gives rounding noise of ≈1e-7 relative;
//! the loss is compared with a relative tolerance of 1e-4 (three orders above the noise, far
//! below any real error), the parameters after the Adam step as
//! ‖after_wgpu − after_flex‖₂ / ‖after_flex − before‖₂ ≤ 1e-3 (Adam's first step is
//! ≈ lr·sign(g), so a gradient that is pure rounding noise may flip one entry's step).
#![cfg(feature = "wgpu")]

use burn::prelude::*;

use imagine_common::config::{Architecture, RewardConfig};
use imagine_common::nets::flat_params;
use imagine_env::grammar::{DescrId, catalog};
use imagine_env::playground::STATE_DIM;
use imagine_env::rng::Rng;
use imagine_env::social_partner::describe;
use imagine_reward_trainer::memory::{MemoryConfig, RewardMemory};
use imagine_reward_trainer::scripted::scripted_episode;
use imagine_reward_trainer::trainer::RewardTrainer;

/// Relative tolerance of the loss (see the module comment).
const REL_TOL: f64 = 1e-4;
/// Parameter error after one step, relative to the step (see the module comment).
const STEP_TOL: f64 = 1e-3;

/// A reward memory of `episodes` scripted episodes' final states, labelled as the partner does.
fn memory(episodes: usize, batch_goals: usize) -> RewardMemory {
    let mut rng = Rng::new(0);
    let cfg = MemoryConfig {
        batch_goals,
        ..MemoryConfig::default()
    };
    let mut memory = RewardMemory::new(cfg, catalog().strings.len());
    let mut known: Vec<DescrId> = Vec::new();
    for _ in 0..episodes {
        let e = scripted_episode(&mut rng);
        let (first, last) = (&e.observations[0], e.observations.last().unwrap());
        let pos = describe(first, last).unwrap().train_ids();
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
    memory
}

#[test]
fn reward_training_batch_matches_flex() {
    let (spec, wgpu) = imagine_common::compute::parity_device_for_tests("reward.device");
    let memory = memory(150, 128);
    let held_out_from = memory.next_id() - 30;
    for arch in [Architecture::Modular, Architecture::Flat] {
        // One update of exactly one batch (one epoch of one batch), then the held-out F1.
        let cfg = RewardConfig {
            arch,
            batch_goals: 128,
            batches_per_epoch: 1,
            max_epochs: 1,
            ..RewardConfig::default()
        };
        let trainer = |device: &Device| {
            let device = device.clone().autodiff();
            let model = arch
                .reward_model(cfg.lstm_init, &device, &mut Rng::new(4))
                .unwrap();
            RewardTrainer::new(model, cfg.clone(), device)
        };
        let (mut cpu, mut gpu) = (trainer(&Device::flex()), trainer(&wgpu));
        let before = flat_params(cpu.model());
        assert_eq!(before, flat_params(gpu.model()), "same initial parameters");
        let r_cpu = cpu
            .update(&memory, held_out_from, &mut Rng::new(8), |_, _, _| {})
            .unwrap();
        let r_gpu = gpu
            .update(&memory, held_out_from, &mut Rng::new(8), |_, _, _| {})
            .unwrap();
        let (l_cpu, l_gpu) = (r_cpu.losses[0], r_gpu.losses[0]);
        let rl = (l_cpu - l_gpu).abs() / l_cpu.abs();
        let (a, b) = (flat_params(cpu.model()), flat_params(gpu.model()));
        let norm =
            |f: &dyn Fn(usize) -> f64| (0..a.len()).map(|i| f(i).powi(2)).sum::<f64>().sqrt();
        let err = norm(&|i| b[i] as f64 - a[i] as f64);
        let step = norm(&|i| a[i] as f64 - before[i] as f64);
        let max_entry = (0..a.len())
            .map(|i| (a[i] - b[i]).abs() as f64 / (a[i].abs().max(b[i].abs()) as f64).max(1e-3))
            .fold(0.0, f64::max);
        eprintln!(
            "{arch:?} reward batch: loss flex {l_cpu:.9} {spec} {l_gpu:.9} rel {rl:.2e}; \
             params error/step {:.2e}, max rel entry {max_entry:.2e}; held-out F1 {} / {}",
            err / step,
            r_cpu.best_f1,
            r_gpu.best_f1
        );
        assert!(
            rl <= REL_TOL,
            "{arch:?} loss: flex {l_cpu} vs {spec} {l_gpu}"
        );
        assert!(
            err / step <= STEP_TOL,
            "{arch:?} params: error/step {}",
            err / step
        );
        assert!(
            (r_cpu.best_f1 - r_gpu.best_f1).abs() <= 0.05,
            "{arch:?} held-out F1 {} vs {}",
            r_cpu.best_f1,
            r_gpu.best_f1
        );
    }
}

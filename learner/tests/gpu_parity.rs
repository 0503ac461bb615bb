//! Parity of the learner's GPU code path with the CPU one, without a GPU: one DDPG update
//! (plus the Polyak step) and one hindsight scoring run on `flex` (`learner.device = "cpu"`,
//! with its fast paths) and on wgpu's software adapter (`"wgpu-cpu"`, Mesa's lavapipe: the
//! plain generic path that a GPU runs) from the same parameters and inputs.
//!
//! Run: `cargo test --release --features wgpu -p imagine-learner --test gpu_parity` (needs
//! `libvulkan1` and `mesa-vulkan-drivers`; `.ci/gpu_parity.sh` installs them). On a
//! machine with a GPU, `IMAGINE_PARITY_DEVICE=wgpu` compares flex with it instead (the device
//! check's `parity` phase, deploy/device_check.sh).
//!
//! Tolerance: both devices compute in f32 but sum in different orders (flex's blocked
//! matmuls and the packed inputs, which drop zero columns and share the body part, vs
//! lavapipe's WGSL kernels on the full inputs), so every value carries rounding noise of a
//! few f32 ulps per reduction (≈1e-7 relative over ~100-term sums). Losses, targets and
//! probabilities are compared with a relative tolerance of 1e-4: three orders of magnitude
//! above that noise, and far below any real difference (a wrong layer, a missing term or a
//! mis-ordered input changes them by percent). Parameters after one Adam step are compared as
//! ‖after_wgpu − after_flex‖₂ / ‖after_flex − before‖₂ (the error relative to the step
//! itself) ≤ 1e-3: Adam's first step is ≈ lr·sign(g), so a gradient that is pure rounding
//! noise (|g| ≈ 1e-9, e.g. a nearly dead unit) may flip sign and move one entry by 2·lr;
//! such entries are rare, and the norm over all parameters bounds them without hiding a
//! systematic error (which would be O(1) of the step).
#![cfg(feature = "wgpu")]

use burn::prelude::*;

use imagine_common::compute::{DeviceSpec, is_flex};
use imagine_common::config::{Architecture, PolicyConfig, RewardConfig};
use imagine_common::nets::{EMBED_DIM, flat_params};
use imagine_env::grammar::catalog;
use imagine_env::rng::Rng;
use imagine_learner::ddpg::synthetic::OwnedBatch;
use imagine_learner::hindsight::{RewardScorer, ScoreQuery};
use imagine_learner::scorer::Scorer;
use imagine_learner::{Ddpg, UpdateOptions};

/// Relative tolerance of losses, targets and probabilities (see the module comment).
const REL_TOL: f64 = 1e-4;
/// Parameter error after one step, relative to the step (see the module comment).
const STEP_TOL: f64 = 1e-3;

/// The device compared with flex (the software adapter unless `IMAGINE_PARITY_DEVICE` names
/// another), or a panic with the open error (lavapipe missing, …).
fn other_device() -> (DeviceSpec, Device) {
    imagine_common::compute::parity_device_for_tests("learner.device")
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-12)
}

/// Max relative difference of two vectors (entries below `floor` in size count as `floor`).
fn max_rel(a: &[f32], b: &[f32], floor: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).abs() / (x.abs().max(y.abs()) as f64).max(floor))
        .fold(0.0, f64::max)
}

/// ‖after_b − after_a‖₂ / ‖after_a − before‖₂.
fn step_error(before: &[f32], after_a: &[f32], after_b: &[f32]) -> f64 {
    let norm =
        |f: &dyn Fn(usize) -> f64| (0..before.len()).map(|i| f(i).powi(2)).sum::<f64>().sqrt();
    let err = norm(&|i| after_b[i] as f64 - after_a[i] as f64);
    let step = norm(&|i| after_a[i] as f64 - before[i] as f64);
    err / step.max(1e-30)
}

fn ddpg_parity(arch: Architecture) {
    let (spec, wgpu) = other_device();
    let cfg = PolicyConfig {
        arch,
        ..PolicyConfig::default()
    };
    let mut cpu = Ddpg::new(&cfg, Device::flex(), &mut Rng::new(11));
    let mut gpu = Ddpg::new(&cfg, wgpu.clone(), &mut Rng::new(11));
    assert!(is_flex(cpu.device()) && !is_flex(gpu.device()));
    // The device picks the implementation: fast paths on flex, the plain path elsewhere.
    assert_eq!(cpu.options, UpdateOptions::default());
    assert!(!gpu.options.fast_inputs && !gpu.options.concurrent_steps);
    let (a0, c0) = (flat_params(cpu.actor()), flat_params(cpu.critic()));
    assert_eq!(a0, flat_params(gpu.actor()), "same initial actor");
    assert_eq!(c0, flat_params(gpu.critic()), "same initial critic");

    // Six logical workers of 32 transitions (lavapipe is slow; the shapes are the run's).
    let mut rng = Rng::new(5);
    let owned: Vec<OwnedBatch> = (0..6).map(|_| OwnedBatch::random(32, &mut rng)).collect();
    let batches: Vec<_> = owned.iter().map(|b| b.batch()).collect();
    let (s_cpu, s_gpu) = (cpu.update(&batches), gpu.update(&batches));
    let mut worst = 0.0f64;
    for (what, a, b) in [
        ("critic loss", s_cpu.critic_loss, s_gpu.critic_loss),
        ("actor loss", s_cpu.actor_loss, s_gpu.actor_loss),
        ("mean Q", s_cpu.mean_q, s_gpu.mean_q),
        ("mean target", s_cpu.mean_target, s_gpu.mean_target),
    ] {
        eprintln!(
            "{arch:?} {what}: flex {a:.9} {spec} {b:.9} rel {:.2e}",
            rel(a, b)
        );
        assert!(
            rel(a, b) <= REL_TOL,
            "{arch:?} {what}: flex {a} vs {spec} {b}"
        );
        worst = worst.max(rel(a, b));
    }
    for (what, before, a, b) in [
        (
            "actor",
            &a0,
            flat_params(cpu.actor()),
            flat_params(gpu.actor()),
        ),
        (
            "critic",
            &c0,
            flat_params(cpu.critic()),
            flat_params(gpu.critic()),
        ),
    ] {
        let e = step_error(before, &a, &b);
        eprintln!(
            "{arch:?} {what} after one step: error/step {e:.2e}, max rel entry {:.2e}",
            max_rel(&a, &b, 1e-3)
        );
        assert!(e <= STEP_TOL, "{arch:?} {what}: error/step {e}");
    }
    // Polyak step, then the targets y of fresh transitions through the moved target networks.
    cpu.soft_update();
    gpu.soft_update();
    let b = OwnedBatch::random(64, &mut rng);
    let (y_cpu, y_gpu) = (
        cpu.targets(&b.r, &b.s2, &b.g),
        gpu.targets(&b.r, &b.s2, &b.g),
    );
    let r = max_rel(&y_cpu, &y_gpu, 1e-2);
    eprintln!("{arch:?} targets after soft update: max rel {r:.2e} (worst loss rel {worst:.2e})");
    assert!(r <= REL_TOL, "{arch:?} targets: max rel {r}");
}

#[test]
fn ddpg_update_matches_flex_modular() {
    ddpg_parity(Architecture::Modular);
}

#[test]
fn ddpg_update_matches_flex_flat() {
    ddpg_parity(Architecture::Flat);
}

#[test]
fn hindsight_scoring_matches_flex() {
    let (spec, wgpu) = other_device();
    for arch in [Architecture::Modular, Architecture::Flat] {
        let cfg = RewardConfig {
            arch,
            ..RewardConfig::default()
        };
        let mut cpu = Scorer::new(&cfg, Device::flex()).unwrap();
        let mut gpu = Scorer::new(&cfg, wgpu.clone()).unwrap();
        // Not the constructor's parameters: a model of another seed, loaded into both as the
        // reward-trainer's blobs are.
        let bytes = arch
            .reward_model(cfg.lstm_init, &Device::flex(), &mut Rng::new(3))
            .unwrap()
            .to_bytes()
            .unwrap();
        cpu.try_load(&bytes).unwrap();
        gpu.try_load(&bytes).unwrap();
        assert_eq!(flat_params(&cpu.net), flat_params(&gpu.net));

        // Goal embeddings of 40 catalog goals (the encoder's LSTM on both devices).
        let texts: Vec<&str> = catalog()
            .strings
            .iter()
            .take(40)
            .map(|s| s.as_str())
            .collect();
        let (e_cpu, e_gpu) = (cpu.embed(&texts), gpu.embed(&texts));
        let (e_cpu, e_gpu) = (e_cpu.concat(), e_gpu.concat());
        assert_eq!(e_cpu.len(), 40 * EMBED_DIM);
        let re = max_rel(&e_cpu, &e_gpu, 1e-2);
        eprintln!("{arch:?} goal embeddings on {spec}: max rel {re:.2e}");
        assert!(re <= REL_TOL, "{arch:?} embeddings: max rel {re}");

        // One hindsight query: 50 states × 40 goals, 600 pairs, the flex embeddings on both.
        let mut rng = Rng::new(9);
        let states = OwnedBatch::random(50, &mut rng).s;
        let pairs: Vec<(u32, u32)> = (0..600)
            .map(|i| ((i * 7 % 50) as u32, (i * 13 % 40) as u32))
            .collect();
        let q = ScoreQuery {
            states,
            goals: e_cpu.clone(),
            pairs,
        };
        let (p_cpu, p_gpu) = (
            cpu.net.score_pairs(&q.states, &q.goals, &q.pairs),
            gpu.net.score_pairs(&q.states, &q.goals, &q.pairs),
        );
        let rp = max_rel(&p_cpu, &p_gpu, 1e-2);
        let mut b_cpu = vec![false; q.pairs.len()];
        let mut b_gpu = vec![false; q.pairs.len()];
        cpu.score(&q, &mut b_cpu);
        gpu.score(&q, &mut b_gpu);
        // A binary reward may only differ where the probability is within rounding of 0.5.
        let flips = (0..q.pairs.len())
            .filter(|&i| b_cpu[i] != b_gpu[i] && (p_cpu[i] - 0.5).abs() > 1e-5)
            .count();
        eprintln!(
            "{arch:?} hindsight scores: max rel {rp:.2e}, {} positives of {}, {flips} flips",
            b_cpu.iter().filter(|&&b| b).count(),
            b_cpu.len()
        );
        assert!(rp <= REL_TOL, "{arch:?} probabilities: max rel {rp}");
        assert_eq!(flips, 0, "{arch:?}: binary rewards differ away from 0.5");
    }
}

#[test]
fn an_absent_device_is_one_line() {
    imagine_common::compute::quiet_mesa();
    // No machine this runs on has 200 discrete GPUs.
    let e = DeviceSpec::Wgpu(199).open("learner.device").unwrap_err();
    eprintln!("{e}");
    assert!(e.starts_with("learner.device = \"wgpu:199\": "), "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");
    // A build with wgpu but without cuda names the missing feature.
    if !cfg!(feature = "cuda") {
        assert_eq!(
            DeviceSpec::Cuda(0).open("learner.device").unwrap_err(),
            "learner.device = \"cuda\" needs a build with --features cuda"
        );
    }
}

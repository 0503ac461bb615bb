//! DDPG update benchmark (MA actor/critic, on the CPU or, with `--device D`, any device).
//!
//! `cargo bench -p imagine-learner --bench ddpg_update` runs the full benchmark (B = 1536 = 6 ×
//! 256 and B = 256, every implementation variant, ≥ 10 timed iterations after warm-up); without
//! `--bench` (e.g. `cargo test --benches`) it runs a tiny smoke pass. Options:
//! `--threads N` (rayon threads, and the shard threads of `host+shards`; default 2),
//! `--shards S` (gradient shards of the `host+shards` variant, default `learner.grad_shards`'s), `--shard-threads T`
//! (threads computing them, default N), `--iters N`, `--warmup N`, `--variant NAME` (repeatable),
//! `--batch B` (repeatable; B is split into shards of 256), `--device D` (`cpu` default,
//! `cuda[:N]`, `wgpu[:N]`, `wgpu-cpu`; off the CPU only the variant the learner runs there,
//! `device-default`: frozen critic, no packed inputs, one thread), `--no-tune-alloc` (keep glibc's
//! malloc defaults instead of [`imagine_learner::tune_allocator`]).
//!
//! One iteration = `Ddpg::update` (host prepare, target forward, actor step through the critic,
//! critic step) + `soft_update` (Polyak on both targets; IMAGINE does it once per 50 updates,
//! timed here every iteration as a separate phase). The `host` variants therefore copy the
//! target networks to the host in every iteration, which the learner does once per cycle.

use std::time::Instant;

use imagine_common::config::{LearnerConfig, PolicyConfig};
use imagine_env::rng::Rng;
use imagine_learner::ddpg::synthetic::OwnedBatch;
use imagine_learner::{Batch, Ddpg, UpdateOptions};

/// Process CPU time (all threads, user + system) in ms, from /proc/self/stat (10 ms ticks).
fn cpu_ms() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = s.rsplit_once(") ").map_or("", |r| r.1);
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    if f.len() > 12 {
        (f[11] + f[12]) * 10.0
    } else {
        f64::NAN
    }
}

fn stats(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (v[0], v[v.len() / 2])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let full = args.iter().any(|a| a == "--bench");
    let get = |name: &str| -> Vec<String> {
        args.windows(2)
            .filter(|w| w[0] == name)
            .map(|w| w[1].clone())
            .collect()
    };
    let num = |name: &str, d: usize| get(name).last().map_or(d, |v| v.parse().expect(name));
    let threads = num("--threads", 2);
    let iters = num("--iters", if full { 12 } else { 1 });
    let warmup = num("--warmup", if full { 3 } else { 0 });
    let mut batches: Vec<usize> = get("--batch").iter().map(|v| v.parse().unwrap()).collect();
    if batches.is_empty() {
        batches = if full { vec![1536, 256] } else { vec![32] };
    }
    // Gradient shards of the `host+shards` variant (`--shards S`, default the learner's).
    let shards = num("--shards", LearnerConfig::default().grad_shards);
    let shard_threads = num("--shard-threads", threads);
    // (name, packed inputs, concurrent steps, host kernels, gradient shards); every variant's
    // actor loss runs through the frozen (no_grad) critic copy, as the update always does.
    let all = [
        ("device-default", false, false, false, 1),
        ("frozen-critic", false, false, false, 1),
        ("fast+frozen", true, false, false, 1),
        ("all+concurrent", true, true, false, 1),
        ("host", true, false, true, 1),
        ("host+concurrent", true, true, true, 1),
        ("host+shards", true, true, true, shards),
    ];
    let mut wanted = get("--variant");
    // `--device D` (cpu, cuda[:N], wgpu[:N], wgpu-cpu): where the networks live.
    let (spec, device) = imagine_common::compute::bench_device(&args);
    // The CPU variants are flex optimisations; elsewhere time what the learner runs there.
    if wanted.is_empty() {
        let on_cpu = imagine_common::compute::is_flex(&device);
        wanted = all
            .iter()
            .map(|v| v.0)
            .filter(|&n| (n == "device-default") != on_cpu)
            .map(String::from)
            .collect();
    }
    let tuned = !args.iter().any(|a| a == "--no-tune-alloc") && imagine_learner::tune_allocator();
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .expect("rayon pool");
    println!(
        "# DDPG update, MA actor/critic, burn 0.22.1 on {spec}, {threads} rayon threads, {iters} timed iterations after {warmup} warm-up, allocator tuned: {tuned}"
    );
    println!(
        "# frozen-critic = reference Actor/Critic::forward, no_grad critic copy in the actor loss (every variant has it)"
    );
    println!(
        "# fast-inputs   = packed MA inputs (zero Δ one-hot/Δ RGB columns skipped, shared first-layer part once per sample)"
    );
    println!(
        "# concurrent    = critic side on a second thread; host = forward/backward by hand around gemm (ddpg/host.rs), burn's Adam; the others: burn autodiff"
    );
    println!(
        "# host+shards   = host kernels on {shards} gradient shards computed by {shard_threads} threads (one gemm thread each), summed in shard order, then both Adam steps at once"
    );
    println!(
        "{:>5} {:<14} {:>9} {:>9} {:>9} {:>9} {:>8} {:>10} {:>10} {:>8}",
        "B",
        "variant",
        "prep",
        "target",
        "actor",
        "critic",
        "polyak",
        "total min",
        "total med",
        "cpu/upd"
    );
    for &b in &batches {
        let mut rng = Rng::new(b as u64);
        let n_shards = b.div_ceil(256);
        let owned: Vec<OwnedBatch> = (0..n_shards)
            .map(|k| OwnedBatch::random((b - 256 * k).min(256), &mut rng))
            .collect();
        let views: Vec<Batch> = owned.iter().map(OwnedBatch::batch).collect();
        for &(name, fast, concurrent, host, grad_shards) in &all {
            if !wanted.is_empty() && !wanted.iter().any(|w| w == name) {
                continue;
            }
            let mut d = Ddpg::new(&PolicyConfig::default(), device.clone(), &mut Rng::new(1));
            d.options = UpdateOptions {
                fast_inputs: fast,
                concurrent_steps: concurrent,
                host_kernels: host,
                grad_shards,
                shard_threads,
            };
            let mut ph: [Vec<f64>; 6] = Default::default();
            let mut cpu0 = 0.0;
            for it in 0..warmup + iters {
                if it == warmup {
                    cpu0 = cpu_ms();
                }
                let t0 = Instant::now();
                let st = d.update(&views);
                let t1 = Instant::now();
                d.soft_update();
                let t2 = Instant::now();
                if it >= warmup {
                    let t = st.times;
                    ph[0].push(t.prepare_ms);
                    ph[1].push(t.target_ms);
                    ph[2].push(t.actor_ms);
                    ph[3].push(t.critic_ms);
                    ph[4].push((t2 - t1).as_secs_f64() * 1e3);
                    ph[5].push((t2 - t0).as_secs_f64() * 1e3);
                }
            }
            let cpu = (cpu_ms() - cpu0) / iters as f64;
            let med: Vec<f64> = ph.iter_mut().map(|v| stats(v).1).collect();
            let (tmin, tmed) = stats(&mut ph[5]);
            println!(
                "{b:>5} {name:<14} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>8.2} {tmin:>10.2} {tmed:>10.2} {cpu:>8.1}",
                med[0], med[1], med[2], med[3], med[4]
            );
        }
    }
    println!(
        "# phases: median wall ms; total = update + soft_update; cpu/upd = process CPU ms per iteration (all threads, 10 ms ticks)"
    );
}

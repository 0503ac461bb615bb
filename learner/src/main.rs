//! `imagine-learner`: the learner process of a run (its loop is in `learner.rs`,
//! `lockstep.rs` and `free_running.rs`). Exit status: docs/processes.md.

use std::process::ExitCode;

use clap::Parser;
use imagine_common::role::{RoleArgs, role_main};
use imagine_learner::learner::Learner;

#[derive(Parser)]
#[command(name = "imagine-learner", version, about = "IMAGINE learner process")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let role = &args.role;
    role_main("imagine-learner", "learner-0", role, |cfg| {
        gemm_threads();
        Learner::new(cfg, &role.run_dir)?.run(&role.run_id, role.launch)
    })
}

/// Without gradient shards (`learner.grad_shards = 1`, or burn autodiff) each DDPG update runs
/// its critic side and its actor step on two OS threads (concurrent steps), both calling gemm
/// through the global rayon pool. On the 2-core machine a one-thread pool is fastest (182 vs
/// 205 ms per update of 6 × 256, hindsight unchanged), so the pool gets half the cores. The
/// sharded host path runs its shards on threads of its own, one per core, each shard's gemm on
/// its thread. RAYON_NUM_THREADS overrides.
fn gemm_threads() {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / 2).max(1);
    match rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
    {
        Ok(()) => tracing::info!(threads, cores, "gemm thread pool"),
        Err(e) => tracing::warn!("gemm thread pool left as it is: {e}"),
    }
}

//! `imagine-learner`: the learner process of a run (its loop is in `learner.rs`,
//! `lockstep.rs` and `free_running.rs`). Exit status: docs/processes.md.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use imagine_common::config::Config;
use imagine_common::exit::RoleError;
use imagine_learner::learner::Learner;

#[derive(Parser)]
#[command(name = "imagine-learner", version, about = "IMAGINE learner process")]
struct Args {
    /// Run id (namespaces shared memory).
    #[arg(long)]
    run_id: String,
    /// Run directory (logs, metrics, checkpoints).
    #[arg(long)]
    run_dir: PathBuf,
    /// The run's resolved config.toml.
    #[arg(long)]
    config: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let _log = match imagine_common::logging::init(&args.run_dir, "learner-0") {
        Ok(g) => g,
        Err(e) => {
            return refuse(RoleError::Refused(format!(
                "{}: {e}",
                args.run_dir.display()
            )));
        }
    };
    let cfg = match Config::load(&args.config) {
        Ok(c) => c,
        Err(e) => return refuse(RoleError::Refused(e.to_string())),
    };
    gemm_threads();
    let result = Learner::new(cfg, &args.run_dir).and_then(|mut l| l.run(&args.run_id));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => refuse(e),
    }
}

/// Log why the learner ends early, print it on stderr, and exit with its status.
fn refuse(e: RoleError) -> ExitCode {
    match &e {
        RoleError::Stopped => tracing::info!("learner stopped by a signal"),
        e => {
            tracing::error!("learner failed: {e}");
            eprintln!("imagine-learner: {e}");
        }
    }
    e.exit_code()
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

//! `imagine-learner`: the learner process of a run (see `coordinator` for its main loop).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use imagine_common::config::{Architecture, Config};
use imagine_learner::coordinator::Learner;
use imagine_learner::{FlatArch, MaArch};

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
            eprintln!("imagine-learner: {}: {e}", args.run_dir.display());
            return ExitCode::from(2);
        }
    };
    let cfg = match Config::load(&args.config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("imagine-learner: {e}");
            return ExitCode::from(2);
        }
    };
    // Each DDPG update runs its target + critic step and its actor step on two OS threads
    // (concurrent steps), both calling gemm through the global rayon pool. On the 2-core
    // machine a one-thread pool is fastest (182 vs 205 ms per update of 6 × 256, hindsight
    // unchanged), so the pool gets half the cores. RAYON_NUM_THREADS overrides.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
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
    let result = match cfg.policy.arch {
        Architecture::Modular => {
            Learner::<MaArch>::new(cfg, &args.run_id, &args.run_dir).and_then(|mut l| l.run())
        }
        Architecture::Flat => {
            Learner::<FlatArch>::new(cfg, &args.run_id, &args.run_dir).and_then(|mut l| l.run())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("learner failed: {e}");
            eprintln!("imagine-learner: {e}");
            ExitCode::FAILURE
        }
    }
}

//! `imagine-config`: resolve a run configuration (preset file + overrides), validate it, and
//! write it out with every default spelled out. Used by `deploy/run_local.sh`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use imagine_common::config::{Config, Schedule};

#[derive(Parser)]
#[command(
    name = "imagine-config",
    version,
    about = "Resolve and validate an IMAGINE run config"
)]
struct Args {
    /// Preset or config file (TOML); omitted = all defaults.
    #[arg(long)]
    file: Option<PathBuf>,
    /// Override run.epochs.
    #[arg(long)]
    epochs: Option<u64>,
    /// Override run.seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override run.actors.
    #[arg(long)]
    actors: Option<usize>,
    /// Use the free-running schedule.
    #[arg(long)]
    free_running: bool,
    /// Override learner.device and reward.device (cpu, cuda[:N], wgpu[:N], wgpu-cpu).
    #[arg(long, value_name = "D")]
    device: Option<String>,
    /// Where to write the resolved config.
    #[arg(long, required_unless_present = "ipc_paths")]
    out: Option<PathBuf>,
    /// Print the shared-memory prefix and the iceoryx2 root of the run in directory RUN_DIR
    /// (its last component is the run id), then exit.
    #[arg(long, value_name = "RUN_DIR")]
    ipc_paths: Option<PathBuf>,
}

fn main() -> ExitCode {
    let a = Args::parse();
    if let Some(dir) = &a.ipc_paths {
        let id = dir.file_name().map(|n| n.to_string_lossy().into_owned());
        let services = imagine_common::wire::Services::new(id.as_deref().unwrap_or(""), dir);
        return match services {
            Ok(s) => {
                println!("{} {}", s.shm_prefix(), s.ipc_root());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("imagine-config: --ipc-paths: {e}");
                ExitCode::from(2)
            }
        };
    }
    let out = a.out.clone().expect("clap requires --out");
    let cfg = match &a.file {
        Some(f) => Config::load(f),
        None => Ok(Config::default()),
    };
    let mut cfg = match cfg {
        Ok(c) => c,
        Err(e) => {
            eprintln!("imagine-config: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(e) = a.epochs {
        cfg.run.epochs = e;
    }
    if let Some(s) = a.seed {
        cfg.run.seed = s;
    }
    if let Some(n) = a.actors {
        cfg.run.actors = n;
    }
    if a.free_running {
        cfg.run.schedule = Schedule::FreeRunning;
    }
    if let Some(d) = &a.device {
        cfg.learner.device = d.clone();
        cfg.reward.device = d.clone();
    }
    if let Err((key, why)) = cfg.validate() {
        eprintln!("imagine-config: {key}: {why}");
        return ExitCode::from(2);
    }
    if let Err(e) = std::fs::write(&out, cfg.to_toml()) {
        eprintln!("imagine-config: {}: {e}", out.display());
        return ExitCode::from(2);
    }
    ExitCode::SUCCESS
}

//! `imagine-reward-trainer`: the reward-function trainer role. `serve` is the process of a run
//! (ingesting episodes over iceoryx2, retraining every 1,200 episodes, publishing the goal book
//! and the reward model; exit statuses in docs/processes.md); `offline` is the reward-function
//! benchmark (scripted episodes, F1 per goal).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use imagine_common::config::Architecture;
use imagine_common::contract::roles::{Role, SERVE};
use imagine_common::exit::ToolStatus;
use imagine_common::role::{RoleArgs, role_main};
use imagine_reward_trainer::offline::{OfflineConfig, run};

#[derive(Parser)]
#[command(
    name = Role::Trainer.binary(),
    version,
    about = "IMAGINE reward-function trainer"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve a run: ingest episodes over iceoryx2, keep goals and reward data, imagine goals,
    /// retrain every second epoch, publish the goal book and the reward model.
    #[command(name = SERVE)]
    Serve(RoleArgs),
    /// Collect scripted episodes, train the reward function on train goals, report F1 per goal
    /// on states of held-out episodes.
    Offline {
        /// Episodes to collect.
        #[arg(long, default_value_t = 50_000)]
        episodes: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Where to write the JSON report.
        #[arg(long)]
        out: PathBuf,
        /// Architecture.
        #[arg(long, value_enum, default_value = "modular")]
        arch: Architecture,
        /// Batches per training epoch (code 200, paper 100).
        #[arg(long)]
        batches_per_epoch: Option<usize>,
        /// Maximum training epochs (code 100).
        #[arg(long)]
        max_epochs: Option<usize>,
        /// Epochs without improvement before stopping (code 15, paper 10).
        #[arg(long)]
        patience: Option<usize>,
        /// States s_t evaluated per held-out episode.
        #[arg(long, default_value_t = 10)]
        eval_steps: usize,
        /// At most this many held-out evaluation episodes.
        #[arg(long, default_value_t = 2000)]
        eval_episodes: usize,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
}

fn main() -> ExitCode {
    imagine_common::role::answer_wire_schema();
    match Cli::parse().command {
        Command::Serve(role) => serve_main(&role),
        Command::Offline {
            episodes,
            seed,
            out,
            arch,
            batches_per_epoch,
            max_epochs,
            patience,
            eval_steps,
            eval_episodes,
            quiet,
        } => {
            let mut cfg = OfflineConfig::new(episodes, seed, arch);
            if let Some(b) = batches_per_epoch {
                cfg.reward.batches_per_epoch = b;
            }
            if let Some(m) = max_epochs {
                cfg.reward.max_epochs = m;
            }
            if let Some(p) = patience {
                cfg.reward.patience = p;
            }
            cfg.eval_steps = eval_steps.max(1);
            cfg.eval_episodes_max = eval_episodes;
            cfg.progress = !quiet;
            offline_main(&cfg, &out)
        }
    }
}

/// The process of a run: logs to `<run-dir>/logs/reward-trainer-0.log`, exit status per
/// docs/processes.md.
fn serve_main(role: &RoleArgs) -> ExitCode {
    role_main(Role::Trainer, role, |cfg| {
        imagine_reward_trainer::serve::serve(cfg, &role.run_id, &role.run_dir, role.launch)
    })
}

/// The offline benchmark: train on scripted episodes, write the JSON report.
fn offline_main(cfg: &OfflineConfig, out: &Path) -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
    if cfg.episodes < 10 {
        eprintln!("imagine-reward-trainer: --episodes: at least 10 episodes are needed");
        return ToolStatus::Refused.into();
    }
    let report = run(cfg);
    let json = serde_json::to_string_pretty(&report).expect("report serialises");
    if let Err(e) = std::fs::write(out, &json) {
        eprintln!("imagine-reward-trainer: {}: {e}", out.display());
        return ToolStatus::Refused.into();
    }
    println!(
        "f1_train {:.3}  f1_test {:.3}  by type {:?}  ({} episodes, {:.0} s) -> {}",
        report.f1_train,
        report.f1_test,
        report.f1_by_type,
        report.episodes,
        report.seconds,
        out.display()
    );
    ExitCode::SUCCESS
}

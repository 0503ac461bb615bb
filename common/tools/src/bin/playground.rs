//! `playground`: replay scenarios, list goal sets, run goal imagination, render episodes,
//! evaluate trained agents (the authors' checkpoint or ours) and convert the authors' checkpoint.
//!
//! Bad input prints one line naming the field and exits with code 2.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use burn::prelude::Device;
use clap::{Parser, Subcommand, ValueEnum};
use imagine_common::config::{Architecture, Config};
use imagine_common::metrics::Real;
use imagine_common::run_dir::{Manifest, RunPaths};
use imagine_env::evaluation::evaluated_sets;
use imagine_env::grammar::{Split, catalog};
use imagine_env::imagination::{
    ImaginationConfig, ImaginationMethod, coverage_precision, imagine_from_train,
};
use imagine_env::playground::Obs;
use imagine_env::scenario::{SCENARIO_STEPS, Scenario};
use imagine_env::social_partner::{Descriptions, describe};
use imagine_tools::evaluation::{
    EvalConfig, EvalReport, Policy, evaluate, evaluate_sets, record_episode,
};
use imagine_tools::import::{
    AuthorsAgent, BurnPolicy, RunPolicy, load_checkpoint_dir, save_checkpoint_dir,
};
use imagine_tools::render::{RenderOptions, render_episode};

#[derive(Parser)]
#[command(
    name = "playground",
    about = "The IMAGINE Playground from the command line",
    version
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
enum SplitArg {
    Train,
    Test,
    Extra,
    All,
}

#[derive(Subcommand)]
enum Command {
    /// Replay a scenario file (scene + 50 actions) and print o_0, o_T and the descriptions as JSON.
    Replay {
        /// Scenario JSON: {"objects":[{type,color,rgb,size,position} x3],"actions":[[a0,a1,a2] x50]}.
        file: PathBuf,
    },
    /// Render an episode as PNG frames and an animated GIF, with the social partner's final
    /// descriptions as the caption: either a scenario file's replay, or one deterministic
    /// evaluation episode of a trained agent for `--goal` (give exactly one of FILE,
    /// --authors-checkpoint, --checkpoint).
    Render {
        /// Scenario JSON (as for `replay`).
        file: Option<PathBuf>,
        /// The authors' checkpoint directory (safetensors + reference.json).
        #[arg(long)]
        authors_checkpoint: Option<PathBuf>,
        /// Our checkpoint directory (actor.bpk + encoder.bpk or reward.bpk).
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Seed of the evaluation scenes (agent episodes).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Which evaluation episode of the goal (agent episodes).
        #[arg(long, default_value_t = 0)]
        episode: usize,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Arena side in pixels (the authors' screen is 800).
        #[arg(long, default_value_t = 480)]
        size: u32,
        /// Write only the GIF, no per-step PNG frames.
        #[arg(long)]
        no_frames: bool,
        /// Goal text to show in the header (required for agent episodes: the goal it pursues).
        #[arg(long)]
        goal: Option<String>,
    },
    /// Evaluate a trained agent: deterministic episodes with the social partner's scene
    /// organisation on all train and test goals, oracle success on the final state. With a
    /// run's checkpoint directory (`runs/<id>/checkpoints`, which has a manifest.json) it is
    /// the evaluation of the epoch that checkpoint closes, with the run's config (seed, goal
    /// sets, episodes, actors), and prints that epoch's metrics-row columns as epochs.csv does
    /// (docs/evaluation.md).
    Evaluate {
        /// The authors' checkpoint directory (safetensors + reference.json).
        #[arg(long)]
        authors_checkpoint: Option<PathBuf>,
        /// Our checkpoint directory (actor.bpk + encoder.bpk or reward.bpk), or a run's
        /// `checkpoints/` directory.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Episodes per train goal [default: 10; a run's: its config's].
        #[arg(long)]
        train_episodes: Option<usize>,
        /// Episodes per test goal [default: 30; a run's: its config's].
        #[arg(long)]
        test_episodes: Option<usize>,
        /// Seed of the scenes [default: 0; a run's: its run seed].
        #[arg(long)]
        seed: Option<u64>,
        /// Write the report as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Convert the authors' checkpoint into our checkpoint format (actor.bpk, reward.bpk).
    ConvertAuthors {
        /// The authors' checkpoint directory.
        #[arg(long)]
        authors_checkpoint: PathBuf,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// List goal sets.
    Goals {
        /// Which set.
        #[arg(long, value_enum, default_value = "all")]
        split: SplitArg,
        /// Show each goal's split and, for test goals, its generalisation type.
        #[arg(long)]
        types: bool,
    },
    /// Run goal imagination on the 191 train goals and print what it imagines.
    Imagine {
        /// Imagination variant.
        #[arg(long, value_enum, default_value = "cgh")]
        variant: ImaginationMethod,
        /// Seed of the processing order (stands in for Python's hash order).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Merge overlapping equivalence sets instead of dropping them (the code drops them).
        #[arg(long)]
        fix_merge: bool,
        /// Print one JSON object instead of lines.
        #[arg(long)]
        json: bool,
    },
}

/// A user error: one line on stderr, exit code 2.
struct UserError(String);

/// `evaluate --json`: the report, and for a run's checkpoint the epoch it closes and that
/// epoch's metrics-row cells as epochs.csv writes them.
#[derive(serde::Serialize)]
struct JsonReport<'a> {
    #[serde(flatten)]
    report: &'a EvalReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    epoch: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    row: Option<&'a BTreeMap<String, Real>>,
}

/// A run's checkpoint directory: the run's files, its config and the epoch whose metrics row
/// the networks in it were evaluated for.
struct RunCheckpoint {
    paths: RunPaths,
    cfg: Config,
    epoch: u64,
}

/// `dir` as a run's `checkpoints/` directory (or the run directory itself), `None` when it is
/// a plain networks directory (no manifest.json). The networks there are the ones the
/// learner wrote with its last checkpoint; at the end of epoch e (the manifest then says
/// epoch e + 1, cycle (e + 1) · cycles_per_epoch) they are the policy and encoder epoch e's
/// evaluation used. A checkpoint inside an epoch (a stopped run) holds networks no row
/// evaluated, and is refused.
fn run_checkpoint(dir: &Path) -> Result<Option<RunCheckpoint>, UserError> {
    let root = if dir.join("manifest.json").is_file() {
        dir.parent().unwrap_or(Path::new("."))
    } else if dir.join("checkpoints").join("manifest.json").is_file() {
        dir
    } else {
        return Ok(None);
    };
    let paths = RunPaths::new(root);
    let Some(m) = Manifest::read(&paths).map_err(UserError)? else {
        return Ok(None);
    };
    let cfg = Config::load(&paths.config()).map_err(|e| UserError(e.to_string()))?;
    let boundary = m.epoch * cfg.run.cycles_per_epoch;
    if m.epoch == 0 || m.cycle != boundary {
        return Err(UserError(format!(
            "{}: the checkpoint is at cycle {} of epoch {} (a stopped run), not at an epoch's \
             end: its networks were not evaluated by any metrics row (resume the run to the \
             epoch's end)",
            paths.manifest().display(),
            m.cycle,
            m.epoch
        )));
    }
    if cfg.policy.arch != Architecture::Modular {
        return Err(UserError(format!(
            "{}: policy.arch is {:?}; the learner writes the networks of modular policies only",
            paths.config().display(),
            cfg.policy.arch
        )));
    }
    Ok(Some(RunCheckpoint {
        paths,
        cfg,
        epoch: m.epoch - 1,
    }))
}

fn read(path: &PathBuf) -> Result<String, UserError> {
    std::fs::read_to_string(path).map_err(|e| UserError(format!("{}: {e}", path.display())))
}

fn load_scenario(path: &PathBuf) -> Result<Scenario, UserError> {
    Scenario::parse(&read(path)?, Some(SCENARIO_STEPS))
        .map_err(|e| UserError(format!("{}: {e}", path.display())))
}

/// Exactly one of the two checkpoint options (plus, for `render`, the scenario file).
fn load_policy(
    authors: Option<&PathBuf>,
    ours: Option<&PathBuf>,
    device: &Device,
) -> Result<BurnPolicy, UserError> {
    match (authors, ours) {
        (Some(d), None) => Ok(AuthorsAgent::load(d, device)
            .map_err(|e| UserError(e.to_string()))?
            .policy(device)),
        (None, Some(d)) => load_checkpoint_dir(d, device).map_err(|e| UserError(e.to_string())),
        _ => Err(UserError(
            "give exactly one of --authors-checkpoint and --checkpoint".into(),
        )),
    }
}

fn caption_of(d: &Descriptions) -> Vec<String> {
    [Split::Train, Split::Test, Split::Extra]
        .into_iter()
        .map(|sp| {
            let v = d.sorted_strings(sp);
            let list = if v.is_empty() {
                "(none)".to_string()
            } else {
                v.join(", ")
            };
            format!("{}: {list}", sp.name())
        })
        .collect()
}

fn run(cli: Cli) -> Result<(), UserError> {
    match cli.command {
        Command::Replay { file } => {
            let s = load_scenario(&file)?;
            let r = s
                .replay()
                .map_err(|e| UserError(format!("{}: {e}", file.display())))?;
            println!("{}", r.to_json());
        }
        Command::Render {
            file,
            authors_checkpoint,
            checkpoint,
            seed,
            episode,
            out,
            size,
            no_frames,
            goal,
        } => {
            let sources = [
                file.is_some(),
                authors_checkpoint.is_some(),
                checkpoint.is_some(),
            ];
            if sources.iter().filter(|&&x| x).count() != 1 {
                return Err(UserError(
                    "render: give exactly one of FILE, --authors-checkpoint, --checkpoint".into(),
                ));
            }
            let (observations, caption): (Vec<Obs>, Vec<String>) = if let Some(file) = &file {
                let s = load_scenario(file)?;
                let r = s
                    .replay()
                    .map_err(|e| UserError(format!("{}: {e}", file.display())))?;
                (r.observations, caption_of(&r.descriptions))
            } else {
                let g = goal.as_deref().ok_or_else(|| {
                    UserError("render: --goal is required with a checkpoint".into())
                })?;
                if catalog().id(g).is_none() {
                    return Err(UserError(format!(
                        "goal: {g:?} is not a train, test or extra goal"
                    )));
                }
                let device = Device::flex();
                let policy =
                    load_policy(authors_checkpoint.as_ref(), checkpoint.as_ref(), &device)?;
                let ep = record_episode(&policy, g, seed, episode);
                let first = &ep.observations[0];
                let last = ep.observations.last().expect("51 observations");
                let d = describe(first, last).map_err(|e| UserError(e.to_string()))?;
                let mut caption = caption_of(&d);
                caption.push(format!(
                    "goal {g:?} {} (seed {seed}, episode {episode})",
                    if ep.success { "reached" } else { "NOT reached" }
                ));
                (ep.observations, caption)
            };
            let opts = RenderOptions {
                size,
                write_frames: !no_frames,
                ..RenderOptions::default()
            };
            let sum = render_episode(&observations, goal.as_deref(), &caption, &out, &opts)
                .map_err(|e| UserError(e.to_string()))?;
            if let (Some(first), Some(last)) = (sum.frames.first(), sum.frames.last()) {
                println!(
                    "wrote {} frames ({}x{}): {} .. {}",
                    sum.frames.len(),
                    sum.width,
                    sum.height,
                    first.display(),
                    last.display()
                );
            }
            if let Some(g) = &sum.gif {
                println!(
                    "wrote {} ({} frames, {}x{}, {} bytes)",
                    g.display(),
                    sum.n_frames,
                    sum.width,
                    sum.height,
                    sum.gif_bytes
                );
            }
        }
        Command::Evaluate {
            authors_checkpoint,
            checkpoint,
            train_episodes,
            test_episodes,
            seed,
            json,
            quiet,
        } => {
            let device = Device::flex();
            let run = match (&authors_checkpoint, &checkpoint) {
                (None, Some(d)) => run_checkpoint(d)?,
                _ => None,
            };
            let (report, run_row) = if let Some(run) = run {
                for (given, flag) in [
                    (train_episodes.is_some(), "--train-episodes"),
                    (test_episodes.is_some(), "--test-episodes"),
                    (seed.is_some(), "--seed"),
                ] {
                    if given {
                        return Err(UserError(format!(
                            "{flag}: a run's checkpoint is evaluated with its config ({})",
                            run.paths.config().display()
                        )));
                    }
                }
                let dir = run.paths.checkpoints();
                let policy = RunPolicy::load(&dir, run.cfg.policy.arch, &device)
                    .map_err(|e| UserError(e.to_string()))?;
                let (r, e) = (&run.cfg.run, &run.cfg.eval);
                let cfg = EvalConfig {
                    train_episodes: e.train_episodes,
                    test_episodes: e.test_episodes,
                    seed: r.seed,
                    epoch: run.epoch,
                    actors: r.actors as u32,
                    progress: !quiet,
                };
                let (train, test) =
                    evaluated_sets(run.epoch, r.epochs, e.train_every, e.test_every);
                let report = evaluate_sets(&policy, &cfg, train, test);
                (report, Some(run.epoch))
            } else {
                let policy =
                    load_policy(authors_checkpoint.as_ref(), checkpoint.as_ref(), &device)?;
                let cfg = EvalConfig {
                    train_episodes: train_episodes.unwrap_or(10),
                    test_episodes: test_episodes.unwrap_or(30),
                    seed: seed.unwrap_or(0),
                    progress: !quiet,
                    ..EvalConfig::default()
                };
                (evaluate(&policy as &dyn Policy, &cfg), None)
            };
            print!("{}", report.table());
            // The row's cells as epochs.csv writes them (Real: 6 decimals, NaN empty).
            let row: BTreeMap<String, Real> = report
                .row()
                .into_iter()
                .map(|(k, v)| (k, Real(v)))
                .collect();
            if let Some(epoch) = run_row {
                let mut names = vec!["epoch".to_string()];
                let mut cells = vec![epoch.to_string()];
                for (k, _) in report.row() {
                    let cell = serde_json::to_value(row[&k]).expect("a cell");
                    cells.push(cell.as_str().unwrap_or_default().to_string());
                    names.push(k);
                }
                println!("epoch {epoch}: the columns of its metrics/epochs.csv row");
                println!("{}", names.join(","));
                println!("{}", cells.join(","));
            }
            if let Some(path) = json {
                let out = JsonReport {
                    report: &report,
                    epoch: run_row,
                    row: run_row.map(|_| &row),
                };
                let text = serde_json::to_string_pretty(&out).expect("serialisable report");
                std::fs::write(&path, text + "\n")
                    .map_err(|e| UserError(format!("{}: {e}", path.display())))?;
                println!("wrote {}", path.display());
            }
        }
        Command::ConvertAuthors {
            authors_checkpoint,
            out,
        } => {
            let device = Device::flex();
            let agent = AuthorsAgent::load(&authors_checkpoint, &device)
                .map_err(|e| UserError(e.to_string()))?;
            save_checkpoint_dir(&agent.actor, &agent.reward, &out)
                .map_err(|e| UserError(e.to_string()))?;
            println!(
                "wrote {} and {}",
                out.join("actor.bpk").display(),
                out.join("reward.bpk").display()
            );
        }
        Command::Goals { split, types } => {
            let c = catalog();
            let splits: &[Split] = match split {
                SplitArg::Train => &[Split::Train],
                SplitArg::Test => &[Split::Test],
                SplitArg::Extra => &[Split::Extra],
                SplitArg::All => &[Split::Train, Split::Test, Split::Extra],
            };
            for &s in splits {
                for id in c.ids(s) {
                    if types {
                        let t = c
                            .test_type(id)
                            .map(|t| format!("\ttype {t}"))
                            .unwrap_or_default();
                        println!("{}\t{}{t}", c.text(id), s.name());
                    } else {
                        println!("{}", c.text(id));
                    }
                }
            }
        }
        Command::Imagine {
            variant,
            seed,
            fix_merge,
            json,
        } => {
            let config = ImaginationConfig {
                variant,
                fix_merge,
                ..ImaginationConfig::default()
            };
            let (_, imagined) = imagine_from_train(config, seed);
            let c = catalog();
            // Which split an imagined goal falls in, and a test goal's generalisation type.
            let label = |g: &str| match c.id(g) {
                Some(id) => (c.split(id).name(), c.test_type(id)),
                None => ("none", None),
            };
            let (coverage, precision) = coverage_precision(&imagined);
            let in_test = imagined.iter().filter(|g| label(g).0 == "test").count();
            if json {
                let goals: Vec<serde_json::Value> = imagined
                    .iter()
                    .map(|g| {
                        let (split, t) = label(g);
                        serde_json::json!({"goal": g, "split": split, "type": t})
                    })
                    .collect();
                let out = serde_json::json!({
                    "variant": config.variant.name(),
                    "seed": seed,
                    "fix_merge": fix_merge,
                    "imagined": goals,
                    "count": imagined.len(),
                    "in_test": in_test,
                    "coverage": coverage,
                    "precision": precision,
                });
                println!("{out}");
            } else {
                for g in &imagined {
                    match label(g) {
                        (split, Some(t)) => println!("{g}\t{split}\ttype {t}"),
                        (split, None) => println!("{g}\t{split}"),
                    }
                }
                println!(
                    "# variant {} seed {seed}: {} imagined, {in_test} in test, coverage {coverage:.4}, precision {precision:.4}",
                    config.variant.name(),
                    imagined.len()
                );
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    // Die quietly on a closed pipe (`playground goals | head`) instead of panicking in println!.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(UserError(msg)) => {
            eprintln!("playground: {msg}");
            imagine_common::exit::ToolStatus::Refused.into()
        }
    }
}

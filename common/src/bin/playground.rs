//! `playground`: replay scenarios, list goal sets, run goal imagination, render episodes.
//!
//! Bad input prints one line naming the field and exits with code 2.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use imagine_common::grammar::{Split, catalog};
use imagine_common::imagination::{
    ImaginationConfig, ImaginationMethod, coverage_precision, imagine_from_train,
};
use imagine_common::render::{RenderOptions, render_episode};
use imagine_common::scenario::{SCENARIO_STEPS, Scenario};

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

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
enum VariantArg {
    /// Construction-grammar heuristic.
    Cgh,
    /// Half of CGH's test and non-test candidates.
    LowCoverage,
    /// CGH plus as many random sentences as it has non-test candidates.
    LowPrecision,
    /// Test goals only, plus the 8 "flower" goals.
    Oracle,
    /// The code's random variant: CGH's non-test candidates plus random filler.
    #[value(alias = "random")]
    RandomCode,
    /// The paper's random variant: random sentences only.
    RandomPaper,
}

impl From<VariantArg> for ImaginationMethod {
    fn from(v: VariantArg) -> ImaginationMethod {
        match v {
            VariantArg::Cgh => ImaginationMethod::Cgh,
            VariantArg::LowCoverage => ImaginationMethod::LowCoverage,
            VariantArg::LowPrecision => ImaginationMethod::LowPrecision,
            VariantArg::Oracle => ImaginationMethod::Oracle,
            VariantArg::RandomCode => ImaginationMethod::RandomCode,
            VariantArg::RandomPaper => ImaginationMethod::RandomPaper,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Replay a scenario file (scene + 50 actions) and print o_0, o_T and the descriptions as JSON.
    Replay {
        /// Scenario JSON: {"objects":[{type,color,rgb,size,position} x3],"actions":[[a0,a1,a2] x50]}.
        file: PathBuf,
    },
    /// Replay a scenario file and render it: PNG frames and an animated GIF, with the social
    /// partner's final descriptions as the caption.
    Render {
        /// Scenario JSON (as for `replay`).
        file: PathBuf,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Arena side in pixels (the authors' screen is 800).
        #[arg(long, default_value_t = 480)]
        size: u32,
        /// Write only the GIF, no per-step PNG frames.
        #[arg(long)]
        no_frames: bool,
        /// Goal text to show in the header.
        #[arg(long)]
        goal: Option<String>,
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
        variant: VariantArg,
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

fn read(path: &PathBuf) -> Result<String, UserError> {
    std::fs::read_to_string(path).map_err(|e| UserError(format!("{}: {e}", path.display())))
}

fn load_scenario(path: &PathBuf) -> Result<Scenario, UserError> {
    Scenario::parse(&read(path)?, Some(SCENARIO_STEPS))
        .map_err(|e| UserError(format!("{}: {e}", path.display())))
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
            out,
            size,
            no_frames,
            goal,
        } => {
            let s = load_scenario(&file)?;
            let r = s
                .replay()
                .map_err(|e| UserError(format!("{}: {e}", file.display())))?;
            let d = &r.descriptions;
            let caption: Vec<String> = [Split::Train, Split::Test, Split::Extra]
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
                .collect();
            let opts = RenderOptions {
                size,
                write_frames: !no_frames,
                ..RenderOptions::default()
            };
            let sum = render_episode(&r.observations, goal.as_deref(), &caption, &out, &opts)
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
                method: variant.into(),
                fix_merge,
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
                    "variant": config.method.name(),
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
                    config.method.name(),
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
            ExitCode::from(2)
        }
    }
}

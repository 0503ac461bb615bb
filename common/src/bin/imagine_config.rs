//! `imagine-config`: resolve a run configuration (preset file + overrides), validate it, and
//! write it out with every default spelled out. Used by the launcher (`deploy/run_local.sh`),
//! which reports the last line this prints on stderr: every refusal is one line, status 2.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use imagine_common::config::{Available, Config, MemoryNeed};
use imagine_common::contract::overrides::Overrides;
use imagine_common::exit::ToolStatus;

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
    #[command(flatten)]
    overrides: Overrides,
    /// Where to write the resolved config (atomically: a kill or a full disk leaves the old
    /// file or the new one, never a torn one).
    #[arg(long, required_unless_present_any = ["ipc_paths", "check_memory"])]
    out: Option<PathBuf>,
    /// Refuse (status 2) a config whose run needs more memory than this machine has available
    /// (MemAvailable, or the cgroup limit where smaller); without --out nothing is written.
    #[arg(long)]
    check_memory: bool,
    /// Print the shared-memory prefix and the iceoryx2 root of the run in directory RUN_DIR
    /// (its last component is the run id), then exit.
    #[arg(long, value_name = "RUN_DIR")]
    ipc_paths: Option<PathBuf>,
}

fn main() -> ExitCode {
    imagine_common::role::answer_wire_schema();
    let a = match Args::try_parse() {
        Ok(a) => a,
        Err(e) if !e.use_stderr() => e.exit(), // --help, --version
        Err(e) => {
            // One line: the launcher shows the last one.
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("bad arguments");
            say(&format!(
                "imagine-config: {}",
                first.trim_start_matches("error: ")
            ));
            return ToolStatus::Refused.into();
        }
    };
    if let Some(dir) = &a.ipc_paths {
        let id = dir.file_name().map(|n| n.to_string_lossy().into_owned());
        let services = imagine_common::wire::Services::new(id.as_deref().unwrap_or(""), dir);
        return match services {
            Ok(s) => {
                println!("{} {}", s.shm_prefix(), s.ipc_root());
                ExitCode::SUCCESS
            }
            Err(e) => {
                say(&format!("imagine-config: --ipc-paths: {e}"));
                ToolStatus::Refused.into()
            }
        };
    }
    let cfg = match &a.file {
        Some(f) => Config::load(f),
        None => Ok(Config::default()),
    };
    let mut cfg = match cfg {
        Ok(c) => c,
        Err(e) => {
            say(&format!("imagine-config: {e}"));
            return ToolStatus::Refused.into();
        }
    };
    cfg.apply(&a.overrides);
    if let Err((key, why)) = cfg.validate() {
        say(&format!("imagine-config: {key}: {why}"));
        return ToolStatus::Refused.into();
    }
    if a.check_memory
        && let Some(available) = Available::now()
        && let Some(why) = MemoryNeed::of(&cfg).refusal(&cfg, &available)
    {
        say(&format!("imagine-config: {why}"));
        return ToolStatus::Refused.into();
    }
    let Some(out) = &a.out else {
        return ExitCode::SUCCESS;
    };
    if let Err(e) = imagine_common::durable::write_atomic(out, cfg.to_toml().as_bytes()) {
        say(&format!("imagine-config: {e}"));
        return ToolStatus::Refused.into();
    }
    ExitCode::SUCCESS
}

/// A line on stderr; never a panic when stderr cannot be written (the status says it all).
fn say(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{line}");
}

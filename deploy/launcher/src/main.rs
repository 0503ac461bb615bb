//! `imagine-launch`: the launcher of an IMAGINE run, what `deploy/run_local.sh` execs. It owns
//! the run directory (`run.lock`), resolves the config with `imagine-config`, clears what an
//! earlier launch left, starts and supervises the actors, the learner and the reward-trainer,
//! and stops them in order when asked. The contract it keeps is `docs/processes.md`.

mod budget;
mod builds;
mod cleanup;
mod cli;
mod config;
mod log;
mod progress;
mod roles;
mod signals;
mod summary;
mod supervise;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::mpsc::Receiver;
use std::time::Duration;

use cleanup::IpcPaths;
use cli::Args;
use config::{RunSettings, TempConfig};
use imagine_contract::layout::{self, RunPaths};
use imagine_contract::lock::{self, Lock, LockError};
use imagine_contract::metrics::EpochRow;
use imagine_contract::status::ToolStatus;
use log::{Log, shown};
use supervise::{Outcome, Plan, Supervisor, TERM_GRACE};

/// Why a launch ended before or around the supervision: refused (2) or failed (1).
#[derive(Debug, thiserror::Error)]
enum Fatal {
    /// Bad option or config, a run too big for the memory, a run directory that cannot be made
    /// or written (a runs directory that is a file, a read-only or full disk), live run,
    /// changed config on resume, unsafe IPC root.
    #[error("{0}")]
    Refused(String),
    /// Anything else (the current directory or this binary's path unknown, …).
    #[error("{0}")]
    Failed(String),
}

/// A file operation under the run directory failed: a refusal naming the path (retrying
/// would meet the same disk).
fn disk(path: &Path, e: impl std::fmt::Display) -> Fatal {
    Fatal::Refused(format!("{}: {e}", shown(path)))
}

impl Fatal {
    fn status(&self) -> ToolStatus {
        match self {
            Fatal::Refused(_) => ToolStatus::Refused,
            Fatal::Failed(_) => ToolStatus::Failed,
        }
    }
}

fn main() -> ExitCode {
    // First of all, so that from here on SIGTERM is a request to stop in order.
    let signals = match signals::install() {
        Ok(s) => s,
        Err(e) => {
            let _ = writeln!(
                std::io::stderr(),
                "imagine-launch: cannot install the signal handlers: {e}"
            );
            return ToolStatus::Failed.into();
        }
    };
    let args = Args::from_env();
    let mut log = Log::new();
    match launch(&args, &signals, &mut log) {
        Ok(status) => status.into(),
        Err(e) => {
            log.last(&format!("imagine-launch: {e}"));
            e.status().into()
        }
    }
}

/// One launch, top to bottom; returns the exit status of a run that got to start.
fn launch(args: &Args, signals: &Receiver<i32>, log: &mut Log) -> Result<ToolStatus, Fatal> {
    let env = Env::discover(args).map_err(Fatal::Failed)?;
    // Processes of two builds drop each other's every message: refused before anything starts.
    let wire_schema = builds::check_one_build(&env.bin_dir).map_err(Fatal::Refused)?;
    // Checked before anything is made: a typo in a preset name, a bad value, a run too big for
    // this machine's memory leave no run directory.
    let source = config_source(args, &env)?;
    if !args.resume {
        let file = source
            .as_deref()
            .expect("a fresh launch has a config source");
        config::resolve(&env.tool("imagine-config"), file, &args.overrides, None)
            .map_err(Fatal::Refused)?;
    }
    let run = RunDir::open(args, &env)?;
    let _lock = Lock::run(&run.dir).map_err(|e| lock_refusal(&run, e))?;
    if !args.resume {
        run.refuse_if_used()?;
    }
    // Before anything is written: a refused launch leaves only run.lock behind.
    let ipc = IpcPaths::query(&env.tool("imagine-config"), &run.dir).map_err(Fatal::Refused)?;
    let dead_neighbour = refuse_a_colliding_run(&run, &ipc)?;
    prepare_config(args, &env, &run, source.as_deref(), log)?;
    let paths = RunPaths::new(&run.dir);
    let launcher_log = paths.launcher_log();
    log.attach(&launcher_log)
        .map_err(|e| disk(&launcher_log, e))?;
    let config = paths.config();
    let text = std::fs::read_to_string(&config).map_err(|e| disk(&config, e))?;
    let settings = RunSettings::parse(&text, &shown(&config)).map_err(Fatal::Refused)?;
    for d in layout::DIRS {
        let p = run.dir.join(d);
        std::fs::create_dir_all(&p).map_err(|e| disk(&p, e))?;
    }
    if let Some(other) = dead_neighbour {
        log.event(&format!(
            "the shared-memory names were left by the run {}, which is not running: removing them",
            shown(&other)
        ));
    }
    clean_before(&run, &ipc, log)?;
    log.event(&format!(
        "run {}: {} actors + learner + reward-trainer, {} epochs ({} done); logs in {}",
        run.id,
        settings.actors,
        settings.epochs,
        progress::epochs_done(&run.dir),
        shown(&paths.logs())
    ));
    let plan = Plan {
        run_id: run.id.clone(),
        run_dir: run.dir.clone(),
        config,
        bin_dir: env.bin_dir.clone(),
        wire_schema,
        actors: settings.actors,
        epochs: settings.epochs,
        launch: launch_token(),
        max_restarts: args.max_restarts,
        stop_grace: Duration::from_secs_f64(args.stop_grace),
    };
    let outcome = Supervisor::new(&plan, log, signals).run();
    clean_after(&run, &ipc, log);
    let mut last = last_line(&outcome, &run, args, settings.epochs);
    if matches!(outcome, Outcome::Finished) {
        // What a user reads at the end: the final rates and what to run next.
        let report = env.repo.join("deploy/report");
        // The binaries as the user knows them (target/release/), not where a symlinked target
        // directory resolves to.
        let usual = env.repo.join("target/release");
        let bin_dir = if usual.canonicalize().ok() == env.bin_dir.canonicalize().ok() {
            usual
        } else {
            env.bin_dir.clone()
        };
        for line in summary::lines(&run.dir, &report, &bin_dir.join("playground")) {
            last.push('\n');
            last.push_str(&line);
        }
    }
    log.last(&last);
    Ok(outcome.status())
}

/// Where things are: the role binaries, the repository (presets, default runs directory) and
/// the directory the user launched from (relative paths are theirs).
struct Env {
    bin_dir: PathBuf,
    repo: PathBuf,
    cwd: PathBuf,
}

impl Env {
    fn discover(args: &Args) -> Result<Env, String> {
        let cwd = std::env::current_dir().map_err(|e| format!("current directory: {e}"))?;
        let exe = std::env::current_exe().map_err(|e| format!("this binary's path: {e}"))?;
        let exe_dir = exe.parent().unwrap_or(Path::new("/")).to_path_buf();
        let bin_dir = args
            .bin_dir
            .clone()
            .or_else(|| std::env::var_os("IMAGINE_BIN_DIR").map(PathBuf::from))
            .map_or(exe_dir.clone(), |d| cwd.join(d));
        // run_local.sh says where the repository is; a direct call from target/release/ finds
        // it two levels up.
        let repo = std::env::var_os("IMAGINE_REPO")
            .map(|d| cwd.join(d))
            .or_else(|| {
                let up = exe_dir.ancestors().nth(2)?;
                up.join("deploy/presets").is_dir().then(|| up.to_path_buf())
            })
            .unwrap_or_else(|| cwd.clone());
        Ok(Env { bin_dir, repo, cwd })
    }

    fn tool(&self, name: &str) -> PathBuf {
        self.bin_dir.join(name)
    }
}

/// The run directory of this launch.
struct RunDir {
    id: String,
    /// Absolute and canonical: the roles get it on their command line, and leftovers of an
    /// earlier launch are recognised by it.
    dir: PathBuf,
}

impl RunDir {
    fn open(args: &Args, env: &Env) -> Result<RunDir, Fatal> {
        let id = match (&args.run_id, args.resume) {
            (Some(id), _) => id.clone(),
            (None, true) => return Err(Fatal::Refused("--resume needs --run-id".into())),
            (None, false) => default_run_id(args),
        };
        let runs = match &args.runs_dir {
            Some(d) => env.cwd.join(d),
            None => env.repo.join("runs"),
        };
        let dir = runs.join(&id);
        // A runs directory that is a file (or has one on its path) fails create_dir_all with
        // "Not a directory" naming the run directory: name what is wrong instead.
        if let Some(file) = runs.ancestors().find(|a| a.is_file()) {
            let inside = if file == runs {
                String::new()
            } else {
                format!(": {}", shown(file))
            };
            return Err(Fatal::Refused(format!(
                "runs directory {}{inside} is a file, not a directory",
                shown(&runs)
            )));
        }
        if args.resume && !dir.is_dir() {
            return Err(Fatal::Refused(format!(
                "--resume: no run directory {}; start the run without --resume",
                shown(&dir)
            )));
        }
        std::fs::create_dir_all(&dir).map_err(|e| {
            Fatal::Refused(format!(
                "cannot make the run directory {}: {e}",
                shown(&dir)
            ))
        })?;
        let dir = dir.canonicalize().map_err(|e| disk(&dir, e))?;
        Ok(RunDir { id, dir })
    }

    /// A fresh launch must not write into a run that exists (run.lock alone does not count:
    /// it is left by every launch, even one that was refused).
    fn refuse_if_used(&self) -> Result<(), Fatal> {
        let used = std::fs::read_dir(&self.dir)
            .map_err(|e| disk(&self.dir, e))?
            .flatten()
            .any(|e| e.file_name() != layout::LOCK);
        if used {
            return Err(Fatal::Refused(format!(
                "{} exists; continue it with --resume or pick another --run-id",
                shown(&self.dir)
            )));
        }
        Ok(())
    }
}

fn default_run_id(args: &Args) -> String {
    let stem = match (&args.preset, &args.config) {
        (Some(p), _) => p.as_str(),
        (None, Some(_)) => "custom",
        (None, None) => cli::DEFAULT_PRESET,
    };
    // "2026-05-01T12:03:04+02:00" → "20260501-120304".
    let t: String = log::timestamp()
        .chars()
        .take(19)
        .filter(|c| c.is_ascii_digit() || *c == 'T')
        .collect();
    format!("{stem}-{}", t.replace('T', "-"))
}

fn lock_refusal(run: &RunDir, e: LockError) -> Fatal {
    match e {
        LockError::Held { pid, .. } => Fatal::Refused(format!(
            "run {} is live: its launcher{} holds {}",
            run.id,
            pid.map(|p| format!(" (pid {p})")).unwrap_or_default(),
            shown(&RunPaths::new(&run.dir).lock())
        )),
        // Cannot be made or written: a read-only or full disk, named by the error.
        LockError::Io { path, source } => disk(&path, source),
    }
}

/// The file the config comes from: `--preset`, `--config`, the default preset for a fresh
/// launch, or `None` (the stored config) for `--resume` without either.
fn config_source(args: &Args, env: &Env) -> Result<Option<PathBuf>, Fatal> {
    if let Some(p) = &args.preset {
        return preset_file(env, p).map(Some);
    }
    if let Some(c) = &args.config {
        // Relative to where the user launched from, which run_local.sh keeps.
        let f = env.cwd.join(c);
        if !f.is_file() {
            return Err(Fatal::Refused(format!(
                "config file {} not found",
                c.display()
            )));
        }
        return Ok(Some(f));
    }
    if args.resume {
        return Ok(None);
    }
    preset_file(env, cli::DEFAULT_PRESET).map(Some)
}

/// Write `<run>/config.toml` (fresh launch), or check that the config asked for equals the
/// stored one (`--resume`). Either way `imagine-config` resolves it, validates it and checks
/// the memory the run needs against what this machine has.
fn prepare_config(
    args: &Args,
    env: &Env,
    run: &RunDir,
    source: Option<&Path>,
    log: &mut Log,
) -> Result<(), Fatal> {
    let stored = RunPaths::new(&run.dir).config();
    let tool = env.tool("imagine-config");
    let overrides = &args.overrides;
    if !args.resume {
        let file = source.expect("a fresh launch always has a config source");
        return config::resolve(&tool, file, overrides, Some(&stored)).map_err(Fatal::Refused);
    }
    if !stored.is_file() {
        return Err(Fatal::Refused(format!(
            "--resume: {} has no config.toml; start the run without --resume",
            shown(&run.dir)
        )));
    }
    // The run is ours from here: its log tells why a resume was refused.
    let launcher_log = RunPaths::new(&run.dir).launcher_log();
    log.attach(&launcher_log)
        .map_err(|e| disk(&launcher_log, e))?;
    // Resolved again even when nothing is asked to change: that checks the memory on this
    // machine, and a stored file that lost its end (it is written with every key) is refused,
    // naming it, instead of resuming with defaults. Overrides without --preset/--config apply
    // to the stored config: `--resume --epochs 8` asks to change run.epochs, which is refused
    // like any other change.
    let as_stored = source.is_none() && !args.overrides.any();
    let base = source.unwrap_or(&stored);
    let fresh = TempConfig::new(&run.dir);
    config::resolve(&tool, base, overrides, Some(fresh.path())).map_err(Fatal::Refused)?;
    let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| disk(p, e));
    let (old, new) = (read(&stored)?, read(fresh.path())?);
    let change = config::first_change(&old, &shown(&stored), &new, "the resolved config")
        .map_err(Fatal::Refused)?;
    match change {
        Some(c) if as_stored && c.old.is_none() => Err(Fatal::Refused(format!(
            "{}: {} missing: the file is incomplete (truncated?), a run's config holds every key",
            shown(&stored),
            c.key
        ))),
        Some(c) => Err(Fatal::Refused(c.refusal(&shown(&stored)))),
        None if as_stored => {
            log.event("resuming with the stored config");
            Ok(())
        }
        None => {
            log.event("resuming: the config asked for equals the stored one");
            Ok(())
        }
    }
}

fn preset_file(env: &Env, name: &str) -> Result<PathBuf, Fatal> {
    let dir = env.repo.join("deploy/presets");
    let f = dir.join(format!("{name}.toml"));
    if f.is_file() {
        return Ok(f);
    }
    let mut have: Vec<String> = std::fs::read_dir(&dir)
        .map(|d| {
            d.flatten()
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    n.strip_suffix(".toml").map(str::to_string)
                })
                .collect()
        })
        .unwrap_or_default();
    have.sort();
    Err(Fatal::Refused(format!(
        "no preset '{name}' in {} (have: {})",
        shown(&dir),
        have.join(" ")
    )))
}

/// The run's shared-memory names are a 40-bit hash of its directory: when they are already
/// another directory's, that run's files must not be touched while it lives (refused, naming
/// it); a dead one's leftovers are removed with ours (returned: that run's directory).
fn refuse_a_colliding_run(run: &RunDir, ipc: &IpcPaths) -> Result<Option<PathBuf>, Fatal> {
    let Some(other) = ipc.owner().filter(|o| *o != run.dir) else {
        return Ok(None);
    };
    if let Some(pid) = lock::run_holder(&other) {
        let pid = pid
            .map(|p| format!(" (launcher pid {p})"))
            .unwrap_or_default();
        return Err(Fatal::Refused(format!(
            "the shared-memory names of {} collide with those of the live run {}{pid}; use \
             another --run-id",
            shown(&run.dir),
            shown(&other)
        )));
    }
    Ok(Some(other))
}

/// Before the start: stop what an earlier launch of this run left, and remove its shared
/// memory (it would block or confuse the new processes).
fn clean_before(run: &RunDir, ipc: &IpcPaths, log: &mut Log) -> Result<(), Fatal> {
    let stopped = cleanup::stop_leftovers(&run.dir, TERM_GRACE).map_err(Fatal::Failed)?;
    if !stopped.is_empty() {
        log.event(&format!(
            "stopped {} leftover process(es) of an earlier launch of this run (pid {})",
            stopped.len(),
            join(&stopped)
        ));
    }
    match ipc.remove() {
        Ok(0) => Ok(()),
        Ok(n) => {
            log.event(&format!(
                "removed {n} shared-memory entries of an earlier launch"
            ));
            Ok(())
        }
        Err(e) => Err(Fatal::Refused(e)),
    }
}

/// After the end: the same clean-up; what fails is only reported (the run's outcome stands).
fn clean_after(run: &RunDir, ipc: &IpcPaths, log: &mut Log) {
    match cleanup::stop_leftovers(&run.dir, TERM_GRACE) {
        Ok(p) if p.is_empty() => {}
        Ok(p) => log.event(&format!("stopped left-over process(es) {}", join(&p))),
        Err(e) => log.event(&e),
    }
    if let Err(e) = ipc.remove() {
        log.event(&format!("shared memory not removed: {e}"));
    }
}

/// What the launch prints last (docs/processes.md, "The launcher's exit status").
fn last_line(outcome: &Outcome, run: &RunDir, args: &Args, epochs: u64) -> String {
    let id = &run.id;
    match outcome {
        Outcome::Finished => format!(
            "run {id} finished: metrics in {}",
            shown(&RunPaths::new(&run.dir).metrics_of::<EpochRow>())
        ),
        Outcome::Stopped => {
            let done = progress::epochs_done(&run.dir);
            let mut again = format!("deploy/run_local.sh --resume --run-id {id}");
            if args.runs_dir.is_some()
                && let Some(runs) = run.dir.parent()
            {
                again.push_str(&format!(" --runs-dir {}", runs.display()));
            }
            format!("stopped at epoch {done} of {epochs}; resume with {again}")
        }
        Outcome::Refused(line) => line.clone(),
        Outcome::Failed(why) => format!(
            "run {id} failed: {why}; logs in {}",
            shown(&RunPaths::new(&run.dir).logs())
        ),
    }
}

/// A token for this launch: 64 random bits from the kernel (never 0), or, if that fails, this
/// process's pid and start time (distinct between the launches of one run all the same).
fn launch_token() -> u64 {
    let mut b = [0u8; 8];
    // SAFETY: getrandom writes at most `b.len()` bytes into `b`.
    let n = unsafe { libc::getrandom(b.as_mut_ptr().cast(), b.len(), 0) };
    let t = u64::from_le_bytes(b);
    if n == 8 && t != 0 {
        return t;
    }
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_nanos() as u64);
    (now ^ ((std::process::id() as u64) << 40)) | 1
}

fn join(pids: &[i32]) -> String {
    pids.iter()
        .map(i32::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

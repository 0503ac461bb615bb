//! Local mode: the sweep's runs on this machine, a few at a time, each on its own cores.
//!
//! Each launcher (`deploy/run_local.sh`) starts in its own process group, so a Ctrl-C in the
//! terminal reaches only the sweeper, which then stops every launcher the documented way
//! (SIGTERM, and SIGINT for a second Ctrl-C); `PR_SET_PDEATHSIG` stops a launcher whose
//! sweeper died without that.

use std::collections::VecDeque;
use std::fs::OpenOptions;
use std::io::Write;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use imagine_contract::layout::RunPaths;
use imagine_contract::lock::{Lock, LockError};
use imagine_contract::overrides::Overrides;
use imagine_contract::status::killed_by;

use crate::cores::{self, Mask};
use crate::error::{Error, IoContext};
use crate::layout::{Layout, tail};
use crate::spec::{RunSpec, Sweep};
use crate::status::{self, QueueView, Record, State};

/// How a local sweep ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Every run is done.
    AllDone,
    /// These runs did not finish (failed, or stopped without being asked).
    NotFinished(Vec<String>),
    /// Stopped by SIGINT/SIGTERM; the unfinished runs resume when the sweep is run again.
    Stopped,
}

/// Settings of a local sweep.
#[derive(Debug, Clone)]
pub struct LocalOptions {
    /// The repository root (`deploy/run_local.sh` is under it).
    pub repo: PathBuf,
    /// At most this many runs at once (default: the cores ÷ cores per run).
    pub parallel: Option<usize>,
    /// The command that continues the sweep (printed when it is stopped).
    pub continue_cmd: String,
    /// How long stopping launchers may take before they are killed.
    pub stop_deadline: Duration,
    /// Lines of a failed run's launcher output to show.
    pub tail_lines: usize,
}

static SIGNALS: AtomicUsize = AtomicUsize::new(0);

extern "C" fn on_signal(_: libc::c_int) {
    SIGNALS.fetch_add(1, Ordering::SeqCst);
}

/// Count SIGINT and SIGTERM instead of dying of them.
fn install_signal_handlers() {
    // SAFETY: the handler only touches an atomic, which is async-signal-safe.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_signal as *const () as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
    }
}

/// The sweep's lock (`sweep.lock`, the contract's [`Lock`], as a run's `run.lock`): one live
/// `deploy/sweep run` per sweep, so no run is launched twice. Taken, or says which process
/// holds it.
fn take_lock(layout: &Layout) -> Result<Lock, Error> {
    std::fs::create_dir_all(&layout.dir).at(&layout.dir)?;
    Lock::acquire(&layout.lock_file()).map_err(|e| match e {
        LockError::Held { path, pid } => Error::Input(format!(
            "{}: another deploy/sweep run of this sweep is live (pid {}); wait for it or stop it",
            path.display(),
            pid.map_or("?".into(), |p| p.to_string())
        )),
        LockError::Io { path, source } => Error::io(path, source),
    })
}

struct Live {
    run: RunSpec,
    child: Child,
    slot: usize,
    started: Instant,
}

/// Run every unfinished run of `sweep` (condition files already written, see
/// [`crate::prepare`]); done runs are skipped, started ones resume.
pub fn run(
    sweep: &Sweep,
    layout: &Layout,
    condition_files: &[PathBuf],
    opts: &LocalOptions,
) -> Result<Outcome, Error> {
    let _lock = take_lock(layout)?;
    install_signal_handlers();
    let cpus = cores::allowed_cpus();
    let n_slots = cores::slots(cpus.len(), sweep.resources.cores, opts.parallel);
    let sets = cores::partition(&cpus, sweep.resources.cores, n_slots);
    if sweep.resources.cores > cpus.len() {
        eprintln!(
            "deploy/sweep: each run asks for {} cores but only {} are available here; runs share all of them",
            sweep.resources.cores,
            cpus.len()
        );
    }
    let logs = layout.dir.join("logs");
    std::fs::create_dir_all(&logs).at(&logs)?;

    let mut queue = VecDeque::new();
    let host = status::hostname();
    for r in sweep.runs() {
        let st = status::run_status(layout, sweep, &r, &QueueView::NotSubmitted, &host);
        match st.state {
            State::Done => eprintln!("skip    {}: done ({} epochs)", r.id, st.epochs_done),
            State::Running => {
                return Err(Error::Input(format!(
                    "{}: its launcher is already running (see {}); stop it first",
                    r.id,
                    layout.state_file(&r.id).display()
                )));
            }
            _ => queue.push_back(r),
        }
    }
    let total = queue.len();
    if total == 0 {
        eprintln!("sweep {}: every run is done", sweep.name);
        return Ok(Outcome::AllDone);
    }
    eprintln!(
        "sweep {}: {total} runs to go, {} at a time on core sets {}",
        sweep.name,
        sets.len(),
        sets.iter()
            .map(|s| cores::cpu_list(s))
            .collect::<Vec<_>>()
            .join(" | ")
    );

    let mut free: Vec<usize> = (0..sets.len()).rev().collect();
    let mut live: Vec<Live> = Vec::new();
    let mut unfinished = Vec::new();
    let mut started = 0usize;
    let poll = Duration::from_millis(200);
    while SIGNALS.load(Ordering::SeqCst) == 0 {
        while SIGNALS.load(Ordering::SeqCst) == 0 && !queue.is_empty() && !free.is_empty() {
            let run = queue.pop_front().expect("not empty");
            let slot = free.pop().expect("not empty");
            started += 1;
            let cond = &condition_files[run.condition];
            match start(layout, &run, cond, &sets[slot], &opts.repo) {
                Ok(child) => {
                    eprintln!(
                        "start   {} ({started}/{total}) on cores {}",
                        run.id,
                        cores::cpu_list(&sets[slot])
                    );
                    live.push(Live {
                        run,
                        child,
                        slot,
                        started: Instant::now(),
                    });
                }
                Err(e) => {
                    eprintln!("FAILED  {}: could not start its launcher: {e}", run.id);
                    unfinished.push(run.id);
                    free.push(slot);
                }
            }
        }
        let mut i = 0;
        while i < live.len() {
            if let Some(st) = live[i].child.try_wait().at(&live[i].run.id)? {
                let l = live.swap_remove(i);
                free.push(l.slot);
                let code = exit_code(st);
                record_exit(layout, &l.run, code)?;
                let s = status::run_status(layout, sweep, &l.run, &QueueView::NotSubmitted, &host);
                if s.state == State::Done {
                    eprintln!(
                        "done    {} ({} epochs, sr_train {}, {})",
                        l.run.id,
                        s.epochs_done,
                        s.sr_train.map_or("-".into(), |x| format!("{x:.3}")),
                        status::human_seconds(l.started.elapsed().as_secs_f64())
                    );
                } else {
                    report_unfinished(layout, &l.run, &s, opts.tail_lines);
                    unfinished.push(l.run.id.clone());
                }
            } else {
                i += 1;
            }
        }
        if live.is_empty() && queue.is_empty() {
            break;
        }
        std::thread::sleep(poll);
    }

    if SIGNALS.load(Ordering::SeqCst) > 0 {
        let left = queue.len() + live.len() + unfinished.len();
        stop_all(layout, sweep, &mut live, opts)?;
        eprintln!(
            "sweep {} stopped: {left} runs not finished yet; continue with:\n  {}",
            sweep.name, opts.continue_cmd
        );
        return Ok(Outcome::Stopped);
    }
    if unfinished.is_empty() {
        eprintln!("sweep {}: all {total} runs done", sweep.name);
        Ok(Outcome::AllDone)
    } else {
        Ok(Outcome::NotFinished(unfinished))
    }
}

/// A shell's view of how a child ended: its code, or 128 + the signal that killed it.
fn exit_code(st: std::process::ExitStatus) -> i32 {
    st.code()
        .unwrap_or_else(|| killed_by(st.signal().unwrap_or(0)))
}

fn record_exit(layout: &Layout, run: &RunSpec, code: i32) -> Result<(), Error> {
    status::write_record(
        &layout.state_file(&run.id),
        &Record::Exited {
            code,
            at: status::now(),
            job: None,
        },
    )
}

/// The launcher's command line for a run (`--resume` once the run directory has a config).
pub fn launcher_args(layout: &Layout, run: &RunSpec, condition_file: &Path) -> Vec<String> {
    let mut args = vec![
        "--no-build".to_string(),
        "--config".into(),
        condition_file.display().to_string(),
    ];
    let seed = Overrides {
        seed: Some(run.seed),
        ..Overrides::default()
    };
    args.extend(seed.to_args());
    args.extend([
        "--run-id".into(),
        run.id.clone(),
        "--runs-dir".into(),
        layout.runs_dir.display().to_string(),
    ]);
    // The contract refuses an existing run directory without --resume; one without a config
    // never got far enough to resume, and the launcher starts it afresh.
    if RunPaths::new(&layout.run_dir(&run.id)).config().exists() {
        args.push("--resume".into());
    }
    args
}

fn start(
    layout: &Layout,
    run: &RunSpec,
    condition_file: &Path,
    cpus: &[usize],
    repo: &Path,
) -> Result<Child, Error> {
    let log_path = layout.launcher_log(&run.id);
    let mut log = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .at(&log_path)?;
    let args = launcher_args(layout, run, condition_file);
    writeln!(
        log,
        "==== {} deploy/sweep: deploy/run_local.sh {} (cores {})",
        status::utc(status::now()),
        args.join(" "),
        cores::cpu_list(cpus)
    )
    .at(&log_path)?;
    let err_log = log.try_clone().at(&log_path)?;
    let mask = Mask::of(cpus);
    let parent = std::process::id() as libc::pid_t;
    let mut cmd = Command::new(repo.join("deploy/run_local.sh"));
    cmd.args(&args)
        .current_dir(repo)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err_log);
    // SAFETY: only async-signal-safe system calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            libc::setpgid(0, 0);
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong);
            if libc::getppid() != parent {
                // The sweeper died before the death signal was armed.
                libc::_exit(1);
            }
            mask.apply()
        });
    }
    let child = cmd.spawn().map_err(|e| {
        Error::Failed(format!(
            "{}: {e}",
            repo.join("deploy/run_local.sh").display()
        ))
    })?;
    status::write_record(
        &layout.state_file(&run.id),
        &Record::Running {
            pid: child.id(),
            host: status::hostname(),
            since: status::now(),
            job: None,
        },
    )?;
    Ok(child)
}

fn report_unfinished(layout: &Layout, run: &RunSpec, s: &status::RunStatus, n: usize) {
    let log = layout.launcher_log(&run.id);
    eprintln!(
        "FAILED  {}: {} ({} of {} epochs); last lines of {}:",
        run.id,
        s.note,
        s.epochs_done,
        s.total.map_or("?".into(), |t| t.to_string()),
        log.display()
    );
    for l in tail(&log, n) {
        eprintln!("    {l}");
    }
}

/// SIGTERM to every live launcher, then wait for them; a further SIGINT/SIGTERM to the
/// sweeper is passed on as SIGINT (the launcher's "stop at once"); past the deadline the
/// launcher's whole process group is killed.
fn stop_all(
    layout: &Layout,
    sweep: &Sweep,
    live: &mut Vec<Live>,
    opts: &LocalOptions,
) -> Result<(), Error> {
    if live.is_empty() {
        return Ok(());
    }
    eprintln!(
        "deploy/sweep: stopping {} runs (SIGTERM to each launcher; they checkpoint first; Ctrl-C again to stop at once)…",
        live.len()
    );
    for l in live.iter() {
        // SAFETY: a pid of our own child, not yet reaped.
        unsafe { libc::kill(l.child.id() as libc::pid_t, libc::SIGTERM) };
    }
    let mut seen = SIGNALS.load(Ordering::SeqCst);
    let deadline = Instant::now() + opts.stop_deadline;
    let host = status::hostname();
    let mut killed = false;
    while !live.is_empty() {
        let now_signals = SIGNALS.load(Ordering::SeqCst);
        if now_signals > seen {
            seen = now_signals;
            for l in live.iter() {
                // SAFETY: as above.
                unsafe { libc::kill(l.child.id() as libc::pid_t, libc::SIGINT) };
            }
        }
        if !killed && Instant::now() >= deadline {
            killed = true;
            for l in live.iter() {
                eprintln!(
                    "deploy/sweep: {} did not stop within {} s; killing its processes",
                    l.run.id,
                    opts.stop_deadline.as_secs()
                );
                // SAFETY: the launcher leads its own process group (setpgid in pre_exec).
                unsafe { libc::killpg(l.child.id() as libc::pid_t, libc::SIGKILL) };
            }
        }
        let mut i = 0;
        while i < live.len() {
            if let Some(st) = live[i].child.try_wait().at(&live[i].run.id)? {
                let l = live.swap_remove(i);
                record_exit(layout, &l.run, exit_code(st))?;
                let s = status::run_status(layout, sweep, &l.run, &QueueView::NotSubmitted, &host);
                eprintln!(
                    "{:<7} {} at epoch {}/{} (launcher exit {})",
                    s.state.word(),
                    l.run.id,
                    s.epochs_done,
                    s.total.map_or("?".into(), |t| t.to_string()),
                    exit_code(st)
                );
            } else {
                i += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(())
}

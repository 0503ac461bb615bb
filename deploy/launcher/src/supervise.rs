//! Supervision: start the roles, learn of their exits from SIGCHLD (never by polling), restart
//! them by the contract's table within their budgets, and stop them in order when asked
//! (docs/processes.md, "The launcher's exit status" and "The roles' exit statuses").

use std::collections::{HashMap, VecDeque};
use std::convert::Infallible;
use std::fs::OpenOptions;
use std::io::{Read, Seek, SeekFrom};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use imagine_contract::layout::RunPaths;
use imagine_contract::roles::{arg, launch_token};
use imagine_contract::status::ToolStatus;

use crate::budget::RestartBudget;
use crate::log::{Log, shown};
use crate::progress;
use crate::roles::{Exit, Role, Verdict, signal_name, verdict};
use crate::signals::is_stop;

/// How long a process gets between SIGTERM and SIGKILL when the launcher stops it.
pub const TERM_GRACE: Duration = Duration::from_secs(5);

/// How long to wait for a SIGKILLed process to be reaped before reporting it.
const KILL_WAIT: Duration = Duration::from_secs(5);

/// How often the terminal status line is redrawn (the only timer in the supervision).
const TICK: Duration = Duration::from_secs(1);

/// What the supervisor runs.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The run id (namespaces the shared memory).
    pub run_id: String,
    /// The run directory, absolute and canonical (leftovers are found by it).
    pub run_dir: PathBuf,
    /// The resolved `config.toml`.
    pub config: PathBuf,
    /// Where the role binaries are.
    pub bin_dir: PathBuf,
    /// Their build's wire schema (`builds::check_one_build`), asked again before a restart.
    pub wire_schema: String,
    /// run.actors.
    pub actors: u32,
    /// run.epochs.
    pub epochs: u64,
    /// This launch's token, given to every role (`--launch`): messages of other launches of
    /// the run are dropped.
    pub launch: u64,
    /// Restarts allowed per process kind in any sliding hour.
    pub max_restarts: u32,
    /// How long the learner gets to checkpoint and exit after a stop request.
    pub stop_grace: Duration,
}

/// How a supervised run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// The learner did every epoch (exit 0).
    Finished,
    /// Stopped on request (exit 3).
    Stopped,
    /// A role refused to go on, or could not write the run directory (exit 2; the line).
    Refused(String),
    /// A restart budget ran out, or a role could not be started (exit 1; the reason).
    Failed(String),
}

impl Outcome {
    /// The launcher's exit status for this outcome.
    pub fn status(&self) -> ToolStatus {
        match self {
            Outcome::Finished => ToolStatus::Finished,
            Outcome::Failed(_) => ToolStatus::Failed,
            Outcome::Refused(_) => ToolStatus::Refused,
            Outcome::Stopped => ToolStatus::Stopped,
        }
    }
}

/// What gets started (and restarted) as one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Unit {
    /// The learner and the reward-trainer: each resumes from the run's checkpoint, so they
    /// must start from the same one.
    Pair,
    /// One actor: it holds no state worth keeping.
    Actor(u32),
}

enum Event {
    Signal(i32),
    Exit(Role, Exit),
}

struct Child {
    role: Role,
    pid: i32,
}

/// The supervisor of one launch. Runs on the main thread: PR_SET_PDEATHSIG fires when the
/// thread that forked a child ends, and only the main thread lives as long as the launcher.
pub struct Supervisor<'a> {
    plan: &'a Plan,
    log: &'a mut Log,
    signals: &'a Receiver<i32>,
    children: Vec<Child>,
    // Where each role's current incarnation started writing its stderr file.
    stderr_from: HashMap<Role, u64>,
    // Events seen while waiting for something else, handled next.
    deferred: VecDeque<Event>,
    pending: Vec<(Instant, Unit)>,
    pair_budget: RestartBudget,
    actor_budget: RestartBudget,
    stop_deadline: Option<Instant>,
    tearing_down: bool,
    started: Instant,
    epochs_at_start: u64,
    next_tick: Instant,
}

impl<'a> Supervisor<'a> {
    /// A supervisor for `plan`, reporting to `log`, woken by `signals`.
    pub fn new(plan: &'a Plan, log: &'a mut Log, signals: &'a Receiver<i32>) -> Supervisor<'a> {
        let now = Instant::now();
        Supervisor {
            plan,
            log,
            signals,
            children: Vec::new(),
            stderr_from: HashMap::new(),
            deferred: VecDeque::new(),
            pending: Vec::new(),
            pair_budget: RestartBudget::new(plan.max_restarts),
            actor_budget: RestartBudget::new(plan.max_restarts),
            stop_deadline: None,
            tearing_down: false,
            started: now,
            epochs_at_start: progress::epochs_done(&plan.run_dir),
            next_tick: now,
        }
    }

    /// Start the roles and supervise them until the run ends; then stop whatever still runs
    /// (SIGTERM, SIGKILL after 5 s) and say how it ended.
    pub fn run(mut self) -> Outcome {
        let outcome = match self.supervise() {
            Err(outcome) => outcome,
            Ok(never) => match never {},
        };
        self.teardown();
        outcome
    }

    // The run's end travels as Err, so every step can use `?`.
    fn supervise(&mut self) -> Result<Infallible, Outcome> {
        // A stop asked for during set-up: nothing has started, the checkpoint is as it was.
        while let Ok(sig) = self.signals.try_recv() {
            if is_stop(sig) {
                let name = signal_name(sig);
                self.log
                    .event(&format!("{name} received before the start: stopping"));
                return Err(Outcome::Stopped);
            }
        }
        self.start(Unit::Pair)?;
        for k in 0..self.plan.actors {
            self.start(Unit::Actor(k))?;
        }
        loop {
            match self.next_event()? {
                Some(Event::Signal(sig)) => self.on_signal(sig)?,
                Some(Event::Exit(role, exit)) => self.on_exit(role, exit)?,
                None => {}
            }
            self.on_time()?;
        }
    }

    /// The next exit or signal; `None` when a timer (back-off, stop grace, status line) is due.
    fn next_event(&mut self) -> Result<Option<Event>, Outcome> {
        if self.deferred.is_empty() {
            self.reap_into_deferred();
        }
        if let Some(e) = self.deferred.pop_front() {
            return Ok(Some(e));
        }
        let sig = match self.next_deadline() {
            Some(t) => match self
                .signals
                .recv_timeout(t.saturating_duration_since(Instant::now()))
            {
                Ok(sig) => sig,
                Err(RecvTimeoutError::Timeout) => return Ok(None),
                Err(RecvTimeoutError::Disconnected) => return Err(lost_signals()),
            },
            None => self.signals.recv().map_err(|_| lost_signals())?,
        };
        if sig == libc::SIGCHLD {
            self.reap_into_deferred();
            return Ok(self.deferred.pop_front());
        }
        Ok(Some(Event::Signal(sig)))
    }

    fn next_deadline(&self) -> Option<Instant> {
        let tick = self.log.is_tty().then_some(self.next_tick);
        self.pending
            .iter()
            .map(|&(t, _)| t)
            .chain(self.stop_deadline)
            .chain(tick)
            .min()
    }

    fn on_signal(&mut self, sig: i32) -> Result<(), Outcome> {
        if !is_stop(sig) {
            return Ok(());
        }
        if self.stop_deadline.is_none() {
            return self.begin_stop(sig);
        }
        if sig == libc::SIGINT {
            self.log.event("second SIGINT: stopping every process now");
            self.signal_all(libc::SIGKILL);
            return Err(Outcome::Stopped);
        }
        let name = signal_name(sig);
        self.log
            .event(&format!("{name} again: still waiting for the learner"));
        Ok(())
    }

    /// The stop protocol: the learner first (it checkpoints at its next cycle boundary), the
    /// others once it has exited or its grace has passed.
    fn begin_stop(&mut self, sig: i32) -> Result<(), Outcome> {
        self.pending.clear();
        let name = signal_name(sig);
        let Some(pid) = self.pid_of(Role::Learner) else {
            self.log.event(&format!(
                "{name} received: stopping the run (the learner is not running)"
            ));
            return Err(Outcome::Stopped);
        };
        let grace = self.plan.stop_grace;
        self.log.event(&format!(
            "{name} received: stopping the run; the learner checkpoints first (at most {} s)",
            secs(grace)
        ));
        send(pid, libc::SIGTERM);
        self.stop_deadline = Some(Instant::now() + grace);
        Ok(())
    }

    fn on_exit(&mut self, role: Role, exit: Exit) -> Result<(), Outcome> {
        if self.stop_deadline.is_some() {
            return self.exited_while_stopping(role, exit);
        }
        match verdict(exit) {
            Verdict::Refused | Verdict::Disk => {
                Err(Outcome::Refused(self.failure_line(role, exit)))
            }
            Verdict::Finished => self.finished(role, exit),
            Verdict::Restart => self.restart(role, &exit.to_string()),
        }
    }

    fn exited_while_stopping(&mut self, role: Role, exit: Exit) -> Result<(), Outcome> {
        if role != Role::Learner {
            self.log.event(&format!("{role} exited ({exit})"));
            return Ok(());
        }
        self.log
            .event(&format!("learner exited ({exit}) after the stop request"));
        match verdict(exit) {
            // The checkpoint it was writing may be missing: that is not a clean stop.
            Verdict::Refused | Verdict::Disk => {
                Err(Outcome::Refused(self.failure_line(role, exit)))
            }
            // The stop came too late to matter: every epoch is done.
            Verdict::Finished if self.epochs_done() >= self.plan.epochs => Err(Outcome::Finished),
            _ => Err(Outcome::Stopped),
        }
    }

    fn finished(&mut self, role: Role, exit: Exit) -> Result<(), Outcome> {
        let (done, total) = (self.epochs_done(), self.plan.epochs);
        if done >= total {
            if role == Role::Learner {
                self.log.event(&format!(
                    "learner finished ({exit}): {done} of {total} epochs done"
                ));
                return Err(Outcome::Finished);
            }
            self.log.event(&format!("{role} finished ({exit})"));
            return Ok(());
        }
        // Status 0 before the last epoch is not the end of the run (today's roles also exit 0
        // when someone else sends them SIGTERM): restart it like a crash.
        self.restart(
            role,
            &format!("{exit} after epoch {done} of {total}, before the end"),
        )
    }

    /// Restart `role` (with its partner) after the back-off, or end the run when its kind's
    /// budget is spent.
    fn restart(&mut self, role: Role, why: &str) -> Result<(), Outcome> {
        let now = Instant::now();
        match (role, role.partner()) {
            (Role::Actor(k), _) => {
                let max = self.actor_budget.max();
                let Some(g) = self.actor_budget.take(now) else {
                    return Err(Outcome::Failed(format!(
                        "actor {k} exited ({why}) after {max} restarts of the actors in the last \
hour: giving up"
                    )));
                };
                self.log.event(&format!(
                    "actor {k} exited ({why}); restart {}/{max} in {} s",
                    g.number,
                    g.delay.as_secs()
                ));
                self.pending.push((now + g.delay, Unit::Actor(k)));
            }
            (_, Some(partner)) => {
                let max = self.pair_budget.max();
                let Some(g) = self.pair_budget.take(now) else {
                    return Err(Outcome::Failed(format!(
                        "{role} exited ({why}) after {max} restarts of the learner and the \
reward-trainer in the last hour: giving up"
                    )));
                };
                self.log.event(&format!(
                    "{role} exited ({why}); restart {}/{max} of the learner and the \
reward-trainer from their checkpoints in {} s",
                    g.number,
                    g.delay.as_secs()
                ));
                self.stop_roles(&[partner]);
                self.pending.push((now + g.delay, Unit::Pair));
            }
            (_, None) => unreachable!("only actors have no partner"),
        }
        Ok(())
    }

    fn on_time(&mut self) -> Result<(), Outcome> {
        let now = Instant::now();
        if self.stop_deadline.is_some_and(|d| now >= d) {
            let grace = secs(self.plan.stop_grace);
            self.log
                .event(&format!("the learner did not stop within {grace} s"));
            return Err(Outcome::Stopped);
        }
        let (due, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.pending)
            .into_iter()
            .partition(|&(t, _)| t <= now);
        self.pending = later;
        for (_, unit) in due {
            self.check_build(unit)?;
            self.start(unit)?;
        }
        if self.log.is_tty() && now >= self.next_tick {
            self.show_status();
            self.next_tick = now + TICK;
        }
        Ok(())
    }

    /// A restart runs the binaries the run started with: one rebuilt meanwhile would drop
    /// every message of the others (and they its), so the run ends with exit 2 naming it.
    fn check_build(&self, unit: Unit) -> Result<(), Outcome> {
        let roles = match unit {
            Unit::Pair => vec![Role::Trainer, Role::Learner],
            Unit::Actor(k) => vec![Role::Actor(k)],
        };
        for role in roles {
            let bin = self.plan.bin_dir.join(role.binary());
            crate::builds::still_of_the_build(&bin, &self.plan.wire_schema)
                .map_err(Outcome::Refused)?;
        }
        Ok(())
    }

    fn start(&mut self, unit: Unit) -> Result<(), Outcome> {
        match unit {
            // No readiness wait between the two: the learner blocks until the reward-trainer's
            // first model arrives over iceoryx2, and the trainer publishes it only after it has
            // subscribed to the episodes, so no cycle can run before the trainer sees it.
            Unit::Pair => {
                self.spawn(Role::Trainer)?;
                self.spawn(Role::Learner)
            }
            Unit::Actor(k) => self.spawn(Role::Actor(k)),
        }
    }

    fn spawn(&mut self, role: Role) -> Result<(), Outcome> {
        let p = self.plan;
        let bin = p.bin_dir.join(role.binary());
        let stderr = self.stderr_path(role);
        let fail = |what: &Path, e: std::io::Error| {
            Outcome::Failed(format!("cannot start {role}: {}: {e}", what.display()))
        };
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&stderr)
            .map_err(|e| fail(&stderr, e))?;
        let from = file.metadata().map(|m| m.len()).unwrap_or(0);
        let stdout = file.try_clone().map_err(|e| fail(&stderr, e))?;
        let mut cmd = Command::new(&bin);
        cmd.args(role.subcommand());
        let flag = |name: &str| format!("--{name}");
        cmd.arg(flag(arg::RUN_ID))
            .arg(&p.run_id)
            .arg(flag(arg::RUN_DIR))
            .arg(&p.run_dir)
            .arg(flag(arg::CONFIG))
            .arg(&p.config)
            .arg(flag(arg::LAUNCH))
            .arg(launch_token(p.launch));
        if let Role::Actor(k) = role {
            cmd.arg(flag(arg::ACTOR)).arg(k.to_string());
        }
        cmd.current_dir(&p.run_dir)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(file);
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: child_setup makes only async-signal-safe system calls.
        unsafe {
            cmd.pre_exec(move || child_setup(parent));
        }
        let child = cmd.spawn().map_err(|e| fail(&bin, e))?;
        // Reaped with waitpid by pid (see `reap`); std's handle is not needed.
        let pid = child.id() as i32;
        drop(child);
        self.children.push(Child { role, pid });
        self.stderr_from.insert(role, from);
        self.log.event(&format!("started {role} (pid {pid})"));
        Ok(())
    }

    fn reap_into_deferred(&mut self) {
        for (role, exit) in self.reap() {
            self.deferred.push_back(Event::Exit(role, exit));
        }
    }

    /// Collect every child that has exited, without blocking.
    fn reap(&mut self) -> Vec<(Role, Exit)> {
        let mut exits = Vec::new();
        self.children.retain(|c| {
            let mut status: libc::c_int = 0;
            // SAFETY: waitpid on our own child's pid, WNOHANG.
            let r = unsafe { libc::waitpid(c.pid, &mut status, libc::WNOHANG) };
            if r == c.pid {
                exits.push((c.role, Exit::from_wait(status)));
                false
            } else if r < 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ECHILD)
            {
                // Not ours to wait for any more (cannot happen: nothing else reaps): count it
                // as gone with an unknown status rather than wait for it forever.
                exits.push((c.role, Exit::Status(-1)));
                false
            } else {
                true
            }
        });
        exits
    }

    /// Stop `roles` (SIGTERM, SIGKILL after [`TERM_GRACE`]); other events wait in `deferred`.
    fn stop_roles(&mut self, roles: &[Role]) {
        // Their exits belong to this stop, not to the supervision.
        self.deferred
            .retain(|e| !matches!(e, Event::Exit(r, _) if roles.contains(r)));
        self.signal_roles(roles, libc::SIGTERM);
        if self.wait_gone(roles, TERM_GRACE) {
            return;
        }
        let left: Vec<String> = self
            .children
            .iter()
            .filter(|c| roles.contains(&c.role))
            .map(|c| format!("{} (pid {})", c.role, c.pid))
            .collect();
        self.log.event(&format!(
            "SIGKILL to {} after {} s",
            left.join(", "),
            TERM_GRACE.as_secs()
        ));
        self.signal_roles(roles, libc::SIGKILL);
        if !self.wait_gone(roles, KILL_WAIT) {
            self.log.event(&format!(
                "{} still not reaped after SIGKILL",
                left.join(", ")
            ));
        }
    }

    /// Wait until no child of `roles` is left, at most `timeout`; false when some are.
    fn wait_gone(&mut self, roles: &[Role], timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            for (role, exit) in self.reap() {
                if roles.contains(&role) {
                    self.log.event(&format!("{role} stopped ({exit})"));
                } else {
                    self.deferred.push_back(Event::Exit(role, exit));
                }
            }
            if !self.children.iter().any(|c| roles.contains(&c.role)) {
                return true;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            match self.signals.recv_timeout(left) {
                Ok(libc::SIGCHLD) | Err(RecvTimeoutError::Timeout) => {}
                Ok(libc::SIGINT) if self.stop_deadline.is_some() || self.tearing_down => {
                    self.log.event("second SIGINT: stopping every process now");
                    self.signal_all(libc::SIGKILL);
                }
                Ok(sig) => self.deferred.push_back(Event::Signal(sig)),
                // Cannot happen (the signal thread never ends); sleep rather than spin.
                Err(RecvTimeoutError::Disconnected) => std::thread::sleep(left),
            }
        }
    }

    /// Stop every process still running, and log the exits nobody handled.
    fn teardown(&mut self) {
        self.tearing_down = true;
        self.pending.clear();
        for e in std::mem::take(&mut self.deferred) {
            if let Event::Exit(role, exit) = e {
                self.log.event(&format!("{role} exited ({exit})"));
            }
        }
        let roles: Vec<Role> = self.children.iter().map(|c| c.role).collect();
        if !roles.is_empty() {
            self.stop_roles(&roles);
        }
    }

    fn signal_roles(&self, roles: &[Role], sig: i32) {
        for c in self.children.iter().filter(|c| roles.contains(&c.role)) {
            send(c.pid, sig);
        }
    }

    fn signal_all(&self, sig: i32) {
        for c in &self.children {
            send(c.pid, sig);
        }
    }

    fn pid_of(&self, role: Role) -> Option<i32> {
        self.children.iter().find(|c| c.role == role).map(|c| c.pid)
    }

    fn epochs_done(&self) -> u64 {
        progress::epochs_done(&self.plan.run_dir)
    }

    fn stderr_path(&self, role: Role) -> PathBuf {
        RunPaths::new(&self.plan.run_dir).role_stderr(role)
    }

    /// "<role> exited with <status>: <its last error line> (see <file>)". A role that could not
    /// write its run directory (status 5) may not have been able to write that line either
    /// (its stderr is on the same disk): then the line names the run directory.
    fn failure_line(&self, role: Role, exit: Exit) -> String {
        let stderr = self.stderr_path(role);
        let from = self.stderr_from.get(&role).copied().unwrap_or(0);
        let log = RunPaths::new(&self.plan.run_dir).role_log(role);
        let found = last_line(&stderr, from, |_| true)
            .map(|l| (l, &stderr))
            .or_else(|| {
                last_line(&log, 0, |l| l.contains(" ERROR ")).map(|l| (error_text(&l), &log))
            });
        match found {
            Some((line, file)) => {
                format!("{role} exited with {exit}: {line} (see {})", shown(file))
            }
            None if verdict(exit) == Verdict::Disk => format!(
                "{role} exited with {exit}: writing under {} failed (disk full or read-only: \
                 free space and resume), and its error could not be written either",
                shown(&self.plan.run_dir)
            ),
            None => format!(
                "{role} exited with {exit}, and wrote no error to {} or {}",
                shown(&stderr),
                shown(&log)
            ),
        }
    }

    fn show_status(&mut self) {
        let Ok(text) = std::fs::read_to_string(RunPaths::new(&self.plan.run_dir).status()) else {
            return;
        };
        let line = progress::status_line(
            &text,
            self.plan.epochs,
            self.epochs_at_start,
            self.started.elapsed(),
        );
        self.log.status(&line);
    }
}

/// Between fork and exec, in the child.
fn child_setup(parent: libc::pid_t) -> std::io::Result<()> {
    // SAFETY: plain system calls on the forked process; nothing is allocated.
    unsafe {
        // The role gets SIGTERM when the launcher dies, even by SIGKILL.
        if libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGTERM as libc::c_ulong,
            0,
            0,
            0,
        ) != 0
        {
            return Err(std::io::Error::last_os_error());
        }
        // The launcher may have died between fork and prctl; then that signal never comes.
        if libc::getppid() != parent {
            return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
        }
        // Its own process group: a terminal's Ctrl-C reaches only the launcher, which then
        // stops the roles in the contract's order instead of all at once.
        if libc::setpgid(0, 0) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

fn send(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a child we have not reaped yet, so the pid cannot have been reused.
    unsafe {
        libc::kill(pid, sig);
    }
}

fn lost_signals() -> Outcome {
    Outcome::Failed("the signal thread ended; cannot supervise without it".into())
}

/// "120" or "0.5": seconds as the user typed them.
fn secs(d: Duration) -> String {
    let s = d.as_secs_f64();
    if s.fract() == 0.0 {
        format!("{}", s as u64)
    } else {
        format!("{s}")
    }
}

/// The last non-empty line (terminal colours removed) of `path` after byte `from` that
/// satisfies `keep`, looking at no more than its last 64 KiB.
fn last_line(path: &Path, from: u64, keep: impl Fn(&str) -> bool) -> Option<String> {
    let mut f = std::fs::File::open(path).ok()?;
    let len = f.metadata().ok()?.len();
    let start = from.max(len.saturating_sub(64 * 1024));
    f.seek(SeekFrom::Start(start)).ok()?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes).ok()?;
    let text = strip_ansi(&String::from_utf8_lossy(&bytes));
    text.lines()
        .rev()
        .map(str::trim)
        .find(|l| !l.is_empty() && keep(l))
        .map(str::to_string)
}

/// What a tracing line of a role's log says after its level and target ("2026-…Z ERROR
/// imagine_common::role: learner-0 failed: …" → "learner-0 failed: …").
fn error_text(line: &str) -> String {
    line.split_once(" ERROR ")
        .and_then(|(_, rest)| rest.split_once(": "))
        .map_or(line, |(_, text)| text)
        .to_string()
}

/// Remove ANSI escape sequences (tracing colours its stderr lines on a terminal).
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\x1b' {
            if chars.peek() == Some(&'[') {
                chars.next();
                for d in chars.by_ref() {
                    if ('@'..='~').contains(&d) {
                        break;
                    }
                }
            }
            continue;
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_error_line_is_of_this_incarnation_without_colours() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("learner-0.stderr");
        std::fs::write(&f, "old error\n").unwrap();
        let from = std::fs::metadata(&f).unwrap().len();
        assert_eq!(last_line(&f, from, |_| true), None);
        std::fs::write(
            &f,
            "old error\n\x1b[31mERROR\x1b[0m imagine_learner: checkpoint bad\n\n",
        )
        .unwrap();
        assert_eq!(
            last_line(&f, from, |_| true).as_deref(),
            Some("ERROR imagine_learner: checkpoint bad")
        );
        assert_eq!(
            last_line(&f, 0, |l| l.starts_with("old")).as_deref(),
            Some("old error")
        );
        assert_eq!(last_line(&d.path().join("absent"), 0, |_| true), None);
    }

    #[test]
    fn a_log_line_is_reported_without_its_time_level_and_target() {
        assert_eq!(
            error_text(
                "2026-12-24T09:52:34.754970Z ERROR imagine_common::role: reward-trainer-0 \
                 failed: /r/x.bin: No space left on device (os error 28)"
            ),
            "reward-trainer-0 failed: /r/x.bin: No space left on device (os error 28)"
        );
        assert_eq!(error_text("no level here"), "no level here");
    }

    #[test]
    fn seconds_print_as_typed() {
        assert_eq!(secs(Duration::from_secs(120)), "120");
        assert_eq!(secs(Duration::from_millis(500)), "0.5");
    }

    #[test]
    fn outcomes_map_to_the_contracts_statuses() {
        assert_eq!(Outcome::Finished.status().code(), 0);
        assert_eq!(Outcome::Failed(String::new()).status().code(), 1);
        assert_eq!(Outcome::Refused(String::new()).status().code(), 2);
        assert_eq!(Outcome::Stopped.status().code(), 3);
    }
}

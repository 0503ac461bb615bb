//! Signals as messages: the stop signals and SIGCHLD are caught by signal-hook's self-pipe and
//! forwarded by one thread to a channel, so the supervisor sleeps in `recv` until a child exits
//! or the launcher is asked to stop, and handles both in ordinary code.

use std::sync::mpsc::{self, Receiver};

use signal_hook::consts::{SIGCHLD, SIGHUP, SIGINT, SIGQUIT, SIGTERM};
use signal_hook::iterator::Signals;

/// The signals that ask the launcher to stop the run, all handled alike (checkpoint, stop
/// everything, exit 3): SIGTERM (a scheduler's preemption), SIGINT (Ctrl-C), SIGHUP (the
/// terminal closed, an ssh connection dropped) and SIGQUIT (Ctrl-\). Uncaught, the last two
/// would end the launcher at once, leaving its roles to PR_SET_PDEATHSIG and its shared
/// memory to the next launch.
pub const STOP: [i32; 4] = [SIGTERM, SIGINT, SIGHUP, SIGQUIT];

/// Catch the stop signals and SIGCHLD from now on; each delivery arrives on the returned
/// channel (deliveries of one signal may merge, so a SIGCHLD means "reap every child that
/// exited").
pub fn install() -> std::io::Result<Receiver<i32>> {
    let mut signals = Signals::new(STOP.iter().copied().chain([SIGCHLD]))?;
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                if tx.send(sig).is_err() {
                    break;
                }
            }
        })?;
    Ok(rx)
}

/// True for the signals that ask the launcher to stop the run.
pub fn is_stop(sig: i32) -> bool {
    STOP.contains(&sig)
}

//! Signals as messages: SIGTERM, SIGINT and SIGCHLD are caught by signal-hook's self-pipe and
//! forwarded by one thread to a channel, so the supervisor sleeps in `recv` until a child exits
//! or the launcher is asked to stop, and handles both in ordinary code.

use std::sync::mpsc::{self, Receiver};

use signal_hook::consts::{SIGCHLD, SIGINT, SIGTERM};
use signal_hook::iterator::Signals;

/// Catch SIGTERM, SIGINT and SIGCHLD from now on; each delivery arrives on the returned channel
/// (deliveries of one signal may merge, so a SIGCHLD means "reap every child that exited").
pub fn install() -> std::io::Result<Receiver<i32>> {
    let mut signals = Signals::new([SIGTERM, SIGINT, SIGCHLD])?;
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
    sig == SIGTERM || sig == SIGINT
}

//! The launcher's voice: every event goes to `logs/launcher.log` with a timestamp and to
//! stderr; on a terminal a status line is redrawn in place between events.
//!
//! stderr is written by a thread of its own ([`Terminal`]): a terminal paused with Ctrl-S, or
//! a pipe nobody reads, blocks that thread alone, never the supervision. A line that finds the
//! thread's queue full is dropped (launcher.log has every event).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::Duration;

/// Lines waiting for the terminal before new ones are dropped.
const QUEUE: usize = 256;

/// How long the launch's end waits for the terminal to take its last lines.
const LAST_WAIT: Duration = Duration::from_secs(1);

/// launcher.log (once the run directory is ours) plus stderr.
pub struct Log {
    file: Option<File>,
    tty: bool,
    term: Terminal,
}

impl Default for Log {
    fn default() -> Self {
        Log::new()
    }
}

impl Log {
    /// A log that writes to stderr only, until [`Log::attach`].
    pub fn new() -> Log {
        // SAFETY: isatty only inspects the descriptor.
        let tty = unsafe { libc::isatty(libc::STDERR_FILENO) } == 1;
        Log {
            file: None,
            tty,
            term: Terminal::spawn(std::io::stderr()),
        }
    }

    /// From now on also append to `path` (creating its directory).
    pub fn attach(&mut self, path: &Path) -> Result<(), String> {
        if self.file.is_some() {
            return Ok(());
        }
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        let f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        self.file = Some(f);
        Ok(())
    }

    /// Whether stderr is a terminal (the status line is shown only there).
    pub fn is_tty(&self) -> bool {
        self.tty
    }

    /// An event: timestamped, in launcher.log and on stderr.
    pub fn event(&mut self, msg: &str) {
        let line = format!("{} {msg}", timestamp());
        self.write_file(&line);
        self.term.send(Line::Event(line));
    }

    /// The launch's last line: on stderr as it is, in launcher.log timestamped. Waits (at most
    /// [`LAST_WAIT`]) until the terminal has taken every line so far.
    pub fn last(&mut self, msg: &str) {
        self.write_file(&format!("{} {msg}", timestamp()));
        self.term.send(Line::Event(msg.to_string()));
        self.term.flush(LAST_WAIT);
    }

    /// Redraw the status line (terminals only; never written to launcher.log).
    pub fn status(&mut self, line: &str) {
        if self.tty {
            self.term.send(Line::Status(line.to_string()));
        }
    }

    /// Lines the terminal could not take so far.
    #[cfg(test)]
    pub fn dropped(&self) -> u64 {
        self.term.dropped
    }

    fn write_file(&mut self, line: &str) {
        if let Some(f) = &mut self.file {
            // A log that cannot be written must not stop the supervision of a day-long run.
            let _ = writeln!(f, "{line}");
        }
    }
}

/// What the terminal thread writes.
enum Line {
    /// A line of its own (the status line, if shown, is cleared first).
    Event(String),
    /// The status line, redrawn in place.
    Status(String),
    /// Tell the sender when every line before this one is written.
    Flush(SyncSender<()>),
}

/// stderr behind a bounded queue and a thread that may block alone.
struct Terminal {
    tx: SyncSender<Line>,
    dropped: u64,
}

impl Terminal {
    fn spawn<W: Write + Send + 'static>(out: W) -> Terminal {
        let (tx, rx) = sync_channel(QUEUE);
        // Without the thread (it cannot be started) lines are dropped, as for a full queue.
        let _ = std::thread::Builder::new()
            .name("terminal".into())
            .spawn(move || write_lines(out, rx));
        Terminal { tx, dropped: 0 }
    }

    fn send(&mut self, line: Line) {
        match self.tx.try_send(line) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => self.dropped += 1,
        }
    }

    /// Wait until the thread has written what was sent, at most `wait`.
    fn flush(&mut self, wait: Duration) {
        let (ack, done) = sync_channel(1);
        if self.tx.try_send(Line::Flush(ack)).is_ok() {
            let _ = done.recv_timeout(wait);
        }
    }
}

/// The terminal thread: every write may block (that is why it is here); errors are dropped
/// (a detached terminal, a reader that went away).
fn write_lines(mut out: impl Write, rx: Receiver<Line>) {
    let mut status_shown = false;
    for line in rx {
        match line {
            Line::Event(text) => {
                let clear = if std::mem::take(&mut status_shown) {
                    "\r\x1b[K"
                } else {
                    ""
                };
                // One write per line: a line is never split between two writes.
                let _ = out.write_all(format!("{clear}{text}\n").as_bytes());
            }
            Line::Status(text) => {
                let _ = out.write_all(format!("\r\x1b[K{text}").as_bytes());
                status_shown = true;
            }
            Line::Flush(ack) => {
                let _ = out.flush();
                let _ = ack.send(());
            }
        }
        let _ = out.flush();
    }
}

/// Local time as ISO 8601 with the UTC offset (what `date -Is` prints).
pub fn timestamp() -> String {
    // SAFETY: time and localtime_r write only into the values passed.
    unsafe {
        let now = libc::time(std::ptr::null_mut());
        let mut tm: libc::tm = std::mem::zeroed();
        if libc::localtime_r(&now, &mut tm).is_null() {
            return format!("@{now}");
        }
        let off = tm.tm_gmtoff / 60;
        format!(
            "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}{}{:02}:{:02}",
            tm.tm_year + 1900,
            tm.tm_mon + 1,
            tm.tm_mday,
            tm.tm_hour,
            tm.tm_min,
            tm.tm_sec,
            if off < 0 { '-' } else { '+' },
            off.abs() / 60,
            off.abs() % 60
        )
    }
}

/// A path as the user should read it: relative to the current directory when inside it.
pub fn shown(path: &Path) -> String {
    let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("/"));
    match path.strip_prefix(&cwd) {
        Ok(rel) if !rel.as_os_str().is_empty() => rel.display().to_string(),
        _ => path.display().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_look_like_date_is() {
        let t = timestamp();
        assert_eq!(t.len(), 25, "{t}");
        let b = t.as_bytes();
        assert_eq!(
            (b[4], b[7], b[10], b[13], b[16], b[22]),
            (b'-', b'-', b'T', b':', b':', b':')
        );
        assert!(b[19] == b'+' || b[19] == b'-', "{t}");
    }

    #[test]
    fn events_reach_the_file_with_a_timestamp() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("logs/launcher.log");
        let mut log = Log::new();
        log.event("before attach");
        log.attach(&path).unwrap();
        log.event("actor 1 exited (status 1); restart 1/5 in 1 s");
        log.last("run x finished");
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(lines[0].ends_with(" actor 1 exited (status 1); restart 1/5 in 1 s"));
        assert_eq!(
            lines[0].len(),
            26 + "actor 1 exited (status 1); restart 1/5 in 1 s".len()
        );
        assert!(lines[1].ends_with(" run x finished"));
    }

    /// A terminal that takes nothing until `go` says so.
    struct Stuck {
        go: std::sync::mpsc::Receiver<()>,
        got: std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
    }

    impl Write for Stuck {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            let _ = self.go.recv();
            self.got.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_terminal_that_blocks_never_blocks_the_log() {
        let (go, wait) = std::sync::mpsc::channel();
        let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut log = Log {
            file: None,
            tty: true,
            term: Terminal::spawn(Stuck {
                go: wait,
                got: got.clone(),
            }),
        };
        let t = std::time::Instant::now();
        for k in 0..3 * QUEUE {
            log.event(&format!("event {k}"));
            log.status("epoch 1/3");
        }
        log.last("run x finished");
        // Only the last line's wait for the terminal (1 s) is spent, not one per line.
        assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
        assert!(log.dropped() >= 4 * QUEUE as u64, "{}", log.dropped());
        // Once it takes lines again, the queued ones arrive whole and in order.
        for _ in 0..10 * QUEUE {
            let _ = go.send(());
        }
        let start = std::time::Instant::now();
        while !String::from_utf8_lossy(&got.lock().unwrap()).contains("event 1\n")
            && start.elapsed() < Duration::from_secs(10)
        {
            std::thread::sleep(Duration::from_millis(5));
        }
        let text = String::from_utf8_lossy(&got.lock().unwrap()).into_owned();
        assert!(
            text.contains(" event 0\n\r\x1b[Kepoch 1/3\r\x1b[K"),
            "{text:?}"
        );
        assert!(text.contains(" event 1\n"), "{text:?}");
    }
}

//! The launcher's voice: every event goes to `logs/launcher.log` with a timestamp and to
//! stderr; on a terminal a status line is redrawn in place between events.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// launcher.log (once the run directory is ours) plus stderr.
pub struct Log {
    file: Option<File>,
    tty: bool,
    status_shown: bool,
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
            status_shown: false,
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
        self.write_stderr(&line);
    }

    /// The launch's last line: on stderr as it is, in launcher.log timestamped.
    pub fn last(&mut self, msg: &str) {
        self.write_file(&format!("{} {msg}", timestamp()));
        self.write_stderr(msg);
    }

    /// Redraw the status line (terminals only; never written to launcher.log).
    pub fn status(&mut self, line: &str) {
        if self.tty {
            let _ = write!(std::io::stderr(), "\r\x1b[K{line}");
            self.status_shown = true;
        }
    }

    fn write_file(&mut self, line: &str) {
        if let Some(f) = &mut self.file {
            // A log that cannot be written must not stop the supervision of a day-long run.
            let _ = writeln!(f, "{line}");
        }
    }

    fn write_stderr(&mut self, line: &str) {
        let mut err = std::io::stderr().lock();
        if std::mem::take(&mut self.status_shown) {
            let _ = write!(err, "\r\x1b[K");
        }
        // Never panic on a closed stderr (a detached terminal, a reader that went away).
        let _ = writeln!(err, "{line}");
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
}

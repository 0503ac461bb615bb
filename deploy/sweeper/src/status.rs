//! Where each run of a sweep stands, from its run directory, the sweeper's state record and
//! (under Slurm) the queue.
//!
//! A run is **done** exactly when `metrics/epochs.csv` has a row for every epoch its
//! `config.toml` asks for: exit statuses say how a launcher ended, the metrics say whether the
//! run is complete (a launcher stopped with status 3 is resumable, never done).

use std::collections::{BTreeSet, HashMap};
use std::path::Path;

use imagine_contract::layout::RunPaths;
use imagine_contract::metrics::EpochRow;
use imagine_contract::status::{ToolStatus, killed_by};

use crate::error::{Error, IoContext, write_atomic};
use crate::layout::Layout;
use crate::spec::{RunSpec, Sweep};

/// What the sweeper last knew of a run's launcher (`<sweep>/state/<run id>`).
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A launcher was started and had not exited when this was written.
    Running {
        /// The launcher's pid (on `host`).
        pid: u32,
        /// Where it runs (`hostname -s`).
        host: String,
        /// Unix time it started.
        since: u64,
        /// The Slurm task (`JOBID_TASK`) it runs in, if any.
        job: Option<String>,
    },
    /// The launcher exited with `code`.
    Exited {
        /// Its exit status (128 + N for a signal N, as a shell reports it).
        code: i32,
        /// Unix time it exited.
        at: u64,
        /// The Slurm task it ran in, if any.
        job: Option<String>,
    },
}

impl Record {
    /// One line: `running pid=… host=… since=… [job=…]` or `exited code=… at=… [job=…]`.
    pub fn to_line(&self) -> String {
        match self {
            Record::Running {
                pid,
                host,
                since,
                job,
            } => {
                let job = job
                    .as_ref()
                    .map(|j| format!(" job={j}"))
                    .unwrap_or_default();
                format!("running pid={pid} host={host} since={since}{job}")
            }
            Record::Exited { code, at, job } => {
                let job = job
                    .as_ref()
                    .map(|j| format!(" job={j}"))
                    .unwrap_or_default();
                format!("exited code={code} at={at}{job}")
            }
        }
    }

    /// Parse [`Record::to_line`]'s format (also what the batch script writes).
    pub fn parse(line: &str) -> Option<Record> {
        let mut words = line.split_whitespace();
        let kind = words.next()?;
        let kv: HashMap<&str, &str> = words.filter_map(|w| w.split_once('=')).collect();
        let job = kv.get("job").map(|j| j.to_string());
        match kind {
            "running" => Some(Record::Running {
                pid: kv.get("pid")?.parse().ok()?,
                host: kv.get("host")?.to_string(),
                since: kv.get("since")?.parse().ok()?,
                job,
            }),
            "exited" => Some(Record::Exited {
                code: kv.get("code")?.parse().ok()?,
                at: kv.get("at")?.parse().ok()?,
                job,
            }),
            _ => None,
        }
    }
}

/// Read a run's record (None when there is none or it cannot be parsed).
pub fn read_record(path: &Path) -> Option<Record> {
    let text = std::fs::read_to_string(path).ok()?;
    Record::parse(text.lines().next()?)
}

/// Write a run's record atomically.
pub fn write_record(path: &Path, r: &Record) -> Result<(), Error> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).at(dir)?;
    }
    write_atomic(path, format!("{}\n", r.to_line()).as_bytes())
}

/// Seconds since the Unix epoch.
pub fn now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// `2026-12-15T09:38:11Z` for a Unix time (UTC; for log lines).
pub fn utc(secs: u64) -> String {
    // Days to a civil date (H. Hinnant's algorithm), to need no date crate.
    let (days, rem) = ((secs / 86400) as i64, secs % 86400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

/// This machine's short host name (what the batch script records with `hostname -s`).
pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "localhost".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name = String::from_utf8_lossy(&buf[..end]).into_owned();
    name.split('.').next().unwrap_or(&name).to_string()
}

/// What `metrics/epochs.csv` says about a run's progress.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Progress {
    /// Epochs with a row (distinct `epoch` values).
    pub epochs_done: u64,
    /// `sr_train` of the last row.
    pub sr_train: Option<f64>,
    /// Mean `epoch_seconds` over the rows that have it.
    pub mean_epoch_seconds: Option<f64>,
    /// `wall_seconds` of the last row.
    pub wall_seconds: Option<f64>,
}

/// The `epochs.csv` columns the progress is read from (the contract's `EpochRow` fields; a test
/// checks they are).
const PROGRESS_COLUMNS: [&str; 4] = ["epoch", "sr_train", "epoch_seconds", "wall_seconds"];

/// Read `metrics/epochs.csv` by column name. `Ok(None)` when the file does not exist yet; a
/// last row with fewer cells than the header (being written right now) is ignored.
pub fn read_progress(run_dir: &Path) -> Result<Option<Progress>, String> {
    let path = RunPaths::new(run_dir).metrics_of::<EpochRow>();
    let file = match std::fs::File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let mut rd = csv::ReaderBuilder::new().flexible(true).from_reader(file);
    let headers = rd
        .headers()
        .map_err(|e| format!("{}: {e}", path.display()))?
        .clone();
    let col = |name: &str| headers.iter().position(|h| h == name);
    let [epoch_name, sr_train, epoch_seconds, wall_seconds] = PROGRESS_COLUMNS;
    let Some(epoch_col) = col(epoch_name) else {
        return Err(format!("{}: no column \"{epoch_name}\"", path.display()));
    };
    let (sr, es, ws) = (col(sr_train), col(epoch_seconds), col(wall_seconds));
    let mut epochs = BTreeSet::new();
    let mut p = Progress::default();
    let (mut sum, mut n) = (0.0, 0usize);
    for (i, row) in rd.records().enumerate() {
        let row = row.map_err(|e| format!("{}: {e}", path.display()))?;
        if row.len() < headers.len() {
            continue;
        }
        let num = |c: Option<usize>| {
            c.and_then(|c| row.get(c))
                .filter(|s| !s.is_empty())
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|x| x.is_finite())
        };
        let epoch: u64 = row[epoch_col].parse().map_err(|_| {
            format!(
                "{}:{}: column \"epoch\": \"{}\" is not an epoch",
                path.display(),
                i + 2,
                &row[epoch_col]
            )
        })?;
        epochs.insert(epoch);
        p.sr_train = num(sr);
        p.wall_seconds = num(ws);
        if let Some(s) = num(es) {
            sum += s;
            n += 1;
        }
    }
    p.epochs_done = epochs.len() as u64;
    p.mean_epoch_seconds = if n > 0 {
        Some(sum / n as f64)
    } else {
        // A file without epoch_seconds: the learner's wall time per epoch.
        p.wall_seconds
            .filter(|_| p.epochs_done > 0)
            .map(|w| w / p.epochs_done as f64)
    };
    Ok(Some(p))
}

/// `[run] epochs` of a config file (a run's `config.toml` or a condition's file).
pub fn config_epochs(path: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let t: toml::Table = toml::from_str(&text).ok()?;
    let e = t.get("run")?.get("epochs")?.as_integer()?;
    u64::try_from(e).ok()
}

/// The state of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Not started yet (or waiting in the Slurm queue).
    Queued,
    /// Its launcher is running.
    Running,
    /// Every epoch has its metrics row.
    Done,
    /// Stopped before the end in a resumable way (asked to stop, preempted, interrupted).
    Stopped,
    /// Its launcher failed; the run is not complete.
    Failed,
}

impl State {
    /// The word the status table shows.
    pub fn word(self) -> &'static str {
        match self {
            State::Queued => "queued",
            State::Running => "running",
            State::Done => "done",
            State::Stopped => "stopped",
            State::Failed => "failed",
        }
    }
}

/// What the Slurm queue says of a sweep's runs.
#[derive(Debug, Clone, PartialEq)]
pub enum QueueView {
    /// The sweep was never submitted.
    NotSubmitted,
    /// `squeue` answered: run id → its task's state (runs missing are not in the queue).
    Queue(HashMap<String, String>),
    /// The sweep was submitted but `squeue` could not be asked (why).
    Unavailable(String),
}

/// One row of the status table.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStatus {
    /// The run id.
    pub id: String,
    /// Its condition's name.
    pub condition: String,
    /// Its seed.
    pub seed: u64,
    /// Where it stands.
    pub state: State,
    /// Epochs with a metrics row.
    pub epochs_done: u64,
    /// Epochs it runs (its `config.toml`, else its condition's file).
    pub total: Option<u64>,
    /// `sr_train` of its last metrics row.
    pub sr_train: Option<f64>,
    /// Mean seconds per epoch so far.
    pub epoch_seconds: Option<f64>,
    /// Seconds left, while running (mean epoch time × epochs left).
    pub eta_seconds: Option<f64>,
    /// Its Slurm task's state, if it is in the queue.
    pub slurm: Option<String>,
    /// Why it is in this state (exit status, interruption, a bad metrics file…).
    pub note: String,
}

/// Is `pid` a live launcher of `run_id` on this machine? (Its command line names the run, so a
/// recycled pid does not count.)
fn launcher_alive(pid: u32, run_id: &str) -> bool {
    let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
        return false;
    };
    let cmd = String::from_utf8_lossy(&cmd);
    cmd.split('\0').any(|a| a == run_id)
}

/// Compute one run's status.
pub fn run_status(
    layout: &Layout,
    sweep: &Sweep,
    run: &RunSpec,
    queue: &QueueView,
    this_host: &str,
) -> RunStatus {
    let cond = &sweep.conditions[run.condition];
    let dir = layout.run_dir(&run.id);
    let config = RunPaths::new(&dir).config();
    let total =
        config_epochs(&config).or_else(|| config_epochs(&layout.condition_file(&cond.name)));
    let mut note = String::new();
    let (progress, metrics_err) = match read_progress(&dir) {
        Ok(p) => (p, None),
        Err(e) => (None, Some(e)),
    };
    let p = progress.clone().unwrap_or_default();
    let record = read_record(&layout.state_file(&run.id));
    let slurm = match queue {
        QueueView::Queue(q) => q.get(&run.id).cloned(),
        _ => None,
    };
    let remaining = |p: &Progress| match (p.mean_epoch_seconds, total) {
        (Some(s), Some(t)) => Some(s * t.saturating_sub(p.epochs_done) as f64),
        _ => None,
    };
    let mut eta = None;
    let complete = total.is_some_and(|t| p.epochs_done >= t);
    let state = if complete {
        State::Done
    } else if let Some(sq) = slurm.as_deref().filter(|s| slurm_running(s)) {
        eta = remaining(&p);
        note = format!("slurm {sq}");
        State::Running
    } else if let Some(sq) = slurm.as_deref().filter(|s| slurm_waiting(s)) {
        note = if config.exists() {
            format!("slurm {sq}; resumes from its checkpoint")
        } else {
            format!("slurm {sq}")
        };
        State::Queued
    } else {
        match &record {
            Some(Record::Running { pid, host, .. }) => {
                if host == this_host && launcher_alive(*pid, &run.id) {
                    eta = remaining(&p);
                    State::Running
                } else if host != this_host && matches!(queue, QueueView::Unavailable(_)) {
                    eta = remaining(&p);
                    note = format!("on {host}; not verified: the queue cannot be read");
                    State::Running
                } else {
                    note = format!(
                        "interrupted: its launcher (pid {pid} on {host}) is gone without an exit status"
                    );
                    State::Stopped
                }
            }
            Some(Record::Exited { code, .. }) => match ToolStatus::from_code(*code) {
                Some(ToolStatus::Finished) => {
                    note = format!(
                        "launcher exited 0 after {} of {} epochs",
                        p.epochs_done,
                        total.map_or("?".into(), |t| t.to_string())
                    );
                    State::Failed
                }
                Some(ToolStatus::Stopped) => {
                    note = format!("stopped (exit {code}), resumable");
                    State::Stopped
                }
                _ if [libc::SIGINT, libc::SIGTERM].map(killed_by).contains(code) => {
                    note = format!("stopped by a signal (exit {code}), resumable");
                    State::Stopped
                }
                _ => {
                    note = format!("launcher exit {code}");
                    State::Failed
                }
            },
            None if config.exists() => {
                note = "started, not finished (no launcher record)".into();
                State::Stopped
            }
            None => State::Queued,
        }
    };
    if let Some(e) = metrics_err {
        note = if note.is_empty() {
            e
        } else {
            format!("{note}; {e}")
        };
    }
    RunStatus {
        id: run.id.clone(),
        condition: cond.name.clone(),
        seed: run.seed,
        state,
        epochs_done: p.epochs_done,
        total,
        sr_train: p.sr_train,
        epoch_seconds: p.mean_epoch_seconds,
        eta_seconds: eta,
        slurm,
        note,
    }
}

/// Slurm states of a task that is executing.
fn slurm_running(s: &str) -> bool {
    matches!(
        s,
        "RUNNING" | "COMPLETING" | "CONFIGURING" | "SIGNALING" | "STAGE_OUT" | "RESIZING"
    )
}

/// Slurm states of a task that waits to run (again).
fn slurm_waiting(s: &str) -> bool {
    matches!(
        s,
        "PENDING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED" | "SUSPENDED" | "RESV_DEL_HOLD"
    )
}

/// Every run's status.
pub fn sweep_status(layout: &Layout, sweep: &Sweep, queue: &QueueView) -> Vec<RunStatus> {
    let host = hostname();
    sweep
        .runs()
        .iter()
        .map(|r| run_status(layout, sweep, r, queue, &host))
        .collect()
}

/// `95s`, `12m05s`, `3h07m`, `2d04h`.
pub fn human_seconds(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        3600..86400 => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
        _ => format!("{}d{:02}h", s / 86400, (s % 86400) / 3600),
    }
}

/// The status table, a line per run, and a summary line.
pub fn render(rows: &[RunStatus], queue: &QueueView) -> String {
    let with_slurm = !matches!(queue, QueueView::NotSubmitted);
    let mut table: Vec<Vec<String>> = vec![
        ["run", "state", "epoch", "sr_train", "eta"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
    ];
    if with_slurm {
        table[0].push("slurm".into());
    }
    table[0].push("note".into());
    for r in rows {
        let mut line = vec![
            r.id.clone(),
            r.state.word().to_string(),
            format!(
                "{}/{}",
                r.epochs_done,
                r.total.map_or("?".into(), |t| t.to_string())
            ),
            r.sr_train.map_or("-".into(), |x| format!("{x:.3}")),
            r.eta_seconds.map_or("-".into(), human_seconds),
        ];
        if with_slurm {
            line.push(r.slurm.clone().unwrap_or_else(|| "-".into()));
        }
        line.push(r.note.clone());
        table.push(line);
    }
    let widths: Vec<usize> = (0..table[0].len())
        .map(|c| {
            table
                .iter()
                .map(|l| l[c].chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    for l in &table {
        let mut s = String::new();
        for (c, cell) in l.iter().enumerate() {
            if c + 1 == l.len() {
                s.push_str(cell);
            } else {
                s.push_str(&format!("{cell:<w$}  ", w = widths[c]));
            }
        }
        out.push_str(s.trim_end());
        out.push('\n');
    }
    out.push_str(&summary(rows));
    out.push('\n');
    if let QueueView::Unavailable(why) = queue {
        out.push_str(&format!("slurm queue not read: {why}\n"));
    }
    out
}

/// `4 runs: 2 done, 1 running, 1 queued; about 1h20m of run time left (…)`.
pub fn summary(rows: &[RunStatus]) -> String {
    let count = |s: State| rows.iter().filter(|r| r.state == s).count();
    let mut parts = Vec::new();
    for s in [
        State::Done,
        State::Running,
        State::Queued,
        State::Stopped,
        State::Failed,
    ] {
        let n = count(s);
        if n > 0 {
            parts.push(format!("{n} {}", s.word()));
        }
    }
    // Runs without a measured epoch are estimated from their condition's measured runs.
    let mut per_cond: HashMap<&str, (f64, usize)> = HashMap::new();
    for r in rows {
        if let Some(s) = r.epoch_seconds {
            let e = per_cond.entry(r.condition.as_str()).or_default();
            e.0 += s;
            e.1 += 1;
        }
    }
    let (mut left, mut unknown) = (0.0, 0usize);
    for r in rows.iter().filter(|r| r.state != State::Done) {
        let secs = r.epoch_seconds.or_else(|| {
            per_cond
                .get(r.condition.as_str())
                .map(|(s, n)| s / *n as f64)
        });
        match (secs, r.total) {
            (Some(s), Some(t)) => left += s * t.saturating_sub(r.epochs_done) as f64,
            _ => unknown += 1,
        }
    }
    let mut line = format!("{} runs: {}", rows.len(), parts.join(", "));
    if rows.iter().any(|r| r.state != State::Done) {
        if unknown < rows.iter().filter(|r| r.state != State::Done).count() {
            line.push_str(&format!(
                "; about {} of run time left (measured epoch times × epochs left",
                human_seconds(left)
            ));
            if unknown > 0 {
                line.push_str(&format!("; {unknown} runs not estimated yet"));
            }
            line.push(')');
        } else {
            line.push_str("; no epoch measured yet, so no time estimate");
        }
    }
    line
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_progress_columns_are_the_learners() {
        let header = imagine_contract::metrics::header_of::<EpochRow>();
        for c in PROGRESS_COLUMNS {
            assert!(
                header.iter().any(|h| h == c),
                "{c} is not an epochs.csv column"
            );
        }
    }

    use super::*;
    use crate::spec::{Condition, Resources, SlurmOptions};
    use std::path::PathBuf;

    struct Fixture {
        dir: PathBuf,
        sweep: Sweep,
        layout: Layout,
    }

    impl Drop for Fixture {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }

    fn fixture(tag: &str) -> Fixture {
        let dir =
            std::env::temp_dir().join(format!("imagine-sweep-status-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let sweep = Sweep {
            name: "t".into(),
            origin: "test".into(),
            runs_dir: dir.clone(),
            seeds: vec![0, 1, 2, 3, 4, 5, 6, 7, 8],
            conditions: vec![Condition {
                name: "c".into(),
                preset: "smoke".into(),
                overrides: toml::Table::new(),
            }],
            resources: Resources {
                cores: 1,
                gpus: 0,
                time_limit: None,
            },
            slurm: SlurmOptions::default(),
        };
        let layout = Layout::of(&sweep);
        Fixture { dir, sweep, layout }
    }

    /// A run directory with `total` epochs configured and `rows` metrics rows
    /// (sr_train = epoch / 10, 10 s per epoch), plus `extra` appended verbatim.
    fn run_dir(f: &Fixture, id: &str, total: u64, rows: u64, extra: &str) {
        let d = f.layout.run_dir(id);
        std::fs::create_dir_all(d.join("metrics")).unwrap();
        std::fs::write(
            d.join("config.toml"),
            format!("[run]\nseed = 0\nepochs = {total}\n[eval]\ntest_every = 2\n"),
        )
        .unwrap();
        // Columns in an order unlike the real file's: they are read by name.
        let mut csv = String::from("sr_train,wall_seconds,epoch,sr_test,epoch_seconds\n");
        for e in 0..rows {
            csv.push_str(&format!("{},{},{e},,10\n", e as f64 / 10.0, 10 * (e + 1)));
        }
        csv.push_str(extra);
        std::fs::write(d.join("metrics/epochs.csv"), csv).unwrap();
    }

    fn record(f: &Fixture, id: &str, r: &Record) {
        write_record(&f.layout.state_file(id), r).unwrap();
    }

    fn exited(code: i32) -> Record {
        Record::Exited {
            code,
            at: 1,
            job: None,
        }
    }

    #[test]
    fn records_round_trip() {
        for r in [
            Record::Running {
                pid: 12,
                host: "n1".into(),
                since: 5,
                job: Some("7_3".into()),
            },
            Record::Exited {
                code: 3,
                at: 9,
                job: None,
            },
        ] {
            assert_eq!(Record::parse(&r.to_line()), Some(r));
        }
        assert_eq!(
            Record::parse("exited code=143 at=17 job=12_0"),
            Some(Record::Exited {
                code: 143,
                at: 17,
                job: Some("12_0".into())
            })
        );
        assert_eq!(Record::parse("bogus"), None);
    }

    #[test]
    fn states_from_run_directories() {
        let f = fixture("states");
        let id = |s: u64| run_id_of(&f, s);
        // s0: complete. s1: stopped with 3. s2: failed. s3: exit 0 but incomplete.
        // s4: queued. s5: started, no record. s6: launcher gone. s7: killed by a signal.
        // s8: running (a live process whose command line names the run).
        run_dir(&f, &id(0), 3, 3, "");
        record(&f, &id(0), &exited(0));
        run_dir(&f, &id(1), 10, 4, "");
        record(&f, &id(1), &exited(3));
        run_dir(&f, &id(2), 10, 2, "");
        record(&f, &id(2), &exited(1));
        run_dir(&f, &id(3), 10, 5, "");
        record(&f, &id(3), &exited(0));
        run_dir(&f, &id(5), 10, 1, "");
        run_dir(&f, &id(6), 10, 1, "");
        record(
            &f,
            &id(6),
            &Record::Running {
                pid: u32::MAX - 1,
                host: hostname(),
                since: 1,
                job: None,
            },
        );
        run_dir(&f, &id(7), 10, 1, "");
        record(&f, &id(7), &exited(143));
        // The last row is being written: fewer cells than the header.
        run_dir(&f, &id(8), 10, 4, "0.9,50,4");
        // `sleep; true`, so the shell does not exec sleep and keeps the run id in its
        // command line; wait until it has exec'd.
        let mut live = std::process::Command::new("sh")
            .args(["-c", "sleep 30; true", &id(8)])
            .spawn()
            .unwrap();
        let t = std::time::Instant::now();
        while !launcher_alive(live.id(), &id(8)) {
            assert!(
                t.elapsed().as_secs() < 10,
                "the stand-in launcher did not start"
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        record(
            &f,
            &id(8),
            &Record::Running {
                pid: live.id(),
                host: hostname(),
                since: 1,
                job: None,
            },
        );
        let rows = sweep_status(&f.layout, &f.sweep, &QueueView::NotSubmitted);
        live.kill().unwrap();
        live.wait().unwrap();
        let states: Vec<State> = rows.iter().map(|r| r.state).collect();
        assert_eq!(
            states,
            [
                State::Done,
                State::Stopped,
                State::Failed,
                State::Failed,
                State::Queued,
                State::Stopped,
                State::Stopped,
                State::Stopped,
                State::Running
            ]
        );
        assert_eq!(rows[0].epochs_done, 3);
        assert_eq!(rows[0].total, Some(3));
        assert_eq!(rows[0].sr_train, Some(0.2));
        assert_eq!(rows[0].eta_seconds, None);
        assert_eq!(rows[1].note, "stopped (exit 3), resumable");
        assert_eq!(rows[2].note, "launcher exit 1");
        assert_eq!(rows[3].note, "launcher exited 0 after 5 of 10 epochs");
        assert_eq!(rows[4].total, None);
        assert!(rows[6].note.starts_with("interrupted"), "{}", rows[6].note);
        assert_eq!(rows[7].note, "stopped by a signal (exit 143), resumable");
        // 4 complete rows of 10 s each, 6 epochs left.
        assert_eq!(rows[8].epochs_done, 4);
        assert_eq!(rows[8].sr_train, Some(0.3));
        assert_eq!(rows[8].eta_seconds, Some(60.0));

        let table = render(&rows, &QueueView::NotSubmitted);
        let lines: Vec<&str> = table.lines().collect();
        assert!(lines[0].starts_with("run "), "{table}");
        assert!(!lines[0].contains("slurm"), "{table}");
        let cols: Vec<&str> = lines[1].split_whitespace().collect();
        assert_eq!(cols, ["t-c-s0", "done", "3/3", "0.200", "-"]);
        let cols: Vec<&str> = lines[9].split_whitespace().collect();
        assert_eq!(cols[..5], ["t-c-s8", "running", "4/10", "0.300", "1m00s"]);
        // Time left: s1 6×10 + s2 8×10 + s3 5×10 + s5..s7 9×10 each + s8 6×10; s4 is
        // estimated from its condition's mean (10 s) but has no epoch count.
        assert_eq!(
            lines[10],
            "9 runs: 1 done, 1 running, 1 queued, 4 stopped, 2 failed; about 8m40s of run time left \
             (measured epoch times × epochs left; 1 runs not estimated yet)"
        );
    }

    fn run_id_of(f: &Fixture, seed: u64) -> String {
        crate::spec::run_id(&f.sweep.name, "c", seed)
    }

    #[test]
    fn the_slurm_queue_decides_queued_and_running() {
        let f = fixture("slurm");
        let id = |s: u64| run_id_of(&f, s);
        run_dir(&f, &id(0), 10, 2, "");
        record(
            &f,
            &id(0),
            &Record::Running {
                pid: 1,
                host: "node7".into(),
                since: 1,
                job: Some("5_0".into()),
            },
        );
        run_dir(&f, &id(1), 10, 2, "");
        record(&f, &id(1), &exited(143));
        run_dir(&f, &id(2), 10, 10, "");
        run_dir(&f, &id(3), 10, 3, "");
        record(
            &f,
            &id(3),
            &Record::Running {
                pid: 1,
                host: "node7".into(),
                since: 1,
                job: Some("5_3".into()),
            },
        );
        let q: HashMap<String, String> = [
            (id(0), "RUNNING".to_string()),
            (id(1), "PENDING".to_string()),
            (id(4), "PENDING".to_string()),
        ]
        .into_iter()
        .collect();
        let view = QueueView::Queue(q);
        let rows = sweep_status(&f.layout, &f.sweep, &view);
        assert_eq!(rows[0].state, State::Running);
        assert_eq!(rows[0].eta_seconds, Some(80.0));
        assert_eq!(rows[0].slurm.as_deref(), Some("RUNNING"));
        assert_eq!(rows[1].state, State::Queued);
        assert_eq!(rows[1].note, "slurm PENDING; resumes from its checkpoint");
        assert_eq!(rows[2].state, State::Done);
        // Not in the queue any more and no exit recorded: the task was killed.
        assert_eq!(rows[3].state, State::Stopped);
        assert!(rows[3].note.contains("node7"), "{}", rows[3].note);
        assert_eq!(rows[4].state, State::Queued);
        assert_eq!(rows[4].note, "slurm PENDING");
        let table = render(&rows, &view);
        let header: Vec<&str> = table.lines().next().unwrap().split_whitespace().collect();
        assert_eq!(
            header,
            ["run", "state", "epoch", "sr_train", "eta", "slurm", "note"]
        );
        // Without a readable queue a remote "running" record is shown as unverified.
        let rows = sweep_status(
            &f.layout,
            &f.sweep,
            &QueueView::Unavailable("no squeue".into()),
        );
        assert_eq!(rows[3].state, State::Running);
        assert!(rows[3].note.contains("not verified"), "{}", rows[3].note);
        assert!(
            render(&rows, &QueueView::Unavailable("no squeue".into()))
                .contains("slurm queue not read: no squeue")
        );
    }

    #[test]
    fn bad_metrics_are_reported_not_hidden() {
        let f = fixture("bad");
        let id = run_id_of(&f, 0);
        run_dir(&f, &id, 3, 1, "0.1,20,x1,,10\n");
        let rows = sweep_status(&f.layout, &f.sweep, &QueueView::NotSubmitted);
        assert!(
            rows[0]
                .note
                .contains("column \"epoch\": \"x1\" is not an epoch"),
            "{}",
            rows[0].note
        );
        assert_ne!(rows[0].state, State::Done);
    }

    #[test]
    fn utc_times() {
        assert_eq!(utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc(1_797_326_252), "2026-12-15T09:17:32Z");
    }

    #[test]
    fn without_epoch_seconds_the_wall_time_gives_the_epoch_time() {
        let f = fixture("wall");
        let d = f.layout.run_dir("w");
        std::fs::create_dir_all(d.join("metrics")).unwrap();
        std::fs::write(
            d.join("metrics/epochs.csv"),
            "epoch,sr_train,wall_seconds\n0,0.1,30\n1,0.2,60\n2,0.3,90\n",
        )
        .unwrap();
        let p = read_progress(&d).unwrap().unwrap();
        assert_eq!(p.epochs_done, 3);
        assert_eq!(p.mean_epoch_seconds, Some(30.0));
        assert_eq!(p.wall_seconds, Some(90.0));
    }

    #[test]
    fn human_times() {
        assert_eq!(human_seconds(5.4), "5s");
        assert_eq!(human_seconds(125.0), "2m05s");
        assert_eq!(human_seconds(3.0 * 3600.0 + 420.0), "3h07m");
        assert_eq!(human_seconds(2.0 * 86400.0 + 4.0 * 3600.0), "2d04h");
    }
}

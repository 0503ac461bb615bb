//! One log file per process: `runs/<id>/logs/<role>-<k>.log`, plain text through `tracing`,
//! plus warnings and errors on stderr.

use std::path::Path;

use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer, fmt};

/// Keeps the log writer alive; drop it last (on exit) so nothing is lost.
pub struct LogGuard(#[allow(dead_code)] tracing_appender::non_blocking::WorkerGuard);

/// Send this process's logs to `<run_dir>/logs/<name>.log` (level from `RUST_LOG`, default
/// info) and warnings to stderr.
///
/// Both are files on the run's disk, and a full disk must not turn a log line into a panic:
/// tracing-subscriber reports a failed write with `eprintln!` (`log_internal_errors`), which
/// panics when stderr cannot be written either, so that report is off on both layers (a line
/// that cannot be written is lost; the role's exit status still says why it ended).
pub fn init(run_dir: &Path, name: &str) -> std::io::Result<LogGuard> {
    let dir = imagine_contract::layout::RunPaths::new(run_dir).logs();
    std::fs::create_dir_all(&dir)?;
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(format!("{name}.log")))?;
    let (writer, guard) = tracing_appender::non_blocking(file);
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    tracing_subscriber::registry()
        .with(
            fmt::layer()
                .with_ansi(false)
                .with_writer(writer)
                .log_internal_errors(false)
                .with_filter(filter),
        )
        .with(
            fmt::layer()
                .with_writer(std::io::stderr)
                .log_internal_errors(false)
                .with_filter(tracing_subscriber::filter::LevelFilter::WARN),
        )
        .init();
    Ok(LogGuard(guard))
}

/// This process's resident memory now and at its peak, in MiB (Linux `/proc/self/status`;
/// `None` elsewhere).
pub fn resident_mib() -> Option<(f64, f64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))?
            .split_whitespace()
            .nth(1)?
            .parse::<f64>()
            .ok()
            .map(|kib| kib / 1024.0)
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

//! One log file per process: `runs/<id>/logs/<role>-<k>.log`, plain text through `tracing`,
//! plus warnings and errors on stderr.

use std::path::Path;

use imagine_contract::layout::RunPaths;
use imagine_contract::roles::Role;

use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer, fmt};

/// Keeps the log writer alive; drop it last (on exit) so nothing is lost.
pub struct LogGuard(#[allow(dead_code)] tracing_appender::non_blocking::WorkerGuard);

/// Send the logs of `role` to `<run_dir>/logs/<stem>.log` (the file the launcher reads its
/// errors from; level from `RUST_LOG`, default info) and warnings to stderr.
///
/// Both are files on the run's disk, and a full disk must not turn a log line into a panic:
/// tracing-subscriber reports a failed write with `eprintln!` (`log_internal_errors`), which
/// panics when stderr cannot be written either, so that report is off on both layers (a line
/// that cannot be written is lost; the role's exit status still says why it ended).
pub fn init(run_dir: &Path, role: Role) -> std::io::Result<LogGuard> {
    let paths = RunPaths::new(run_dir);
    std::fs::create_dir_all(paths.logs())?;
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(paths.role_log(role))?;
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

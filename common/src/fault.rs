//! Fault points for the fault-injection tests (`tests/tests/fault_points.rs`, `deploy/chaos.sh`):
//! with `IMAGINE_FAULT=<point>@<n>:<KILL|TERM>:<marker file>` in the environment (several
//! separated by `;`), the process that reaches `point` for the n-th time creates the marker file
//! and sends itself the signal — once per marker: a restarted process finds the marker and goes
//! on. Without the variable a point costs a load of an empty list.
//!
//! Points: `learner.cycle` (a cycle stored and trained, its policy not yet published),
//! `learner.evaluation` (an evaluation order sent), `learner.checkpoint` (the learner's file
//! written, the manifest not yet), `trainer.journal` (a cycle journalled, not yet reported),
//! `trainer.reward-update` (after a training epoch of a reward update),
//! `trainer.checkpoint` (a state file written), `actor.episode` (one episode of a cycle
//! published, the others not).

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

struct Fault {
    point: String,
    nth: u64,
    signal: i32,
    marker: std::path::PathBuf,
    seen: AtomicU64,
}

fn parse(spec: &str) -> Option<Fault> {
    let mut parts = spec.splitn(3, ':');
    let (at, sig, marker) = (parts.next()?, parts.next()?, parts.next()?);
    let (point, nth) = at.split_once('@').unwrap_or((at, "1"));
    Some(Fault {
        point: point.to_string(),
        nth: nth.parse().ok()?,
        signal: if sig == "TERM" {
            libc::SIGTERM
        } else {
            libc::SIGKILL
        },
        marker: marker.into(),
        seen: AtomicU64::new(0),
    })
}

fn armed() -> &'static [Fault] {
    static FAULTS: OnceLock<Vec<Fault>> = OnceLock::new();
    FAULTS.get_or_init(|| {
        std::env::var("IMAGINE_FAULT")
            .map(|v| v.split(';').filter_map(parse).collect())
            .unwrap_or_default()
    })
}

/// A named point of the code: fire an armed fault here if it is its turn.
pub fn point(name: &str) {
    for f in armed() {
        if f.point != name || f.seen.fetch_add(1, Ordering::Relaxed) + 1 != f.nth {
            continue;
        }
        // Once per marker: create_new fails if an earlier incarnation already fired it.
        if std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&f.marker)
            .is_err()
        {
            continue;
        }
        tracing::warn!(point = name, "fault injected here (IMAGINE_FAULT)");
        // SAFETY: raising a signal at ourselves has no memory-safety implications. SIGTERM is
        // handled (the process stops at its next boundary); SIGKILL never returns.
        unsafe {
            libc::raise(f.signal);
        }
    }
}

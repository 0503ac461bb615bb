//! How far a run is: the epochs done (from the checkpoint manifest, or the metrics rows while
//! the roles do not write one yet) and the status line shown on a terminal.

use std::path::Path;
use std::time::Duration;

use imagine_contract::layout::{Manifest, RunPaths};
use imagine_contract::metrics::EpochRow;

/// Epochs done: `epoch` of `checkpoints/manifest.json`, else the data rows of
/// `metrics/epochs.csv` (roles from before the manifest), else 0.
pub fn epochs_done(run_dir: &Path) -> u64 {
    let paths = RunPaths::new(run_dir);
    if let Ok(Some(m)) = Manifest::read(&paths) {
        return m.epoch;
    }
    std::fs::read_to_string(paths.metrics_of::<EpochRow>())
        .map(|t| {
            t.lines()
                .filter(|l| !l.trim().is_empty())
                .count()
                .saturating_sub(1) as u64
        })
        .unwrap_or(0)
}

/// The terminal status line: the learner's `status.txt` ("epoch E cycle C …") with the epoch
/// count and an ETA from this launch's pace (epochs done since it started, over its time).
pub fn status_line(status: &str, total: u64, start_epochs: u64, elapsed: Duration) -> String {
    let line = status.trim();
    let mut words = line.split_whitespace();
    let done = match (words.next(), words.next().map(str::parse::<u64>)) {
        (Some("epoch"), Some(Ok(e))) => e,
        _ => return line.to_string(),
    };
    let rest: Vec<&str> = words.collect();
    let mut out = format!("epoch {done}/{total}");
    if !rest.is_empty() {
        out.push(' ');
        out.push_str(&rest.join(" "));
    }
    let here = done.saturating_sub(start_epochs);
    if here > 0 && done < total {
        let eta = elapsed.as_secs_f64() * (total - done) as f64 / here as f64;
        out.push_str(&format!(" eta {}", human(eta)));
    }
    out
}

fn human(secs: f64) -> String {
    let s = secs.round() as u64;
    match s {
        0..=99 => format!("{s}s"),
        100..=5999 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_manifest_wins_over_the_metrics_rows() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(epochs_done(d.path()), 0);
        std::fs::create_dir_all(d.path().join("metrics")).unwrap();
        std::fs::write(d.path().join("metrics/epochs.csv"), "epoch,x\n0,1\n1,2\n\n").unwrap();
        assert_eq!(epochs_done(d.path()), 2);
        std::fs::create_dir_all(d.path().join("checkpoints")).unwrap();
        std::fs::write(
            d.path().join("checkpoints/manifest.json"),
            r#"{"epoch": 1, "cycle": 100, "learner": "learner-100.bin"}"#,
        )
        .unwrap();
        assert_eq!(epochs_done(d.path()), 1);
        // A manifest that cannot be read is no worse than none.
        std::fs::write(d.path().join("checkpoints/manifest.json"), "{").unwrap();
        assert_eq!(epochs_done(d.path()), 2);
    }

    #[test]
    fn the_status_line_counts_epochs_and_estimates_the_rest() {
        let s = "epoch 2 cycle 100 episodes 1200 sr_train 0.1\n";
        assert_eq!(
            status_line(s, 10, 0, Duration::from_secs(60)),
            "epoch 2/10 cycle 100 episodes 1200 sr_train 0.1 eta 4m00s"
        );
        // A resumed launch measures its own pace: 1 epoch in 30 s since it started at 1.
        assert_eq!(
            status_line(s, 10, 1, Duration::from_secs(30)),
            "epoch 2/10 cycle 100 episodes 1200 sr_train 0.1 eta 4m00s"
        );
        assert_eq!(
            status_line(s, 10, 2, Duration::from_secs(30)),
            "epoch 2/10 cycle 100 episodes 1200 sr_train 0.1"
        );
        assert_eq!(
            status_line("warming up", 10, 0, Duration::ZERO),
            "warming up"
        );
    }
}

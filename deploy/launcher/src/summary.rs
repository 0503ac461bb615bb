//! What a finished run's last lines say: where its metrics are, its final success rates and
//! wall time (from `metrics/epochs.csv`), and the commands a user runs next.

use std::path::Path;

use imagine_contract::layout::RunPaths;
use imagine_contract::metrics::EpochRow;

use crate::log::shown;

/// The goal the suggested `playground render` command watches (a train goal of the catalogue).
const RENDER_GOAL: &str = "Grow any tree";

/// The figures of `metrics/epochs.csv` the last lines report.
#[derive(Debug, PartialEq)]
pub struct Final {
    /// The last row's 0-based epoch.
    pub epoch: u64,
    /// The last row's `sr_train`.
    pub sr_train: f64,
    /// The last measured `sr_test` (test goals are evaluated every `eval.test_every` epochs)
    /// and the epoch it was measured in; `None` when no row has one.
    pub sr_test: Option<(u64, f64)>,
    /// The last row's `wall_seconds` (the learner's time summed over incarnations).
    pub wall_seconds: f64,
}

/// Read the final figures from an `epochs.csv`, each row as the contract's [`EpochRow`] (so
/// the columns are the learner's by construction); a file without data rows, a missing column
/// or a cell that is not a number is an error naming the file, the row and the column.
pub fn read(path: &Path) -> Result<Final, String> {
    let name = shown(path);
    let mut rd = csv::Reader::from_path(path).map_err(|e| format!("{name}: {e}"))?;
    let header = rd.headers().map_err(|e| format!("{name}: {e}"))?.clone();
    let mut last = None;
    let mut test = None;
    for rec in rd.records() {
        let rec = rec.map_err(|e| format!("{name}: {e}"))?;
        // Row numbers as an editor shows them: the header is line 1.
        let line = rec.position().map_or(0, |p| p.line());
        let row: EpochRow = rec
            .deserialize(Some(&header))
            .map_err(|e| format!("{name} (row {line}): {}", why(&header, &rec, &e)))?;
        if !row.sr_test.0.is_nan() {
            test = Some((row.epoch, row.sr_test.0));
        }
        last = Some((row.epoch, row.sr_train.0, row.wall_seconds.0));
    }
    let (epoch, sr_train, wall_seconds) = last.ok_or_else(|| format!("{name}: no rows"))?;
    Ok(Final {
        epoch,
        sr_train,
        sr_test: test,
        wall_seconds,
    })
}

/// Why a row does not read as an [`EpochRow`]: the first cell that is not a number (every
/// column is one; an empty cell is "not measured"), or csv's reason (a missing column).
fn why(header: &csv::StringRecord, rec: &csv::StringRecord, e: &csv::Error) -> String {
    let bad = header
        .iter()
        .zip(rec.iter())
        .find(|(_, text)| !text.trim().is_empty() && text.trim().parse::<f64>().is_err());
    match (bad, e.kind()) {
        (Some((column, text)), _) => {
            format!("column \"{column}\": expected a number, found \"{text}\"")
        }
        (None, csv::ErrorKind::Deserialize { err, .. }) => err.kind().to_string(),
        (None, _) => e.to_string(),
    }
}

/// The lines after `run X finished: …`: the final figures (or why they cannot be read), then
/// the report and render commands for this run. `report` and `playground` are the paths of
/// `deploy/report` and the `playground` binary.
pub fn lines(run_dir: &Path, report: &Path, playground: &Path) -> Vec<String> {
    let mut out = Vec::new();
    match read(&RunPaths::new(run_dir).metrics_of::<EpochRow>()) {
        Ok(f) => {
            let test = match f.sr_test {
                Some((e, t)) if e == f.epoch => format!("SR_test {t:.3}"),
                Some((e, t)) => format!("SR_test {t:.3} (epoch {e})"),
                None => "SR_test not measured".to_string(),
            };
            out.push(format!(
                "  epoch {}: SR_train {:.3}, {test}; wall time {}",
                f.epoch,
                f.sr_train,
                duration(f.wall_seconds)
            ));
        }
        Err(e) => out.push(format!("  final figures unknown: {e}")),
    }
    let run = shown(run_dir);
    out.push(format!("  next: {} {run}", shown(report)));
    out.push(format!(
        "        {} render --checkpoint {} --goal \"{RENDER_GOAL}\" --out {}",
        shown(playground),
        shown(&run_dir.join("checkpoints")),
        shown(&run_dir.join("watch"))
    ));
    out
}

/// A duration for people: `42.3 s`, `12 min 5 s`, `7 h 31 min`.
fn duration(secs: f64) -> String {
    if !secs.is_finite() {
        return "unknown".to_string();
    }
    if secs < 60.0 {
        return format!("{secs:.1} s");
    }
    let s = secs.round() as u64;
    if s < 3600 {
        format!("{} min {} s", s / 60, s % 60)
    } else {
        format!("{} h {} min", s / 3600, (s % 3600) / 60)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_with(csv: &str) -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("metrics")).unwrap();
        std::fs::write(d.path().join("metrics/epochs.csv"), csv).unwrap();
        d
    }

    /// An `epochs.csv` as the learner writes it, of rows (epoch, sr_train, sr_test, wall).
    fn epochs_csv(rows: &[(u64, f64, f64, f64)]) -> String {
        let mut w = csv::Writer::from_writer(Vec::new());
        for &(epoch, sr_train, sr_test, wall) in rows {
            w.serialize(EpochRow {
                epoch,
                sr_train: sr_train.into(),
                sr_test: sr_test.into(),
                wall_seconds: wall.into(),
                ..EpochRow::default()
            })
            .unwrap();
        }
        String::from_utf8(w.into_inner().unwrap()).unwrap()
    }

    #[test]
    fn the_last_row_and_the_last_measured_test_rate_are_reported() {
        let nan = f64::NAN;
        let d = run_with(&epochs_csv(&[
            (0, 0.1, 0.25, 10.5),
            (1, 0.2, nan, 20.0),
            (2, 0.375, nan, 3725.0),
        ]));
        let f = read(&d.path().join("metrics/epochs.csv")).unwrap();
        assert_eq!(
            f,
            Final {
                epoch: 2,
                sr_train: 0.375,
                sr_test: Some((0, 0.25)),
                wall_seconds: 3725.0
            }
        );
        let l = lines(
            d.path(),
            Path::new("/repo/deploy/report"),
            Path::new("/repo/target/release/playground"),
        );
        assert_eq!(
            l[0],
            "  epoch 2: SR_train 0.375, SR_test 0.250 (epoch 0); wall time 1 h 2 min"
        );
        let run = d.path().display();
        assert_eq!(l[1], format!("  next: /repo/deploy/report {run}"));
        assert_eq!(
            l[2],
            format!(
                "        /repo/target/release/playground render --checkpoint {run}/checkpoints \
--goal \"Grow any tree\" --out {run}/watch"
            )
        );
    }

    #[test]
    fn a_missing_column_or_a_bad_cell_is_named() {
        let d = run_with("epoch,sr_train,wall_seconds\n0,0.1,1\n");
        let e = read(&d.path().join("metrics/epochs.csv")).unwrap_err();
        assert!(
            e.ends_with("epochs.csv (row 2): missing field `episodes`"),
            "{e}"
        );
        let good = epochs_csv(&[(0, 0.1, f64::NAN, 1.0), (1, 0.2, f64::NAN, 2.0)]);
        let bad = good.replacen(",0.200000,", ",0.2x,", 1);
        assert_ne!(bad, good, "the test's damage hit sr_train");
        let d = run_with(&bad);
        let e = read(&d.path().join("metrics/epochs.csv")).unwrap_err();
        assert!(
            e.ends_with(
                "epochs.csv (row 3): column \"sr_train\": expected a number, found \"0.2x\""
            ),
            "{e}"
        );
        // The commands are printed even when the figures cannot be read.
        let l = lines(
            d.path(),
            Path::new("deploy/report"),
            Path::new("playground"),
        );
        assert!(l[0].starts_with("  final figures unknown: "), "{}", l[0]);
        assert!(l[1].starts_with("  next: deploy/report "), "{}", l[1]);
    }

    #[test]
    fn durations_read_as_people_write_them() {
        assert_eq!(duration(42.34), "42.3 s");
        assert_eq!(duration(725.0), "12 min 5 s");
        assert_eq!(duration(27_060.0), "7 h 31 min");
        assert_eq!(duration(f64::NAN), "unknown");
    }
}

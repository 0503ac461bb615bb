//! Reading a run directory: `metrics/epochs.csv`, `metrics/reward.csv` and `config.toml`.
//!
//! Columns are looked up by name so that runs written before or after a schema change can be
//! read alike; a column we do not know is ignored, and an empty cell is a missing value (SR on
//! the test goals, for example, is only measured every few epochs).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use imagine_contract::layout::RunPaths;
use imagine_contract::metrics::{EpochRow, MetricsRow, RewardRow, header_of};

/// A user-facing error: a bad run directory or bad arguments (exit code 2).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

fn err(msg: impl Into<String>) -> InputError {
    InputError(msg.into())
}

/// Every column of `epochs.csv`, in file order: the contract's `EpochRow`.
pub fn epoch_columns() -> &'static [String] {
    static COLUMNS: LazyLock<Vec<String>> = LazyLock::new(header_of::<EpochRow>);
    &COLUMNS
}

/// Columns of `epochs.csv` without which no report can be made.
pub const EPOCH_REQUIRED: &[&str] = &["epoch", "episodes", "sr_train"];

/// Every column of `reward.csv`, in file order: the contract's `RewardRow`.
pub fn reward_columns() -> &'static [String] {
    static COLUMNS: LazyLock<Vec<String>> = LazyLock::new(header_of::<RewardRow>);
    &COLUMNS
}

/// Columns of `reward.csv` without which the file is not used.
pub const REWARD_REQUIRED: &[&str] = &["episodes"];

/// The metrics file a table comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// `metrics/epochs.csv` (the learner's `EpochRow`).
    Epochs,
    /// `metrics/reward.csv` (the reward-trainer's `RewardRow`).
    Reward,
}

impl Source {
    /// Its path inside a run directory, as messages show it.
    pub fn shown(self) -> String {
        let file = match self {
            Source::Epochs => EpochRow::FILE,
            Source::Reward => RewardRow::FILE,
        };
        format!("{}/{file}", imagine_contract::layout::METRICS)
    }
}

/// A parsed CSV file: the known columns that were present, as optional numbers per row.
#[derive(Debug, Clone, Default)]
pub struct Table {
    /// The file it was read from (for messages).
    pub path: PathBuf,
    /// Column name → values, one per data row; `None` is an empty cell.
    pub columns: HashMap<String, Vec<Option<f64>>>,
    /// Number of data rows.
    pub rows: usize,
    /// The file ended in a half-written row (a run still writing), which was left out.
    pub truncated: bool,
}

impl Table {
    /// Whether the header had this column.
    pub fn has(&self, name: &str) -> bool {
        self.columns.contains_key(name)
    }

    /// The values of a column, if the header had it.
    pub fn col(&self, name: &str) -> Option<&[Option<f64>]> {
        self.columns.get(name).map(|v| v.as_slice())
    }

    /// The value of a column in a row (`None` when the column or the value is missing).
    pub fn get(&self, name: &str, row: usize) -> Option<f64> {
        self.col(name).and_then(|c| c.get(row).copied().flatten())
    }

    /// Keep only the given rows, in the given order.
    fn select(&mut self, keep: &[usize]) {
        for v in self.columns.values_mut() {
            *v = keep.iter().map(|&i| v[i]).collect();
        }
        self.rows = keep.len();
    }
}

/// Parse CSV text. `known` lists the columns to parse (others are ignored, whatever they
/// hold); `required` columns must be in the header and non-empty in every row, except those
/// also listed in `may_be_empty`.
pub fn parse_csv(
    path: &Path,
    text: &str,
    known: &[String],
    required: &[&str],
    may_be_empty: &[&str],
) -> Result<Table, InputError> {
    let shown = path.display();
    let csv_err = |e: csv::Error| err(format!("{shown}: {e}"));
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes());
    // Blank lines are skipped by the csv reader; each record knows its line.
    let mut records = reader.records();
    let header_rec = match records.next() {
        Some(r) => r.map_err(csv_err)?,
        None => {
            return Err(err(format!(
                "{shown}: the file is empty (expected a header line)"
            )));
        }
    };
    let header_line = header_rec.position().map_or(1, |p| p.line() as usize);
    let header: Vec<String> = header_rec.iter().map(|s| s.trim().to_string()).collect();
    let mut index: HashMap<&str, usize> = HashMap::new();
    for (i, name) in header.iter().enumerate() {
        if name.is_empty() {
            return Err(err(format!(
                "{shown}:{header_line}:{}: empty column name in the header (field {})",
                column_of(&header_rec, i),
                i + 1
            )));
        }
        if index.insert(name.as_str(), i).is_some() {
            return Err(err(format!(
                "{shown}:{header_line}: column \"{name}\" appears twice in the header"
            )));
        }
    }
    for r in required {
        if !index.contains_key(r) {
            return Err(err(format!(
                "{shown}:{header_line}: missing required column \"{r}\" (required: {}; the header has {} columns: {})",
                required.join(", "),
                header.len(),
                abbreviate(&header)
            )));
        }
    }
    let wanted: Vec<(&str, usize)> = known
        .iter()
        .filter_map(|k| index.get(k.as_str()).map(|&i| (k.as_str(), i)))
        .collect();
    let mut columns: HashMap<String, Vec<Option<f64>>> = wanted
        .iter()
        .map(|(k, _)| (k.to_string(), Vec::new()))
        .collect();
    let mut rows = 0;
    let mut truncated = false;
    let records: Vec<csv::StringRecord> = records.collect::<Result<_, _>>().map_err(csv_err)?;
    let n_records = records.len();
    for (k, rec) in records.iter().enumerate() {
        let lineno = rec.position().map_or(0, |p| p.line() as usize);
        if rec.len() < header.len() && k + 1 == n_records && !text.ends_with('\n') {
            // A writer that has not finished its row yet: not an error in the file.
            truncated = true;
            break;
        }
        if rec.len() != header.len() {
            return Err(err(format!(
                "{shown}:{lineno}: {} fields, but the header has {} columns",
                rec.len(),
                header.len()
            )));
        }
        for (name, col) in &wanted {
            let raw = rec[*col].trim();
            let value = if raw.is_empty() {
                if required.contains(name) && !may_be_empty.contains(name) {
                    return Err(err(format!(
                        "{shown}:{lineno}:{}: column \"{name}\": expected a number, found an empty cell (this column is required)",
                        column_of(rec, *col)
                    )));
                }
                None
            } else {
                match parse_number(raw) {
                    Some(v) => v,
                    None => {
                        return Err(err(format!(
                            "{shown}:{lineno}:{}: column \"{name}\": expected a finite number or an empty cell, found \"{raw}\"",
                            column_of(rec, *col)
                        )));
                    }
                }
            };
            if let Some(c) = columns.get_mut(*name) {
                c.push(value);
            }
        }
        rows += 1;
    }
    Ok(Table {
        path: path.to_path_buf(),
        columns,
        rows,
        truncated,
    })
}

/// 1-based character column where field `i` of a record starts (fields are unquoted here).
fn column_of(rec: &csv::StringRecord, i: usize) -> usize {
    1 + rec
        .iter()
        .take(i)
        .map(|f| f.chars().count() + 1)
        .sum::<usize>()
}

/// A number, `true`/`false` (1/0), or NaN (read as missing, since the writer uses it for
/// "not measured"). `None` means unparsable.
fn parse_number(raw: &str) -> Option<Option<f64>> {
    match raw {
        "true" | "True" => return Some(Some(1.0)),
        "false" | "False" => return Some(Some(0.0)),
        _ => {}
    }
    let v: f64 = raw.parse().ok()?;
    if v.is_nan() {
        Some(None)
    } else if v.is_finite() {
        Some(Some(v))
    } else {
        // An infinite value cannot be plotted or averaged; report it like a typo.
        None
    }
}

fn abbreviate(names: &[String]) -> String {
    if names.len() <= 8 {
        names.join(", ")
    } else {
        format!("{}, …", names[..8].join(", "))
    }
}

/// One run directory, read.
#[derive(Debug, Clone)]
pub struct Run {
    /// The directory as given.
    pub dir: PathBuf,
    /// A short name: the directory's last component.
    pub name: String,
    /// `metrics/epochs.csv`, one row per epoch, sorted by epoch, one row per epoch number.
    pub epochs: Table,
    /// `metrics/reward.csv`, when present.
    pub reward: Option<Table>,
    /// `config.toml`, when present.
    pub config: Option<toml::Table>,
    /// Things worth telling the reader (repeated epochs dropped, files absent).
    pub notes: Vec<String>,
}

impl Run {
    /// Read and check a run directory.
    pub fn load(dir: &Path) -> Result<Run, InputError> {
        let shown = dir.display();
        if !dir.exists() {
            return Err(err(format!("{shown}: no such run directory")));
        }
        if !dir.is_dir() {
            return Err(err(format!(
                "{shown}: not a directory (expected a run directory)"
            )));
        }
        let mut notes = Vec::new();
        let paths = RunPaths::new(dir);
        let epochs_path = paths.metrics_of::<EpochRow>();
        if !epochs_path.is_file() {
            return Err(err(format!(
                "{}: missing (a run directory must contain {})",
                epochs_path.display(),
                Source::Epochs.shown()
            )));
        }
        let text = read(&epochs_path)?;
        let mut epochs = parse_csv(
            &epochs_path,
            &text,
            epoch_columns(),
            EPOCH_REQUIRED,
            &["sr_train"],
        )?;
        if epochs.rows == 0 {
            return Err(err(format!(
                "{}: no data rows (the run has not finished an epoch yet)",
                epochs_path.display()
            )));
        }
        if epochs.truncated {
            notes.push(format!(
                "the last line of {} is incomplete (still being written) and was left out",
                Source::Epochs.shown()
            ));
        }
        let dropped = dedupe_by_epoch(&mut epochs);
        if dropped > 0 {
            notes.push(format!(
                "{} repeats {dropped} epoch(s) (a restarted learner writes an epoch again); the last row of each epoch is used",
                Source::Epochs.shown()
            ));
        }
        let reward_path = paths.metrics_of::<RewardRow>();
        let reward = if reward_path.is_file() {
            let text = read(&reward_path)?;
            let t = parse_csv(&reward_path, &text, reward_columns(), REWARD_REQUIRED, &[])?;
            if t.truncated {
                notes.push(format!(
                    "the last line of {} is incomplete (still being written) and was left out",
                    Source::Reward.shown()
                ));
            }
            if t.rows == 0 {
                notes.push(format!("{} has no rows yet", Source::Reward.shown()));
                None
            } else {
                Some(t)
            }
        } else {
            notes.push(format!("{} is absent", Source::Reward.shown()));
            None
        };
        let config_path = paths.config();
        let config = if config_path.is_file() {
            let text = read(&config_path)?;
            match text.parse::<toml::Table>() {
                Ok(t) => Some(t),
                Err(e) => {
                    return Err(err(format!(
                        "{}: not valid TOML: {}",
                        config_path.display(),
                        e.to_string().trim()
                    )));
                }
            }
        } else {
            notes.push("config.toml is absent".to_string());
            None
        };
        let name = dir
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string());
        Ok(Run {
            dir: dir.to_path_buf(),
            name,
            epochs,
            reward,
            config,
            notes,
        })
    }

    /// Row index of the last epoch.
    pub fn last_row(&self) -> usize {
        self.epochs.rows - 1
    }

    /// The epoch number of a row.
    pub fn epoch_of(&self, row: usize) -> f64 {
        self.epochs.get("epoch", row).unwrap_or(f64::NAN)
    }

    /// The last non-missing value of an epochs.csv column, with its epoch.
    pub fn last_value(&self, name: &str) -> Option<(f64, f64)> {
        let c = self.epochs.col(name)?;
        (0..c.len())
            .rev()
            .find_map(|i| c[i].map(|v| (v, self.epoch_of(i))))
    }

    /// `(episodes, value)` points of an epochs.csv column, missing cells skipped.
    pub fn series(&self, name: &str) -> Vec<(f64, f64)> {
        let Some(c) = self.epochs.col(name) else {
            return Vec::new();
        };
        (0..c.len())
            .filter_map(|i| Some((self.epochs.get("episodes", i)?, c[i]?)))
            .collect()
    }

    /// `(episodes, value)` points of a reward.csv column.
    pub fn reward_series(&self, name: &str) -> Vec<(f64, f64)> {
        let Some(t) = &self.reward else {
            return Vec::new();
        };
        let Some(c) = t.col(name) else {
            return Vec::new();
        };
        (0..c.len())
            .filter_map(|i| Some((t.get("episodes", i)?, c[i]?)))
            .collect()
    }

    /// The first epoch with `imagination_active` = 1, and the episode count at which it
    /// started (the previous epoch's total, 0 for the first row).
    pub fn imagination_onset(&self) -> Option<(f64, f64)> {
        let c = self.epochs.col("imagination_active")?;
        let row = c.iter().position(|v| v.is_some_and(|x| x >= 0.5))?;
        let episodes = if row == 0 {
            0.0
        } else {
            self.epochs.get("episodes", row - 1).unwrap_or(0.0)
        };
        Some((self.epoch_of(row), episodes))
    }

    /// A value of config.toml by dotted path (`run.seed`), shown as TOML.
    pub fn config_value(&self, dotted: &str) -> Option<String> {
        let mut parts = dotted.split('.');
        let mut v = self.config.as_ref()?.get(parts.next()?)?;
        for p in parts {
            v = v.as_table()?.get(p)?;
        }
        Some(match v {
            toml::Value::String(s) => s.clone(),
            other => other.to_string(),
        })
    }
}

fn read(path: &Path) -> Result<String, InputError> {
    std::fs::read_to_string(path).map_err(|e| err(format!("{}: cannot read: {e}", path.display())))
}

/// Sort rows by epoch and keep the last row written for each epoch; returns how many rows
/// were dropped.
fn dedupe_by_epoch(t: &mut Table) -> usize {
    let epochs: Vec<f64> = t
        .col("epoch")
        .map(|c| c.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
        .unwrap_or_default();
    let mut last: Vec<(f64, usize)> = Vec::new();
    let mut seen: HashMap<u64, usize> = HashMap::new();
    for (i, e) in epochs.iter().enumerate() {
        match seen.get(&e.to_bits()) {
            Some(&k) => last[k].1 = i,
            None => {
                seen.insert(e.to_bits(), last.len());
                last.push((*e, i));
            }
        }
    }
    let dropped = epochs.len() - last.len();
    last.sort_by(|a, b| a.0.total_cmp(&b.0));
    let sorted = last.windows(2).all(|w| w[0].1 < w[1].1);
    if dropped > 0 || !sorted {
        let keep: Vec<usize> = last.iter().map(|x| x.1).collect();
        t.select(&keep);
    }
    dropped
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_by_name_and_ignores_unknown_columns() {
        let t = parse_csv(
            Path::new("x.csv"),
            "episodes,zzz,epoch,sr_train\n10,abc,0,0.5\n20,,1,\n",
            epoch_columns(),
            EPOCH_REQUIRED,
            &["sr_train"],
        )
        .unwrap();
        assert_eq!(t.rows, 2);
        assert_eq!(t.col("episodes").unwrap(), &[Some(10.0), Some(20.0)]);
        assert_eq!(t.col("sr_train").unwrap(), &[Some(0.5), None]);
        assert!(!t.has("zzz"));
    }

    #[test]
    fn bad_value_names_line_and_column() {
        let e = parse_csv(
            Path::new("m/epochs.csv"),
            "epoch,episodes,sr_train\n0,10,0.5\n1,20,x1\n",
            epoch_columns(),
            EPOCH_REQUIRED,
            &["sr_train"],
        )
        .unwrap_err();
        assert_eq!(
            e.0,
            "m/epochs.csv:3:6: column \"sr_train\": expected a finite number or an empty cell, found \"x1\""
        );
    }

    #[test]
    fn half_written_last_row_is_left_out() {
        let t = parse_csv(
            Path::new("x.csv"),
            "epoch,episodes,sr_train\n0,10,0.5\n1,2",
            epoch_columns(),
            EPOCH_REQUIRED,
            &["sr_train"],
        )
        .unwrap();
        assert_eq!(t.rows, 1);
        assert!(t.truncated);
        // The same short row followed by a newline is an error in the file.
        let e = parse_csv(
            Path::new("x.csv"),
            "epoch,episodes,sr_train\n0,10,0.5\n1,2\n",
            epoch_columns(),
            EPOCH_REQUIRED,
            &["sr_train"],
        )
        .unwrap_err();
        assert_eq!(e.0, "x.csv:3: 2 fields, but the header has 3 columns");
    }

    #[test]
    fn repeated_epochs_keep_the_last_row() {
        let mut t = parse_csv(
            Path::new("x.csv"),
            "epoch,episodes,sr_train\n0,10,0.1\n1,20,0.2\n1,20,0.3\n2,30,0.4\n",
            epoch_columns(),
            EPOCH_REQUIRED,
            &["sr_train"],
        )
        .unwrap();
        assert_eq!(dedupe_by_epoch(&mut t), 1);
        assert_eq!(
            t.col("sr_train").unwrap(),
            &[Some(0.1), Some(0.3), Some(0.4)]
        );
    }
}

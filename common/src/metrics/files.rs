//! The metrics CSV files: appended to row by row with the `csv` crate, and on every start from a
//! checkpoint first checked against it and cut back to the rows it covers, so every epoch and
//! every reward update is in the file exactly once.
//!
//! What a start checks ([`CsvAppender::resume`]): the header is exactly the row type's; every
//! complete row parses; the rows begin with exactly the keys the checkpoint covers (epochs
//! 0…E−1, updates 1…U, (update, goal) pairs), in order, each once; the rows after them (written
//! after the checkpoint, by an incarnation that did not checkpoint them) belong to later epochs
//! or updates and are cut, atomically. A half-written last line (a kill while appending) is cut
//! too. Anything else refuses the start with one line naming the file and the first bad row:
//! `<path> (row N): expected epoch K, found …` (row N is the N-th row after the header), or
//! `<path> (header): expected …, found …`.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use super::rows::{MetricsRow, RowKey, header_of};
use crate::durable::{WriteError, write_atomic};
use crate::exit::RoleError;

/// Why a metrics file does not fit the checkpoint a process starts from, or why cutting it back
/// failed.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    /// The header is not the row type's.
    #[error("{} (header): expected {expected}, found {found}", path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// What the row type has there.
        expected: String,
        /// What the file has.
        found: String,
    },
    /// A row is not the one the checkpoint says comes next.
    #[error("{} (row {row}): expected {expected}, found {found}", path.display())]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based, the header not counted.
        row: usize,
        /// The key the checkpoint says comes there.
        expected: String,
        /// What the file has there.
        found: String,
    },
    /// The file exists but cannot be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// Cutting the file back failed.
    #[error(transparent)]
    Write(#[from] WriteError),
}

impl From<ResumeError> for RoleError {
    fn from(e: ResumeError) -> RoleError {
        match e {
            // Starting again would meet the same file: refused (status 2).
            ResumeError::Write(w) => w.into(),
            other => RoleError::Refused(other.to_string()),
        }
    }
}

/// An open metrics file that rows of type `R` are appended to.
pub struct CsvAppender<R> {
    out: csv::Writer<File>,
    path: PathBuf,
    _row: std::marker::PhantomData<R>,
}

impl<R: MetricsRow> CsvAppender<R> {
    /// Open `path` for appending after a start from a checkpoint that covers the rows `covered`
    /// (none for a fresh start): the file is checked and cut back first (see the module's
    /// docs), a missing file is created with the header of `R`. Returns the rows kept.
    pub fn resume(
        path: &Path,
        covered: &[RowKey],
    ) -> Result<(CsvAppender<R>, Vec<R>), ResumeError> {
        let (kept, fresh) = match std::fs::read(path) {
            Ok(bytes) => {
                let (kept_bytes, rows) = check::<R>(path, &bytes, covered)?;
                if kept_bytes < bytes.len() {
                    let dropped = &bytes[kept_bytes..];
                    tracing::info!(
                        file = %path.display(),
                        lines = dropped.iter().filter(|&&b| b == b'\n').count()
                            + !dropped.ends_with(b"\n") as usize,
                        "rows after the checkpoint cut"
                    );
                    write_atomic(path, &bytes[..kept_bytes])?;
                }
                (rows, kept_bytes == 0)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => match covered.first() {
                Some(first) => {
                    return Err(ResumeError::Row {
                        path: path.to_path_buf(),
                        row: 1,
                        expected: first.to_string(),
                        found: "no file".into(),
                    });
                }
                None => (Vec::new(), true),
            },
            Err(source) => {
                return Err(ResumeError::Read {
                    path: path.to_path_buf(),
                    source,
                });
            }
        };
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| WriteError::at(path, e))?;
        if fresh {
            writeln!(file, "{}", header_of::<R>().join(","))
                .map_err(|e| WriteError::at(path, e))?;
        }
        let out = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(file);
        let appender = CsvAppender {
            out,
            path: path.to_path_buf(),
            _row: std::marker::PhantomData,
        };
        Ok((appender, kept))
    }
}

impl<R: Serialize> CsvAppender<R> {
    /// Append one row and push it to the file.
    pub fn append(&mut self, row: &R) -> Result<(), WriteError> {
        let io = |e: csv::Error| match e.into_kind() {
            csv::ErrorKind::Io(e) => e,
            k => std::io::Error::other(format!("{k:?}")),
        };
        self.out
            .serialize(row)
            .map_err(|e| WriteError::at(&self.path, io(e)))?;
        self.out.flush().map_err(|e| WriteError::at(&self.path, e))
    }
}

/// Check `bytes` (the file at `path`) against the rows `covered`; returns how many leading
/// bytes to keep (0: no complete line, the file starts afresh) and the rows kept.
fn check<R: MetricsRow>(
    path: &Path,
    bytes: &[u8],
    covered: &[RowKey],
) -> Result<(usize, Vec<R>), ResumeError> {
    let row_error = |row: usize, expected: String, found: String| ResumeError::Row {
        path: path.to_path_buf(),
        row,
        expected,
        found,
    };
    // A half-written last line (a kill while appending) is not the file's: it is cut.
    let complete = &bytes[..bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1)];
    if complete.is_empty() {
        return match covered.first() {
            Some(first) => Err(row_error(1, first.to_string(), "an empty file".into())),
            None => Ok((0, Vec::new())),
        };
    }
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(complete);
    let header = reader
        .byte_headers()
        .map_err(|e| ResumeError::Header {
            path: path.to_path_buf(),
            expected: "the header line".into(),
            found: unreadable(&e, &[]),
        })?
        .clone();
    let names: Vec<String> = header
        .iter()
        .map(|f| String::from_utf8_lossy(f).into_owned())
        .collect();
    let want = header_of::<R>();
    if names != want {
        let k = names.iter().zip(&want).take_while(|(a, b)| a == b).count();
        let column = |h: &[String]| match h.get(k) {
            Some(c) => format!("column {} {c:?} ({} columns)", k + 1, h.len()),
            None => format!("the end of the header ({} columns)", h.len()),
        };
        let mut found = column(&names);
        // Columns are only ever appended: a header that is the start of today's is the file of
        // an older build. Its rows cannot be continued under today's header either.
        if k == names.len() {
            found.push_str(": an older layout");
        }
        return Err(ResumeError::Header {
            path: path.to_path_buf(),
            expected: column(&want),
            found,
        });
    }
    let limit = covered.last().map_or(0, |k| k.counter + 1);
    let mut kept = Vec::with_capacity(covered.len());
    let mut kept_bytes = reader.position().byte() as usize;
    let mut record = csv::ByteRecord::new();
    for row in 1.. {
        let expected = || match covered.get(row - 1) {
            Some(k) => k.to_string(),
            None => format!(
                "{} {limit} or later (written after the checkpoint)",
                covered.first().map_or(want[0].as_str(), |k| k.column)
            ),
        };
        let more = reader
            .read_byte_record(&mut record)
            .map_err(|e| row_error(row, expected(), unreadable(&e, &names)))?;
        if !more {
            if let Some(missing) = covered.get(row - 1) {
                return Err(row_error(
                    row,
                    missing.to_string(),
                    "the end of the file".into(),
                ));
            }
            break;
        }
        let parsed: R = record.deserialize(Some(&header)).map_err(|e| {
            let column = bad_column::<R>(&record, &header);
            row_error(row, expected(), unreadable_cell(&e, &names, column))
        })?;
        let key = parsed.key();
        match covered.get(row - 1) {
            Some(k) if *k == key => {
                kept.push(parsed);
                kept_bytes = reader.position().byte() as usize;
            }
            Some(k) => return Err(row_error(row, k.to_string(), key.to_string())),
            None if key.counter < limit => {
                return Err(row_error(row, expected(), key.to_string()));
            }
            None => {}
        }
    }
    Ok((kept_bytes, kept))
}

/// What a row that does not parse is, for a refusal: `a row that does not parse (…)`.
fn unreadable(e: &csv::Error, names: &[String]) -> String {
    unreadable_cell(e, names, None)
}

/// [`unreadable`], naming the cell at fault (`column`, 0-based) when csv does not.
fn unreadable_cell(e: &csv::Error, names: &[String], column: Option<usize>) -> String {
    let why = match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("{len} fields, not {expected_len}"),
        csv::ErrorKind::Deserialize { err, .. } => {
            match err.field().map(|f| f as usize).or(column) {
                Some(f) => {
                    let name = names.get(f).map_or("?", |n| n.as_str());
                    format!("column {} {name:?}: {}", f + 1, err.kind())
                }
                None => err.kind().to_string(),
            }
        }
        csv::ErrorKind::Utf8 { .. } => "not UTF-8".to_string(),
        _ => e.to_string(),
    };
    format!("a row that does not parse ({why})")
}

/// The first cell of `record` that keeps it from parsing as an `R` (0-based): errors of a
/// cell type's own parser (a [`super::Real`] that is not a number) do not say which cell they
/// are in. Found by parsing the record's first k cells followed by a default row's others.
fn bad_column<R: MetricsRow>(record: &csv::ByteRecord, header: &csv::ByteRecord) -> Option<usize> {
    let mut w = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    w.serialize(R::default()).ok()?;
    let bytes = w.into_inner().ok()?;
    let default = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(bytes.as_slice())
        .byte_records()
        .next()?
        .ok()?;
    (0..record.len()).find(|&k| {
        let mixed: csv::ByteRecord = record
            .iter()
            .take(k + 1)
            .chain(default.iter().skip(k + 1))
            .collect();
        mixed.deserialize::<R>(Some(header)).is_err()
    })
}

/// The rows of a metrics file, by column name; a half-written last line (a kill while
/// appending) is left out.
pub fn read_rows<R: DeserializeOwned>(path: &Path) -> Result<Vec<R>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    csv::Reader::from_reader(complete.as_bytes())
        .deserialize()
        .enumerate()
        .map(|(k, r)| r.map_err(|e| format!("{} (row {}): {e}", path.display(), k + 1)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::rows::{EpochRow, Real, RewardGoalRow, RewardRow};

    /// A fresh directory for one test.
    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("imagine-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// An `epochs.csv` written by the appender with the rows of `epochs`, in that order.
    fn epochs_file(dir: &Path, epochs: &[u64]) -> PathBuf {
        let p = dir.join("epochs.csv");
        let _ = std::fs::remove_file(&p);
        let (mut out, _) = CsvAppender::<EpochRow>::resume(&p, &[]).unwrap();
        for &e in epochs {
            out.append(&epoch_row(e)).unwrap();
        }
        p
    }

    fn epoch_row(epoch: u64) -> EpochRow {
        EpochRow {
            epoch,
            episodes: 24 * (epoch + 1),
            sr_train: Real(0.5),
            ..Default::default()
        }
    }

    fn epochs(n: u64) -> Vec<RowKey> {
        (0..n).map(RowKey::epoch).collect()
    }

    /// The refusal of resuming `path` at a checkpoint of `covered`: a role's status 2 with the
    /// same line.
    fn refusal<R: MetricsRow>(path: &Path, covered: &[RowKey]) -> String {
        let Err(e) = CsvAppender::<R>::resume(path, covered) else {
            panic!("{} resumed", path.display())
        };
        let line = e.to_string();
        match RoleError::from(e) {
            RoleError::Refused(m) => assert_eq!(m, line),
            other => panic!("not a refusal: {other}"),
        }
        line
    }

    #[test]
    fn damaged_epoch_files_are_refused_naming_the_file_and_the_first_bad_row() {
        let dir = scratch("resume-epochs");
        let at = |p: &Path| format!("{} (row", p.display());
        // The damaged files, each at a checkpoint of 5 epochs.
        let cases: [(&[u64], &str); 3] = [
            (&[2, 3, 4], " 1): expected epoch 0, found epoch 2"),
            (&[0, 2, 3, 4], " 2): expected epoch 1, found epoch 2"),
            (&[0, 1, 0, 2, 3, 4], " 3): expected epoch 2, found epoch 0"),
        ];
        for (rows, want) in cases {
            let p = epochs_file(&dir, rows);
            let before = std::fs::read(&p).unwrap();
            let e = refusal::<EpochRow>(&p, &epochs(5));
            assert_eq!(e, format!("{}{want}", at(&p)), "{rows:?}");
            assert_eq!(
                std::fs::read(&p).unwrap(),
                before,
                "a refused file is left as it is"
            );
        }
        // [0 junk 1 2 3 4]: a line that is not a row, and a row with a bad cell.
        let p = epochs_file(&dir, &[0, 1, 2, 3, 4]);
        let text = std::fs::read_to_string(&p).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        lines.insert(2, "junk");
        std::fs::write(&p, lines.join("\n") + "\n").unwrap();
        let e = refusal::<EpochRow>(&p, &epochs(5));
        assert_eq!(
            e,
            format!(
                "{} 2): expected epoch 1, found a row that does not parse (1 fields, not 57)",
                at(&p)
            )
        );
        let bad_cell = lines[1].replacen(",0.500000,", ",half,", 1);
        lines[2] = &bad_cell;
        std::fs::write(&p, lines.join("\n") + "\n").unwrap();
        let e = refusal::<EpochRow>(&p, &epochs(5));
        assert_eq!(
            e,
            format!(
                "{} 2): expected epoch 1, found a row that does not parse (column 5 \"sr_train\": \"half\" is not a number)",
                at(&p)
            )
        );
        // Too few rows for the checkpoint, and none at all.
        let p = epochs_file(&dir, &[0, 1, 2]);
        let e = refusal::<EpochRow>(&p, &epochs(5));
        assert_eq!(
            e,
            format!("{} 4): expected epoch 3, found the end of the file", at(&p))
        );
        std::fs::write(&p, "").unwrap();
        let e = refusal::<EpochRow>(&p, &epochs(1));
        assert_eq!(
            e,
            format!("{} 1): expected epoch 0, found an empty file", at(&p))
        );
        std::fs::remove_file(&p).unwrap();
        let e = refusal::<EpochRow>(&p, &epochs(2));
        assert_eq!(e, format!("{} 1): expected epoch 0, found no file", at(&p)));
        // A row after the prefix that the checkpoint covers again (a duplicate) is damage too.
        let p = epochs_file(&dir, &[0, 1, 2, 1]);
        let e = refusal::<EpochRow>(&p, &epochs(3));
        assert_eq!(
            e,
            format!(
                "{} 4): expected epoch 3 or later (written after the checkpoint), found epoch 1",
                at(&p)
            )
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_garbled_or_older_header_is_refused_and_the_file_left_alone() {
        let dir = scratch("resume-header");
        let p = epochs_file(&dir, &[0, 1]);
        let text = std::fs::read_to_string(&p).unwrap();
        let garbled = text.replacen("sr_train", "sr_trian", 1);
        std::fs::write(&p, &garbled).unwrap();
        let e = refusal::<EpochRow>(&p, &epochs(2));
        assert_eq!(
            e,
            format!(
                "{} (header): expected column 5 \"sr_train\" (57 columns), found column 5 \"sr_trian\" (57 columns)",
                p.display()
            )
        );
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            garbled,
            "not moved aside"
        );
        // An older layout (fewer columns, today's first ones): refused as well, even with no row
        // to keep (its rows cannot be continued under today's header).
        std::fs::write(&p, "epoch,episodes,cycles,updates\n").unwrap();
        let e = refusal::<EpochRow>(&p, &[]);
        assert_eq!(
            e,
            format!(
                "{} (header): expected column 5 \"sr_train\" (57 columns), found the end of the header (4 columns): an older layout",
                p.display()
            )
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn rows_after_the_checkpoint_and_a_torn_line_are_cut_and_appending_continues() {
        let dir = scratch("resume-cut");
        let p = epochs_file(&dir, &[0, 1, 2, 3]);
        let full = std::fs::read_to_string(&p).unwrap();
        let header_and_two: String = full.lines().take(3).map(|l| format!("{l}\n")).collect();
        // Rows 2 and 3 came after a checkpoint of 2 epochs, and a kill tore a fifth line.
        std::fs::write(&p, format!("{full}4,96,0,0,0.5")).unwrap();
        let (mut out, kept) = CsvAppender::<EpochRow>::resume(&p, &epochs(2)).unwrap();
        assert_eq!(kept, vec![epoch_row(0), epoch_row(1)]);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), header_and_two);
        out.append(&epoch_row(2)).unwrap();
        let (_, kept) = CsvAppender::<EpochRow>::resume(&p, &epochs(3)).unwrap();
        assert_eq!(kept.len(), 3);
        // A torn header (a kill while writing it) with nothing to keep: the file starts afresh.
        std::fs::write(&p, "epoch,epis").unwrap();
        let (mut out, kept) = CsvAppender::<EpochRow>::resume(&p, &[]).unwrap();
        assert!(kept.is_empty());
        out.append(&epoch_row(0)).unwrap();
        assert_eq!(read_rows::<EpochRow>(&p).unwrap(), vec![epoch_row(0)]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn reward_files_are_checked_by_update_and_by_update_and_goal() {
        let dir = scratch("resume-reward");
        let main = dir.join("reward.csv");
        let row = |u| RewardRow {
            update: u,
            f1_train: Real(0.5),
            ..Default::default()
        };
        // A deleted reward.csv, when the checkpoint has one update: refused, update 1 would be lost.
        let e = refusal::<RewardRow>(&main, &[RowKey::update(1)]);
        assert_eq!(
            e,
            format!(
                "{} (row 1): expected update 1, found no file",
                main.display()
            )
        );
        let (mut out, _) = CsvAppender::<RewardRow>::resume(&main, &[]).unwrap();
        for u in [1, 2, 3] {
            out.append(&row(u)).unwrap();
        }
        let (_, kept) =
            CsvAppender::<RewardRow>::resume(&main, &[RowKey::update(1), RowKey::update(2)])
                .unwrap();
        assert_eq!(
            kept,
            vec![row(1), row(2)],
            "update 3 came after the checkpoint"
        );
        let e = refusal::<RewardRow>(&main, &[RowKey::update(2)]);
        assert_eq!(
            e,
            format!(
                "{} (row 1): expected update 2, found update 1",
                main.display()
            )
        );

        let goals = dir.join("reward_goals.csv");
        let goal_row = |u, g: &str| RewardGoalRow {
            update: u,
            goal: g.into(),
            split: "train".into(),
            ..Default::default()
        };
        let (mut out, _) = CsvAppender::<RewardGoalRow>::resume(&goals, &[]).unwrap();
        for (u, g) in [
            (1, "Go left"),
            (1, "Go right"),
            (2, "Go left"),
            (2, "Go left"),
        ] {
            out.append(&goal_row(u, g)).unwrap();
        }
        let covered = |u: u64| {
            (1..=u)
                .flat_map(|u| [RowKey::goal(u, "Go left"), RowKey::goal(u, "Go right")])
                .collect::<Vec<_>>()
        };
        let e = refusal::<RewardGoalRow>(&goals, &covered(2));
        assert_eq!(
            e,
            format!(
                "{} (row 4): expected update 2 goal \"Go right\", found update 2 goal \"Go left\"",
                goals.display()
            )
        );
        let (_, kept) = CsvAppender::<RewardGoalRow>::resume(&goals, &covered(1)).unwrap();
        assert_eq!(kept, vec![goal_row(1, "Go left"), goal_row(1, "Go right")]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

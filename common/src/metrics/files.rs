//! The metrics CSV files: appended to row by row with the `csv` crate (header only when the file
//! is new, so a restarted process continues it), and cut back atomically on resume to the rows
//! its checkpoint covers, so every epoch and every reward update is in the file exactly once.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use super::rows::header_of;
use crate::durable::{WriteError, write_atomic};

/// An open metrics file that rows of type `R` are appended to.
pub struct CsvAppender<R> {
    out: csv::Writer<File>,
    path: PathBuf,
    _row: std::marker::PhantomData<R>,
}

impl<R: Serialize + Default> CsvAppender<R> {
    /// Open `path` for appending; a new file gets the header of `R`. A file whose header is not
    /// `R`'s (an older layout) is moved aside to `<name>.<unix secs>.csv.old` first, because its
    /// rows could not be read under the new header.
    pub fn open(path: &Path) -> Result<CsvAppender<R>, WriteError> {
        let header = header_of::<R>().join(",");
        if let Ok(text) = std::fs::read_to_string(path)
            && text.lines().next().unwrap_or("") != header
        {
            let secs = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            let aside = path.with_extension(format!("{secs}.csv.old"));
            tracing::warn!(from = %path.display(), to = %aside.display(), "another header; moved aside");
            std::fs::rename(path, &aside).map_err(|e| WriteError::at(path, e))?;
        }
        let fresh = !path.exists();
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| WriteError::at(path, e))?;
        if fresh {
            writeln!(file, "{header}").map_err(|e| WriteError::at(path, e))?;
        }
        Ok(CsvAppender {
            out: csv::WriterBuilder::new()
                .has_headers(false)
                .from_writer(file),
            path: path.to_path_buf(),
            _row: std::marker::PhantomData,
        })
    }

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

/// After a resume: drop the rows whose first column (an epoch or update counter) is `limit` or
/// more — they were written after the checkpoint the process resumes from and will be written
/// again — and a half-written last line. The rewrite is atomic ([`write_atomic`]), so a kill
/// or a full disk leaves the old file. Call it before opening the file for appending. Returns
/// the rows dropped; a missing file is not an error.
pub fn drop_rows_from(path: &Path, limit: u64) -> Result<usize, WriteError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(0);
    };
    let mut kept = String::with_capacity(text.len());
    let mut dropped = 0;
    let torn = !text.is_empty() && !text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    for (k, line) in lines.iter().enumerate() {
        if torn && k + 1 == lines.len() {
            dropped += 1;
            continue;
        }
        let counter = line.split(',').next().and_then(|c| c.parse::<u64>().ok());
        if k > 0 && counter.is_some_and(|c| c >= limit) {
            dropped += 1;
        } else {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    if dropped > 0 {
        write_atomic(path, kept.as_bytes())?;
    }
    Ok(dropped)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::rows::{Real, RewardRow};

    #[test]
    fn rows_after_a_checkpoint_and_a_torn_line_are_dropped() {
        let dir = std::env::temp_dir().join(format!("imagine-drop-rows-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("epochs.csv");
        std::fs::write(&p, "epoch,x\n0,a\n1,b\n2,c\n1,b\n").unwrap();
        assert_eq!(drop_rows_from(&p, 2).unwrap(), 1);
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            "epoch,x\n0,a\n1,b\n1,b\n"
        );
        assert_eq!(drop_rows_from(&p, 1).unwrap(), 2);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "epoch,x\n0,a\n");
        std::fs::write(&p, "epoch,x\n0,a\n1,b").unwrap();
        assert_eq!(drop_rows_from(&p, 5).unwrap(), 1, "the torn last line goes");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "epoch,x\n0,a\n");
        assert_eq!(drop_rows_from(&dir.join("missing.csv"), 0).unwrap(), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn appends_rows_under_one_header_and_moves_an_old_layout_aside() {
        let dir = std::env::temp_dir().join(format!("imagine-append-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("reward.csv");
        std::fs::write(&p, "update,old\n1,2\n").unwrap();
        let row = |u| RewardRow {
            update: u,
            f1_train: Real(0.5),
            ..Default::default()
        };
        CsvAppender::open(&p).unwrap().append(&row(1)).unwrap();
        CsvAppender::open(&p).unwrap().append(&row(2)).unwrap();
        let rows: Vec<RewardRow> = read_rows(&p).unwrap();
        assert_eq!(rows, vec![row(1), row(2)]);
        let aside = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".csv.old"))
            .count();
        assert_eq!(aside, 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

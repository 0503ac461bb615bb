//! A minimal TensorBoard scalar writer: TFRecord framing around hand-encoded `Event` protobufs.
//!
//! We write our own instead of depending on `tensorboard-rs` (its last release pulls protobuf
//! 2.x and image 0.23) because scalars need only four protobuf fields: `Event{wall_time = 1
//! (double), step = 2 (int64), file_version = 3 (string), summary = 5}`, `Summary{value = 1}`,
//! `Value{tag = 1 (string), simple_value = 2 (float)}`. A record is
//! `u64 LE length · masked crc32c(length) · data · masked crc32c(data)`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// TFRecord's checksum: crc32c rotated right by 15 bits plus a constant, so that a CRC of data
/// that itself contains CRCs stays well distributed.
pub fn masked_crc32c(bytes: &[u8]) -> u32 {
    let c = crc32c::crc32c(bytes);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Field key: number << 3 | wire type (0 varint, 1 fixed64, 2 length-delimited, 5 fixed32).
fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, ((field as u64) << 3) | wire as u64);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    key(out, field, 2);
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

/// The `Event` carrying scalar `values` (tag, value) at `step`.
fn scalar_event(wall_time: f64, step: i64, values: &[(&str, f32)]) -> Vec<u8> {
    let mut summary = Vec::new();
    for (tag, v) in values {
        let mut value = Vec::new();
        bytes_field(&mut value, 1, tag.as_bytes());
        key(&mut value, 2, 5);
        value.extend_from_slice(&v.to_le_bytes());
        bytes_field(&mut summary, 1, &value);
    }
    let mut ev = Vec::new();
    key(&mut ev, 1, 1);
    ev.extend_from_slice(&wall_time.to_le_bytes());
    key(&mut ev, 2, 0);
    // int64 is encoded as its two's-complement u64 (steps are never negative here anyway).
    varint(&mut ev, step as u64);
    bytes_field(&mut ev, 5, &summary);
    ev
}

/// The first `Event` of a file: TensorBoard checks `file_version` to pick the reader.
fn version_event(wall_time: f64) -> Vec<u8> {
    let mut ev = Vec::new();
    key(&mut ev, 1, 1);
    ev.extend_from_slice(&wall_time.to_le_bytes());
    bytes_field(&mut ev, 3, b"brain.Event:2");
    ev
}

/// Frame one record (TFRecord).
pub fn frame(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname writes at most that many bytes.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name = String::from_utf8_lossy(&buf[..end]).into_owned();
    if rc != 0 || name.is_empty() {
        "localhost".to_string()
    } else {
        name
    }
}

/// Appends scalar events to `<dir>/events.out.tfevents.<unix secs>.<hostname>.<role>`.
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

/// The records of a TFRecord file, in order, up to the first torn or corrupted one (a kill while
/// appending leaves at most a torn tail).
pub fn records(bytes: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 12 <= bytes.len() {
        let len_bytes = &bytes[i..i + 8];
        let n = u64::from_le_bytes(len_bytes.try_into().expect("8")) as usize;
        let crc_len = u32::from_le_bytes(bytes[i + 8..i + 12].try_into().expect("4"));
        if crc_len != masked_crc32c(len_bytes) || bytes.len() - i - 12 < n.saturating_add(4) {
            break;
        }
        let data = &bytes[i + 12..i + 12 + n];
        let crc = u32::from_le_bytes(bytes[i + 12 + n..i + 16 + n].try_into().expect("4"));
        if crc != masked_crc32c(data) {
            break;
        }
        out.push(data);
        i += 16 + n;
    }
    out
}

/// The `step` (field 2) of an encoded `Event`; 0 when absent (the file-version event).
pub fn event_step(data: &[u8]) -> i64 {
    let mut i = 0;
    let varint = |i: &mut usize| -> Option<u64> {
        let (mut v, mut shift) = (0u64, 0);
        loop {
            let x = *data.get(*i)?;
            *i += 1;
            v |= ((x & 0x7f) as u64) << shift;
            if x < 0x80 {
                return Some(v);
            }
            shift += 7;
        }
    };
    while i < data.len() {
        let Some(k) = varint(&mut i) else { break };
        match (k >> 3, k & 7) {
            (2, 0) => return varint(&mut i).map_or(0, |v| v as i64),
            (_, 0) => {
                if varint(&mut i).is_none() {
                    break;
                }
            }
            (_, 1) => i += 8,
            (_, 5) => i += 4,
            (_, 2) => match varint(&mut i) {
                Some(n) => i += n as usize,
                None => break,
            },
            _ => break,
        }
    }
    0
}

impl EventWriter {
    /// [`EventWriter::resume`] keeping the steps up to `last_step`, or `None` with a warning:
    /// TensorBoard files are a convenience, and a role runs on without them.
    pub fn resume_until(dir: &Path, role: &str, last_step: i64) -> Option<EventWriter> {
        match EventWriter::resume(dir, role, |s| s <= last_step) {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::warn!("no TensorBoard events: {e}");
                None
            }
        }
    }

    /// Continue `role`'s event file in `dir` (or start one): existing files of the role keep
    /// only the events whose step satisfies `keep` (a resumed process writes the later ones
    /// again, so no point appears twice), rewritten atomically; new events are appended to the
    /// newest file.
    pub fn resume(
        dir: &Path,
        role: &str,
        keep: impl Fn(i64) -> bool,
    ) -> std::io::Result<EventWriter> {
        std::fs::create_dir_all(dir)?;
        let suffix = format!(".{role}");
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .map(|n| n.to_string_lossy())
                    .is_some_and(|n| n.starts_with("events.out.tfevents.") && n.ends_with(&suffix))
            })
            .collect();
        files.sort();
        let Some(newest) = files.last().cloned() else {
            return EventWriter::create(dir, role);
        };
        for f in &files {
            let bytes = std::fs::read(f)?;
            let mut kept = Vec::with_capacity(bytes.len());
            for r in records(&bytes) {
                if event_step(r) == 0 || keep(event_step(r)) {
                    kept.extend_from_slice(&frame(r));
                }
            }
            if kept != bytes {
                crate::durable::write_atomic(f, &kept).map_err(|e| e.source)?;
            }
        }
        let file = std::fs::OpenOptions::new().append(true).open(&newest)?;
        Ok(EventWriter {
            out: BufWriter::new(file),
            path: newest,
        })
    }

    /// Create `dir` if needed and start a new event file.
    pub fn create(dir: &Path, role: &str) -> std::io::Result<EventWriter> {
        std::fs::create_dir_all(dir)?;
        let t = now();
        let path = dir.join(format!(
            "events.out.tfevents.{}.{}.{role}",
            t as u64,
            hostname()
        ));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        let mut w = EventWriter {
            out: BufWriter::new(file),
            path,
        };
        w.out.write_all(&frame(&version_event(t)))?;
        w.out.flush()?;
        Ok(w)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Write scalars at `step`; non-finite values are skipped (an empty CSV cell stays absent).
    pub fn scalars(&mut self, step: i64, values: &[(&str, f64)]) -> std::io::Result<()> {
        let v: Vec<(&str, f32)> = values
            .iter()
            .filter(|(_, x)| x.is_finite())
            .map(|(t, x)| (*t, *x as f32))
            .collect();
        if v.is_empty() {
            return Ok(());
        }
        self.out.write_all(&frame(&scalar_event(now(), step, &v)))
    }

    /// Push buffered events to the file (once per epoch or update).
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_known_vector() {
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        let c = 0xE306_9283u32;
        assert_eq!(
            masked_crc32c(b"123456789"),
            c.rotate_right(15).wrapping_add(0xa282_ead8)
        );
    }

    /// What a reader recovers from one event.
    #[derive(Debug, Default, PartialEq)]
    struct Ev {
        step: i64,
        version: Option<String>,
        values: Vec<(String, f32)>,
    }

    fn read_varint(b: &[u8], i: &mut usize) -> u64 {
        let (mut v, mut shift) = (0u64, 0);
        loop {
            let x = b[*i];
            *i += 1;
            v |= ((x & 0x7f) as u64) << shift;
            if x < 0x80 {
                return v;
            }
            shift += 7;
        }
    }

    /// Parse protobuf fields into (field, wire, payload bytes or varint).
    fn fields(b: &[u8]) -> Vec<(u32, u8, Vec<u8>, u64)> {
        let mut i = 0;
        let mut out = Vec::new();
        while i < b.len() {
            let k = read_varint(b, &mut i);
            let (f, w) = ((k >> 3) as u32, (k & 7) as u8);
            match w {
                0 => {
                    let v = read_varint(b, &mut i);
                    out.push((f, w, Vec::new(), v));
                }
                1 => {
                    out.push((f, w, b[i..i + 8].to_vec(), 0));
                    i += 8;
                }
                5 => {
                    out.push((f, w, b[i..i + 4].to_vec(), 0));
                    i += 4;
                }
                2 => {
                    let n = read_varint(b, &mut i) as usize;
                    out.push((f, w, b[i..i + n].to_vec(), 0));
                    i += n;
                }
                _ => panic!("unexpected wire type {w}"),
            }
        }
        out
    }

    fn parse_event(b: &[u8]) -> Ev {
        let mut ev = Ev::default();
        for (f, _, data, v) in fields(b) {
            match f {
                2 => ev.step = v as i64,
                3 => ev.version = Some(String::from_utf8(data).unwrap()),
                5 => {
                    for (_, _, value, _) in fields(&data) {
                        let mut tag = String::new();
                        let mut x = f32::NAN;
                        for (g, _, d, _) in fields(&value) {
                            match g {
                                1 => tag = String::from_utf8(d).unwrap(),
                                2 => x = f32::from_le_bytes(d.try_into().unwrap()),
                                _ => {}
                            }
                        }
                        ev.values.push((tag, x));
                    }
                }
                _ => {}
            }
        }
        ev
    }

    /// Read a TFRecord file back, checking both checksums of every record.
    fn read_records_strict(bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut i = 0;
        let mut out = Vec::new();
        while i < bytes.len() {
            let len_bytes = &bytes[i..i + 8];
            let n = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
            let crc_len = u32::from_le_bytes(bytes[i + 8..i + 12].try_into().unwrap());
            assert_eq!(crc_len, masked_crc32c(len_bytes));
            let data = &bytes[i + 12..i + 12 + n];
            let crc = u32::from_le_bytes(bytes[i + 12 + n..i + 16 + n].try_into().unwrap());
            assert_eq!(crc, masked_crc32c(data));
            out.push(data.to_vec());
            i += 16 + n;
        }
        out
    }

    #[test]
    fn events_round_trip() {
        let dir = std::env::temp_dir().join(format!("imagine-tb-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = EventWriter::create(&dir, "learner").unwrap();
        w.scalars(12, &[("success/train", 0.25), ("loss/critic", -1.5)])
            .unwrap();
        w.scalars(300, &[("success/test", f64::NAN)]).unwrap(); // nothing written
        w.scalars(1 << 40, &[("time/epoch_seconds", 3.0)]).unwrap();
        w.flush().unwrap();
        let name = w.path().file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.starts_with("events.out.tfevents.") && name.ends_with(".learner"));
        let events: Vec<Ev> = read_records_strict(&std::fs::read(w.path()).unwrap())
            .iter()
            .map(|r| parse_event(r))
            .collect();
        assert_eq!(events.len(), 3);
        assert_eq!(events[0].version.as_deref(), Some("brain.Event:2"));
        assert_eq!(events[1].step, 12);
        assert_eq!(
            events[1].values,
            vec![
                ("success/train".to_string(), 0.25),
                ("loss/critic".to_string(), -1.5)
            ]
        );
        assert_eq!(events[2].step, 1 << 40);
        assert_eq!(
            events[2].values,
            vec![("time/epoch_seconds".to_string(), 3.0)]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_resumed_writer_drops_later_points_and_a_torn_tail() {
        let dir = std::env::temp_dir().join(format!("imagine-tb-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = EventWriter::create(&dir, "learner").unwrap();
        for step in [10, 20, 30] {
            w.scalars(step, &[("success/train", step as f64)]).unwrap();
        }
        w.flush().unwrap();
        let path = w.path().to_path_buf();
        drop(w);
        // A kill while appending: half a record at the end.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(&frame(b"torn record")[..9]);
        std::fs::write(&path, &bytes).unwrap();
        let mut w = EventWriter::resume(&dir, "learner", |s| s <= 20).unwrap();
        assert_eq!(w.path(), path, "the same file continues");
        w.scalars(30, &[("success/train", 31.0)]).unwrap();
        w.flush().unwrap();
        let steps: Vec<(i64, Vec<(String, f32)>)> =
            read_records_strict(&std::fs::read(&path).unwrap())
                .iter()
                .map(|r| parse_event(r))
                .map(|e| (e.step, e.values))
                .collect();
        assert_eq!(steps.len(), 4, "version, 10, 20 and the new 30: {steps:?}");
        assert_eq!(steps[3], (30, vec![("success/train".to_string(), 31.0)]));
        assert!(steps.iter().filter(|(s, _)| *s == 30).count() == 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

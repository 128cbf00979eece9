//! TensorBoard event files of scalars, written and read without TensorFlow or protobuf
//! code generation: TFRecord framing (a little-endian `u64` length, its masked CRC-32C,
//! the payload, the payload's masked CRC-32C) around `Event` messages encoded by hand.
//!
//! The messages, field by field, of TensorFlow's `event.proto` and `summary.proto`:
//! `Event { double wall_time = 1; int64 step = 2; string file_version = 3;
//! Summary summary = 5; }`, `Summary { repeated Value value = 1; }`,
//! `Value { string tag = 1; float simple_value = 2; }`. A file starts with an event that
//! holds only `file_version = "brain.Event:2"`. TensorBoard, and Weights & Biases through
//! its TensorBoard import, read such files as they are.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// The version string of the first event of every file.
pub const FILE_VERSION: &str = "brain.Event:2";

/// CRC-32C (Castagnoli, reflected polynomial `0x82F63B78`), the checksum of TFRecord.
pub fn crc32c(bytes: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut table = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 == 1 {
                    (c >> 1) ^ 0x82F6_3B78
                } else {
                    c >> 1
                };
                k += 1;
            }
            table[i] = c;
            i += 1;
        }
        table
    };
    let mut crc = !0u32;
    for &b in bytes {
        crc = TABLE[((crc ^ b as u32) & 0xff) as usize] ^ (crc >> 8);
    }
    !crc
}

/// TFRecord's masked checksum: the CRC rotated right by 15 bits plus `0xa282ead8`, so
/// that a CRC over data holding CRCs stays well distributed.
pub fn masked_crc32c(bytes: &[u8]) -> u32 {
    let crc = crc32c(bytes);
    (crc.rotate_right(15)).wrapping_add(0xa282_ead8)
}

/// One record's bytes as TFRecord frames them.
pub fn frame(payload: &[u8]) -> Vec<u8> {
    let len = (payload.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(payload.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&masked_crc32c(payload).to_le_bytes());
    out
}

/// One event of a scalar file: its time, its step, and either the file's version (the
/// first event) or scalars by tag.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Seconds since the Unix epoch.
    pub wall_time: f64,
    /// The step the scalars belong to (0 for the version event).
    pub step: i64,
    /// `Some` in the first event of a file only.
    pub file_version: Option<String>,
    /// `(tag, value)` pairs.
    pub scalars: Vec<(String, f32)>,
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn length_delimited(out: &mut Vec<u8>, field: u64, bytes: &[u8]) {
    varint(out, (field << 3) | 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

impl Event {
    /// The event's protobuf encoding. Fields at their default (step 0) are left out, as
    /// protobuf's own encoders do.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        out.push((1 << 3) | 1);
        out.extend_from_slice(&self.wall_time.to_le_bytes());
        if self.step != 0 {
            out.push(2 << 3);
            varint(&mut out, self.step as u64);
        }
        if let Some(v) = &self.file_version {
            length_delimited(&mut out, 3, v.as_bytes());
        }
        if !self.scalars.is_empty() {
            let mut summary = Vec::new();
            for (tag, value) in &self.scalars {
                let mut v = Vec::new();
                length_delimited(&mut v, 1, tag.as_bytes());
                v.push((2 << 3) | 5);
                v.extend_from_slice(&value.to_le_bytes());
                length_delimited(&mut summary, 1, &v);
            }
            length_delimited(&mut out, 5, &summary);
        }
        out
    }

    /// Decodes what [`Event::encode`] writes; fields it does not know are skipped.
    pub fn decode(bytes: &[u8]) -> Result<Event, TbError> {
        let mut e = Event {
            wall_time: 0.0,
            step: 0,
            file_version: None,
            scalars: Vec::new(),
        };
        for (field, value) in Fields::new(bytes) {
            match (field?, value) {
                (1, Wire::Fixed64(v)) => e.wall_time = f64::from_bits(v),
                (2, Wire::Varint(v)) => e.step = v as i64,
                (3, Wire::Bytes(b)) => {
                    e.file_version = Some(String::from_utf8_lossy(b).into_owned());
                }
                (5, Wire::Bytes(summary)) => {
                    for (f, v) in Fields::new(summary) {
                        if let (1, Wire::Bytes(value)) = (f?, v) {
                            let (mut tag, mut simple) = (String::new(), None);
                            for (f, v) in Fields::new(value) {
                                match (f?, v) {
                                    (1, Wire::Bytes(t)) => {
                                        tag = String::from_utf8_lossy(t).into_owned();
                                    }
                                    (2, Wire::Fixed32(x)) => simple = Some(f32::from_bits(x)),
                                    _ => {}
                                }
                            }
                            if let Some(x) = simple {
                                e.scalars.push((tag, x));
                            }
                        }
                    }
                }
                _ => {}
            }
        }
        Ok(e)
    }
}

enum Wire<'a> {
    Varint(u64),
    Fixed64(u64),
    Fixed32(u32),
    Bytes(&'a [u8]),
    Malformed,
}

/// The `(field number, value)` pairs of one protobuf message.
struct Fields<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn new(bytes: &'a [u8]) -> Fields<'a> {
        Fields { bytes, at: 0 }
    }

    fn varint(&mut self) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.bytes.get(self.at)?;
            self.at += 1;
            v |= ((b & 0x7f) as u64) << shift;
            if b < 0x80 {
                return Some(v);
            }
        }
        None
    }

    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.at.checked_add(n)?;
        let out = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(out)
    }
}

impl<'a> Iterator for Fields<'a> {
    type Item = (Result<u64, TbError>, Wire<'a>);

    fn next(&mut self) -> Option<Self::Item> {
        if self.at >= self.bytes.len() {
            return None;
        }
        let malformed = || {
            (
                Err(TbError::Malformed("a truncated protobuf field")),
                Wire::Malformed,
            )
        };
        let Some(key) = self.varint() else {
            self.at = self.bytes.len();
            return Some(malformed());
        };
        let value = match key & 7 {
            0 => self.varint().map(Wire::Varint),
            1 => self
                .take(8)
                .map(|b| Wire::Fixed64(u64::from_le_bytes(b.try_into().expect("8 bytes")))),
            2 => self
                .varint()
                .and_then(|n| usize::try_from(n).ok())
                .and_then(|n| self.take(n))
                .map(Wire::Bytes),
            5 => self
                .take(4)
                .map(|b| Wire::Fixed32(u32::from_le_bytes(b.try_into().expect("4 bytes")))),
            _ => None,
        };
        match value {
            Some(v) => Some((Ok(key >> 3), v)),
            None => {
                self.at = self.bytes.len();
                Some(malformed())
            }
        }
    }
}

/// Why an event file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum TbError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A record's framing or checksum is wrong, or its message does not decode.
    #[error("not a TensorBoard event record: {0}")]
    Malformed(&'static str),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TbError + '_ {
    move |source| TbError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The records of a TFRecord stream, checksums checked. A record cut short at the end
/// (a writer killed mid-record) ends the stream without error; any other damage is one.
pub fn read_records(bytes: &[u8]) -> Result<Vec<&[u8]>, TbError> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let Some(head) = bytes.get(at..at + 12) else {
            break;
        };
        let (len, len_crc) = head.split_at(8);
        if masked_crc32c(len) != u32::from_le_bytes(len_crc.try_into().expect("4 bytes")) {
            return Err(TbError::Malformed(
                "a record length's checksum does not match",
            ));
        }
        let len = u64::from_le_bytes(len.try_into().expect("8 bytes"));
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|n| (at + 12).checked_add(n))
        else {
            return Err(TbError::Malformed("a record longer than memory"));
        };
        let Some(tail) = bytes.get(end..end + 4) else {
            break;
        };
        let payload = &bytes[at + 12..end];
        if masked_crc32c(payload) != u32::from_le_bytes(tail.try_into().expect("4 bytes")) {
            return Err(TbError::Malformed("a record's checksum does not match"));
        }
        out.push(payload);
        at = end + 4;
    }
    Ok(out)
}

/// The events of one event file.
pub fn read_events(path: &Path) -> Result<Vec<Event>, TbError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(io(path))?;
    read_records(&bytes)?
        .into_iter()
        .map(Event::decode)
        .collect()
}

/// The event files of `dir` (names holding `tfevents`), in name order, as TensorBoard
/// reads them.
pub fn event_files(dir: &Path) -> Result<Vec<PathBuf>, TbError> {
    let mut out = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(io(dir)(e)),
    };
    for entry in entries {
        let path = entry.map_err(io(dir))?.path();
        let is_events = path
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.contains("tfevents") && !n.ends_with(".tmp"));
        if is_events && path.is_file() {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// Keeps, in every event file of `dir`, the version events and the events up to `step`
/// (each file rewritten whole or not at all), so that a run resumed from a checkpoint at
/// `step` writes the later steps once.
pub fn truncate_after(dir: &Path, step: i64) -> Result<(), TbError> {
    for path in event_files(dir)? {
        let events = read_events(&path)?;
        let keep: Vec<&Event> = events
            .iter()
            .filter(|e| e.file_version.is_some() || e.step <= step)
            .collect();
        if keep.len() == events.len() {
            continue;
        }
        crate::atomic_file::write_atomic_with(&path, |w| {
            for e in keep {
                w.write_all(&frame(&e.encode()))?;
            }
            Ok(())
        })
        .map_err(|e| TbError::Io {
            path: e.path,
            source: e.source,
        })?;
    }
    Ok(())
}

/// Appends scalar events to one event file of a folder: a new file
/// `events.out.tfevents.<seconds>.<host>` (its version event first), or the folder's last
/// event file when one exists, so that a resumed run goes on in the file it wrote.
pub struct EventWriter {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl EventWriter {
    /// Opens `dir`'s event file for appending, creating `dir` and the file as needed.
    pub fn open(dir: &Path, host: &str) -> Result<EventWriter, TbError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let existing = event_files(dir)?.pop();
        let (path, fresh) = match existing {
            Some(p) => (p, false),
            None => {
                let secs = now().floor() as u64;
                let host: String = host
                    .chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || c == '-' {
                            c
                        } else {
                            '_'
                        }
                    })
                    .collect();
                (dir.join(format!("events.out.tfevents.{secs}.{host}")), true)
            }
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        let mut w = EventWriter {
            file: std::io::BufWriter::new(file),
            path,
        };
        if fresh {
            w.write(&Event {
                wall_time: now(),
                step: 0,
                file_version: Some(FILE_VERSION.to_string()),
                scalars: Vec::new(),
            })?;
            w.flush()?;
        }
        Ok(w)
    }

    /// The file written to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends `scalars` at `step`, stamped with the current time.
    pub fn scalars(&mut self, step: i64, scalars: &[(&str, f64)]) -> Result<(), TbError> {
        self.write(&Event {
            wall_time: now(),
            step,
            file_version: None,
            scalars: scalars
                .iter()
                .map(|&(tag, v)| (tag.to_string(), v as f32))
                .collect(),
        })
    }

    fn write(&mut self, event: &Event) -> Result<(), TbError> {
        self.file
            .write_all(&frame(&event.encode()))
            .map_err(io(&self.path))
    }

    /// Hands what is buffered to the file and the file to the disk.
    pub fn flush(&mut self) -> Result<(), TbError> {
        self.file.flush().map_err(io(&self.path))?;
        self.file.get_ref().sync_data().map_err(io(&self.path))
    }
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_has_its_check_value() {
        // The CRC-32C catalogue's check value: the CRC of "123456789".
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn events_round_trip_through_their_frames() {
        let e = Event {
            wall_time: 1.7e9 + 0.25,
            step: 123_456,
            file_version: None,
            scalars: vec![
                ("charts/SPS".into(), 151.5),
                ("losses/alpha".into(), -0.125),
            ],
        };
        let framed = [frame(&e.encode()), frame(&e.encode())].concat();
        let records = read_records(&framed).unwrap();
        assert_eq!(records.len(), 2);
        assert_eq!(Event::decode(records[1]).unwrap(), e);
    }

    #[test]
    fn a_resumed_writer_drops_the_later_steps_and_goes_on_in_the_same_file() {
        let dir = std::env::temp_dir().join(format!("opac-tb-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = EventWriter::open(&dir, "host.name").unwrap();
        assert!(w.path().to_str().unwrap().ends_with(".host_name"));
        for step in 1..=7 {
            w.scalars(step, &[("x", step as f64)]).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        // Resumed from a checkpoint at 4: steps 5 to 7 come again.
        truncate_after(&dir, 4).unwrap();
        let mut w = EventWriter::open(&dir, "other").unwrap();
        for step in 5..=9 {
            w.scalars(step, &[("x", 10.0 * step as f64)]).unwrap();
        }
        w.flush().unwrap();
        let files = event_files(&dir).unwrap();
        assert_eq!(files.len(), 1, "{files:?}");
        let events = read_events(&files[0]).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(events[0].file_version.as_deref(), Some(FILE_VERSION));
        let points: Vec<(i64, f32)> = events[1..]
            .iter()
            .map(|e| (e.step, e.scalars[0].1))
            .collect();
        let want: Vec<(i64, f32)> = (1..=4)
            .map(|s| (s, s as f32))
            .chain((5..=9).map(|s| (s, 10.0 * s as f32)))
            .collect();
        assert_eq!(points, want);
    }

    #[test]
    fn a_record_cut_short_ends_the_stream_and_a_wrong_checksum_is_refused() {
        let e = Event {
            wall_time: 2.0,
            step: 7,
            file_version: None,
            scalars: vec![("x".into(), 1.0)],
        };
        let one = frame(&e.encode());
        let two = [one.clone(), one.clone()].concat();
        for cut in 1..one.len() {
            assert_eq!(
                read_records(&two[..one.len() + cut]).unwrap().len(),
                1,
                "{cut}"
            );
        }
        let mut bad = two.clone();
        let last = bad.len() - 6;
        bad[last] ^= 1;
        assert!(matches!(read_records(&bad), Err(TbError::Malformed(_))));
        let mut bad_len = two;
        bad_len[one.len()] ^= 1;
        assert!(matches!(read_records(&bad_len), Err(TbError::Malformed(_))));
    }
}

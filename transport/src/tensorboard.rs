//! TensorBoard event files, written by hand: no maintained crate writes them without a
//! protobuf toolchain or image libraries (tensorboard-rs pulls both and is unmaintained), and
//! scalars need only the TFRecord framing and five protobuf fields.
//!
//! A file is a sequence of TFRecords: the data's length as a little-endian u64, the masked
//! CRC-32C of those 8 bytes (u32 LE), the data, and the data's masked CRC-32C (u32 LE); a
//! mask is ((crc >> 15) | (crc << 17)) + 0xa282ead8. Each record's data is a serialised
//! `tensorflow.Event`:
//!
//!   Event   { double wall_time = 1; int64 step = 2; string file_version = 3;
//!             Summary summary = 5; }
//!   Summary { repeated Value value = 1; }
//!   Value   { string tag = 1; float simple_value = 2; }
//!
//! The first record carries `file_version = "brain.Event:2"`; every other carries one
//! scalar. Files are named `events.out.tfevents.<unix seconds>.<host>.<role>`, so several
//! roles of a run (one file each) share the run's `tb/` folder and TensorBoard reads them as
//! one run.

use std::io::Write;
use std::path::{Path, PathBuf};

/// One role's event file.
pub struct EventFile {
    file: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
}

fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited field (wire type 2).
fn bytes_field(field: u32, bytes: &[u8], out: &mut Vec<u8>) {
    varint(u64::from(field << 3 | 2), out);
    varint(bytes.len() as u64, out);
    out.extend_from_slice(bytes);
}

/// An Event with its wall time and step, then `rest` (its remaining fields, encoded).
fn event(wall_time: f64, step: i64, rest: &[u8]) -> Vec<u8> {
    let mut e = vec![1 << 3 | 1]; // wall_time: 64-bit
    e.extend_from_slice(&wall_time.to_le_bytes());
    varint(2 << 3, &mut e); // step: varint (two's complement for negatives, as protobuf)
    varint(step as u64, &mut e);
    e.extend_from_slice(rest);
    e
}

/// The Event of one scalar.
pub fn scalar_event(tag: &str, value: f32, step: i64, wall_time: f64) -> Vec<u8> {
    let mut v = Vec::with_capacity(tag.len() + 8);
    bytes_field(1, tag.as_bytes(), &mut v);
    v.push(2 << 3 | 5); // simple_value: 32-bit
    v.extend_from_slice(&value.to_le_bytes());
    let mut summary = Vec::with_capacity(v.len() + 2);
    bytes_field(1, &v, &mut summary);
    let mut rest = Vec::with_capacity(summary.len() + 2);
    bytes_field(5, &summary, &mut rest);
    event(wall_time, step, &rest)
}

/// `data` framed as one TFRecord.
pub fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut r = Vec::with_capacity(data.len() + 16);
    r.extend_from_slice(&len);
    r.extend_from_slice(&masked_crc(&len).to_le_bytes());
    r.extend_from_slice(data);
    r.extend_from_slice(&masked_crc(data).to_le_bytes());
    r
}

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl EventFile {
    /// A new file for `role` in `dir` (created if missing), its version record written.
    pub fn create(dir: &Path, role: &str) -> std::io::Result<Self> {
        Self::open(dir, role).map_err(|e| crate::io_error_at(dir, e))
    }

    fn open(dir: &Path, role: &str) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let now = unix_now();
        let host = std::fs::read_to_string("/etc/hostname")
            .ok()
            .map(|h| h.trim().to_string())
            .filter(|h| !h.is_empty() && h.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'))
            .unwrap_or_else(|| "localhost".into());
        let path = dir.join(format!("events.out.tfevents.{}.{host}.{role}", now as u64));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        let mut this = Self {
            file: std::io::BufWriter::new(file),
            path,
        };
        let mut version = Vec::new();
        bytes_field(3, b"brain.Event:2", &mut version);
        this.file.write_all(&record(&event(now, 0, &version)))?;
        this.file.flush()?;
        Ok(this)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one scalar (not flushed: [`EventFile::flush`] after a group).
    pub fn scalar(&mut self, tag: &str, value: f32, step: i64) -> std::io::Result<()> {
        self.file
            .write_all(&record(&scalar_event(tag, value, step, unix_now())))
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One decoded Event: wall_time, step, file_version, and (tag, simple_value).
    type Decoded = (f64, i64, Option<String>, Option<(String, f32)>);

    /// A reader written from the format's description alone: frames, checks both CRCs and
    /// decodes each Event.
    fn read(bytes: &[u8]) -> Vec<Decoded> {
        fn crc_ok(data: &[u8], stored: &[u8]) -> bool {
            let c = crc32c::crc32c(data);
            let masked = c.rotate_right(15).wrapping_add(0xa282_ead8);
            masked.to_le_bytes() == stored
        }
        fn read_varint(b: &[u8], i: &mut usize) -> u64 {
            let (mut v, mut shift) = (0u64, 0);
            loop {
                let byte = b[*i];
                *i += 1;
                v |= u64::from(byte & 0x7f) << shift;
                if byte < 0x80 {
                    return v;
                }
                shift += 7;
            }
        }
        /// (field, wire type, payload) of each field of a message.
        fn fields(b: &[u8]) -> Vec<(u64, u64, Vec<u8>)> {
            let (mut i, mut out) = (0, Vec::new());
            while i < b.len() {
                let key = read_varint(b, &mut i);
                let (field, wire) = (key >> 3, key & 7);
                let payload = match wire {
                    0 => read_varint(b, &mut i).to_le_bytes().to_vec(),
                    1 => {
                        i += 8;
                        b[i - 8..i].to_vec()
                    }
                    2 => {
                        let n = read_varint(b, &mut i) as usize;
                        i += n;
                        b[i - n..i].to_vec()
                    }
                    5 => {
                        i += 4;
                        b[i - 4..i].to_vec()
                    }
                    w => panic!("wire type {w}"),
                };
                out.push((field, wire, payload));
            }
            out
        }
        let (mut at, mut events) = (0, Vec::new());
        while at < bytes.len() {
            let len_bytes = &bytes[at..at + 8];
            assert!(crc_ok(len_bytes, &bytes[at + 8..at + 12]), "length CRC");
            let n = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
            let data = &bytes[at + 12..at + 12 + n];
            assert!(crc_ok(data, &bytes[at + 12 + n..at + 16 + n]), "data CRC");
            at += 16 + n;
            let (mut wall, mut step, mut version, mut scalar) = (0.0, 0, None, None);
            for (field, wire, p) in fields(data) {
                match (field, wire) {
                    (1, 1) => wall = f64::from_le_bytes(p.try_into().unwrap()),
                    (2, 0) => step = i64::from_le_bytes(p.try_into().unwrap()),
                    (3, 2) => version = Some(String::from_utf8(p).unwrap()),
                    (5, 2) => {
                        let (_, _, value) = fields(&p).remove(0);
                        let (mut tag, mut v) = (String::new(), f32::NAN);
                        for (f, w, q) in fields(&value) {
                            match (f, w) {
                                (1, 2) => tag = String::from_utf8(q).unwrap(),
                                (2, 5) => v = f32::from_le_bytes(q.try_into().unwrap()),
                                other => panic!("value field {other:?}"),
                            }
                        }
                        scalar = Some((tag, v));
                    }
                    other => panic!("event field {other:?}"),
                }
            }
            events.push((wall, step, version, scalar));
        }
        events
    }

    #[test]
    fn an_event_file_reads_back_through_an_independent_decoder() {
        let dir = std::env::temp_dir().join(format!("tb-test-{}", std::process::id()));
        let mut f = EventFile::create(&dir, "learner").unwrap();
        f.scalar("losses/critic_loss", 0.25, 10).unwrap();
        f.scalar("eval/success_rate", 1.0, 300_000).unwrap();
        f.scalar("charts/SPS", -3.5, 1 << 40).unwrap();
        f.flush().unwrap();
        let name = f.path().file_name().unwrap().to_str().unwrap().to_string();
        assert!(name.starts_with("events.out.tfevents.") && name.ends_with(".learner"));
        let events = read(&std::fs::read(f.path()).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(events.len(), 4);
        assert_eq!(events[0].2.as_deref(), Some("brain.Event:2"));
        let scalars: Vec<_> = events[1..]
            .iter()
            .map(|(_, step, _, s)| (*step, s.clone().unwrap()))
            .collect();
        assert_eq!(
            scalars,
            vec![
                (10, ("losses/critic_loss".to_string(), 0.25)),
                (300_000, ("eval/success_rate".to_string(), 1.0)),
                (1 << 40, ("charts/SPS".to_string(), -3.5)),
            ]
        );
        let now = unix_now();
        assert!(events.iter().all(|e| (now - e.0).abs() < 60.0));
    }

    #[test]
    fn the_crc_is_the_castagnoli_one_masked() {
        // CRC-32C of "123456789" is 0xe3069283 (the standard check value); masked:
        // ((c >> 15) | (c << 17)) + 0xa282ead8 mod 2^32, worked out by hand.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }
}

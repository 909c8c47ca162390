//! The replay server's write-ahead log: every stored episode is appended to a segment file
//! before the server acknowledges it as durable; a checkpoint starts a new segment and the
//! segments its predecessor covers are removed; a restarted server loads its checkpoint and
//! replays the segments from the one the checkpoint names.
//!
//! A record is `magic u32 | payload bytes u32 | crc32 of the payload u32 | payload`, all
//! little-endian; the payload is the episode's sender, incarnation, sequence, weight
//! version, flags and shape (4 u64, 5 u32) followed by its `f32` data. A record that is
//! short, has another magic, or fails its checksum (a write torn by a crash at the end of a
//! segment; pages lost or damaged on the disk anywhere) is dropped, never half-loaded, and
//! reading resumes at the next offset where a whole record passes its checksum: a damaged
//! record costs that record, not the rest of its segment (a false match needs the magic and
//! a 32-bit checksum to agree by chance). Checksums over candidates that then fail may take
//! about the segment's size in all: a segment damaged into many headers that each claim a
//! long, well-shaped record (which random damage practically never makes) is abandoned from
//! there on, so that reading any segment stays linear in its size.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use wire::layout::EpisodeLayout;

const MAGIC: u32 = 0x4c41_5747; // "GWAL"
const HEADER: usize = 12;
const META: usize = 4 * 8 + 5 * 4;
/// Larger records are not believed (a corrupt length field).
const MAX_RECORD: usize = 256 << 20;

#[derive(Debug, thiserror::Error)]
pub enum WalError {
    #[error("replay log {path}: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    /// A checkpoint names a segment its log never reached (a checkpoint of another log, or
    /// a forged one): replaying from there would skip every record.
    #[error(
        "replay log {path}: the checkpoint names segment {from}, but the log's newest is \
         {newest}: the checkpoint was not written with this log"
    )]
    Ahead {
        path: PathBuf,
        from: u64,
        newest: u64,
    },
    #[error("replay log {path}: segment numbers are exhausted (a segment named 2^64-1)")]
    Exhausted { path: PathBuf },
}

/// Who sent an episode and with what, as its message header said.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeOrigin {
    pub sender_id: u64,
    pub incarnation: u64,
    pub sequence: u64,
    pub model_version: u64,
    pub flags: u32,
}

/// One logged episode, as read back.
#[derive(Debug, Clone, PartialEq)]
pub struct WalRecord {
    pub origin: EpisodeOrigin,
    pub layout: EpisodeLayout,
    pub payload: Vec<f32>,
}

/// What reading the log found.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Recovery {
    pub segments: usize,
    pub records: usize,
    /// Bytes skipped as torn or corrupt records...
    pub dropped_bytes: usize,
    /// ...in this many stretches (a torn end of a segment is one).
    pub gaps: usize,
    /// Segments whose reading stopped at damage that would have taken more checksum work
    /// than the segment's size to search through (the rest of each is in `dropped_bytes`).
    pub abandoned: usize,
}

pub struct Wal {
    dir: PathBuf,
    segment: u64,
    file: BufWriter<File>,
    /// Records appended since the last commit.
    uncommitted: usize,
    fsync: bool,
}

fn segment_path(dir: &Path, n: u64) -> PathBuf {
    dir.join(format!("{n:010}.wal"))
}

/// The segment numbers in `dir`, ascending.
fn segments(dir: &Path) -> std::io::Result<Vec<u64>> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let file_name = entry?.file_name();
        let name = file_name.to_string_lossy();
        // Only the names `segment_path` writes, so that a stray `7.wal` or `+7.wal` is not
        // taken for segment 7.
        let number = name.strip_suffix(".wal").and_then(|d| {
            d.parse::<u64>()
                .ok()
                .filter(|&n| segment_path(dir, n).file_name() == Some(file_name.as_os_str()))
        });
        found.extend(number);
    }
    found.sort_unstable();
    Ok(found)
}

impl Wal {
    /// Opens the log in `dir` (created if missing): reads every record of the segments
    /// numbered `from` and above, oldest first, and starts a new segment after the newest
    /// for appends. With `fsync`, each commit waits for the disk.
    pub fn open(
        dir: &Path,
        from: u64,
        fsync: bool,
    ) -> Result<(Self, Vec<WalRecord>, Recovery), WalError> {
        let io = |source| WalError::Io {
            path: dir.to_path_buf(),
            cause: source,
        };
        if dir.exists() && !dir.is_dir() {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::NotADirectory,
                "is a file, not the log's directory",
            )));
        }
        std::fs::create_dir_all(dir).map_err(io)?;
        let mut records = Vec::new();
        let mut recovery = Recovery::default();
        let existing = segments(dir).map_err(io)?;
        // A checkpoint's rotation creates the segment it names, and only older ones are
        // ever removed, so a log that exists holds it.
        if let Some(&newest) = existing.last().filter(|&&n| n < from) {
            return Err(WalError::Ahead {
                path: dir.to_path_buf(),
                from,
                newest,
            });
        }
        for &n in existing.iter().filter(|&&n| n >= from) {
            let path = segment_path(dir, n);
            let bytes = std::fs::read(&path).map_err(|source| WalError::Io {
                path,
                cause: source,
            })?;
            let read = decode_all(&bytes);
            recovery.segments += 1;
            recovery.records += read.records.len();
            recovery.dropped_bytes += read.dropped;
            recovery.gaps += read.gaps;
            recovery.abandoned += usize::from(read.abandoned);
            records.extend(read.records);
        }
        let segment = match existing.last() {
            Some(&n) => n.checked_add(1).ok_or_else(|| WalError::Exhausted {
                path: dir.to_path_buf(),
            })?,
            None => from,
        };
        let wal = Self {
            file: Self::create(dir, segment)?,
            dir: dir.to_path_buf(),
            segment,
            uncommitted: 0,
            fsync,
        };
        Ok((wal, records, recovery))
    }

    fn create(dir: &Path, n: u64) -> Result<BufWriter<File>, WalError> {
        let path = segment_path(dir, n);
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|source| WalError::Io {
                path,
                cause: source,
            })?;
        Ok(BufWriter::with_capacity(1 << 20, file))
    }

    /// The segment appends go to.
    pub fn segment(&self) -> u64 {
        self.segment
    }

    /// Records appended and not yet committed.
    pub fn uncommitted(&self) -> usize {
        self.uncommitted
    }

    /// Appends one episode (buffered: durable after the next [`Self::commit`]).
    pub fn append(
        &mut self,
        origin: EpisodeOrigin,
        layout: EpisodeLayout,
        payload: &[f32],
    ) -> Result<(), WalError> {
        let bytes = encode(origin, layout, payload);
        self.file.write_all(&bytes).map_err(|e| self.err(e))?;
        self.uncommitted += 1;
        Ok(())
    }

    /// Writes what was appended through to the file (and to the disk with `fsync`); returns
    /// how many records became durable.
    pub fn commit(&mut self) -> Result<usize, WalError> {
        if self.uncommitted == 0 {
            return Ok(0);
        }
        self.file.flush().map_err(|e| self.err(e))?;
        if self.fsync {
            self.file.get_ref().sync_data().map_err(|e| self.err(e))?;
        }
        Ok(std::mem::take(&mut self.uncommitted))
    }

    /// Commits and starts the next segment; returns its number: a checkpoint of the state
    /// now holds everything in the segments before it.
    pub fn rotate(&mut self) -> Result<u64, WalError> {
        self.commit()?;
        self.segment = self
            .segment
            .checked_add(1)
            .ok_or_else(|| WalError::Exhausted {
                path: self.dir.clone(),
            })?;
        self.file = Self::create(&self.dir, self.segment)?;
        if self.fsync {
            // The new segment's name is durable before a checkpoint names it.
            File::open(&self.dir)
                .and_then(|d| d.sync_all())
                .map_err(|e| self.err(e))?;
        }
        Ok(self.segment)
    }

    /// Removes the segments numbered below `segment` (a checkpoint covers them).
    pub fn remove_before(&self, segment: u64) -> Result<usize, WalError> {
        let io = |source| WalError::Io {
            path: self.dir.clone(),
            cause: source,
        };
        let mut removed = 0;
        for n in segments(&self.dir).map_err(io)? {
            if n < segment {
                std::fs::remove_file(segment_path(&self.dir, n)).map_err(io)?;
                removed += 1;
            }
        }
        Ok(removed)
    }

    fn err(&self, source: std::io::Error) -> WalError {
        WalError::Io {
            path: segment_path(&self.dir, self.segment),
            cause: source,
        }
    }
}

fn encode(o: EpisodeOrigin, l: EpisodeLayout, payload: &[f32]) -> Vec<u8> {
    let mut body = Vec::with_capacity(META + 4 * payload.len());
    for v in [o.sender_id, o.incarnation, o.sequence, o.model_version] {
        body.extend_from_slice(&v.to_le_bytes());
    }
    for v in [o.flags, l.len, l.obs_dim, l.goal_dim, l.act_dim] {
        body.extend_from_slice(&v.to_le_bytes());
    }
    for v in payload {
        body.extend_from_slice(&v.to_le_bytes());
    }
    let mut out = Vec::with_capacity(HEADER + body.len());
    out.extend_from_slice(&MAGIC.to_le_bytes());
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
    out.extend_from_slice(&body);
    out
}

#[cfg(test)]
thread_local! {
    /// Bytes this thread's reads have run checksums over (for the tests).
    static HASHED: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// What one segment holds.
struct Segment {
    /// Its whole records, in order...
    records: Vec<WalRecord>,
    /// ...the bytes skipped between and after them...
    dropped: usize,
    /// ...in this many stretches...
    gaps: usize,
    /// ...and whether reading stopped at damage too costly to search through.
    abandoned: bool,
}

/// Every whole record of a segment. Once checksums over candidates that failed have read
/// more bytes than the segment holds, the rest of it is abandoned (so at most twice its
/// size is read for checksums that fail).
fn decode_all(bytes: &[u8]) -> Segment {
    let magic = MAGIC.to_le_bytes();
    let mut read = Segment {
        records: Vec::new(),
        dropped: 0,
        gaps: 0,
        abandoned: false,
    };
    let (mut at, mut budget) = (0, bytes.len());
    // The record at `i` if it is whole; a failed checksum is charged to the budget.
    let mut try_at = |i: usize, abandoned: &mut bool| -> Option<(WalRecord, usize)> {
        let len = frame(&bytes[i..])?;
        if let Some(found) = decode(&bytes[i..], len) {
            return Some(found);
        }
        match budget.checked_sub(len) {
            Some(left) => budget = left,
            None => *abandoned = true,
        }
        None
    };
    while at < bytes.len() {
        if let Some((record, len)) = try_at(at, &mut read.abandoned) {
            read.records.push(record);
            at += len;
            continue;
        }
        // The next offset where a whole record passes its checksum, or the end.
        let mut next = None;
        for i in (at + 1..bytes.len()).filter(|&i| bytes[i..].starts_with(&magic)) {
            if read.abandoned {
                break;
            }
            if let Some(found) = try_at(i, &mut read.abandoned) {
                next = Some((i, found));
                break;
            }
        }
        read.gaps += 1;
        match next {
            Some((i, (record, len))) => {
                read.dropped += i - at;
                read.records.push(record);
                at = i + len;
            }
            None => {
                read.dropped += bytes.len() - at;
                at = bytes.len();
            }
        }
    }
    read
}

/// The body length of the record that starts `bytes` if its header is one (the magic, a
/// length within bounds that `bytes` holds, and the size its shape implies): no checksum.
fn frame(bytes: &[u8]) -> Option<usize> {
    let u32_at = |b: &[u8], i: usize| u32::from_le_bytes(b[i..i + 4].try_into().unwrap());
    if bytes.len() < HEADER || u32_at(bytes, 0) != MAGIC {
        return None;
    }
    let len = u32_at(bytes, 4) as usize;
    if !(META..=MAX_RECORD).contains(&len) || bytes.len() < HEADER + len {
        return None;
    }
    let body = &bytes[HEADER..HEADER + len];
    // The size the shape implies, checked before the checksum: a damaged length field
    // costs no pass over up to MAX_RECORD bytes (u128: the fields may be anything here).
    let [t, o, g, a] = [36, 40, 44, 48].map(|i| u128::from(u32_at(body, i)));
    ((len - META) as u128 == 4 * ((t + 1) * (o + g) + t * a + g)).then_some(len)
}

/// The record that starts `bytes`, framed by [`frame`] with body length `len`, if its
/// checksum holds.
fn decode(bytes: &[u8], len: usize) -> Option<(WalRecord, usize)> {
    let u32_at = |b: &[u8], i: usize| u32::from_le_bytes(b[i..i + 4].try_into().unwrap());
    let u64_at = |b: &[u8], i: usize| u64::from_le_bytes(b[i..i + 8].try_into().unwrap());
    let body = &bytes[HEADER..HEADER + len];
    #[cfg(test)]
    HASHED.with(|h| h.set(h.get() + len));
    if crc32fast::hash(body) != u32_at(bytes, 8) {
        return None;
    }
    let layout = EpisodeLayout {
        len: u32_at(body, 36),
        obs_dim: u32_at(body, 40),
        goal_dim: u32_at(body, 44),
        act_dim: u32_at(body, 48),
    };
    let origin = EpisodeOrigin {
        sender_id: u64_at(body, 0),
        incarnation: u64_at(body, 8),
        sequence: u64_at(body, 16),
        model_version: u64_at(body, 24),
        flags: u32_at(body, 32),
    };
    let payload = body[META..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    Some((
        WalRecord {
            origin,
            layout,
            payload,
        },
        HEADER + len,
    ))
}

#[cfg(test)]
mod tests;

use super::*;

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gcrl-wal-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn episode(seq: u64, len: u32) -> (EpisodeOrigin, EpisodeLayout, Vec<f32>) {
    let layout = EpisodeLayout {
        len,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
    };
    let payload = (0..layout.payload_len())
        .map(|i| seq as f32 + i as f32 * 0.25)
        .collect();
    let origin = EpisodeOrigin {
        sender_id: 7,
        incarnation: 99,
        sequence: seq,
        model_version: 10 * seq,
        flags: (seq % 2) as u32,
    };
    (origin, layout, payload)
}

fn write(d: &Path, seqs: std::ops::Range<u64>) -> Wal {
    let (mut wal, _, _) = Wal::open(d, 0, true).unwrap();
    for s in seqs {
        let (o, l, p) = episode(s, 3 + s as u32);
        wal.append(o, l, &p).unwrap();
    }
    assert!(wal.commit().unwrap() > 0);
    wal
}

#[test]
fn committed_records_read_back_whole_and_in_order() {
    let d = dir("round-trip");
    let wal = write(&d, 0..5);
    let first = wal.segment();
    drop(wal);
    let (wal, records, recovery) = Wal::open(&d, 0, true).unwrap();
    assert_eq!(recovery.records, 5);
    assert_eq!(recovery.dropped_bytes, 0);
    for (s, r) in records.iter().enumerate() {
        let (o, l, p) = episode(s as u64, 3 + s as u32);
        assert_eq!((r.origin, r.layout, &r.payload), (o, l, &p));
    }
    // Appends after a restart go to a new segment, read after the old ones.
    assert!(wal.segment() > first);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_torn_last_record_is_dropped_never_half_loaded() {
    let d = dir("torn");
    let wal = write(&d, 0..3);
    let path = segment_path(&d, wal.segment());
    drop(wal);
    let len = std::fs::metadata(&path).unwrap().len();
    // The crash cut the last record 5 bytes short.
    let f = OpenOptions::new().write(true).open(&path).unwrap();
    f.set_len(len - 5).unwrap();
    let (mut wal, records, recovery) = Wal::open(&d, 0, true).unwrap();
    assert_eq!(records.len(), 2);
    let torn = std::fs::read(&path).unwrap();
    let whole = |b: &[u8]| frame(b).and_then(|len| decode(b, len)).unwrap().1;
    let first = whole(&torn);
    let second = whole(&torn[first..]);
    assert_eq!(recovery.dropped_bytes, torn.len() - first - second);
    assert_eq!(recovery.gaps, 1);
    assert_eq!(records[1].origin.sequence, 1);
    // The log goes on after the torn one.
    let (o, l, p) = episode(3, 4);
    wal.append(o, l, &p).unwrap();
    wal.commit().unwrap();
    drop(wal);
    let (_, records, _) = Wal::open(&d, 0, true).unwrap();
    let seqs: Vec<u64> = records.iter().map(|r| r.origin.sequence).collect();
    assert_eq!(seqs, [0, 1, 3]);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_corrupt_record_is_skipped_and_the_records_after_it_are_kept() {
    let d = dir("corrupt");
    let wal = write(&d, 0..5);
    let path = segment_path(&d, wal.segment());
    drop(wal);
    let mut bytes = std::fs::read(&path).unwrap();
    let mut starts = vec![0];
    while let Some(len) = frame(&bytes[*starts.last().unwrap()..]) {
        starts.push(starts.last().unwrap() + HEADER + len);
    }
    assert_eq!(starts.len(), 6, "five records");
    let len = |i: usize| starts[i + 1] - starts[i];
    bytes[starts[1] + HEADER + 40] ^= 0x55; // a byte of the second record's body
    bytes[starts[3]] ^= 0x01; // the fourth record's magic
    std::fs::write(&path, &bytes).unwrap();
    let (_, records, recovery) = Wal::open(&d, 0, true).unwrap();
    let seqs: Vec<u64> = records.iter().map(|r| r.origin.sequence).collect();
    assert_eq!(seqs, [0, 2, 4], "every whole record around the damaged two");
    assert_eq!(recovery.gaps, 2);
    assert_eq!(recovery.dropped_bytes, len(1) + len(3));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn rotation_starts_a_segment_that_a_checkpoint_names_and_old_ones_are_removed() {
    let d = dir("rotate");
    let mut wal = write(&d, 0..2);
    let next = wal.rotate().unwrap();
    let (o, l, p) = episode(2, 3);
    wal.append(o, l, &p).unwrap();
    wal.commit().unwrap();
    // A restart from a checkpoint taken at the rotation replays only the newer segment.
    let (_, records, _) = Wal::open(&d, next, true).unwrap();
    assert_eq!(records.len(), 1);
    assert_eq!(records[0].origin.sequence, 2);
    assert!(wal.remove_before(next).unwrap() >= 1);
    let (_, all, _) = Wal::open(&d, 0, true).unwrap();
    assert_eq!(all.len(), 1, "the covered segment is gone");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_checkpoint_naming_a_segment_the_log_never_reached_is_refused() {
    let d = dir("ahead");
    let mut wal = write(&d, 0..2);
    let next = wal.rotate().unwrap();
    drop(wal);
    for from in [next + 1, u64::MAX] {
        let err = Wal::open(&d, from, true).map(|_| ()).unwrap_err();
        assert!(matches!(err, WalError::Ahead { .. }), "{err}");
        assert!(err.to_string().contains(&from.to_string()), "{err}");
    }
    assert!(Wal::open(&d, next, true).is_ok());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_file_where_the_log_directory_goes_is_named() {
    let d = dir("file");
    std::fs::write(&d, b"not a directory").unwrap();
    let err = Wal::open(&d, 0, true).map(|_| ()).unwrap_err().to_string();
    assert!(
        err.contains("not the log's directory") && err.contains(&*d.to_string_lossy()),
        "{err}"
    );
    let _ = std::fs::remove_file(&d);
}

#[test]
fn files_not_named_as_segments_are_not_taken_for_segments() {
    let d = dir("stray");
    let wal = write(&d, 0..2);
    let segment = wal.segment();
    drop(wal);
    // Each would parse as a number; only the log's own ten-digit names are segments.
    for stray in [
        format!("{segment}.wal"),
        format!("+{segment}.wal"),
        "7.wal".into(),
    ] {
        std::fs::write(d.join(stray), b"not a segment").unwrap();
    }
    let (wal, records, recovery) = Wal::open(&d, 0, true).unwrap();
    assert_eq!(
        (records.len(), recovery.segments, recovery.dropped_bytes),
        (2, 1, 0)
    );
    // Removing the log's old segments leaves them too.
    assert_eq!(wal.remove_before(wal.segment()).unwrap(), 1);
    assert!(d.join("7.wal").exists() && d.join(format!("+{segment}.wal")).exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// A header for a record of `len` steps whose checksum is wrong, claiming all the bytes
/// after it (shape 0 x 0 x 0 with goal_dim g: 4 (len + 1 + 1) g bytes of data).
fn forged_header(steps: u32, goal_dim: u32) -> Vec<u8> {
    let data = 4 * (u64::from(steps) + 2) * u64::from(goal_dim);
    let mut h = Vec::new();
    h.extend_from_slice(&MAGIC.to_le_bytes());
    h.extend_from_slice(&((META as u64 + data) as u32).to_le_bytes());
    h.extend_from_slice(&0u32.to_le_bytes()); // no body hashes to this, whatever follows
    h.extend_from_slice(&[0; 36]); // origin
    for v in [steps, 0, goal_dim, 0] {
        h.extend_from_slice(&v.to_le_bytes());
    }
    h
}

#[test]
fn forged_headers_cost_at_most_about_twice_the_segment_in_checksums() {
    // Headers 64 bytes apart, each claiming a well-shaped record that runs to near the end:
    // searching past each one by its checksum would read ~n^2 / 2 bytes in all.
    const STRIDE: usize = 64;
    let n = 4096;
    let total = n * STRIDE;
    let mut bytes = Vec::with_capacity(total);
    while bytes.len() + STRIDE <= total {
        // Room after this header's own 12 + 52 bytes, rounded down to whole goal vectors.
        let room = total - bytes.len() - HEADER - META;
        let steps = (room / 4 - 2) as u32; // goal_dim 1: 4 (steps + 2) bytes of data
        let mut h = forged_header(steps, 1);
        h.resize(STRIDE, 0);
        bytes.extend_from_slice(&h);
    }
    assert!(frame(&bytes).is_some() && frame(&bytes[STRIDE..]).is_some());
    HASHED.with(|h| h.set(0));
    let read = decode_all(&bytes);
    let hashed = HASHED.with(|h| h.get());
    assert!(read.records.is_empty() && read.abandoned);
    assert_eq!(read.dropped, bytes.len());
    // At most the segment's size before it gives up, plus the candidate that crossed it.
    assert!(
        hashed <= 2 * bytes.len(),
        "{hashed} bytes over {}",
        bytes.len()
    );
}

#[test]
fn damage_within_the_budget_costs_only_the_damaged_records() {
    // A forged header that claims half the segment, then whole records: the search past it
    // is charged half the segment, within the budget, and finds the records.
    let d = dir("budget");
    let wal = write(&d, 0..8);
    let path = segment_path(&d, wal.segment());
    drop(wal);
    let records = std::fs::read(&path).unwrap();
    let claim = (records.len() / 2 - HEADER - META) / 4 - 2;
    let mut bytes = forged_header(claim as u32, 1);
    let forged = bytes.len();
    bytes.extend_from_slice(&records);
    assert!(frame(&bytes).is_some());
    let read = decode_all(&bytes);
    assert!(!read.abandoned);
    assert_eq!(read.records.len(), 8);
    assert_eq!((read.dropped, read.gaps), (forged, 1));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn random_damage_never_panics_nor_loads_a_record_that_was_not_written() {
    use rand::{Rng, SeedableRng};
    let written: Vec<Vec<u8>> = (0..6)
        .map(|s| {
            let (o, l, p) = episode(s, 1 + s as u32);
            encode(o, l, &p)
        })
        .collect();
    let whole: Vec<u8> = written.concat();
    let originals: Vec<WalRecord> = written
        .iter()
        .map(|b| decode(b, frame(b).unwrap()).unwrap().0)
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
    for round in 0..3000 {
        let mut bytes = whole.clone();
        for _ in 0..rng.random_range(1..6) {
            let at = rng.random_range(0..bytes.len());
            match rng.random_range(0..5) {
                0 => bytes[at] ^= 1 << rng.random_range(0..8),
                1 => bytes.truncate(at),
                2 => drop(bytes.drain(at..(at + rng.random_range(1..64)).min(bytes.len()))),
                3 => {
                    let junk: Vec<u8> =
                        (0..rng.random_range(1..64)).map(|_| rng.random()).collect();
                    bytes.splice(at..at, junk);
                }
                _ => {
                    // A stretch written twice (a record repeated, or a header inside data).
                    let end = (at + rng.random_range(1..256)).min(bytes.len());
                    let copy = bytes[at..end].to_vec();
                    let to = rng.random_range(0..=bytes.len());
                    bytes.splice(to..to, copy);
                }
            }
            if bytes.is_empty() {
                break;
            }
        }
        let read = decode_all(&bytes);
        for r in &read.records {
            assert!(
                originals.contains(r),
                "round {round}: a record never written: {r:?}"
            );
        }
        let loaded: usize = read
            .records
            .iter()
            .map(|r| HEADER + META + 4 * r.payload.len())
            .sum();
        assert_eq!(
            loaded + read.dropped,
            bytes.len(),
            "round {round}: bytes unaccounted"
        );
    }
}

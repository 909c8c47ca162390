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
    let (_, first) = decode(&torn).unwrap();
    let (_, second) = decode(&torn[first..]).unwrap();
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
    while let Some((_, len)) = decode(&bytes[*starts.last().unwrap()..]) {
        starts.push(starts.last().unwrap() + len);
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

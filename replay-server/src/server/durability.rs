//! The replay server's durability: its write-ahead log, the group commit and the
//! acknowledgements actors wait for (see `docs/DESIGN.md`, "The write-ahead log").

use super::{Counters, Store, WAL_SEGMENT};
use anyhow::{Context, Result};
use config::ExperimentConfig;
use replay::wal::{EpisodeOrigin, Wal};
use std::time::{Duration, Instant};
use tracing::{info, warn};
use wire::delivery::{Admission, Deliveries, EpisodeSequences};
use wire::layout::EpisodeLayout;

/// The write-ahead log and what it acknowledges.
pub(super) struct Durability {
    pub(super) wal: Option<Wal>,
    /// Episodes stored and not yet acknowledged (waiting for the log's commit).
    pub(super) unacknowledged: Vec<(u64, u64, u64)>,
    pub(super) since: Option<Instant>,
    pub(super) commit_after: Duration,
    /// What the replay server holds durably, per actor incarnation.
    pub(super) deliveries: Deliveries,
    /// The segment of the checkpoint being written, and of the newest one written: the
    /// log is kept from the older one (`replay.prev.safetensors` may be what loads).
    pub(super) writing_segment: Option<u64>,
    pub(super) newest_segment: u64,
    pub(super) repeats: u64,
    pub(super) out_of_order: u64,
}

impl Durability {
    /// Opens the run's log. Resuming, it replays the episodes logged after the restored
    /// checkpoint into `store` (repeats dropped; torn or damaged records, and whole ones
    /// that fail an episode's checks, skipped, and the gaps they leave in an actor's
    /// sequence accepted: those episodes were acknowledged and their actors no longer hold
    /// them); starting afresh, an old log is removed.
    pub(super) fn open(
        config: &ExperimentConfig,
        run_path: &std::path::Path,
        resume: bool,
        restored: Option<&nets::Tensors>,
        store: &mut Store,
        counters: &mut Counters,
        (expected, max_len): (EpisodeLayout, u32),
    ) -> Result<Self> {
        let rc = &config.replay;
        let mut d = Self {
            wal: None,
            unacknowledged: Vec::new(),
            since: None,
            commit_after: Duration::from_secs_f32(rc.wal_commit_ms * 1e-3),
            deliveries: Deliveries::new(Duration::from_secs(600)),
            writing_segment: None,
            newest_segment: 0,
            repeats: 0,
            out_of_order: 0,
        };
        let dir = run_path.join("replay-wal");
        if !rc.wal {
            return Ok(d);
        }
        if !resume && dir.exists() {
            std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
        }
        let from = restored
            .and_then(|t| t.metadata.get(WAL_SEGMENT))
            .map(|v| v.parse::<u64>())
            .transpose()
            .context("the replay checkpoint's wal_segment")?
            .unwrap_or(0);
        let (wal, records, recovery) = Wal::open(&dir, from, rc.wal_fsync)?;
        let (mut replayed, mut lost, mut invalid) = (0, 0, 0);
        for r in &records {
            let o = r.origin;
            // A record's checksum says it is whole, not that it holds a valid episode: it gets
            // the checks of an episode received live, and one that fails them is dropped like
            // a damaged record (its gap in the actor's sequence counted as lost).
            let checked = EpisodeLayout::from_dims(&r.layout.to_dims(), expected, max_len)
                .map_err(wire::ValidationError::from)
                .and_then(|layout| layout.validate(&r.payload));
            let view = match checked {
                Ok(view) => view,
                Err(e) => {
                    warn!(
                        sender = o.sender_id,
                        incarnation = o.incarnation,
                        sequence = o.sequence,
                        "skipped an invalid episode of the replay log in {}: {e}",
                        dir.display()
                    );
                    invalid += 1;
                    continue;
                }
            };
            match store
                .sequences
                .admit(o.sender_id, o.incarnation, o.sequence)
            {
                Admission::New { missing } => lost += missing,
                _ => {
                    d.repeats += 1;
                    continue;
                }
            }
            match store.insert(o, r.layout, &view, counters) {
                Ok(()) => {
                    d.deliveries
                        .record((o.sender_id, o.incarnation, o.sequence), Instant::now());
                    replayed += 1;
                }
                Err(e) => warn!("a logged episode does not fit the buffer: {e}"),
            }
        }
        if resume {
            info!(
                from_segment = from,
                segments = recovery.segments,
                replayed,
                invalid,
                repeats = d.repeats,
                dropped_bytes = recovery.dropped_bytes,
                "replayed the replay log after the checkpoint"
            );
        }
        if lost > 0 {
            warn!(
                lost,
                "episodes acknowledged as durable are missing from the damaged replay log"
            );
        }
        // Everything the checkpoint and the log hold is durable: acknowledge it all (an
        // actor's resend of it is dropped as a repeat, and must not wait forever).
        let now = Instant::now();
        for id in store.sequences.entries() {
            d.deliveries.record(id, now);
        }
        if recovery.dropped_bytes > 0 {
            warn!(
                bytes = recovery.dropped_bytes,
                stretches = recovery.gaps,
                "skipped torn or corrupt records of the replay log (the whole records around \
                 them were loaded)"
            );
        }
        if recovery.abandoned > 0 {
            warn!(
                segments = recovery.abandoned,
                "stopped reading replay-log segments at damage too costly to search through \
                 (many headers claiming long records that fail their checksums): their rest \
                 is in the skipped bytes"
            );
        }
        d.newest_segment = from;
        d.wal = Some(wal);
        Ok(d)
    }

    /// Appends a stored episode; it is acknowledged after the next commit.
    pub(super) fn log(
        &mut self,
        o: EpisodeOrigin,
        layout: EpisodeLayout,
        payload: &[f32],
    ) -> Result<()> {
        if let Some(wal) = self.wal.as_mut() {
            wal.append(o, layout, payload)?;
        }
        self.unacknowledged
            .push((o.sender_id, o.incarnation, o.sequence));
        self.since.get_or_insert_with(Instant::now);
        Ok(())
    }

    /// Commits once the oldest waiting episode waited `commit_after` (at once with
    /// `force`); returns whether episodes became durable.
    pub(super) fn commit(&mut self, force: bool) -> Result<bool> {
        let Some(since) = self.since else {
            return Ok(false);
        };
        if !force && since.elapsed() < self.commit_after {
            return Ok(false);
        }
        if let Some(wal) = self.wal.as_mut() {
            wal.commit()?;
        }
        let now = Instant::now();
        for id in self.unacknowledged.drain(..) {
            self.deliveries.record(id, now);
        }
        self.since = None;
        Ok(true)
    }

    /// A new segment for a checkpoint about to be taken; returns its number.
    pub(super) fn rotate(&mut self) -> Result<u64> {
        let segment = match self.wal.as_mut() {
            Some(wal) => wal.rotate()?,
            None => 0,
        };
        self.writing_segment = Some(segment);
        Ok(segment)
    }

    /// After a checkpoint write finished: the log before the previous checkpoint's segment
    /// is no longer needed (both checkpoints hold it).
    pub(super) fn checkpoint_written(&mut self) -> Result<()> {
        let Some(segment) = self.writing_segment.take() else {
            return Ok(());
        };
        if let Some(wal) = self.wal.as_ref() {
            wal.remove_before(self.newest_segment)?;
        }
        self.newest_segment = segment;
        Ok(())
    }
}

pub(super) fn encode_sequences(s: &EpisodeSequences) -> String {
    let mut entries: Vec<_> = s.entries().collect();
    entries.sort_unstable();
    entries
        .iter()
        .map(|(a, i, q)| format!("{a}:{i}:{q}"))
        .collect::<Vec<_>>()
        .join(";")
}

pub(super) fn decode_sequences(text: &str) -> Result<EpisodeSequences> {
    let mut entries = Vec::new();
    for item in text.split(';').filter(|t| !t.is_empty()) {
        let parts: Vec<&str> = item.split(':').collect();
        let [a, i, q] = parts.as_slice() else {
            anyhow::bail!("`{item}` is not actor:incarnation:sequence");
        };
        let num = |v: &str| {
            v.parse::<u64>()
                .with_context(|| format!("`{item}`: `{v}` is not a number"))
        };
        entries.push((num(a)?, num(i)?, num(q)?));
    }
    Ok(EpisodeSequences::from_entries(entries))
}

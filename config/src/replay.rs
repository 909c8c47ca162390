//! `[replay]`: capacity, HER fractions, rate limiting, prefetch, checkpoints.

use crate::{invalid, ConfigError};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HerFractions {
    /// Keep the episode's own goal.
    pub original: f32,
    /// A state drawn uniformly from the whole buffer.
    pub buffer: f32,
    /// A future state of the same episode, index uniform over [t, T].
    pub future: f32,
    /// A stored state drawn from Skew-Fit's p_skewed (needs `skew_fit.enabled`).
    pub skewed: f32,
}

impl Default for HerFractions {
    fn default() -> Self {
        Self {
            original: 0.2,
            buffer: 0.4,
            future: 0.4,
            skewed: 0.0,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// Capacity in transitions; the oldest whole episodes are evicted first.
    pub capacity: usize,
    pub her: HerFractions,
    /// Reverb `SampleToInsertRatio`: sampled transitions per inserted transition
    /// (= batch size x updates per environment step).
    pub samples_per_insert: f64,
    /// No batch is sampled before this many transitions were inserted.
    pub min_size_to_sample: u64,
    /// Allowed deviation (in sampled transitions) from the exact ratio.
    pub error_buffer: f64,
    /// Ready batches kept in loaned shared-memory samples ahead of the learner.
    pub prefetch: u32,
    /// Seconds between checkpoints of the stored episodes (`replay.safetensors`, the
    /// previous one kept as `replay.prev.safetensors`); 0: only at a clean stop.
    pub checkpoint_every_s: f32,
    /// Log every stored episode (`replay-wal/` in the run directory) before acknowledging
    /// it as durable; a restarted server replays the log after its checkpoint.
    pub wal: bool,
    /// Group commit: the longest an appended episode waits before the log is written
    /// through and the episode acknowledged (milliseconds).
    pub wal_commit_ms: f32,
    /// Whether a commit waits for the disk (`fdatasync`); without it a crash of the process
    /// loses nothing, a crash of the machine may lose the last commits.
    pub wal_fsync: bool,
    /// Whether a sampled transition whose next state reaches its (relabelled) goal ends the
    /// critic's bootstrapping: the batch's done flag is the success (every method here,
    /// and HER). `false` never sets it, as in the DisCo authors' runs (rlkit on multiworld,
    /// whose environments never end an episode; the thesis states no termination): meant for
    /// environments whose episodes run their whole horizon (Flat World, Box 2D), and refused
    /// for the others, whose episodes end at the goal.
    pub success_is_terminal: bool,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            capacity: 1_000_000,
            her: HerFractions::default(),
            samples_per_insert: 256.0,
            min_size_to_sample: 10_000,
            error_buffer: 256.0 * 1000.0,
            prefetch: 4,
            checkpoint_every_s: 300.0,
            wal: true,
            wal_commit_ms: 10.0,
            wal_fsync: true,
            success_is_terminal: true,
        }
    }
}

impl ReplayConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let r = self;
        if r.capacity == 0 {
            return Err(invalid("replay.capacity", "must be positive"));
        }
        let h = &r.her;
        for (field, f) in [
            ("replay.her.original", h.original),
            ("replay.her.buffer", h.buffer),
            ("replay.her.future", h.future),
            ("replay.her.skewed", h.skewed),
        ] {
            if !(f.is_finite() && f >= 0.0) {
                return Err(invalid(field, "must be a non-negative fraction"));
            }
        }
        let total = h.original + h.buffer + h.future + h.skewed;
        if (total - 1.0).abs() > 1e-4 {
            return Err(invalid(
                "replay.her",
                format!("fractions must sum to 1, they sum to {total}"),
            ));
        }
        if !(r.samples_per_insert.is_finite() && r.samples_per_insert > 0.0) {
            return Err(invalid(
                "replay.samples_per_insert",
                "must be a positive number",
            ));
        }
        // Reverb rejects windows narrower than 2 max(1, spi). Batches here are sampled B
        // transitions at a time and episodes are inserted whole, so the window must also
        // hold one batch: otherwise sampling and inserting can block each other forever.
        if !(r.checkpoint_every_s.is_finite() && r.checkpoint_every_s >= 0.0) {
            return Err(invalid(
                "replay.checkpoint_every_s",
                "must be a non-negative number of seconds",
            ));
        }
        if !(r.wal_commit_ms.is_finite() && (0.0..=1000.0).contains(&r.wal_commit_ms)) {
            return Err(invalid(
                "replay.wal_commit_ms",
                "must lie in [0, 1000] milliseconds",
            ));
        }
        if r.prefetch == 0 || r.prefetch > 64 {
            return Err(invalid("replay.prefetch", "must lie in 1..=64"));
        }
        Ok(())
    }
}

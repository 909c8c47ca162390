//! The replay server's checkpoints, written off the loop's thread.

use anyhow::{Context, Result};
use replay::{EpisodeBuffer, RateLimiter, SkewFit};
use std::time::Instant;
use tracing::info;

/// Checkpoint keys of the batch sampler's and Skew-Fit's generators.
pub const BATCH_RNG: &str = "rng.batches";
pub const SKEW_RNG: &str = "rng.skew_fit";

/// The replay server's checkpoints: `replay.safetensors` and the generation before it,
/// `replay.prev.safetensors` (`nets::Generations`), each written whole (temporary file,
/// fsync, rename) with a content checksum. The loop waits only while the state is copied;
/// serialising, writing, fsync and the renames run on a writer thread, one write at a time.
pub struct Checkpoints {
    generations: nets::Generations,
    /// The write in progress, if any.
    writing: Option<std::thread::JoinHandle<Result<()>>>,
}

impl Checkpoints {
    pub fn new(run_path: &std::path::Path) -> Self {
        Self {
            generations: nets::Generations::new(run_path, "replay"),
            writing: None,
        }
    }

    /// Whether no write is in progress; a finished write's error is returned here.
    pub fn idle(&mut self) -> Result<bool> {
        if self.writing.as_ref().is_some_and(|w| !w.is_finished()) {
            return Ok(false);
        }
        self.finish()?;
        Ok(true)
    }

    /// Waits for the write in progress, if any, and returns its outcome.
    pub fn finish(&mut self) -> Result<()> {
        match self.writing.take() {
            Some(w) => w
                .join()
                .map_err(|_| anyhow::anyhow!("the replay checkpoint writer panicked"))?,
            None => Ok(()),
        }
    }

    /// Copies the state (the loop waits for this, logged as `copy_ms`) and hands the copy to
    /// a writer thread (`write_ms`). Call only when [`Self::idle`].
    pub fn start(
        &mut self,
        buffer: &EpisodeBuffer,
        limiter: &RateLimiter,
        skew: Option<&SkewFit>,
        generators: [(&str, &rand_chacha::ChaCha8Rng); 2],
        metadata: &[(&str, String)],
    ) -> Result<()> {
        debug_assert!(self.writing.is_none(), "one checkpoint write at a time");
        let started = Instant::now();
        let mut t = nets::Tensors::default();
        buffer.export(&mut t);
        if let Some(skew) = skew {
            skew.export(&mut t);
        }
        let (inserts, samples) = limiter.counts();
        t.metadata
            .insert("limiter_inserts".into(), inserts.to_string());
        t.metadata
            .insert("limiter_samples".into(), samples.to_string());
        for (key, generator) in generators {
            t.insert_rng(key, generator);
        }
        for (key, value) in metadata {
            t.metadata.insert(key.to_string(), value.clone());
        }
        let copy_ms = started.elapsed().as_secs_f32() * 1e3;
        let (generations, stored) = (self.generations.clone(), buffer.len());
        let write = move || -> Result<()> {
            let started = Instant::now();
            generations
                .save(&t)
                .context("writing the replay checkpoint")?;
            let write_ms = started.elapsed().as_secs_f32() * 1e3;
            info!(stored, copy_ms, write_ms, "replay checkpoint written");
            Ok(())
        };
        let writer = std::thread::Builder::new()
            .name("replay-checkpoint".into())
            .spawn(write)
            .context("starting the checkpoint writer thread")?;
        self.writing = Some(writer);
        Ok(())
    }

    /// The checkpoint files present, newest first.
    pub fn present(&self) -> impl Iterator<Item = &std::path::Path> {
        self.generations.present()
    }

    /// See [`nets::Generations::set_aside_newer_than`].
    pub fn set_aside_newer_than(
        &self,
        used: &std::path::Path,
    ) -> Result<Option<&std::path::Path>, nets::CheckpointError> {
        self.generations.set_aside_newer_than(used)
    }
}

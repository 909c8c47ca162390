//! `[learner]`: batch size, publishing, logging, checkpoints, threads.

use crate::{invalid, ConfigError};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    pub batch_size: u32,
    /// Publish policy weights every this many updates.
    pub publish_every: u32,
    /// Seconds between metric rows / log lines.
    pub log_every_s: f32,
    /// Write a checkpoint every this many updates (0 = only at the end).
    pub checkpoint_every: u64,
    /// Threads one update splits its batches over (`nets::parallel`). Keep 1 when the
    /// learner shares the cores with actors and the replay server: extra threads spin
    /// between the parallel parts of an update.
    pub threads: u32,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            batch_size: 256,
            publish_every: 10,
            log_every_s: 5.0,
            checkpoint_every: 0,
            threads: 1,
        }
    }
}

impl LearnerConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let l = self;
        if l.batch_size == 0 {
            return Err(invalid("learner.batch_size", "must be positive"));
        }
        if l.publish_every == 0 {
            return Err(invalid("learner.publish_every", "must be positive"));
        }
        if !(1..=256).contains(&self.threads) {
            return Err(invalid("learner.threads", "must be between 1 and 256"));
        }
        if !(l.log_every_s.is_finite() && l.log_every_s > 0.0) {
            return Err(invalid("learner.log_every_s", "must be a positive number"));
        }
        Ok(())
    }
}

//! `[run]`: the run's name, seed, budget, size and supervision.

use crate::{invalid, ConfigError};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Default run name (the launcher's `--run` overrides it).
    pub name: String,
    /// Master seed; each role derives its own stream from it.
    pub seed: u64,
    /// Stop the run once this many environment steps are stored in replay.
    pub env_steps: u64,
    /// Training actors the launcher starts (more can attach later).
    pub actors: u32,
    /// Directory under which `<run name>/` holds logs, metrics and checkpoints.
    pub run_dir: PathBuf,
    /// Times the launcher restarts a role that died, per role; past it a core role (replay
    /// server, learner) stops the run and an actor is given up. 0: no restarts.
    pub restart_limit: u32,
    /// Wait before the first restart of a role; doubled for each further one (up to 60 s).
    pub restart_backoff_s: f32,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            name: "point-u-sac".into(),
            seed: 1,
            env_steps: 100_000,
            actors: 1,
            run_dir: "runs".into(),
            restart_limit: 3,
            restart_backoff_s: 1.0,
        }
    }
}

/// The most training actors one launcher starts (`run.actors`, `--actors`).
pub const MAX_LOCAL_ACTORS: u32 = 256;

impl RunConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        crate::RunName::new(&self.name).map_err(|e| invalid("run.name", e.to_string()))?;
        if self.env_steps == 0 {
            return Err(invalid("run.env_steps", "must be positive"));
        }
        if self.actors > MAX_LOCAL_ACTORS {
            return Err(invalid(
                "run.actors",
                format!(
                    "the launcher starts at most {MAX_LOCAL_ACTORS} actor processes, got {} \
                     (more can attach: deploy/attach-actor.sh)",
                    self.actors
                ),
            ));
        }
        if self.restart_limit > 100 {
            return Err(invalid("run.restart_limit", "must lie in 0..=100"));
        }
        if !(self.restart_backoff_s.is_finite() && (0.0..=60.0).contains(&self.restart_backoff_s)) {
            return Err(invalid(
                "run.restart_backoff_s",
                "must lie in [0, 60] seconds",
            ));
        }
        Ok(())
    }
}

//! `[learner]`: batch size, publishing, logging, checkpoints, threads.

use crate::{invalid, ConfigError, EnvKind};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    pub batch_size: u32,
    /// Publish policy weights every this many updates.
    pub publish_every: u32,
    /// Seconds between metric rows / log lines.
    pub log_every_s: f32,
    /// Write a checkpoint every this many updates (0 = only at a clean stop). The default,
    /// 10,000, is about 20 s of the default run here and a few MB a write: what a learner
    /// killed and restarted loses at most.
    pub checkpoint_every: u64,
    /// Threads one update splits its batches over (`nets::parallel`): a number, or
    /// `"auto"` (the default): the machine's cores less the whole cores the run's other
    /// roles on it need ([`crate::ExperimentConfig::learner_threads`]).
    pub threads: Threads,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            batch_size: 256,
            publish_every: 10,
            log_every_s: 5.0,
            checkpoint_every: 10_000,
            threads: Threads::Auto,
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
        if let Threads::Count(n) = self.threads {
            if !(1..=256).contains(&n) {
                return Err(invalid(
                    "learner.threads",
                    "must be \"auto\" or between 1 and 256",
                ));
            }
        }
        if !(l.log_every_s.is_finite() && l.log_every_s > 0.0 && l.log_every_s <= 3600.0) {
            return Err(invalid(
                "learner.log_every_s",
                "must be a number of seconds above 0, at most 3600",
            ));
        }
        Ok(())
    }
}

/// `learner.threads`: `"auto"` or a number of threads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Threads {
    Auto,
    Count(u32),
}

impl Serialize for Threads {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Threads::Auto => s.serialize_str("auto"),
            Threads::Count(n) => s.serialize_u32(*n),
        }
    }
}

impl<'de> Deserialize<'de> for Threads {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        const EXPECTED: &str = "\"auto\" or a whole number of threads from 1 to 256";
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Threads;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(EXPECTED)
            }
            fn visit_u64<E: serde::de::Error>(self, n: u64) -> Result<Threads, E> {
                u32::try_from(n)
                    .map(Threads::Count)
                    .map_err(|_| E::custom(format!("expected {EXPECTED}, got {n}")))
            }
            fn visit_i64<E: serde::de::Error>(self, n: i64) -> Result<Threads, E> {
                u64::try_from(n)
                    .map_err(|_| E::custom(format!("expected {EXPECTED}, got {n}")))
                    .and_then(|n| self.visit_u64(n))
            }
            fn visit_f64<E: serde::de::Error>(self, x: f64) -> Result<Threads, E> {
                Err(E::custom(format!("expected {EXPECTED}, got {x}")))
            }
            fn visit_str<E: serde::de::Error>(self, name: &str) -> Result<Threads, E> {
                match name {
                    "auto" => Ok(Threads::Auto),
                    other => Err(E::custom(format!("expected {EXPECTED}, got \"{other}\""))),
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// Cores one training actor uses at a run's pace (the learner's update rate sets it).
/// Measured with `bench/role_cores.sh CONFIG 2 30` (CPU time from /proc over 30 s of a
/// cluster with 2 learner threads, Intel Xeon, 2 cores): point maze 0.010 at 279 env
/// steps/s, push-and-reach 0.018 at 221, ant maze 0.098 at 360; each rounded up with room
/// for a faster learner.
pub fn actor_cores(kind: EnvKind) -> f32 {
    match kind {
        EnvKind::PointMaze | EnvKind::Box2d | EnvKind::FlatWorld => 0.02,
        EnvKind::AntMaze => 0.15,
        EnvKind::PushAndReach => 0.03,
        // A Python actor (`gcrl.actor`), measured the same way on an AMD EPYC (Zen 1):
        // gymnasium-robotics PointMaze_UMaze 0.022 at 80 env steps/s (0.28 ms a step),
        // AntMaze_UMaze 0.052 at 47 (1.1 ms a step); the ant's figure leaves room for a
        // learner about 3x faster on the heavier one.
        EnvKind::Gymnasium => 0.15,
    }
}

/// The evaluation actor (measured as above: 0.008 point maze, 0.010 push, 0.104 ant).
pub const EVAL_ACTOR_CORES: f32 = 0.1;
/// The replay server (measured as above: 0.14-0.16 in all three).
pub const REPLAY_SERVER_CORES: f32 = 0.2;

//! `[bridge]`: the zenoh bridge to actors on other hosts.

use crate::{invalid, ConfigError};
use serde::{Deserialize, Serialize};

/// The zenoh bridge that carries a run's channels to actors on other hosts (`bridge`).
///
/// Policy weights cross the link latest-only and throttled: a version is forwarded once it
/// is at least `weights_every_updates` updates newer than the last one forwarded *and* at
/// least `weights_every_s` seconds have passed since then (0 drops that condition); a newer
/// version that arrives meanwhile replaces the waiting one.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    pub weights_every_updates: u64,
    pub weights_every_s: f32,
    /// Episodes a remote bridge may have sent but not yet seen taken by the replay server;
    /// more wait on the actor host (and its actors block), so the link never queues deeply.
    /// Measured (docs/results/zenoh_link.md): 4 still moves ~30k transitions/s; 16 doubled
    /// the policy lag of remote actors under the rate limiter's backpressure.
    pub episodes_in_flight: u32,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            weights_every_updates: 0,
            weights_every_s: 1.0,
            episodes_in_flight: 4,
        }
    }
}

impl BridgeConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let b = self;
        if !(1..=4096).contains(&b.episodes_in_flight) {
            return Err(invalid("bridge.episodes_in_flight", "must lie in 1..=4096"));
        }
        if !(b.weights_every_s.is_finite() && (0.0..=3600.0).contains(&b.weights_every_s)) {
            return Err(invalid(
                "bridge.weights_every_s",
                "must lie in [0, 3600] seconds",
            ));
        }
        Ok(())
    }
}

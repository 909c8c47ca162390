//! `[sac]`: soft actor-critic with automatic entropy tuning (the SAC + HER baseline).

use super::BatchSpec;
use crate::{all_positive, invalid, ConfigError};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    pub gamma: f32,
    /// Polyak coefficient of the target critics.
    pub tau: f32,
    pub critic_lr: f32,
    pub actor_lr: f32,
    pub alpha_lr: f32,
    pub initial_alpha: f32,
    /// Entropy target; `None` means -dim(A).
    pub target_entropy: Option<f32>,
    /// Divide rewards by a running scale C <- (1 - rate) C + rate max_b |r_b| before the
    /// critic target, as the DisCo and ODAC authors' launch scripts do (rlkit's
    /// `auto_normalize_by_max_magnitude`); off in the RIS paper's SAC. Algorithm "sac" only:
    /// ODAC always normalises its own reward (`odac.reward_scale_rate`).
    pub normalise_rewards: bool,
    /// The rate of that running scale (the authors' momentum 0.999: 0.001).
    pub reward_scale_rate: f32,
}

impl Default for SacConfig {
    fn default() -> Self {
        // gamma, tau and learning rates as in the RIS paper's SAC baseline (appendix D, Table 1).
        Self {
            gamma: 0.99,
            tau: 0.005,
            critic_lr: 1e-3,
            actor_lr: 1e-3,
            alpha_lr: 1e-3,
            initial_alpha: 0.1,
            target_entropy: None,
            normalise_rewards: false,
            reward_scale_rate: 0.001,
        }
    }
}

impl SacConfig {
    /// What this method's batches carry.
    pub fn batch_spec(&self) -> BatchSpec {
        BatchSpec::default()
    }

    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let s = self;
        if !(0.0..=1.0).contains(&s.gamma) {
            return Err(invalid("sac.gamma", "must lie in [0, 1]"));
        }
        if !(s.tau > 0.0 && s.tau <= 1.0) {
            return Err(invalid("sac.tau", "must lie in (0, 1]"));
        }
        all_positive(&[
            ("sac.critic_lr", s.critic_lr),
            ("sac.actor_lr", s.actor_lr),
            ("sac.alpha_lr", s.alpha_lr),
            ("sac.initial_alpha", s.initial_alpha),
        ])?;
        if !(s.reward_scale_rate > 0.0 && s.reward_scale_rate <= 1.0) {
            return Err(invalid("sac.reward_scale_rate", "must lie in (0, 1]"));
        }
        if let Some(t) = s.target_entropy {
            if !t.is_finite() {
                return Err(invalid("sac.target_entropy", "must be finite"));
            }
        }
        Ok(())
    }
}

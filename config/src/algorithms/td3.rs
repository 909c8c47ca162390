//! `[td3]`: twin delayed deep deterministic policy gradient (Fujimoto, van Hoof & Meger,
//! ICML 2018), goal-conditioned and trained on HER-relabelled batches; the base of TDM
//! (thesis §4.1) and LEAP.

use super::{ActionHead, ActorPolicy, BatchSpec};
use crate::{all_positive, invalid, ConfigError};
use serde::{Deserialize, Serialize};

/// The longest `td3.policy_delay` a config may ask for.
pub const MAX_POLICY_DELAY: u32 = 100;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    pub gamma: f32,
    /// Polyak coefficient of the target critics and the target policy.
    pub tau: f32,
    pub critic_lr: f32,
    pub actor_lr: f32,
    /// Std of the target policy's smoothing noise, in action units.
    pub policy_noise: f32,
    /// The smoothing noise is clipped to [-noise_clip, noise_clip].
    pub noise_clip: f32,
    /// The actor and the targets are updated every this many critic updates.
    pub policy_delay: u32,
    /// Std of the Gaussian exploration noise training actors add to tanh(pi(s, g)).
    pub exploration_noise: f32,
}

impl Default for Td3Config {
    fn default() -> Self {
        // Fujimoto et al. 2018, §6.1 and Table 3 (noise 0.2 clipped at 0.5, delay 2,
        // exploration N(0, 0.1), tau 0.005); learning rates as this project's SAC baseline
        // (the RIS paper's appendix D), which the TD3 paper's 1e-3 matches.
        Self {
            gamma: 0.99,
            tau: 0.005,
            critic_lr: 1e-3,
            actor_lr: 1e-3,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            exploration_noise: 0.1,
        }
    }
}

impl Td3Config {
    /// What this method's batches carry.
    pub fn batch_spec(&self) -> BatchSpec {
        BatchSpec::default()
    }

    /// A deterministic tanh policy with Gaussian exploration noise.
    pub fn actor_policy(&self) -> ActorPolicy {
        ActorPolicy {
            head: ActionHead::Deterministic {
                exploration_noise: self.exploration_noise,
            },
            max_horizon: 0,
            plans: false,
        }
    }

    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(invalid("td3.gamma", "must lie in [0, 1]"));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(invalid("td3.tau", "must lie in (0, 1]"));
        }
        all_positive(&[
            ("td3.critic_lr", self.critic_lr),
            ("td3.actor_lr", self.actor_lr),
        ])?;
        for (field, v) in [
            ("td3.policy_noise", self.policy_noise),
            ("td3.noise_clip", self.noise_clip),
            ("td3.exploration_noise", self.exploration_noise),
        ] {
            if !(v.is_finite() && (0.0..=2.0).contains(&v)) {
                return Err(invalid(field, "must lie in [0, 2] (action units)"));
            }
        }
        if !(1..=MAX_POLICY_DELAY).contains(&self.policy_delay) {
            return Err(invalid(
                "td3.policy_delay",
                format!("must lie in 1..={MAX_POLICY_DELAY}"),
            ));
        }
        Ok(())
    }
}

//! `[tdm]`: temporal difference models (Pong, Gu, Dalal & Levine, ICLR 2018; thesis §4.1):
//! a goal- and horizon-conditioned critic Q(s, a, g, tau) trained with TD3 (as LEAP's code
//! does; the thesis used DDPG). TD3's own hyper-parameters come from `[td3]`.

use super::td3::Td3Config;
use super::{ActionHead, ActorPolicy, BatchSpec};
use crate::{all_positive, invalid, ConfigError};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TdmConfig {
    /// tau_max: the replay server draws tau ~ U{0..=max_horizon} per sampled transition and
    /// actors count tau down from it, wrapping (thesis appendix D.1.1).
    pub max_horizon: u32,
    /// The vector critic, one output per goal coordinate (thesis §4.1.3, D.1.1.5);
    /// `false` is the scalar ablation of thesis Figure 4.3.
    pub vector: bool,
    /// Multiplies the distances the critic regresses onto at tau = 0.
    pub reward_scale: f32,
}

impl Default for TdmConfig {
    fn default() -> Self {
        // tau_max 25 is one of the thesis' grid {15, 25, H - 1} (appendix D.1.1.2) and the
        // horizon of its small reproduction; reward scale 1 is LEAP's code for navigation.
        Self {
            max_horizon: 25,
            vector: true,
            reward_scale: 1.0,
        }
    }
}

impl TdmConfig {
    /// Batches carry a horizon per transition and the next state's achieved goal.
    pub fn batch_spec(&self) -> BatchSpec {
        BatchSpec {
            max_horizon: self.max_horizon,
            achieved_goals: true,
            ..BatchSpec::default()
        }
    }

    /// TD3's deterministic tanh policy, conditioned on the horizon too.
    pub fn actor_policy(&self, td3: &Td3Config) -> ActorPolicy {
        ActorPolicy {
            head: ActionHead::Deterministic {
                exploration_noise: td3.exploration_noise,
            },
            max_horizon: self.max_horizon,
            plans: false,
        }
    }

    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=100_000).contains(&self.max_horizon) {
            return Err(invalid("tdm.max_horizon", "must lie in 1..=100000 steps"));
        }
        all_positive(&[("tdm.reward_scale", self.reward_scale)])
    }
}

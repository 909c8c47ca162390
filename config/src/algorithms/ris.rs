//! `[ris]`: Reinforcement learning with Imagined Subgoals and its ablations (RIS paper
//! §4.2, Figure 5).

use super::BatchSpec;
use crate::{all_positive, invalid, ConfigError};
use serde::{Deserialize, Serialize};

/// The baseline of the high-level policy's advantage.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RisBaseline {
    /// C at the mean of pi_H(s, g): the reference code.
    Mean,
    /// E_{s_g ~ pi_H}[C(s_g)], estimated with `n_subgoals` samples: the paper.
    Expectation,
}

/// The action prior the actor's KL term pulls toward.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RisPrior {
    /// Mixture of the EMA policy at I subgoals drawn from pi_H (RIS).
    Subgoals,
    /// The EMA policy at (s, g) itself, no subgoals (ablation).
    EmaPolicy,
    /// Uniform over actions (ablation: SAC without entropy in the critic target).
    Uniform,
    /// The EMA policy at I subgoals drawn from a Laplace of scale `ris.oracle_scale` around
    /// the midpoint of the shortest free-space path from s to g on the maze raster (the
    /// paper's "oracle subgoals" ablation; point mazes, whose states are xy positions).
    Oracle,
}

/// How the high-level policy is trained.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RisHighLevel {
    /// Advantage-weighted regression onto stored states: the implicit regularisation that
    /// keeps subgoals in the data distribution (RIS).
    AdvantageWeighted,
    /// Minimise E_{s_g ~ pi_H}[C(s_g | s, g)] by reparameterised gradients through the
    /// value functions, with no pull toward valid states (the paper's "no implicit
    /// regularisation" ablation).
    MinimiseCost,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RisConfig {
    pub gamma: f32,
    /// Polyak coefficient of the target critics and of the EMA prior policy.
    pub tau: f32,
    /// Weight of the KL to the subgoal prior in the actor loss.
    pub alpha: f32,
    /// Temperature of the high-level policy's advantage weights.
    pub lambda: f32,
    /// Subgoals I drawn from pi_H per state for the prior mixture.
    pub n_subgoals: u32,
    pub critic_lr: f32,
    pub actor_lr: f32,
    pub high_lr: f32,
    /// Floor added inside the log of the prior mixture (1e-16 ant, 1e-4 manipulation).
    pub prior_eps: f32,
    pub baseline: RisBaseline,
    pub prior: RisPrior,
    pub high_level: RisHighLevel,
    /// Laplace scale of the oracle subgoals (`prior = "oracle"`), in state units.
    pub oracle_scale: f32,
}

impl Default for RisConfig {
    fn default() -> Self {
        // The RIS paper's values (appendix D, Table 1).
        Self {
            gamma: 0.99,
            tau: 0.005,
            alpha: 0.1,
            lambda: 0.1,
            n_subgoals: 10,
            critic_lr: 1e-3,
            actor_lr: 1e-3,
            high_lr: 1e-4,
            prior_eps: 1e-16,
            baseline: RisBaseline::Mean,
            prior: RisPrior::Subgoals,
            high_level: RisHighLevel::AdvantageWeighted,
            oracle_scale: 0.5,
        }
    }
}

impl RisConfig {
    /// What this method's batches carry.
    pub fn batch_spec(&self) -> BatchSpec {
        BatchSpec {
            subgoal_candidates: true,
            ..BatchSpec::default()
        }
    }

    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let r = self;
        if !(0.0..=1.0).contains(&r.gamma) {
            return Err(invalid("ris.gamma", "must lie in [0, 1]"));
        }
        if !(r.tau > 0.0 && r.tau <= 1.0) {
            return Err(invalid("ris.tau", "must lie in (0, 1]"));
        }
        all_positive(&[
            ("ris.alpha", r.alpha),
            ("ris.lambda", r.lambda),
            ("ris.critic_lr", r.critic_lr),
            ("ris.actor_lr", r.actor_lr),
            ("ris.high_lr", r.high_lr),
            ("ris.prior_eps", r.prior_eps),
            ("ris.oracle_scale", r.oracle_scale),
        ])?;
        if r.n_subgoals == 0 || r.n_subgoals > 256 {
            return Err(invalid("ris.n_subgoals", "must lie in 1..=256"));
        }
        Ok(())
    }
}

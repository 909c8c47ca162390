//! `[odac]`: outcome-driven actor-critic (Rudner, Pong et al. 2021; thesis §2.3): SAC whose
//! rewards and discounts come from a learned model p(g | s, a) of where one step leads,
//! instead of from the environment. SAC's own hyper-parameters come from `[sac]`, all but
//! `sac.gamma`: ODAC's discount is the dynamic q(Delta = 0), capped at `prior_continue`.

use super::BatchSpec;
use crate::{all_positive, invalid, ConfigError};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OdacConfig {
    /// The time prior p(Delta = 0): the probability of not yet reaching the outcome at
    /// each step (thesis §2.3.5: geometric with parameter 0.01, i.e. 0.99). It also caps
    /// the dynamic discount q(Delta = 0).
    pub prior_continue: f32,
    /// The family of the learned model of the next achieved goal.
    pub model: OdacModel,
    /// Hidden layers of the model's network (thesis appendix B.4.3: [64, 64], ReLU).
    pub model_hidden: Vec<usize>,
    pub model_lr: f32,
    /// The Gaussian model's log standard deviation is `max_log_std` tanh(.) (the authors'
    /// 2-D model: 2, so sigma lies in [e^-2, e^2]).
    pub max_log_std: f32,
    /// Scale b of the learned Laplace model (the thesis' ant and Sawyer model: 1e-5).
    pub laplace_scale: f32,
    /// Scale b of the fixed model of the "fix p_d" ablation.
    pub fixed_scale: f32,
    /// Ablation "fix q_T" of thesis Table 2.1: q(Delta = 0) = `prior_continue` always.
    pub fixed_discount: bool,
    /// lambda of the running reward scale C <- (1 - lambda) C + lambda max_b |r_b|
    /// (thesis appendix B.4.3: 0.001).
    pub reward_scale_rate: f32,
}

/// The model p(g | s, a) of the achieved goal one step ahead; its mean is the achieved goal
/// of s plus a change the network predicts (the thesis' difference parameterisation,
/// appendix B.4.3).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum OdacModel {
    /// A diagonal Gaussian, the change tanh-bounded to [-1, 1] per coordinate and the log
    /// standard deviation to [-max_log_std, max_log_std] (the thesis' 2-D tasks).
    Gaussian,
    /// A factorised Laplace of fixed scale `laplace_scale`, the change unbounded (the
    /// thesis' ant and Sawyer).
    Laplace,
    /// Ablation "fix p_d" of thesis Table 2.1: no network, a factorised Laplace of scale
    /// `fixed_scale` centred on the achieved goal of s (the thesis' words; the authors'
    /// code used a unit Gaussian there).
    Fixed,
}

impl Default for OdacConfig {
    fn default() -> Self {
        // The thesis states no learning rate and its appendix B.4.3 breaks off before the
        // Gaussian's bounds: model_lr 1e-2, the bounds and the fixed model's unit scale are
        // the authors' code (rlkit's probabilistic_goal_reaching launcher).
        Self {
            prior_continue: 0.99,
            model: OdacModel::Gaussian,
            model_hidden: vec![64, 64],
            model_lr: 1e-2,
            max_log_std: 2.0,
            laplace_scale: 1e-5,
            fixed_scale: 1.0,
            fixed_discount: false,
            reward_scale_rate: 0.001,
        }
    }
}

impl OdacConfig {
    /// The model learns from the achieved goals of s and s'.
    pub fn batch_spec(&self) -> BatchSpec {
        BatchSpec {
            achieved_goals: true,
            ..BatchSpec::default()
        }
    }

    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.prior_continue > 0.0 && self.prior_continue < 1.0) {
            return Err(invalid("odac.prior_continue", "must lie in (0, 1)"));
        }
        crate::hidden_layers("odac.model_hidden", &self.model_hidden)?;
        all_positive(&[
            ("odac.model_lr", self.model_lr),
            ("odac.max_log_std", self.max_log_std),
            ("odac.laplace_scale", self.laplace_scale),
            ("odac.fixed_scale", self.fixed_scale),
        ])?;
        if self.max_log_std > 20.0 {
            return Err(invalid("odac.max_log_std", "must be at most 20"));
        }
        if !(self.reward_scale_rate > 0.0 && self.reward_scale_rate <= 1.0) {
            return Err(invalid("odac.reward_scale_rate", "must lie in (0, 1]"));
        }
        Ok(())
    }
}

//! `[skew_fit]`: Skew-Fit's learned goal distribution in the replay server.

use crate::{all_positive, invalid, ConfigError};
use serde::{Deserialize, Serialize};

/// How Skew-Fit estimates log q(x) from its N importance weights.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SkewFitEstimator {
    /// log mean_i w_i: the thesis' formula.
    LogSumExp,
    /// mean_i log w_i: the rlkit code's variant (an ELBO).
    MeanLogWeight,
}

/// Where Skew-Fit's exploration goals for actors come from.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SkewFitGoals {
    /// Stored states drawn from p_skewed (sampling importance resampling).
    Skewed,
    /// Decoder means of latents drawn from the VAE's prior.
    Vae,
}

/// Skew-Fit in the replay server (thesis §3.2, appendix C.2). The schedule
/// is the thesis' first: plain MLE rounds (alpha = 0) every `warmup_every` inserted steps for
/// the first `warmup_steps`, then skewed rounds every `every` steps; each round trains
/// `warmup_batches` / `batches` VAE batches and then recomputes every stored state's log q.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SkewFitConfig {
    pub enabled: bool,
    /// Weights q(x)^alpha; alpha < 0 skews toward rare states, 0 is plain MLE (RIG).
    pub alpha: f32,
    /// Hidden layers of the encoder and of the decoder (thesis: [400, 300]).
    pub hidden: Vec<usize>,
    pub latent: usize,
    /// Weight of the KL term (beta-VAE).
    pub beta: f32,
    /// Fixed decoder standard deviation, in units of the normalised goal space (the
    /// environment's bounds mapped to [-1, 1]).
    pub decoder_std: f32,
    /// Floor of the encoder's variance: log var = ln(min_posterior_var) + |raw|.
    pub min_posterior_var: f32,
    pub batch_size: usize,
    pub lr: f32,
    /// Importance samples N per density estimate.
    pub likelihood_samples: usize,
    pub estimator: SkewFitEstimator,
    /// States per density-estimate pass of a refresh (one unit of work between batches).
    pub refresh_chunk: usize,
    /// Threads a refresh chunk's columns are split over. 1 by default: on a small machine the
    /// learner's threads take the other cores, and a second spinning team beside theirs
    /// slows both; on a machine with cores to spare, 2 halves a refresh
    /// (`docs/results/skewfit_refresh.md`).
    pub refresh_threads: usize,
    pub warmup_steps: u64,
    pub warmup_every: u64,
    pub warmup_batches: u32,
    pub every: u64,
    pub batches: u32,
    pub goals: SkewFitGoals,
    /// Exploration goals per goal-service message (actors draw from the newest pool).
    pub goal_pool: u32,
}

impl Default for SkewFitConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            alpha: -1.0,
            hidden: vec![400, 300],
            latent: 8,
            beta: 1.0,
            decoder_std: 0.15,
            min_posterior_var: 1e-3,
            batch_size: 256,
            lr: 1e-3,
            likelihood_samples: 10,
            estimator: SkewFitEstimator::LogSumExp,
            refresh_chunk: 256,
            refresh_threads: 1,
            warmup_steps: 5000,
            warmup_every: 500,
            warmup_batches: 1000,
            every: 500,
            batches: 200,
            goals: SkewFitGoals::Skewed,
            goal_pool: 256,
        }
    }
}

impl SkewFitConfig {
    /// Checks every range; errors name the field under `skew_fit.`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.alpha.is_finite() && (-10.0..=0.0).contains(&self.alpha)) {
            return Err(invalid("skew_fit.alpha", "must lie in [-10, 0]"));
        }
        crate::hidden_layers("skew_fit.hidden", &self.hidden)?;
        if !(1..=256).contains(&self.latent) {
            return Err(invalid("skew_fit.latent", "must lie in 1..=256"));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(invalid("skew_fit.beta", "must be a non-negative number"));
        }
        all_positive(&[
            ("skew_fit.decoder_std", self.decoder_std),
            ("skew_fit.lr", self.lr),
        ])?;
        if !(self.min_posterior_var.is_finite()
            && self.min_posterior_var > 0.0
            && self.min_posterior_var <= 1.0)
        {
            return Err(invalid("skew_fit.min_posterior_var", "must lie in (0, 1]"));
        }
        for (field, v, max) in [
            ("skew_fit.batch_size", self.batch_size, 65_536),
            ("skew_fit.likelihood_samples", self.likelihood_samples, 4096),
            ("skew_fit.refresh_chunk", self.refresh_chunk, 65_536),
            ("skew_fit.refresh_threads", self.refresh_threads, 256),
            ("skew_fit.goal_pool", self.goal_pool as usize, 4096),
        ] {
            if !(1..=max).contains(&v) {
                return Err(invalid(field, format!("must lie in 1..={max}")));
            }
        }
        crate::batch_activations(
            "skew_fit.batch_size",
            (self.batch_size as u64, "batch rows"),
            "skew_fit.hidden",
            &self.hidden,
        )?;
        // A refresh chunk decodes `likelihood_samples` latents for each of its states at once.
        crate::batch_activations(
            "skew_fit.refresh_chunk",
            (
                (self.refresh_chunk * self.likelihood_samples) as u64,
                "decoded latents (refresh_chunk x likelihood_samples)",
            ),
            "skew_fit.hidden",
            &self.hidden,
        )?;
        for (field, v) in [
            ("skew_fit.warmup_every", self.warmup_every),
            ("skew_fit.every", self.every),
            ("skew_fit.warmup_batches", self.warmup_batches as u64),
            ("skew_fit.batches", self.batches as u64),
        ] {
            if v == 0 {
                return Err(invalid(field, "must be positive"));
            }
        }
        Ok(())
    }
}

//! ODAC, outcome-driven actor-critic (Rudner, Pong, McAllister, Gal & Levine, NeurIPS 2021;
//! thesis §2.3, Algorithm 1): goal reaching as variational inference. SAC (twin critics,
//! tanh-Gaussian policy, automatic temperature) whose reward and discount come from a
//! learned model p(g | s, a) of the next achieved goal instead of the environment; the
//! environment's reward and done are not used. One update, in Algorithm 1's order:
//!
//!   a' ~ pi(.|s', g),  Q' = min_i Qtarg_i(s', a', g),  l = log p(g | s, a) / C
//!   Lambda = Q' - l                                                  (eq 2.15)
//!   q0 = min(sigmoid(Lambda + logit p0), p0),  q1 = 1 - q0     (eq 2.15, capped at the prior)
//!   r = q1 l - KL(Bern(q0) || Bern(p0))                               (eq 2.22)
//!   y = r + q0 (Q' - alpha log pi(a'|s', g))                           (eq 2.19)
//!   SAC's critic, actor (eq 2.20) and temperature steps on y; Polyak targets
//!   model: one Adam step on -mean_b log p(g'_b | s_b, a_b), g' = s''s achieved goal (eq 2.21)
//!   C <- (1 - lambda) C + lambda max_b |log p_b|,  C_0 = 1        (appendix B.4.3)
//!
//! Variant implemented, where the sources leave a choice:
//! - Lambda uses the target critics' twin minimum without the entropy term (eq 2.15 has
//!   Q; the authors' code adds -alpha log pi) and the normalised log-likelihood l; q0 is a
//!   constant of the update (no gradient).
//! - The reward is eq 2.22 (q1 l minus the KL), not Algorithm 8's log p - KL; only the
//!   log-likelihood is normalised by C (as the authors' code does), the KL is not.
//! - The model's mean is the achieved goal of s plus the predicted change (appendix B.4.3);
//!   `odac.model` picks the family (the thesis' 2-D Gaussian, its ant Laplace, or the fixed
//!   Laplace of the "fix p_d" ablation), `odac.fixed_discount` the "fix q_T" ablation.

#[cfg(test)]
mod tests;

use super::reward_scale::RunningScale;
use super::sac::Sac;
use super::{ActorParams, Algorithm, AlgorithmError, EnvDims, Scalars};
use config::algorithms::odac::{OdacConfig, OdacModel};
use config::algorithms::BatchSpec;
use config::ExperimentConfig;
use nalgebra::DMatrix;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::{concat_rows, Adam, Mlp, MlpWorkspace};
use rand::SeedableRng;
use wire::layout::BatchView;

type Rng = rand_chacha::ChaCha8Rng;

/// The registry's constructor.
pub fn build(
    config: &ExperimentConfig,
    dims: EnvDims,
    seed: u64,
) -> Result<Box<dyn Algorithm>, AlgorithmError> {
    Ok(Box::new(Odac::new(
        config.odac.clone(),
        config.sac.clone(),
        dims,
        &config.algorithm.hidden,
        seed,
    )))
}

const SCALARS: &[&str] = &[
    "critic_loss",
    "actor_loss",
    "alpha",
    "entropy",
    "q_mean",
    "model_nll",
    "discount",
    "reward",
    "reward_scale",
];

/// log(x / y) weighted by x, 0 at x = 0 (the KL's convention).
fn x_log_ratio(x: f64, y: f64) -> f64 {
    if x > 0.0 {
        x * (x / y).ln()
    } else {
        0.0
    }
}

/// q0 = min(sigmoid(Lambda + logit p0), p0), and the KL of Bern(q0) from Bern(p0), in f64.
pub fn dynamic_discount(lambda: f64, prior: f64) -> (f64, f64) {
    let logit = (prior / (1.0 - prior)).ln();
    let q0 = (1.0 / (1.0 + (-(lambda + logit)).exp())).min(prior);
    let kl = x_log_ratio(q0, prior) + x_log_ratio(1.0 - q0, 1.0 - prior);
    (q0, kl)
}

/// One transition's target from the normalised log-likelihood `l`, the next state's
/// twin minimum `q_next` = min_i Qtarg_i(s', a', g) and `alpha_log_pi` = alpha log pi(a'|s', g):
/// returns (y, q0, r) with q0 from eq 2.15 (or the prior, with `fixed_discount`), r from
/// eq 2.22 and y = r + q0 (q_next - alpha_log_pi) (eq 2.19).
pub fn outcome_target(
    l: f64,
    q_next: f64,
    alpha_log_pi: f64,
    prior: f64,
    fixed_discount: bool,
) -> (f64, f64, f64) {
    let (q0, kl) = if fixed_discount {
        (prior, 0.0)
    } else {
        dynamic_discount(q_next - l, prior)
    };
    let r = (1.0 - q0) * l - kl;
    (r + q0 * (q_next - alpha_log_pi), q0, r)
}

/// The model p(g | s, a): its network (none for the fixed model), Adam and buffers.
pub struct GoalModel {
    pub family: OdacModel,
    pub net: Option<Mlp>,
    opt: Adam,
    grads: Vec<f32>,
    max_log_std: f32,
    laplace_scale: f32,
    fixed_scale: f32,
    dims: EnvDims,
    buffers: Option<(MlpWorkspace, DMatrix<f32>)>,
}

const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

impl GoalModel {
    pub fn new(config: &OdacConfig, dims: EnvDims, rng: &mut Rng) -> Self {
        let outputs = match config.model {
            OdacModel::Gaussian => 2 * dims.goal,
            OdacModel::Laplace | OdacModel::Fixed => dims.goal,
        };
        let mut sizes = vec![dims.obs + dims.act];
        sizes.extend(&config.model_hidden);
        sizes.push(outputs);
        let net = (config.model != OdacModel::Fixed).then(|| Mlp::new(&sizes, rng));
        let n = net.as_ref().map_or(0, |m| m.params.len());
        Self {
            family: config.model,
            net,
            opt: Adam::new(n, config.model_lr),
            grads: vec![0.0; n],
            max_log_std: config.max_log_std,
            laplace_scale: config.laplace_scale,
            fixed_scale: config.fixed_scale,
            dims,
            buffers: None,
        }
    }

    /// log p(x_b | s_b, a_b) per column into `log_p`, the model's mean starting from the
    /// batch's achieved goals of s. With `want_grad`, also d log p_b / d(network output)
    /// per column, kept for [`GoalModel::fit`] (the fixed model has no network).
    pub fn log_likelihood(
        &mut self,
        batch: &BatchView,
        x: &[f32],
        log_p: &mut [f32],
        want_grad: bool,
    ) {
        let (g, b) = (self.dims.goal, log_p.len());
        let Some(net) = self.net.as_ref() else {
            // The fixed Laplace centred on the achieved goal of s.
            let scale = f64::from(self.fixed_scale);
            for (k, lp) in log_p.iter_mut().enumerate() {
                let mut sum = 0.0;
                for j in 0..g {
                    let d = f64::from(x[k * g + j] - batch.achieved[k * g + j]);
                    sum -= d.abs() / scale + (2.0 * scale).ln();
                }
                *lp = sum as f32;
            }
            return;
        };
        let (mut ws, mut d_out) = match self.buffers.take() {
            Some((ws, d)) if ws.batch() == b => (ws, d),
            _ => (net.workspace(b), DMatrix::zeros(net.outputs(), b)),
        };
        let d = self.dims;
        concat_rows(ws.input_mut(), &[(batch.obs, d.obs), (batch.action, d.act)]);
        net.forward(&mut ws);
        let out = ws.output().as_slice();
        let n_out = net.outputs();
        let grad = d_out.as_mut_slice();
        for (k, lp) in log_p.iter_mut().enumerate() {
            let o = &out[k * n_out..(k + 1) * n_out];
            let mut sum = 0.0f64;
            for j in 0..g {
                let (xj, base) = (
                    f64::from(x[k * g + j]),
                    f64::from(batch.achieved[k * g + j]),
                );
                match self.family {
                    OdacModel::Gaussian => {
                        let (tu, tv) = (f64::from(o[j]).tanh(), f64::from(o[g + j]).tanh());
                        let max = f64::from(self.max_log_std);
                        let log_std = max * tv;
                        let z = (xj - base - tu) * (-log_std).exp();
                        sum += -0.5 * z * z - log_std - HALF_LN_2PI;
                        if want_grad {
                            // d/d mu = z / sigma; d/d log sigma = z^2 - 1.
                            let mu_grad = z * (-log_std).exp();
                            grad[k * n_out + j] = (mu_grad * (1.0 - tu * tu)) as f32;
                            grad[k * n_out + g + j] =
                                ((z * z - 1.0) * max * (1.0 - tv * tv)) as f32;
                        }
                    }
                    OdacModel::Laplace => {
                        let scale = f64::from(self.laplace_scale);
                        let r = xj - base - f64::from(o[j]);
                        sum -= r.abs() / scale + (2.0 * scale).ln();
                        if want_grad {
                            grad[k * n_out + j] = (r.signum() / scale) as f32;
                        }
                    }
                    OdacModel::Fixed => unreachable!("the fixed model has no network"),
                }
            }
            *lp = sum as f32;
        }
        self.buffers = Some((ws, d_out));
    }

    /// One maximum-likelihood step on (s, a) -> the achieved goal of s' (eq 2.21); returns
    /// the mean negative log-likelihood before the step.
    pub fn fit(&mut self, batch: &BatchView, log_p: &mut [f32]) -> f32 {
        self.log_likelihood(batch, batch.next_achieved, log_p, true);
        let nll = -log_p.iter().map(|&v| f64::from(v)).sum::<f64>() / log_p.len() as f64;
        let (Some(net), Some((ws, d_out))) = (self.net.as_ref(), self.buffers.as_mut()) else {
            return nll as f32;
        };
        // d(-mean log p)/d out = -(1/B) d log p / d out.
        let inv_b = 1.0 / log_p.len() as f32;
        d_out.apply(|v| *v *= -inv_b);
        net.backward(ws, d_out, Some(&mut self.grads), false);
        let net = self.net.as_mut().expect("checked above");
        self.opt.step(&mut net.params, &self.grads);
        nll as f32
    }

    fn export(&self, out: &mut Tensors) {
        if let Some(net) = &self.net {
            net.export("model", out);
            self.opt.export("model.adam", out);
        }
    }

    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        if let Some(net) = self.net.as_mut() {
            net.import("model", tensors)?;
            self.opt.import("model.adam", tensors)?;
        }
        Ok(())
    }
}

pub struct Odac {
    pub config: OdacConfig,
    pub sac: Sac,
    pub model: GoalModel,
    /// The running reward scale C.
    pub reward_scale: RunningScale,
    log_p: Vec<f32>,
}

impl Odac {
    pub fn new(
        config: OdacConfig,
        sac: config::SacConfig,
        dims: EnvDims,
        hidden: &[usize],
        seed: u64,
    ) -> Self {
        let sac = Sac::new(sac, dims.obs, dims.goal, dims.act, hidden, seed);
        let mut rng = Rng::seed_from_u64(seed ^ 0x4f44_4143);
        Self {
            model: GoalModel::new(&config, dims, &mut rng),
            reward_scale: RunningScale::new(config.reward_scale_rate),
            config,
            sac,
            log_p: Vec::new(),
        }
    }
}

impl Algorithm for Odac {
    fn batch_spec(&self) -> BatchSpec {
        self.config.batch_spec()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn update(&mut self, batch: &BatchView) -> Scalars {
        let b = batch.reward.len();
        // ---- The outcome's likelihood under the current model, normalised by C.
        self.log_p.resize(b, 0.0);
        self.model
            .log_likelihood(batch, batch.goal, &mut self.log_p, false);
        let scale = f64::from(self.reward_scale.value);
        let prior = f64::from(self.config.prior_continue);
        let fixed = self.config.fixed_discount;
        let log_p = &self.log_p;
        let (mut discount_sum, mut reward_sum) = (0.0f64, 0.0f64);

        // ---- SAC on the outcome-driven target y = r + q0 (Q' - alpha log pi').
        let sac_scalars = self.sac.update_with_target(batch, |next, y| {
            for (j, y) in y.iter_mut().enumerate() {
                let l = f64::from(log_p[j]) / scale;
                let alpha_log_pi = f64::from(next.alpha * next.log_prob[j]);
                let (target, q0, r) =
                    outcome_target(l, f64::from(next.q_min[j]), alpha_log_pi, prior, fixed);
                *y = target as f32;
                discount_sum += q0;
                reward_sum += r;
            }
        });

        // ---- The running reward scale, then the model's maximum-likelihood step.
        self.reward_scale.observe(log_p);
        let mut scratch = std::mem::take(&mut self.log_p);
        let model_nll = self.model.fit(batch, &mut scratch);
        self.log_p = scratch;

        let mut values: Vec<(&'static str, f32)> = sac_scalars.iter().collect();
        values.extend([
            ("model_nll", model_nll),
            ("discount", (discount_sum / b as f64) as f32),
            ("reward", (reward_sum / b as f64) as f32),
            ("reward_scale", self.reward_scale.value),
        ]);
        Scalars::new(&values)
    }

    fn actor_params(&self) -> ActorParams<'_> {
        self.sac.actor_params()
    }

    fn export(&self, out: &mut Tensors) {
        self.sac.export(out);
        self.model.export(out);
        self.reward_scale.export(out);
    }

    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        self.sac.import(tensors)?;
        self.model.import(tensors)?;
        self.reward_scale.import(tensors)
    }
}

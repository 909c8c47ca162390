//! Reinforcement learning with Imagined Subgoals (Chane-Sane, Schmid & Laptev, ICML 2021,
//! §3 and Algorithm 1). One call of [`Ris::update`] is one iteration, in the order
//! critic -> high-level policy -> actor -> Polyak (critic targets and EMA prior, same tau;
//! the targets move right after the critic step, as nothing after it reads them):
//!
//! - `critic.rs`: the twin critics' Bellman target without entropy (Eq. 1);
//! - `high_level.rs`: V, the subgoal cost C (Eq. 3) and pi_H's advantage-weighted
//!   regression onto stored states (Eq. 7), or the "no implicit regularisation" ablation;
//! - `prior.rs`: the action prior built from imagined subgoals (Eq. 8) and its ablations;
//! - `actor.rs`: the policy's loss, Q plus the KL to that prior (Eq. 9).
//!
//! pi' is the EMA of the policy (never stepped by an optimiser).
//!
//! Ablations (RIS paper Figure 5) are config switches: `prior = "uniform" | "ema_policy"`
//! (no subgoals), `prior = "oracle"` (subgoals from a Laplace around the shortest-path
//! midpoint on the maze raster), and `high_level = "minimise_cost"` (pi_H minimises C
//! directly by reparameterised gradients, without the implicit regularisation).

mod actor;
mod critic;
mod high_level;
mod prior;

pub use high_level::{advantage_weights, softmax_in_place};

use super::{ActorParams, Algorithm, AlgorithmError, EnvDims, PredictSubgoals, Scalars};
use crate::twin::{Dims, TwinCritic, TwinWorkspace};
use config::algorithms::ris::{RisBaseline, RisConfig, RisHighLevel, RisPrior};
use config::algorithms::BatchSpec;
use config::ExperimentConfig;
use nalgebra::DMatrix;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::{
    concat_rows, critic_sizes, policy_sizes, polyak, Adam, Laplace, Mlp, MlpWorkspace, TanhGaussian,
};
use rand::SeedableRng;
use wire::layout::BatchView;

type Rng = rand_chacha::ChaCha8Rng;

/// The registry's constructor: the oracle prior gets the configured maze's shortest paths.
pub fn build(
    config: &ExperimentConfig,
    dims: EnvDims,
    seed: u64,
) -> Result<Box<dyn Algorithm>, AlgorithmError> {
    let hidden = &config.algorithm.hidden;
    let ris = if config.ris.prior == RisPrior::Oracle {
        let maze = envs::Maze::resolve(&config.env.maze).map_err(AlgorithmError::Maze)?;
        let oracle = envs::raster::OracleMidpoints::new(&maze).map_err(AlgorithmError::Maze)?;
        Ris::with_oracle(config.ris.clone(), dims.obs, dims.act, hidden, seed, oracle)?
    } else {
        Ris::new(
            config.ris.clone(),
            dims.obs,
            dims.goal,
            dims.act,
            hidden,
            seed,
        )?
    };
    Ok(Box::new(ris))
}

const SCALARS: &[&str] = &[
    "critic_loss",
    "actor_loss",
    "alpha",
    "entropy",
    "q_mean",
    "high_loss",
    "kl",
];

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RisError {
    #[error("RIS needs goals in the state space (goal_dim {goal_dim} != obs_dim {obs_dim}): subgoals are states")]
    GoalSpace { obs_dim: usize, goal_dim: usize },
    #[error("ris.prior = \"oracle\" needs the maze's oracle (Ris::with_oracle) and xy states (state dim 2, got {0})")]
    Oracle(usize),
}

/// Evaluates V(x, y) for a block of (x, y) pairs with the online actor mean and critics.
struct ValueBuffers {
    policy_ws: MlpWorkspace,
    head: TanhGaussian,
    twin: TwinWorkspace,
    /// Column-major pairs (x, y).
    x: DMatrix<f32>,
    y: DMatrix<f32>,
    v: Vec<f32>,
}

/// Buffers of the "no implicit regularisation" ablation: V on (s, s_g) and (s_g, g) with
/// the backward passes to s_g.
struct DirectBuffers {
    /// Pairs (s, s_g) then (s_g, g), with workspaces that keep what backward needs.
    values: ValueBuffers,
    d_v: Vec<f32>,
    d_policy_out: DMatrix<f32>,
    d_subgoal: DMatrix<f32>,
    /// Standard Laplace noise n of s_g = loc + scale * n.
    noise: DMatrix<f32>,
}

/// Per-batch-size buffers, allocated once.
struct Buffers {
    batch: usize,
    // Critic step.
    policy_ws: MlpWorkspace,
    head: TanhGaussian,
    twin: TwinWorkspace,
    target_twin: TwinWorkspace,
    y: Vec<f32>,
    // High-level step.
    high_ws: MlpWorkspace,
    laplace: Laplace,
    candidates: DMatrix<f32>,
    baseline_points: DMatrix<f32>,
    values: ValueBuffers,
    cost: Vec<f32>,
    /// The advantage's baseline per (s, g).
    baseline: Vec<f32>,
    /// The advantage weights w_b (they sum to 1).
    weights: Vec<f32>,
    /// d L_H / d log pi_H(s_g,b) = -w_b / B.
    log_p_coeff: Vec<f32>,
    log_p: Vec<f32>,
    d_high_out: DMatrix<f32>,
    // Actor step.
    subgoals: DMatrix<f32>,
    direct: Option<DirectBuffers>,
    prior_ws: MlpWorkspace,
    prior_head: TanhGaussian,
    log_prior: Vec<f32>,
    /// log N(u_j; mean'_c, std'_c) at the prior's columns c = i B + j (component i), the I
    /// of batch column j side by side (at j I + i); then the components' responsibilities.
    component_log_p: Vec<f32>,
    /// One mixture component's elementwise log-density terms at the batch (a x B).
    mixture_terms: Vec<f32>,
    log_pi: Vec<f32>,
    d_u: DMatrix<f32>,
    d_mean: DMatrix<f32>,
    d_log_std: DMatrix<f32>,
    d_policy_out: DMatrix<f32>,
}

pub struct Ris {
    pub config: RisConfig,
    dim: usize,
    act_dim: usize,
    pub policy: Mlp,
    /// EMA of the policy: the prior's actor.
    pub prior: Mlp,
    /// The high-level policy pi_H(s_g | s, g).
    pub high: Mlp,
    pub critic: TwinCritic,
    policy_opt: Adam,
    high_opt: Adam,
    policy_grads: Vec<f32>,
    high_grads: Vec<f32>,
    rng: Rng,
    buffers: Option<Buffers>,
    /// Shortest-path midpoints for `prior = "oracle"`.
    oracle: Option<envs::raster::OracleMidpoints>,
}

impl Ris {
    pub fn new(
        config: RisConfig,
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        seed: u64,
    ) -> Result<Self, RisError> {
        if config.prior == RisPrior::Oracle {
            return Err(RisError::Oracle(obs_dim));
        }
        Self::build(config, obs_dim, goal_dim, act_dim, hidden, seed)
    }

    /// RIS whose prior uses oracle subgoals (`prior = "oracle"`) from `oracle`; the states
    /// must be xy positions (the point mazes).
    pub fn with_oracle(
        config: RisConfig,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        seed: u64,
        oracle: envs::raster::OracleMidpoints,
    ) -> Result<Self, RisError> {
        if obs_dim != 2 {
            return Err(RisError::Oracle(obs_dim));
        }
        let mut ris = Self::build(config, obs_dim, obs_dim, act_dim, hidden, seed)?;
        ris.oracle = Some(oracle);
        Ok(ris)
    }

    fn build(
        config: RisConfig,
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        seed: u64,
    ) -> Result<Self, RisError> {
        if obs_dim != goal_dim {
            return Err(RisError::GoalSpace { obs_dim, goal_dim });
        }
        let dim = obs_dim;
        let mut rng = Rng::seed_from_u64(seed);
        let policy = Mlp::new(&policy_sizes(dim, dim, act_dim, hidden), &mut rng);
        let mut high_sizes = vec![2 * dim];
        high_sizes.extend_from_slice(hidden);
        high_sizes.push(2 * dim);
        let high = Mlp::new(&high_sizes, &mut rng);
        let dims = Dims {
            obs: dim,
            act: act_dim,
            goal: dim,
        };
        let critic = TwinCritic::new(
            &critic_sizes(dim, dim, act_dim, hidden),
            dims,
            config.critic_lr,
            &mut rng,
        );
        Ok(Self {
            policy_opt: Adam::new(policy.params.len(), config.actor_lr),
            high_opt: Adam::new(high.params.len(), config.high_lr),
            policy_grads: vec![0.0; policy.params.len()],
            high_grads: vec![0.0; high.params.len()],
            prior: policy.clone(),
            config,
            dim,
            act_dim,
            policy,
            high,
            critic,
            rng,
            buffers: None,
            oracle: None,
        })
    }

    fn buffers(&mut self, batch: usize) -> Buffers {
        if let Some(b) = self.buffers.take() {
            if b.batch == batch {
                return b;
            }
        }
        let (d, a) = (self.dim, self.act_dim);
        let i = self.config.n_subgoals as usize;
        // V is evaluated on the candidates' two segments and on the baseline's: 2B + 2KB pairs.
        let k = match self.config.baseline {
            RisBaseline::Mean => 1,
            RisBaseline::Expectation => i,
        };
        let pairs = 2 * batch + 2 * k * batch;
        let z = DMatrix::zeros;
        Buffers {
            batch,
            policy_ws: self.policy.workspace(batch),
            head: TanhGaussian::new(a, batch),
            twin: self.critic.workspace(batch),
            target_twin: self.critic.forward_workspace(batch),
            y: vec![0.0; batch],
            high_ws: self.high.workspace(batch),
            laplace: Laplace::new(d, batch),
            candidates: z(d, batch),
            baseline_points: z(d, k * batch),
            values: ValueBuffers {
                policy_ws: self.policy.forward_workspace(pairs),
                head: TanhGaussian::new(a, pairs),
                twin: self.critic.forward_workspace(pairs),
                x: z(d, pairs),
                y: z(d, pairs),
                v: vec![0.0; pairs],
            },
            cost: vec![0.0; batch],
            baseline: vec![0.0; batch],
            weights: vec![0.0; batch],
            log_p_coeff: vec![0.0; batch],
            log_p: vec![0.0; batch],
            d_high_out: z(2 * d, batch),
            subgoals: z(d, i * batch),
            direct: (self.config.high_level == RisHighLevel::MinimiseCost).then(|| DirectBuffers {
                values: ValueBuffers {
                    policy_ws: self.policy.workspace(2 * batch),
                    head: TanhGaussian::new(a, 2 * batch),
                    twin: self.critic.workspace(2 * batch),
                    x: z(d, 2 * batch),
                    y: z(d, 2 * batch),
                    v: vec![0.0; 2 * batch],
                },
                d_v: vec![0.0; 2 * batch],
                d_policy_out: z(2 * a, 2 * batch),
                d_subgoal: z(d, batch),
                noise: z(d, batch),
            }),
            // The prior's input is [s_j; s_g^i] at column i * B + j: s_j is shared by the I
            // columns of j, so its first-layer product is computed once.
            prior_ws: self
                .prior
                .forward_workspace_with_prefix(i * batch, d, batch),
            prior_head: TanhGaussian::new(a, i * batch),
            log_prior: vec![0.0; batch],
            component_log_p: vec![0.0; i * batch],
            mixture_terms: vec![0.0; a * batch],
            log_pi: vec![0.0; batch],
            d_u: z(a, batch),
            d_mean: z(a, batch),
            d_log_std: z(a, batch),
            d_policy_out: z(2 * a, batch),
        }
    }

    /// Floating-point operations of the matrix products of one [`Self::update`] at batch
    /// size `batch` (a multiply-add counts 2; bias, activation and optimiser work are left
    /// out). Divided by the update's time this is the rate to hold against sgemm's.
    pub fn update_flops(&self, batch: usize) -> f64 {
        // Per column: forward products p and h; V(s, g) = min_i Q_i(s, pi(s, g), g) forward.
        let (p, h) = (self.policy.forward_flops(), self.high.forward_flops());
        let p1 = self.policy.first_layer_flops();
        let v = p + self.critic.min_flops();
        let i = self.config.n_subgoals as f64;
        let k = match self.config.baseline {
            RisBaseline::Mean => 1.0,
            RisBaseline::Expectation => i,
        };
        // Critic: a' on s' and both targets (V at s'), the regression.
        let critic = v + self.critic.regress_flops();
        // High level: pi_H forward, V on 2 + 2k pairs, pi_H backward.
        let high = h + (2.0 + 2.0 * k) * v + self.high.weight_backward_flops();
        // Actor: policy forward, pi_H forward and the EMA policy at I subgoals (prior),
        // min Q's gradient to the action, policy backward.
        // The prior's first layer multiplies the state part once per sample, not I times.
        let ema_prior = i * p - (i - 1.0) * p1 / 2.0;
        let prior = match self.config.prior {
            RisPrior::Subgoals => h + ema_prior,
            RisPrior::EmaPolicy | RisPrior::Oracle => ema_prior,
            RisPrior::Uniform => 0.0,
        };
        let actor =
            p + prior + self.critic.min_q_action_grad_flops() + self.policy.weight_backward_flops();
        batch as f64 * (critic + high + actor)
    }

    /// The deterministic subgoal (location of pi_H) for each column of (s, g).
    pub fn predict_subgoals(&self, obs: &[f32], goal: &[f32]) -> Vec<f32> {
        let b = obs.len() / self.dim;
        let mut ws = self.high.workspace(b);
        concat_rows(ws.input_mut(), &[(obs, self.dim), (goal, self.dim)]);
        self.high.forward(&mut ws);
        let mut l = Laplace::new(self.dim, b);
        l.set(ws.output());
        l.loc.as_slice().to_vec()
    }
}

/// Row j of a row-major matrix with rows of `d` values.
fn row(m: &[f32], j: usize, d: usize) -> &[f32] {
    &m[j * d..(j + 1) * d]
}

fn set_column(m: &mut DMatrix<f32>, c: usize, values: &[f32]) {
    let rows = m.nrows();
    m.as_mut_slice()[c * rows..(c + 1) * rows].copy_from_slice(values);
}

fn log_add_exp(a: f32, b: f32) -> f32 {
    let m = a.max(b);
    if m == f32::NEG_INFINITY {
        return m;
    }
    m + ((a - m).exp() + (b - m).exp()).ln()
}

impl PredictSubgoals for Ris {
    fn predict_subgoals(&self, obs: &[f32], goal: &[f32]) -> Vec<f32> {
        Ris::predict_subgoals(self, obs, goal)
    }
}

impl Algorithm for Ris {
    fn batch_spec(&self) -> BatchSpec {
        self.config.batch_spec()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    /// One RIS iteration on a batch that carries subgoal candidates (B stored states).
    fn update(&mut self, batch: &BatchView) -> Scalars {
        let b = batch.reward.len();
        assert_eq!(
            batch.subgoals.len(),
            b * self.dim,
            "RIS batches carry B subgoal candidates"
        );
        let mut buf = self.buffers(b);
        let (critic_loss, q_mean) = self.critic_step(batch, &mut buf);
        let high_loss = self.high_level_step(batch, &mut buf);
        buf.head.draw_noise(&mut self.rng);
        let (actor_loss, kl) = self.actor_loss_and_grad(batch, &mut buf, true);
        self.policy_opt
            .step(&mut self.policy.params, &self.policy_grads);
        polyak(&mut self.prior.params, &self.policy.params, self.config.tau);
        // The actor step left log N(u; mean, std) of its sample in `log_pi`.
        let entropy = -buf.log_pi.iter().sum::<f32>() / b as f32;
        self.buffers = Some(buf);
        Scalars::new(&[
            ("critic_loss", critic_loss),
            ("actor_loss", actor_loss),
            ("alpha", self.config.alpha),
            ("entropy", entropy),
            ("q_mean", q_mean),
            ("high_loss", high_loss),
            ("kl", kl),
        ])
    }

    fn actor_params(&self) -> ActorParams<'_> {
        ActorParams::policy(&self.policy.params)
    }

    /// Every network as named tensors (PyTorch layout), with the optimiser moments and the
    /// noise generator's position (everything a resumed run needs).
    fn export(&self, out: &mut Tensors) {
        self.policy.export("policy", out);
        self.policy_opt.export("policy.adam", out);
        self.prior.export("policy_ema", out);
        self.high.export("high_policy", out);
        self.high_opt.export("high_policy.adam", out);
        self.critic.export(out);
        out.insert_rng("rng", &self.rng);
    }

    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        self.policy.import("policy", tensors)?;
        self.policy_opt.import("policy.adam", tensors)?;
        self.prior.import("policy_ema", tensors)?;
        self.high.import("high_policy", tensors)?;
        self.high_opt.import("high_policy.adam", tensors)?;
        self.critic.import(tensors)?;
        self.rng = tensors.rng("rng")?;
        Ok(())
    }

    fn subgoals(&self) -> Option<&dyn PredictSubgoals> {
        Some(self)
    }

    fn update_flops(&self, batch: usize) -> Option<f64> {
        Some(Ris::update_flops(self, batch))
    }
}

#[cfg(test)]
mod tests;

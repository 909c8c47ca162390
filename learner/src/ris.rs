//! Reinforcement learning with Imagined Subgoals (Chane-Sane, Schmid & Laptev, ICML 2021),
//! as ALGORITHMS.md §2 gives it. One call of [`Ris::update`] is one iteration, in the order
//! critic -> high-level policy -> actor -> Polyak (critic targets and EMA prior, same tau):
//!
//!   critic:  y = r + gamma (1 - done) min_i Qtarg_i(s', a', g),  a' ~ pi(.|s', g)  (no entropy)
//!            L_Q = 0.5 sum_i mean_b (Q_i(s, a, g) - y)^2
//!   value:   V(x, y) = min_i Q_i(x, tanh(mean_pi(x, y)), y)
//!   cost:    C(s_g | s, g) = max(|clip(V(s, s_g), -100, 0)|, |clip(V(s_g, g), -100, 0)|)
//!   pi_H:    adv = baseline - C(s_g), w = softmax_b(adv / lambda),
//!            L_H = -mean_b(w_b log pi_H(s_g,b | s_b, g_b)),  s_g = replay's stored states
//!   actor:   u ~ N(mean, std) reparameterised, a = tanh(u), s_g^i ~ pi_H(.|s, g), i = 1..I,
//!            log prior(u) = log((1/I) sum_i N(u; mean'(s, s_g^i), std'(s, s_g^i)) + eps)
//!            L_pi = mean_b(alpha (log N(u; mean, std) - log prior(u)) - min_i Q_i(s, a, g))
//!
//! with pi' the EMA of the policy (never stepped by an optimiser). The baseline defaults to C
//! at the mean of pi_H (the reference code); `baseline = "expectation"` uses the paper's
//! E_{pi_H}[C] with I samples. The prior density lives in pre-tanh space, where the tanh
//! Jacobians of policy and prior cancel.
//!
//! Ablations (RIS paper Figure 5) are config switches: `prior = "uniform" | "ema_policy"`
//! (no subgoals), `prior = "oracle"` (subgoals from a Laplace around the shortest-path
//! midpoint on the maze raster), and `high_level = "minimise_cost"` (pi_H minimises C
//! directly by reparameterised gradients, without the implicit regularisation).

use crate::twin::{Dims, TwinCritic, TwinWorkspace};
use crate::Metrics;
use nalgebra::DMatrix;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::kernels;
use nets::{
    concat_rows, critic_sizes, policy_sizes, polyak, Adam, Laplace, Mlp, MlpWorkspace, TanhGaussian,
};
use protocol::config::{RisBaseline, RisConfig, RisHighLevel, RisPrior};
use protocol::layout::BatchView;
use rand::SeedableRng;

type Rng = rand_chacha::ChaCha8Rng;

/// C uses values clipped to [-100, 0] (about the horizon of the RIS tasks).
const VALUE_CLIP: f32 = 100.0;

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RisError {
    #[error("RIS needs goals in the state space (goal_dim {goal_dim} != obs_dim {obs_dim}): subgoals are states")]
    GoalSpace { obs_dim: usize, goal_dim: usize },
    #[error("ris.prior = \"oracle\" needs the maze's oracle (Ris::with_oracle) and xy states (state dim 2, got {0})")]
    Oracle(usize),
}

/// Buffers of the "no implicit regularisation" ablation: V on (s, s_g) and (s_g, g) with
/// the backward passes to s_g.
struct DirectBuffers {
    policy_ws: MlpWorkspace,
    head: TanhGaussian,
    twin: TwinWorkspace,
    /// Column-major pairs (x, y): (s, s_g) then (s_g, g).
    x: DMatrix<f32>,
    y: DMatrix<f32>,
    v: Vec<f32>,
    d_v: Vec<f32>,
    d_policy_out: DMatrix<f32>,
    d_subgoal: DMatrix<f32>,
    /// Standard Laplace noise n of s_g = loc + scale * n.
    noise: DMatrix<f32>,
}

/// Evaluates V(x, y) for a block of (x, y) pairs with the online actor mean and critics.
struct ValueBuffers {
    policy_ws: MlpWorkspace,
    head: TanhGaussian,
    twin: TwinWorkspace,
    x: DMatrix<f32>,
    y: DMatrix<f32>,
    v: Vec<f32>,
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
    weights: Vec<f32>,
    log_p: Vec<f32>,
    d_high_out: DMatrix<f32>,
    // Actor step.
    subgoals: DMatrix<f32>,
    direct: Option<DirectBuffers>,
    prior_ws: MlpWorkspace,
    prior_head: TanhGaussian,
    log_prior: Vec<f32>,
    /// log N(u_j; mean'_c, std'_c) at the prior's columns c = i B + j (component i).
    component_log_p: Vec<f32>,
    /// (u_j - mean'_c) / std'_c^2 (`A x IB`): minus the gradient of that log-density in u_j.
    component_grad: DMatrix<f32>,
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
            weights: vec![0.0; batch],
            log_p: vec![0.0; batch],
            d_high_out: z(2 * d, batch),
            subgoals: z(d, i * batch),
            direct: (self.config.high_level == RisHighLevel::MinimiseCost).then(|| DirectBuffers {
                policy_ws: self.policy.workspace(2 * batch),
                head: TanhGaussian::new(a, 2 * batch),
                twin: self.critic.workspace(2 * batch),
                x: z(d, 2 * batch),
                y: z(d, 2 * batch),
                v: vec![0.0; 2 * batch],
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
            component_grad: z(a, i * batch),
            log_pi: vec![0.0; batch],
            d_u: z(a, batch),
            d_mean: z(a, batch),
            d_log_std: z(a, batch),
            d_policy_out: z(2 * a, batch),
        }
    }

    /// One RIS iteration on a batch that carries subgoal candidates (B stored states).
    pub fn update(&mut self, batch: &BatchView) -> Metrics {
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
        self.critic.update_targets(self.config.tau);
        polyak(&mut self.prior.params, &self.policy.params, self.config.tau);
        let mut log_pi = std::mem::take(&mut buf.log_pi);
        buf.head.pre_tanh_log_prob(&mut log_pi);
        let entropy = -log_pi.iter().sum::<f32>() / b as f32;
        buf.log_pi = log_pi;
        self.buffers = Some(buf);
        Metrics {
            critic_loss,
            actor_loss,
            alpha: self.config.alpha,
            entropy,
            q_mean,
            high_loss,
            kl,
        }
    }

    fn critic_step(&mut self, batch: &BatchView, buf: &mut Buffers) -> (f32, f32) {
        let d = self.dim;
        concat_rows(
            buf.policy_ws.input_mut(),
            &[(batch.next_obs, d), (batch.goal, d)],
        );
        self.policy.forward(&mut buf.policy_ws);
        buf.head.sample(buf.policy_ws.output(), &mut self.rng);
        self.critic.target_min(
            &mut buf.target_twin,
            batch.next_obs,
            buf.head.action.as_slice(),
            batch.goal,
            &mut buf.y,
        );
        for j in 0..buf.batch {
            buf.y[j] = batch.reward[j] + self.config.gamma * (1.0 - batch.done[j]) * buf.y[j];
        }
        self.critic
            .regress(&mut buf.twin, batch.obs, batch.action, batch.goal, &buf.y)
    }

    /// V(x_k, y_k) for every column k of `vb.x`, `vb.y` into `vb.v`.
    fn values(&self, vb: &mut ValueBuffers) {
        let d = self.dim;
        concat_rows(
            vb.policy_ws.input_mut(),
            &[(vb.x.as_slice(), d), (vb.y.as_slice(), d)],
        );
        self.policy.forward(&mut vb.policy_ws);
        vb.head.mean_action(vb.policy_ws.output());
        self.critic.online_min(
            &mut vb.twin,
            vb.x.as_slice(),
            vb.head.action.as_slice(),
            vb.y.as_slice(),
            &mut vb.v,
        );
    }

    /// One step of pi_H by the configured rule. Returns its loss.
    fn high_level_step(&mut self, batch: &BatchView, buf: &mut Buffers) -> f32 {
        match self.config.high_level {
            RisHighLevel::AdvantageWeighted => self.advantage_weighted_step(batch, buf),
            RisHighLevel::MinimiseCost => self.minimise_cost_step(batch, buf),
        }
    }

    /// The "no implicit regularisation" ablation: L_H = mean_b C(s_g,b | s_b, g_b) with
    /// s_g = loc + scale * n (n standard Laplace) reparameterised, its gradient through both
    /// V terms (critic inputs and the actor mean's dependence on them) into loc and
    /// log-scale. Nothing keeps s_g near valid states. Returns L_H.
    fn minimise_cost_step(&mut self, batch: &BatchView, buf: &mut Buffers) -> f32 {
        let loss = self.minimise_cost_grad(batch, buf, true);
        self.high_opt.step(&mut self.high.params, &self.high_grads);
        loss
    }

    /// L_H of [`Self::minimise_cost_step`] and its gradient in `high_grads`, with fresh
    /// Laplace noise or (finite-difference tests) the noise of the last call.
    fn minimise_cost_grad(&mut self, batch: &BatchView, buf: &mut Buffers, draw: bool) -> f32 {
        let (d, a) = (self.dim, self.act_dim);
        let b = buf.batch;
        concat_rows(buf.high_ws.input_mut(), &[(batch.obs, d), (batch.goal, d)]);
        self.high.forward(&mut buf.high_ws);
        buf.laplace.set(buf.high_ws.output());
        let db = buf
            .direct
            .as_mut()
            .expect("made with high_level = minimise_cost");
        let l = &buf.laplace;
        if draw {
            buf.laplace
                .sample_into(1, &mut self.rng, &mut buf.candidates);
        }
        // Keep the standard noise n, or rebuild s_g = loc + scale * n from the kept one.
        for k in 0..d * b {
            let (loc, scale) = (l.loc[k], l.scale[k]);
            if draw {
                db.noise[k] = (buf.candidates[k] - loc) / scale;
            } else {
                buf.candidates[k] = loc + scale * db.noise[k];
            }
        }
        let sg = buf.candidates.as_slice();
        for j in 0..b {
            set_column(&mut db.x, j, row(batch.obs, j, d));
            set_column(&mut db.y, j, row(sg, j, d));
            set_column(&mut db.x, b + j, row(sg, j, d));
            set_column(&mut db.y, b + j, row(batch.goal, j, d));
        }
        // V(x, y) = min_i Q_i(x, tanh(mean(x, y)), y), keeping activations for backward.
        concat_rows(
            db.policy_ws.input_mut(),
            &[(db.x.as_slice(), d), (db.y.as_slice(), d)],
        );
        self.policy.forward(&mut db.policy_ws);
        db.head.mean_action(db.policy_ws.output());
        self.critic.online_min(
            &mut db.twin,
            db.x.as_slice(),
            db.head.action.as_slice(),
            db.y.as_slice(),
            &mut db.v,
        );
        // C = max(|clip(v1)|, |clip(v2)|): the gradient goes to the larger term, where
        // d|clip(v)|/dv = -1 inside (-100, 0) and 0 where clipped.
        let mut loss = 0.0;
        db.d_v.fill(0.0);
        for j in 0..b {
            let (c1, c2) = (
                db.v[j].clamp(-VALUE_CLIP, 0.0).abs(),
                db.v[b + j].clamp(-VALUE_CLIP, 0.0).abs(),
            );
            loss += c1.max(c2) / b as f32;
            let k = if c1 >= c2 { j } else { b + j };
            let inside = db.v[k] > -VALUE_CLIP && db.v[k] < 0.0;
            db.d_v[k] = if inside { -1.0 / b as f32 } else { 0.0 };
        }
        // Back through the critics to [x; a; y], and through a = tanh(mean(x, y)).
        self.critic.min_input_grad(&mut db.twin, &db.d_v);
        let dq = &db.twin.d_input;
        db.d_policy_out.fill(0.0);
        for c in 0..2 * b {
            for k in 0..a {
                let t = db.head.action[(k, c)];
                db.d_policy_out[(k, c)] = dq[(d + k, c)] * (1.0 - t * t);
            }
        }
        self.policy
            .backward(&mut db.policy_ws, &db.d_policy_out, None, true);
        let dp = db.policy_ws.input_grad();
        // s_g is y of the first pair and x of the second.
        for j in 0..b {
            for i in 0..d {
                db.d_subgoal[(i, j)] =
                    dq[(d + a + i, j)] + dp[(d + i, j)] + dq[(i, b + j)] + dp[(i, b + j)];
            }
        }
        buf.laplace
            .sample_backward(&buf.candidates, &db.d_subgoal, &mut buf.d_high_out);
        self.high_grads.fill(0.0);
        self.high.backward(
            &mut buf.high_ws,
            &buf.d_high_out,
            Some(&mut self.high_grads),
            false,
        );
        loss
    }

    /// Advantage-weighted regression of pi_H toward cheap subgoal candidates. Returns L_H.
    fn advantage_weighted_step(&mut self, batch: &BatchView, buf: &mut Buffers) -> f32 {
        let d = self.dim;
        let b = buf.batch;
        concat_rows(buf.high_ws.input_mut(), &[(batch.obs, d), (batch.goal, d)]);
        self.high.forward(&mut buf.high_ws);
        buf.laplace.set(buf.high_ws.output());
        buf.candidates
            .as_mut_slice()
            .copy_from_slice(batch.subgoals);
        let k = buf.baseline_points.ncols() / b;
        match self.config.baseline {
            RisBaseline::Mean => buf.baseline_points.copy_from(&buf.laplace.loc),
            RisBaseline::Expectation => {
                buf.laplace
                    .sample_into(k, &mut self.rng, &mut buf.baseline_points)
            }
        }
        // Pairs: (s, s_g) | (s_g, g) | (s, p_k) | (p_k, g), with p the baseline points.
        let vb = &mut buf.values;
        let candidates = buf.candidates.as_slice();
        let points = buf.baseline_points.as_slice();
        for j in 0..b {
            set_column(&mut vb.x, j, row(batch.obs, j, d));
            set_column(&mut vb.y, j, row(candidates, j, d));
            set_column(&mut vb.x, b + j, row(candidates, j, d));
            set_column(&mut vb.y, b + j, row(batch.goal, j, d));
        }
        for c in 0..k * b {
            let j = c % b;
            set_column(&mut vb.x, 2 * b + c, row(batch.obs, j, d));
            set_column(&mut vb.y, 2 * b + c, row(points, c, d));
            set_column(&mut vb.x, 2 * b + k * b + c, row(points, c, d));
            set_column(&mut vb.y, 2 * b + k * b + c, row(batch.goal, j, d));
        }
        self.values(vb);
        let cost = |v1: f32, v2: f32| {
            v1.clamp(-VALUE_CLIP, 0.0)
                .abs()
                .max(v2.clamp(-VALUE_CLIP, 0.0).abs())
        };
        let v = &vb.v;
        for j in 0..b {
            buf.cost[j] = cost(v[j], v[b + j]);
            // Baseline per (s, g): C at the mean of pi_H, or its mean over k samples of pi_H.
            buf.weights[j] = (0..k)
                .map(|s| cost(v[2 * b + s * b + j], v[2 * b + k * b + s * b + j]))
                .sum::<f32>()
                / k as f32;
        }
        advantage_weights(&buf.cost, self.config.lambda, &mut buf.weights);
        // L_H = -(1/B) sum_b w_b log pi_H(s_g,b): coefficient of each log-likelihood -w_b / B.
        buf.laplace.log_prob(&buf.candidates, &mut buf.log_p);
        let loss = -buf
            .log_p
            .iter()
            .zip(&buf.weights)
            .map(|(l, w)| l * w)
            .sum::<f32>()
            / b as f32;
        for w in buf.weights.iter_mut() {
            *w = -*w / b as f32;
        }
        buf.laplace
            .log_prob_backward(&buf.candidates, &buf.weights, &mut buf.d_high_out);
        self.high_grads.fill(0.0);
        self.high.backward(
            &mut buf.high_ws,
            &buf.d_high_out,
            Some(&mut self.high_grads),
            false,
        );
        self.high_opt.step(&mut self.high.params, &self.high_grads);
        loss
    }

    /// Actor loss at the noise in `buf.head.noise`, its gradient left in `policy_grads`.
    /// With `draw_subgoals` the I subgoals are drawn afresh from pi_H; otherwise the ones of
    /// the last call are reused (finite-difference tests hold them fixed). Returns (L_pi, KL).
    fn actor_loss_and_grad(
        &mut self,
        batch: &BatchView,
        buf: &mut Buffers,
        draw_subgoals: bool,
    ) -> (f32, f32) {
        let (d, a) = (self.dim, self.act_dim);
        let b = buf.batch;
        let inv_b = 1.0 / b as f32;
        let alpha = self.config.alpha;
        let n_sub = self.config.n_subgoals as usize;
        concat_rows(
            buf.policy_ws.input_mut(),
            &[(batch.obs, d), (batch.goal, d)],
        );
        self.policy.forward(&mut buf.policy_ws);
        buf.head.sample_with_current_noise(buf.policy_ws.output());

        // The prior's components, without gradient: pi'(.|s, s_g^i) at subgoals from pi_H.
        buf.d_u.fill(0.0);
        match self.config.prior {
            RisPrior::Subgoals | RisPrior::EmaPolicy | RisPrior::Oracle => {
                let components = if self.config.prior == RisPrior::EmaPolicy {
                    1
                } else {
                    n_sub
                };
                if draw_subgoals {
                    if self.config.prior == RisPrior::Oracle {
                        self.oracle_subgoals(batch, buf);
                    } else if self.config.prior == RisPrior::Subgoals {
                        concat_rows(buf.high_ws.input_mut(), &[(batch.obs, d), (batch.goal, d)]);
                        self.high.forward(&mut buf.high_ws);
                        buf.laplace.set(buf.high_ws.output());
                        buf.laplace
                            .sample_into(n_sub, &mut self.rng, &mut buf.subgoals);
                    } else {
                        for c in 0..n_sub * b {
                            let j = c % b;
                            set_column(&mut buf.subgoals, c, &batch.goal[j * d..(j + 1) * d]);
                        }
                    }
                    let ws = &mut buf.prior_ws;
                    ws.prefix_input_mut()
                        .as_mut_slice()
                        .copy_from_slice(batch.obs);
                    ws.input_mut().copy_from(&buf.subgoals);
                    self.prior.forward(&mut buf.prior_ws);
                    buf.prior_head.set_params(buf.prior_ws.output());
                }
                // l_c = log N(u_j; mean'_c, std'_c) for every component column c = i B + j, and
                // g_c = (u_j - mean'_c) / std'_c^2 = -d l_c / d u_j.
                let ph = &buf.prior_head;
                let (mean, std, log_std) =
                    (ph.mean.as_slice(), ph.std.as_slice(), ph.log_std.as_slice());
                let (u, g) = (buf.head.u.as_slice(), buf.component_grad.as_mut_slice());
                for c in 0..components * b {
                    let uj = &u[(c % b) * a..][..a];
                    let mut sum = 0.0;
                    for (k, e) in (c * a..(c + 1) * a).enumerate() {
                        let inv_std = 1.0 / std[e];
                        let z = (uj[k] - mean[e]) * inv_std;
                        sum += -0.5 * z * z - log_std[e];
                        g[e] = z * inv_std;
                    }
                    buf.component_log_p[c] = sum - a as f32 * kernels::HALF_LN_2PI;
                }
                // log prior(u_j) = log((1/m) sum_i exp(l_ij) + eps), by log-sum-exp around the
                // largest term; d/du_j = -sum_i r_ij g_ij, r_ij = exp(l_ij) / (sum_i exp(l_ij) + m eps).
                let l = &buf.component_log_p;
                let g = buf.component_grad.as_slice();
                let coeff = alpha * inv_b;
                for j in 0..b {
                    let l_j = |i: usize| l[i * b + j];
                    let max = (0..components).map(l_j).fold(f32::NEG_INFINITY, f32::max);
                    let sum: f32 = (0..components).map(|i| kernels::exp(l_j(i) - max)).sum();
                    let floor = (components as f32 * self.config.prior_eps).ln() - max;
                    // log(sum exp(l) + m eps) - log m, computed around the largest term.
                    let log_total = max + log_add_exp(sum.ln(), floor);
                    buf.log_prior[j] = log_total - (components as f32).ln();
                    let d_u = &mut buf.d_u.as_mut_slice()[j * a..][..a];
                    for i in 0..components {
                        // The KL term is alpha * mean_j(log pi - log prior): d/du_j of -log prior.
                        let r = kernels::exp(l_j(i) - log_total);
                        let g_ij = &g[(i * b + j) * a..][..a];
                        for (d, gk) in d_u.iter_mut().zip(g_ij) {
                            *d += coeff * r * gk;
                        }
                    }
                }
            }
            RisPrior::Uniform => {
                // a ~ U[-1, 1]^A seen in u-space: log p(u) = sum_k [-ln 2 + ln(1 - tanh(u_k)^2)].
                for j in 0..b {
                    let mut lp = 0.0;
                    for k in 0..a {
                        let t = buf.head.action[(k, j)];
                        lp += -std::f32::consts::LN_2 + (1.0 - t * t + 1e-6).ln();
                        buf.d_u[(k, j)] -=
                            alpha * inv_b * (-2.0 * t * (1.0 - t * t) / (1.0 - t * t + 1e-6));
                    }
                    buf.log_prior[j] = lp;
                }
            }
        }

        // The policy's own log N(u; mean, std): d/du = -eps/std, d/dmean|u = eps/std,
        // d/dlog_std|u = eps^2 - 1.
        buf.head.pre_tanh_log_prob(&mut buf.log_pi);
        for j in 0..b {
            for k in 0..a {
                let (e, std) = (buf.head.noise[(k, j)], buf.head.std[(k, j)]);
                buf.d_u[(k, j)] += alpha * inv_b * (-e / std);
                buf.d_mean[(k, j)] = alpha * inv_b * (e / std);
                buf.d_log_std[(k, j)] = alpha * inv_b * (e * e - 1.0);
            }
        }

        // - min_i Q_i(s, tanh(u), g): gradient to the action through the smaller critic.
        let q_min_sum = self.critic.min_q_action_grad(
            &mut buf.twin,
            batch.obs,
            buf.head.action.as_slice(),
            batch.goal,
            -inv_b,
        );
        for j in 0..b {
            for k in 0..a {
                let t = buf.head.action[(k, j)];
                buf.d_u[(k, j)] += buf.twin.d_action[(k, j)] * (1.0 - t * t);
            }
        }
        buf.head
            .backward_partials(&buf.d_u, &buf.d_mean, &buf.d_log_std, &mut buf.d_policy_out);
        self.policy_grads.fill(0.0);
        self.policy.backward(
            &mut buf.policy_ws,
            &buf.d_policy_out,
            Some(&mut self.policy_grads),
            false,
        );

        let kl = buf
            .log_pi
            .iter()
            .zip(&buf.log_prior)
            .map(|(p, q)| p - q)
            .sum::<f32>()
            * inv_b;
        (alpha * kl - q_min_sum * inv_b, kl)
    }

    /// Floating-point operations of the matrix products of one [`Self::update`] at batch
    /// size `batch` (a multiply-add counts 2; bias, activation and optimiser work are left
    /// out). Divided by the update's time this is the rate to hold against sgemm's.
    pub fn update_flops(&self, batch: usize) -> f64 {
        // Per column: f = forward, f1 = its first layer (whose input gradient is skipped).
        let f = |net: &Mlp| -> f64 {
            net.sizes()
                .windows(2)
                .map(|w| 2.0 * (w[0] * w[1]) as f64)
                .sum()
        };
        let f1 = |net: &Mlp| 2.0 * (net.sizes()[0] * net.sizes()[1]) as f64;
        let (p, h, q) = (f(&self.policy), f(&self.high), f(&self.critic.nets[0]));
        let (p1, h1, q1) = (f1(&self.policy), f1(&self.high), f1(&self.critic.nets[0]));
        let i = self.config.n_subgoals as f64;
        let k = match self.config.baseline {
            RisBaseline::Mean => 1.0,
            RisBaseline::Expectation => i,
        };
        // Critic: a' on s', both targets, both critics forward and backward (weights only).
        let critic = p + 2.0 * q + 2.0 * q + 2.0 * (2.0 * q - q1);
        // High level: pi_H forward, V on 2 + 2k pairs, pi_H backward.
        let high = h + (2.0 + 2.0 * k) * (p + 2.0 * q) + (2.0 * h - h1);
        // Actor: policy forward, pi_H forward and the EMA policy at I subgoals (prior),
        // both critics forward, the smaller one's backward to the action (one critic per
        // column), policy backward.
        // The prior's first layer multiplies the state part once per sample, not I times.
        let ema_prior = i * p - (i - 1.0) * p1 / 2.0;
        let prior = match self.config.prior {
            RisPrior::Subgoals => h + ema_prior,
            RisPrior::EmaPolicy | RisPrior::Oracle => ema_prior,
            RisPrior::Uniform => 0.0,
        };
        let actor = p + prior + 2.0 * q + q + (2.0 * p - p1);
        batch as f64 * (critic + high + actor)
    }

    /// Fills `buf.subgoals` with I draws per column from a Laplace of scale `oracle_scale`
    /// around the shortest-path midpoint between s and g (g itself when no path joins them,
    /// e.g. a state rounded into a wall cell).
    fn oracle_subgoals(&mut self, batch: &BatchView, buf: &mut Buffers) {
        let oracle = self.oracle.as_mut().expect("with_oracle checked it");
        for j in 0..buf.batch {
            let (s, g) = (row(batch.obs, j, 2), row(batch.goal, j, 2));
            let m = oracle
                .midpoint([s[0], s[1]], [g[0], g[1]])
                .unwrap_or([g[0], g[1]]);
            set_column(&mut buf.laplace.loc, j, &m);
        }
        buf.laplace.scale.fill(self.config.oracle_scale);
        let n_sub = self.config.n_subgoals as usize;
        buf.laplace
            .sample_into(n_sub, &mut self.rng, &mut buf.subgoals);
    }

    /// Every network as named tensors (PyTorch layout), with the optimiser moments and the
    /// noise generator's position (everything a resumed run needs).
    pub fn export(&self, out: &mut Tensors) {
        self.policy.export("policy", out);
        self.policy_opt.export("policy.adam", out);
        self.prior.export("policy_ema", out);
        self.high.export("high_policy", out);
        self.high_opt.export("high_policy.adam", out);
        self.critic.export(out);
        out.insert_rng("rng", &self.rng);
    }

    pub fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        self.policy.import("policy", tensors)?;
        self.policy_opt.import("policy.adam", tensors)?;
        self.prior.import("policy_ema", tensors)?;
        self.high.import("high_policy", tensors)?;
        self.high_opt.import("high_policy.adam", tensors)?;
        self.critic.import(tensors)?;
        self.rng = tensors.rng("rng")?;
        Ok(())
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

/// Turns per-sample baselines into the high-level policy's weights, in place:
/// w = softmax_b((baseline_b - cost_b) / lambda). They sum to 1 and favour cheap candidates.
pub fn advantage_weights(cost: &[f32], lambda: f32, baseline_then_weights: &mut [f32]) {
    for (w, c) in baseline_then_weights.iter_mut().zip(cost) {
        *w = (*w - c) / lambda;
    }
    softmax_in_place(baseline_then_weights);
}

/// Softmax over the whole slice, in place (max-subtracted).
pub fn softmax_in_place(x: &mut [f32]) {
    let max = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for v in x.iter_mut() {
        *v = (*v - max).exp();
        sum += *v;
    }
    for v in x.iter_mut() {
        *v /= sum;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::layout::BatchLayout;
    use rand::Rng as _;

    const D: usize = 2;

    fn layout(b: u32) -> BatchLayout {
        BatchLayout {
            batch: b,
            obs_dim: D as u32,
            goal_dim: D as u32,
            act_dim: 2,
            subgoals: b,
        }
    }

    fn random_batch(b: u32, rng: &mut Rng) -> Vec<f32> {
        let l = layout(b);
        let mut data = vec![0.0; l.payload_len()];
        let v = l.split_mut(&mut data).unwrap();
        for x in v
            .obs
            .iter_mut()
            .chain(v.next_obs.iter_mut())
            .chain(v.goal.iter_mut())
            .chain(v.subgoals.iter_mut())
        {
            *x = rng.random_range(-3.0..3.0);
        }
        for x in v.action.iter_mut() {
            *x = rng.random_range(-1.0..1.0);
        }
        v.reward.fill(-1.0);
        data
    }

    fn ris(prior: RisPrior) -> Ris {
        let config = RisConfig {
            prior,
            n_subgoals: 4,
            ..RisConfig::default()
        };
        Ris::new(config, D, D, 2, &[16, 16], 3).unwrap()
    }

    #[test]
    fn goals_must_live_in_the_state_space() {
        assert!(Ris::new(RisConfig::default(), 4, 2, 2, &[8], 0).is_err());
    }

    #[test]
    fn weights_sum_to_one_and_favour_cheaper_candidates() {
        let cost = [10.0, 2.0, 5.0, 5.0];
        let mut w = [5.0; 4];
        advantage_weights(&cost, 1.0, &mut w);
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(w[1] > w[2] && w[2] > w[0]);
        assert_eq!(w[2], w[3]);
        // A lower temperature concentrates the weights on the cheapest candidate.
        let mut sharp = [5.0; 4];
        advantage_weights(&cost, 0.1, &mut sharp);
        assert!(sharp[1] > 0.999);
    }

    #[test]
    fn kl_is_zero_when_the_prior_is_the_policy() {
        // The EMA prior starts equal to the policy; at (s, g) it is the same distribution.
        let mut rng = Rng::seed_from_u64(1);
        let data = random_batch(16, &mut rng);
        let batch = layout(16).split(&data).unwrap();
        let mut r = ris(RisPrior::EmaPolicy);
        let mut buf = r.buffers(16);
        buf.head.draw_noise(&mut rng);
        let (_, kl) = r.actor_loss_and_grad(&batch, &mut buf, true);
        assert!(kl.abs() < 1e-5, "KL to itself is {kl}");
        // With subgoals in place of g the prior differs, and the estimate moves away from 0.
        let mut r = ris(RisPrior::Subgoals);
        let mut buf = r.buffers(16);
        buf.head.draw_noise(&mut rng);
        let (_, kl) = r.actor_loss_and_grad(&batch, &mut buf, true);
        assert!(kl.abs() > 1e-3, "KL to a different prior is {kl}");
    }

    #[test]
    fn actor_gradient_matches_finite_differences_for_every_prior() {
        for prior in [RisPrior::Subgoals, RisPrior::EmaPolicy, RisPrior::Uniform] {
            let mut rng = Rng::seed_from_u64(2);
            let data = random_batch(6, &mut rng);
            let batch = layout(6).split(&data).unwrap();
            let mut r = ris(prior);
            // Make the prior differ from the policy so its gradient matters.
            for p in r.prior.params.iter_mut() {
                *p += rng.random_range(-0.2..0.2);
            }
            let mut buf = r.buffers(6);
            buf.head.draw_noise(&mut rng);
            buf.head.noise.apply(|e| *e = e.clamp(-1.5, 1.5));
            r.actor_loss_and_grad(&batch, &mut buf, true);
            let grad = r.policy_grads.clone();
            let eps = 1e-3;
            for (i, &g) in grad.iter().enumerate() {
                let orig = r.policy.params[i];
                r.policy.params[i] = orig + eps;
                let up = r.actor_loss_and_grad(&batch, &mut buf, false).0 as f64;
                r.policy.params[i] = orig - eps;
                let down = r.actor_loss_and_grad(&batch, &mut buf, false).0 as f64;
                r.policy.params[i] = orig;
                let fd = (up - down) / (2.0 * eps as f64);
                assert!(
                    (fd - g as f64).abs() < 2e-3 + 2e-2 * fd.abs(),
                    "{prior:?} param {i}: fd {fd} vs backward {g}"
                );
            }
        }
    }

    #[test]
    fn with_equal_costs_the_high_level_policy_fits_the_candidates() {
        // A zero critic gives V = 0, so every candidate costs the same: the weights are
        // uniform, the weighted likelihood is plain maximum likelihood, and pi_H's location
        // moves to the candidates' centre (the median, for a Laplace).
        let mut rng = Rng::seed_from_u64(5);
        let mut r = Ris::new(
            RisConfig {
                high_lr: 1e-3,
                ..RisConfig::default()
            },
            D,
            D,
            2,
            &[32, 32],
            4,
        )
        .unwrap();
        for c in r.critic.nets.iter_mut() {
            c.params.fill(0.0);
        }
        let l = layout(128);
        let mut data = random_batch(128, &mut rng);
        {
            let v = l.split_mut(&mut data).unwrap();
            for j in 0..128 {
                v.obs[2 * j] = 0.0;
                v.obs[2 * j + 1] = 0.0;
                v.goal[2 * j] = 4.0;
                v.goal[2 * j + 1] = 0.0;
            }
        }
        let batch = l.split(&data).unwrap();
        let mut buf = r.buffers(128);
        for _ in 0..300 {
            r.high_level_step(&batch, &mut buf);
        }
        // `weights` holds the log-likelihood coefficients -w_b / B after a step.
        let uniform_weights = buf
            .weights
            .iter()
            .all(|w| (w + 1.0 / 128.0 / 128.0).abs() < 1e-6);
        assert!(uniform_weights, "equal costs must give equal weights");
        let sub = r.predict_subgoals(&batch.obs[..2], &batch.goal[..2]);
        let centre: f32 = batch.subgoals.chunks(2).map(|s| s[0]).sum::<f32>() / 128.0;
        assert!(
            (sub[0] - centre).abs() < 0.6,
            "predicted {sub:?}, candidates centred at {centre}"
        );
    }

    #[test]
    fn minimise_cost_gradient_matches_finite_differences() {
        let mut rng = Rng::seed_from_u64(7);
        let data = random_batch(5, &mut rng);
        let batch = layout(5).split(&data).unwrap();
        let config = RisConfig {
            high_level: RisHighLevel::MinimiseCost,
            ..RisConfig::default()
        };
        let mut r = Ris::new(config, D, D, 2, &[16, 16], 3).unwrap();
        // Values well inside (-100, 0), so no clipping hides the gradient.
        for c in r.critic.nets.iter_mut() {
            let last = c.params.len() - 1;
            c.params[last] -= 5.0;
        }
        let mut buf = r.buffers(5);
        r.minimise_cost_grad(&batch, &mut buf, true);
        let grad = r.high_grads.clone();
        assert!(
            grad.iter().any(|g| g.abs() > 1e-4),
            "some gradient reaches pi_H"
        );
        let eps = 1e-3;
        for (i, &g) in grad.iter().enumerate() {
            let orig = r.high.params[i];
            r.high.params[i] = orig + eps;
            let up = r.minimise_cost_grad(&batch, &mut buf, false) as f64;
            r.high.params[i] = orig - eps;
            let down = r.minimise_cost_grad(&batch, &mut buf, false) as f64;
            r.high.params[i] = orig;
            let fd = (up - down) / (2.0 * eps as f64);
            assert!(
                (fd - g as f64).abs() < 2e-3 + 2e-2 * fd.abs(),
                "param {i}: fd {fd} vs backward {g}"
            );
        }
    }

    #[test]
    fn oracle_prior_needs_the_maze_and_draws_subgoals_around_the_midpoint() {
        let config = RisConfig {
            prior: RisPrior::Oracle,
            oracle_scale: 0.1,
            n_subgoals: 4,
            ..RisConfig::default()
        };
        assert_eq!(
            Ris::new(config.clone(), D, D, 2, &[8], 0).err(),
            Some(RisError::Oracle(D))
        );
        let maze = envs::Maze::resolve("U").unwrap();
        let oracle = || envs::raster::OracleMidpoints::new(&maze);
        assert!(Ris::with_oracle(config.clone(), 4, 2, &[8], 0, oracle()).is_err());
        let mut r = Ris::with_oracle(config, D, 2, &[16, 16], 0, oracle()).unwrap();
        // Both sides of the U's wall: the midpoint is down in the bottom passage.
        let l = layout(8);
        let mut data = random_batch(8, &mut Rng::seed_from_u64(8));
        {
            let v = l.split_mut(&mut data).unwrap();
            for j in 0..8 {
                v.obs[2 * j..2 * j + 2].copy_from_slice(&[-2.25, 7.5]);
                v.goal[2 * j..2 * j + 2].copy_from_slice(&[2.25, 7.5]);
            }
        }
        let m = r.update(&l.split(&data).unwrap());
        assert!(m.actor_loss.is_finite() && m.kl.is_finite());
        let buf = r.buffers.as_ref().unwrap();
        let expected = envs::raster::Raster::new(&maze)
            .midpoint([-2.25, 7.5], [2.25, 7.5])
            .unwrap();
        for c in 0..4 * 8 {
            let sg = buf.subgoals.column(c);
            let dist = ((sg[0] - expected[0]).powi(2) + (sg[1] - expected[1]).powi(2)).sqrt();
            assert!(
                dist < 1.5,
                "subgoal {sg:?} far from the midpoint {expected:?}"
            );
        }
    }

    #[test]
    fn update_runs_and_reports_finite_metrics() {
        let mut rng = Rng::seed_from_u64(6);
        let mut r = ris(RisPrior::Subgoals);
        for _ in 0..20 {
            let data = random_batch(32, &mut rng);
            let m = r.update(&layout(32).split(&data).unwrap());
            for (name, v) in [
                ("critic", m.critic_loss),
                ("actor", m.actor_loss),
                ("high", m.high_loss),
                ("kl", m.kl),
                ("q", m.q_mean),
            ] {
                assert!(v.is_finite(), "{name} loss is {v}");
            }
        }
        // The EMA prior trails the policy: it moved, but less than the policy.
        assert_ne!(r.prior.params, r.policy.params);
    }
}

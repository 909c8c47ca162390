//! Temporal difference models (Pong, Gu, Dalal & Levine, ICLR 2018; thesis §4.1): a critic
//! conditioned on a goal and a horizon tau that predicts how close the agent can get to the
//! goal in tau steps, trained with TD3 (LEAP's code; the thesis used DDPG). One call of
//! [`Tdm::update`] is one iteration, on a batch whose horizons the replay server drew
//! uniformly from {0..tau_max}:
//!
//!   critic:  f_i(s, a, g, tau) in R^G, one output per goal coordinate (the vector TDM);
//!            Q_ij = -|f_ij - g_j|                     (thesis appendix D.1.1.5's structure)
//!            a' = clip(tanh(mu'(s', g, tau - 1)) + clip(eps, -c, c), -1, 1)
//!            y_j = -r_s |s'_j - g_j|                           when tau = 0 (terminal)
//!            y_j = min_i Q'_ij(s', a', g, tau - 1)             otherwise   (discount 1)
//!            L_Q = 0.5 sum_i mean_b sum_j (Q_ij - y_j)^2
//!   every d iterations (TD3's delay):
//!     actor:   L_mu = -mean_b sum_j Q_1j(s, tanh(mu(s, g, tau)), g, tau)
//!     targets: Polyak averaging of both critics and the policy
//!
//! s'_j is coordinate j of the next state's achieved goal, r_s is `tdm.reward_scale`, and
//! the twin minimum is taken per coordinate. The scalar ablation (`tdm.vector = false`,
//! thesis Figure 4.3) has one unstructured output Q_i = f_i regressed onto
//! y = -r_s sum_j |s'_j - g_j| at tau = 0 and bootstrapped the same way otherwise. tau
//! enters both networks as a raw whole number (thesis appendix D.1.1).

use super::td3::smoothed_actions;
use super::{ActorParams, Algorithm, EnvDims, Scalars};
use crate::algorithms::AlgorithmError;
use config::algorithms::{td3::Td3Config, tdm::TdmConfig, BatchSpec};
use config::ExperimentConfig;
use nalgebra::DMatrix;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::{concat_rows, polyak, Adam, Mlp, MlpWorkspace, PolicyHead};
use rand::SeedableRng;
use wire::layout::BatchView;

type Rng = rand_chacha::ChaCha8Rng;

/// The registry's constructor.
pub fn build(
    config: &ExperimentConfig,
    dims: EnvDims,
    seed: u64,
) -> Result<Box<dyn Algorithm>, AlgorithmError> {
    let tdm = Tdm::new(
        config.tdm.clone(),
        config.td3.clone(),
        dims,
        &config.algorithm.hidden,
        seed,
    );
    Ok(Box::new(tdm))
}

const SCALARS: &[&str] = &["critic_loss", "actor_loss", "q_mean", "terminal_fraction"];

/// Per-batch-size buffers; rebuilt only when the batch size changes.
struct Buffers {
    batch: usize,
    policy_ws: MlpWorkspace,
    target_policy_ws: MlpWorkspace,
    critic_ws: [MlpWorkspace; 2],
    target_ws: [MlpWorkspace; 2],
    /// max(tau - 1, 0): the horizon the target networks see (unused where tau = 0).
    tau_next: Vec<f32>,
    /// a' (target) or a = tanh(mu(s, g, tau)) (actor), `A x B`.
    action: DMatrix<f32>,
    /// The regression targets, `W x B` (W = G for the vector critic, else 1).
    y: DMatrix<f32>,
    /// Q'_i of the target critics at (s', a', g, tau - 1), `W x B` each.
    next_q: [DMatrix<f32>; 2],
    /// Q of one critic and its slope d Q / d f, `W x B` each.
    q: DMatrix<f32>,
    slope: DMatrix<f32>,
    /// d loss / d f of one critic, `W x B`.
    d_f: DMatrix<f32>,
    d_policy_out: DMatrix<f32>,
}

pub struct Tdm {
    pub config: TdmConfig,
    pub td3: Td3Config,
    dims: EnvDims,
    pub policy: Mlp,
    pub target_policy: Mlp,
    /// The twin critics f_1, f_2 and their targets.
    pub critics: [Mlp; 2],
    pub target_critics: [Mlp; 2],
    critic_opts: [Adam; 2],
    critic_grads: [Vec<f32>; 2],
    policy_opt: Adam,
    policy_grads: Vec<f32>,
    /// Iterations since the last actor and target update (0..policy_delay).
    delay_phase: u32,
    /// The last actor loss, reported on the iterations in between.
    last_actor_loss: f32,
    rng: Rng,
    buffers: Option<Buffers>,
}

impl Tdm {
    pub fn new(
        config: TdmConfig,
        td3: Td3Config,
        dims: EnvDims,
        hidden: &[usize],
        seed: u64,
    ) -> Self {
        let mut rng = Rng::seed_from_u64(seed);
        let head = PolicyHead::Deterministic {
            noise_std: td3.exploration_noise,
        };
        // The policy reads (s, g, tau), the critics (s, a, g, tau).
        let mut policy_sizes = nets::policy_sizes(dims.obs, dims.goal + 1, dims.act, hidden);
        *policy_sizes.last_mut().expect("sizes end with the output") = head.outputs(dims.act);
        let policy = Mlp::new(&policy_sizes, &mut rng);
        let mut critic_sizes = nets::critic_sizes(dims.obs, dims.goal + 1, dims.act, hidden);
        *critic_sizes.last_mut().expect("sizes end with the output") =
            if config.vector { dims.goal } else { 1 };
        let critics = [
            Mlp::new(&critic_sizes, &mut rng),
            Mlp::new(&critic_sizes, &mut rng),
        ];
        let adam = |net: &Mlp, lr| Adam::new(net.params.len(), lr);
        Self {
            critic_opts: [
                adam(&critics[0], td3.critic_lr),
                adam(&critics[1], td3.critic_lr),
            ],
            critic_grads: [
                vec![0.0; critics[0].params.len()],
                vec![0.0; critics[1].params.len()],
            ],
            target_critics: critics.clone(),
            policy_opt: adam(&policy, td3.actor_lr),
            policy_grads: vec![0.0; policy.params.len()],
            target_policy: policy.clone(),
            delay_phase: 0,
            last_actor_loss: f32::NAN,
            config,
            td3,
            dims,
            policy,
            critics,
            rng,
            buffers: None,
        }
    }

    /// Outputs per critic: W = G (vector) or 1 (scalar).
    fn width(&self) -> usize {
        self.critics[0].outputs()
    }

    fn buffers(&mut self, batch: usize) -> Buffers {
        match self.buffers.take() {
            Some(b) if b.batch == batch => b,
            _ => {
                let (a, w) = (self.dims.act, self.width());
                Buffers {
                    batch,
                    policy_ws: self.policy.workspace(batch),
                    target_policy_ws: self.target_policy.forward_workspace(batch),
                    critic_ws: self.critics.each_ref().map(|c| c.workspace(batch)),
                    target_ws: self
                        .target_critics
                        .each_ref()
                        .map(|c| c.forward_workspace(batch)),
                    tau_next: vec![0.0; batch],
                    action: DMatrix::zeros(a, batch),
                    y: DMatrix::zeros(w, batch),
                    next_q: [DMatrix::zeros(w, batch), DMatrix::zeros(w, batch)],
                    q: DMatrix::zeros(w, batch),
                    slope: DMatrix::zeros(w, batch),
                    d_f: DMatrix::zeros(w, batch),
                    d_policy_out: DMatrix::zeros(a, batch),
                }
            }
        }
    }

    /// `buf.y`: -r_s |s' - g| (per coordinate, or summed) where tau = 0, else the twin
    /// minimum of the target critics at (s', a', g, tau - 1) with smoothed target actions.
    fn targets(&mut self, batch: &BatchView, buf: &mut Buffers) {
        let (d, b, w) = (self.dims, buf.batch, self.width());
        for (next, &tau) in buf.tau_next.iter_mut().zip(batch.horizon) {
            *next = (tau - 1.0).max(0.0);
        }
        // a' = clip(tanh(mu'(s', g, tau - 1)) + clip(eps, -c, c), -1, 1) (TD3 §5.3).
        let ws = &mut buf.target_policy_ws;
        concat_rows(
            ws.input_mut(),
            &[
                (batch.next_obs, d.obs),
                (batch.goal, d.goal),
                (&buf.tau_next, 1),
            ],
        );
        self.target_policy.forward(ws);
        smoothed_actions(&self.td3, ws.output(), &mut self.rng, &mut buf.action);
        for i in 0..2 {
            let ws = &mut buf.target_ws[i];
            critic_input(
                ws,
                d,
                batch.next_obs,
                buf.action.as_slice(),
                batch.goal,
                &buf.tau_next,
            );
            self.target_critics[i].forward(ws);
            let vector = self.config.vector;
            structured_q(
                vector,
                ws.output(),
                batch.goal,
                &mut buf.next_q[i],
                &mut buf.slope,
            );
        }
        let scale = self.config.reward_scale;
        for j in 0..b {
            if batch.horizon[j] == 0.0 {
                let (s_next, g) = (
                    &batch.next_achieved[j * d.goal..(j + 1) * d.goal],
                    &batch.goal[j * d.goal..(j + 1) * d.goal],
                );
                if self.config.vector {
                    for k in 0..w {
                        buf.y[(k, j)] = -scale * (s_next[k] - g[k]).abs();
                    }
                } else {
                    let l1: f32 = s_next.iter().zip(g).map(|(s, g)| (s - g).abs()).sum();
                    buf.y[(0, j)] = -scale * l1;
                }
            } else {
                for k in 0..w {
                    buf.y[(k, j)] = buf.next_q[0][(k, j)].min(buf.next_q[1][(k, j)]);
                }
            }
        }
    }

    /// One Adam step of each critic on L_Q; returns (L_Q, mean over b of sum_j Q_1j).
    fn regress_critics(&mut self, batch: &BatchView, buf: &mut Buffers) -> (f32, f32) {
        let mut loss = 0.0;
        let mut q1_mean = 0.0;
        for i in 0..2 {
            loss += self.critic_loss_and_grad(i, batch, buf) as f32;
            if i == 0 {
                q1_mean = buf.q.iter().sum::<f32>() / buf.batch as f32;
            }
            self.critic_opts[i].step(&mut self.critics[i].params, &self.critic_grads[i]);
        }
        (loss, q1_mean)
    }

    /// Critic i's part of L_Q, 0.5 mean_b sum_j (Q_ij - y_j)^2, with its gradient w.r.t.
    /// the critic's parameters left in `self.critic_grads[i]` (`buf.y` held fixed). The loss
    /// is summed in f64.
    fn critic_loss_and_grad(&mut self, i: usize, batch: &BatchView, buf: &mut Buffers) -> f64 {
        let d = self.dims;
        let inv_b = 1.0 / buf.batch as f32;
        let ws = &mut buf.critic_ws[i];
        critic_input(ws, d, batch.obs, batch.action, batch.goal, batch.horizon);
        self.critics[i].forward(ws);
        structured_q(
            self.config.vector,
            ws.output(),
            batch.goal,
            &mut buf.q,
            &mut buf.slope,
        );
        // d L / d f_ij = (Q_ij - y_j) / B * d Q_ij / d f_ij.
        let mut loss = 0.0f64;
        for ((d_f, (&q, &y)), &slope) in buf
            .d_f
            .iter_mut()
            .zip(buf.q.iter().zip(buf.y.iter()))
            .zip(buf.slope.iter())
        {
            loss += 0.5 * f64::from(q - y).powi(2) * f64::from(inv_b);
            *d_f = (q - y) * inv_b * slope;
        }
        self.critics[i].backward(ws, &buf.d_f, Some(&mut self.critic_grads[i]), false);
        loss
    }

    /// Actor loss -mean_b sum_j Q_1j(s, tanh(mu(s, g, tau)), g, tau), its gradient w.r.t.
    /// the policy's parameters left in `self.policy_grads` (the critic held fixed). The loss
    /// is summed in f64.
    fn actor_loss_and_grad(&mut self, batch: &BatchView, buf: &mut Buffers) -> f64 {
        let (d, b) = (self.dims, buf.batch);
        let inv_b = 1.0 / b as f32;
        concat_rows(
            buf.policy_ws.input_mut(),
            &[(batch.obs, d.obs), (batch.goal, d.goal), (batch.horizon, 1)],
        );
        self.policy.forward(&mut buf.policy_ws);
        for (a, &u) in buf.action.iter_mut().zip(buf.policy_ws.output().iter()) {
            *a = u.tanh();
        }
        let ws = &mut buf.critic_ws[0];
        critic_input(
            ws,
            d,
            batch.obs,
            buf.action.as_slice(),
            batch.goal,
            batch.horizon,
        );
        self.critics[0].forward(ws);
        structured_q(
            self.config.vector,
            ws.output(),
            batch.goal,
            &mut buf.q,
            &mut buf.slope,
        );
        let q_sum: f64 = buf.q.iter().map(|&q| f64::from(q)).sum();
        // d L / d Q_1j = -1/B, through Q(f), then to f's action inputs.
        for (d_f, &slope) in buf.d_f.iter_mut().zip(buf.slope.iter()) {
            *d_f = -inv_b * slope;
        }
        let rows = d.obs..d.obs + d.act;
        ws.set_input_grad_rows(rows.clone());
        self.critics[0].backward(ws, &buf.d_f, None, true);
        let dx = ws.input_grad();
        for j in 0..b {
            for (k, row) in rows.clone().enumerate() {
                let a = buf.action[(k, j)];
                buf.d_policy_out[(k, j)] = dx[(row, j)] * (1.0 - a * a);
            }
        }
        self.policy.backward(
            &mut buf.policy_ws,
            &buf.d_policy_out,
            Some(&mut self.policy_grads),
            false,
        );
        -q_sum / b as f64
    }
}

/// A critic's input columns [s; a; g; tau].
fn critic_input(
    ws: &mut MlpWorkspace,
    d: EnvDims,
    obs: &[f32],
    act: &[f32],
    goal: &[f32],
    tau: &[f32],
) {
    concat_rows(
        ws.input_mut(),
        &[(obs, d.obs), (act, d.act), (goal, d.goal), (tau, 1)],
    );
}

/// The critics' structure: `q = -|f - g|` per coordinate for the vector TDM (thesis
/// appendix D.1.1.5), `q = f` for the scalar one; `slope = d q / d f` (0 at the kink).
fn structured_q(
    vector: bool,
    f: &DMatrix<f32>,
    goal: &[f32],
    q: &mut DMatrix<f32>,
    slope: &mut DMatrix<f32>,
) {
    if !vector {
        q.copy_from(f);
        slope.fill(1.0);
        return;
    }
    for (((q, slope), &f), &g) in q.iter_mut().zip(slope.iter_mut()).zip(f.iter()).zip(goal) {
        *q = -(f - g).abs();
        *slope = if f > g {
            -1.0
        } else if f < g {
            1.0
        } else {
            0.0
        };
    }
}

impl Algorithm for Tdm {
    fn batch_spec(&self) -> BatchSpec {
        self.config.batch_spec()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    /// One TDM iteration on a batch.
    fn update(&mut self, batch: &BatchView) -> Scalars {
        let mut buf = self.buffers(batch.reward.len());

        // ---- Critics: regress f_i onto the horizon-indexed targets.
        self.targets(batch, &mut buf);
        let (critic_loss, q_mean) = self.regress_critics(batch, &mut buf);

        // ---- Every d iterations: actor on Q_1, then Polyak targets.
        self.delay_phase = (self.delay_phase + 1) % self.td3.policy_delay;
        if self.delay_phase == 0 {
            self.last_actor_loss = self.actor_loss_and_grad(batch, &mut buf) as f32;
            self.policy_opt
                .step(&mut self.policy.params, &self.policy_grads);
            let tau = self.td3.tau;
            for (target, online) in self.target_critics.iter_mut().zip(&self.critics) {
                polyak(&mut target.params, &online.params, tau);
            }
            polyak(&mut self.target_policy.params, &self.policy.params, tau);
        }
        let terminal = batch.horizon.iter().filter(|&&t| t == 0.0).count();
        let terminal_fraction = terminal as f32 / buf.batch as f32;
        self.buffers = Some(buf);
        Scalars::new(&[
            ("critic_loss", critic_loss),
            ("actor_loss", self.last_actor_loss),
            ("q_mean", q_mean),
            ("terminal_fraction", terminal_fraction),
        ])
    }

    fn actor_params(&self) -> ActorParams<'_> {
        ActorParams::policy(&self.policy.params)
    }

    /// Every network, the optimiser moments, the noise generator's position and the
    /// delay phase.
    fn export(&self, out: &mut Tensors) {
        self.policy.export("policy", out);
        self.policy_opt.export("policy.adam", out);
        self.target_policy.export("policy_target", out);
        for i in 0..2 {
            self.critics[i].export(&format!("critic{}", i + 1), out);
            self.target_critics[i].export(&format!("critic{}_target", i + 1), out);
            self.critic_opts[i].export(&format!("critic{}.adam", i + 1), out);
        }
        out.insert_scalar("tdm.delay_phase", self.delay_phase as f32);
        out.insert_rng("rng", &self.rng);
    }

    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        self.policy.import("policy", tensors)?;
        self.policy_opt.import("policy.adam", tensors)?;
        self.target_policy.import("policy_target", tensors)?;
        for i in 0..2 {
            self.critics[i].import(&format!("critic{}", i + 1), tensors)?;
            self.target_critics[i].import(&format!("critic{}_target", i + 1), tensors)?;
            self.critic_opts[i].import(&format!("critic{}.adam", i + 1), tensors)?;
        }
        // Any phase a config's delay allows: a run may resume with another delay.
        let phase = tensors.count("tdm.delay_phase", config::MAX_POLICY_DELAY - 1)?;
        self.delay_phase = phase % self.td3.policy_delay;
        self.last_actor_loss = f32::NAN;
        self.rng = tensors.rng("rng")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;

//! Twin delayed deep deterministic policy gradient (Fujimoto, van Hoof & Meger, ICML 2018,
//! Algorithm 1), goal-conditioned and trained on HER-relabelled batches. One call of
//! [`Td3::update`] is one iteration:
//!
//!   critic:  a' = clip(tanh(mu'(s', g)) + clip(eps, -c, c), -1, 1),  eps ~ N(0, sigma^2)
//!            y = r + gamma (1 - done) min_i Qtarg_i(s', a', g)                   (§4.3, §5.1)
//!            L_Q = 0.5 sum_i mean_b (Q_i(s, a, g) - y)^2
//!   every d iterations (§5.2):
//!     actor:   L_mu = -mean_b Q_1(s, tanh(mu(s, g)), g)
//!     targets: Qtarg <- tau Q + (1 - tau) Qtarg,  mu' <- tau mu + (1 - tau) mu'
//!
//! mu is a deterministic policy with a tanh output; training actors add N(0,
//! exploration_noise^2) to its action (`nets::PolicyHead::Deterministic`).

use super::{ActorParams, Algorithm, AlgorithmError, EnvDims, Scalars};
use crate::twin::{Dims, TwinCritic, TwinWorkspace};
use config::algorithms::{td3::Td3Config, BatchSpec};
use config::ExperimentConfig;
use nalgebra::DMatrix;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::{concat_rows, critic_sizes, polyak, Adam, Mlp, MlpWorkspace, PolicyHead};
use rand::{Rng as _, SeedableRng};
use wire::layout::BatchView;

type Rng = rand_chacha::ChaCha8Rng;

/// The registry's constructor.
pub fn build(
    config: &ExperimentConfig,
    dims: EnvDims,
    seed: u64,
) -> Result<Box<dyn Algorithm>, AlgorithmError> {
    let td3 = Td3::new(config.td3.clone(), dims, &config.algorithm.hidden, seed);
    Ok(Box::new(td3))
}

const SCALARS: &[&str] = &["critic_loss", "actor_loss", "q_mean"];

/// Per-batch-size buffers; rebuilt only when the batch size changes.
struct Buffers {
    batch: usize,
    policy_ws: MlpWorkspace,
    target_policy_ws: MlpWorkspace,
    twin: TwinWorkspace,
    /// a' (target) or a = tanh(mu(s, g)) (actor), `A x B`.
    action: DMatrix<f32>,
    y: Vec<f32>,
    d_policy_out: DMatrix<f32>,
}

pub struct Td3 {
    pub config: Td3Config,
    dims: EnvDims,
    pub policy: Mlp,
    pub target_policy: Mlp,
    pub critic: TwinCritic,
    policy_opt: Adam,
    policy_grads: Vec<f32>,
    /// Iterations since the last actor and target update (0..policy_delay).
    delay_phase: u32,
    /// The last actor loss, reported on the iterations in between.
    last_actor_loss: f32,
    rng: Rng,
    buffers: Option<Buffers>,
}

impl Td3 {
    pub fn new(config: Td3Config, dims: EnvDims, hidden: &[usize], seed: u64) -> Self {
        let mut rng = Rng::seed_from_u64(seed);
        let head = PolicyHead::Deterministic {
            noise_std: config.exploration_noise,
        };
        let mut sizes = nets::policy_sizes(dims.obs, dims.goal, dims.act, hidden);
        *sizes.last_mut().expect("sizes end with the output") = head.outputs(dims.act);
        let policy = Mlp::new(&sizes, &mut rng);
        let critic = TwinCritic::new(
            &critic_sizes(dims.obs, dims.goal, dims.act, hidden),
            Dims {
                obs: dims.obs,
                act: dims.act,
                goal: dims.goal,
            },
            config.critic_lr,
            &mut rng,
        );
        Self {
            policy_opt: Adam::new(policy.params.len(), config.actor_lr),
            policy_grads: vec![0.0; policy.params.len()],
            target_policy: policy.clone(),
            delay_phase: 0,
            last_actor_loss: f32::NAN,
            config,
            dims,
            policy,
            critic,
            rng,
            buffers: None,
        }
    }

    fn buffers(&mut self, batch: usize) -> Buffers {
        match self.buffers.take() {
            Some(b) if b.batch == batch => b,
            _ => Buffers {
                batch,
                policy_ws: self.policy.workspace(batch),
                target_policy_ws: self.target_policy.forward_workspace(batch),
                twin: self.critic.workspace(batch),
                action: DMatrix::zeros(self.dims.act, batch),
                y: vec![0.0; batch],
                d_policy_out: DMatrix::zeros(self.dims.act, batch),
            },
        }
    }

    /// `buf.action` = clip(tanh(mu'(s', g)) + clip(eps, -c, c), -1, 1): target policy
    /// smoothing (§5.3).
    fn target_actions(&mut self, batch: &BatchView, buf: &mut Buffers) {
        let d = self.dims;
        let ws = &mut buf.target_policy_ws;
        concat_rows(
            ws.input_mut(),
            &[(batch.next_obs, d.obs), (batch.goal, d.goal)],
        );
        self.target_policy.forward(ws);
        smoothed_actions(&self.config, ws.output(), &mut self.rng, &mut buf.action);
    }

    /// Actor loss -mean_b Q_1(s, tanh(mu(s, g)), g), its gradient w.r.t. the policy's
    /// parameters left in `self.policy_grads` (the critic held fixed).
    fn actor_loss_and_grad(&mut self, batch: &BatchView, buf: &mut Buffers) -> f32 {
        let d = self.dims;
        let inv_b = 1.0 / buf.batch as f32;
        concat_rows(
            buf.policy_ws.input_mut(),
            &[(batch.obs, d.obs), (batch.goal, d.goal)],
        );
        self.policy.forward(&mut buf.policy_ws);
        for (a, &u) in buf.action.iter_mut().zip(buf.policy_ws.output().iter()) {
            *a = u.tanh();
        }
        // d L / d Q_1 = -1/B, then through a = tanh(u).
        let q_sum = self.critic.q1_action_grad(
            &mut buf.twin,
            batch.obs,
            buf.action.as_slice(),
            batch.goal,
            -inv_b,
        );
        for ((g, &dq), &a) in buf
            .d_policy_out
            .iter_mut()
            .zip(buf.twin.d_action.iter())
            .zip(buf.action.iter())
        {
            *g = dq * (1.0 - a * a);
        }
        self.policy.backward(
            &mut buf.policy_ws,
            &buf.d_policy_out,
            Some(&mut self.policy_grads),
            false,
        );
        -q_sum * inv_b
    }
}

/// `action` = clip(tanh(u) + clip(eps, -c, c), -1, 1) for the target policy's outputs u,
/// eps ~ N(0, policy_noise^2) per coordinate: TD3's target policy smoothing (§5.3), shared
/// with TDM.
pub(super) fn smoothed_actions(
    config: &Td3Config,
    outputs: &DMatrix<f32>,
    rng: &mut Rng,
    action: &mut DMatrix<f32>,
) {
    let (sigma, clip) = (config.policy_noise, config.noise_clip);
    for (a, &u) in action.iter_mut().zip(outputs.iter()) {
        let eps: f32 = sigma * rng.sample::<f32, _>(rand_distr::StandardNormal);
        *a = (u.tanh() + eps.clamp(-clip, clip)).clamp(-1.0, 1.0);
    }
}

impl Algorithm for Td3 {
    fn batch_spec(&self) -> BatchSpec {
        self.config.batch_spec()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    /// One TD3 iteration on a batch.
    fn update(&mut self, batch: &BatchView) -> Scalars {
        let mut buf = self.buffers(batch.reward.len());

        // ---- Critic: regress both Q_i(s, a, g) onto the clipped double-Q target.
        self.target_actions(batch, &mut buf);
        self.critic.target_min(
            &mut buf.twin,
            batch.next_obs,
            buf.action.as_slice(),
            batch.goal,
            &mut buf.y,
        );
        let gamma = self.config.gamma;
        for (j, y) in buf.y.iter_mut().enumerate() {
            *y = batch.reward[j] + gamma * (1.0 - batch.done[j]) * *y;
        }
        let (critic_loss, q_mean) = self.critic.regress(
            &mut buf.twin,
            batch.obs,
            batch.action,
            batch.goal,
            &buf.y,
            None,
        );

        // ---- Every d iterations: actor on Q_1, then Polyak targets (critics and policy).
        self.delay_phase = (self.delay_phase + 1) % self.config.policy_delay;
        if self.delay_phase == 0 {
            self.last_actor_loss = self.actor_loss_and_grad(batch, &mut buf);
            self.policy_opt
                .step(&mut self.policy.params, &self.policy_grads);
            self.critic.update_targets(self.config.tau);
            polyak(
                &mut self.target_policy.params,
                &self.policy.params,
                self.config.tau,
            );
        }
        self.buffers = Some(buf);
        Scalars::new(&[
            ("critic_loss", critic_loss),
            ("actor_loss", self.last_actor_loss),
            ("q_mean", q_mean),
        ])
    }

    fn actor_params(&self) -> ActorParams<'_> {
        ActorParams::policy(&self.policy.params)
    }

    /// Every network, the optimiser moments, the noise generator's position and the
    /// delay phase (everything a resumed run needs; checkpoints hold finite numbers only).
    fn export(&self, out: &mut Tensors) {
        self.policy.export("policy", out);
        self.policy_opt.export("policy.adam", out);
        self.target_policy.export("policy_target", out);
        self.critic.export(out);
        out.insert_scalar("td3.delay_phase", self.delay_phase as f32);
        out.insert_rng("rng", &self.rng);
    }

    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        self.policy.import("policy", tensors)?;
        self.policy_opt.import("policy.adam", tensors)?;
        self.target_policy.import("policy_target", tensors)?;
        self.critic.import(tensors)?;
        // Any phase a config's delay allows: a run may resume with another delay.
        let phase = tensors.count("td3.delay_phase", config::MAX_POLICY_DELAY - 1)?;
        self.delay_phase = phase % self.config.policy_delay;
        // A reported number, not training state: the next actor step sets it again.
        self.last_actor_loss = f32::NAN;
        self.rng = tensors.rng("rng")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;

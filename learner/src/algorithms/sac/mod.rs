//! Soft actor-critic with automatic entropy tuning (Haarnoja et al. 2018, "Soft Actor-Critic
//! Algorithms and Applications" §5), goal-conditioned and trained on HER-relabelled batches:
//! the RIS paper's SAC + HER baseline (§4.1 and appendix D). One call of [`Sac::update`] is one iteration,
//! in CleanRL's order: critic, actor, temperature, then Polyak targets (computed right after
//! the critic step, with the same values: the actor and temperature steps do not read them).
//!
//!   critic:  y = r + gamma (1 - done) (min_i Qtarg_i(s', a', g) - alpha log pi(a'|s', g)),
//!            a' ~ pi(.|s', g);  L_Q = 0.5 sum_i mean_b (Q_i(s, a, g) - y)^2
//!   actor:   L_pi = mean_b (alpha log pi(a|s, g) - min_i Q_i(s, a, g)),  a ~ pi reparameterised
//!   alpha:   L_alpha = -mean_b log_alpha (log pi(a|s, g) + target_entropy)   (SB3's form)
//!   targets: Qtarg <- tau Q + (1 - tau) Qtarg
//!
//! With `sac.normalise_rewards` the critic target takes r / C for the running scale C of
//! [`RunningScale`] (the DisCo and ODAC authors' SAC), updated after each batch.

use super::reward_scale::RunningScale;
use super::{ActorParams, Algorithm, AlgorithmError, EnvDims, Scalars};
use crate::twin::{Dims, TwinCritic, TwinWorkspace};
use config::algorithms::{sac::SacConfig, BatchSpec};
use config::ExperimentConfig;
use nalgebra::DMatrix;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::{concat_rows, critic_sizes, policy_sizes, Adam, Mlp, MlpWorkspace, TanhGaussian};
use rand::SeedableRng;
use wire::layout::BatchView;

type Rng = rand_chacha::ChaCha8Rng;

/// The registry's constructor.
pub fn build(
    config: &ExperimentConfig,
    dims: EnvDims,
    seed: u64,
) -> Result<Box<dyn Algorithm>, AlgorithmError> {
    let sac = Sac::new(
        config.sac.clone(),
        dims.obs,
        dims.goal,
        dims.act,
        &config.algorithm.hidden,
        seed,
    );
    Ok(Box::new(sac))
}

const SCALARS: &[&str] = &["critic_loss", "actor_loss", "alpha", "entropy", "q_mean"];
/// With `sac.normalise_rewards`: also the running reward scale C.
const SCALARS_NORMALISED: &[&str] = &[
    "critic_loss",
    "actor_loss",
    "alpha",
    "entropy",
    "q_mean",
    "reward_scale",
];

/// What a critic target needs at (s', g), per transition, for a' ~ pi(.|s', g).
pub struct NextValues<'a> {
    /// min_i Qtarg_i(s', a', g).
    pub q_min: &'a [f32],
    /// log pi(a' | s', g).
    pub log_prob: &'a [f32],
    pub alpha: f32,
}

/// Per-batch-size buffers; rebuilt only when the batch size changes.
struct Buffers {
    batch: usize,
    policy_ws: MlpWorkspace,
    twin: TwinWorkspace,
    head: TanhGaussian,
    q_min: Vec<f32>,
    y: Vec<f32>,
    d_policy_out: DMatrix<f32>,
    d_log_prob: Vec<f32>,
}

pub struct Sac {
    pub config: SacConfig,
    obs_dim: usize,
    goal_dim: usize,
    act_dim: usize,
    target_entropy: f32,
    pub policy: Mlp,
    pub critic: TwinCritic,
    pub log_alpha: f32,
    /// C, when `sac.normalise_rewards` is on.
    pub reward_scale: Option<RunningScale>,
    policy_opt: Adam,
    alpha_opt: Adam,
    policy_grads: Vec<f32>,
    pub(crate) rng: Rng,
    buffers: Option<Buffers>,
}

impl Sac {
    pub fn new(
        config: SacConfig,
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        seed: u64,
    ) -> Self {
        let mut rng = Rng::seed_from_u64(seed);
        let policy = Mlp::new(&policy_sizes(obs_dim, goal_dim, act_dim, hidden), &mut rng);
        let dims = Dims {
            obs: obs_dim,
            act: act_dim,
            goal: goal_dim,
        };
        let critic = TwinCritic::new(
            &critic_sizes(obs_dim, goal_dim, act_dim, hidden),
            dims,
            config.critic_lr,
            &mut rng,
        );
        Self {
            target_entropy: config.target_entropy.unwrap_or(-(act_dim as f32)),
            log_alpha: config.initial_alpha.ln(),
            reward_scale: config
                .normalise_rewards
                .then(|| RunningScale::new(config.reward_scale_rate)),
            policy_opt: Adam::new(policy.params.len(), config.actor_lr),
            alpha_opt: Adam::new(1, config.alpha_lr),
            policy_grads: vec![0.0; policy.params.len()],
            config,
            obs_dim,
            goal_dim,
            act_dim,
            policy,
            critic,
            rng,
            buffers: None,
        }
    }

    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    fn buffers(&mut self, batch: usize) -> Buffers {
        match self.buffers.take() {
            Some(b) if b.batch == batch => b,
            _ => Buffers {
                batch,
                policy_ws: self.policy.workspace(batch),
                twin: self.critic.workspace(batch),
                head: TanhGaussian::new(self.act_dim, batch),
                q_min: vec![0.0; batch],
                y: vec![0.0; batch],
                d_policy_out: DMatrix::zeros(2 * self.act_dim, batch),
                d_log_prob: vec![0.0; batch],
            },
        }
    }

    /// Actor loss mean_b(alpha log pi(a|s,g) - min_i Q_i(s, a, g)) at the noise in
    /// `buf.head.noise`, with its gradient w.r.t. the policy parameters left in
    /// `self.policy_grads` (the critics are held fixed).
    fn actor_loss_and_grad(&mut self, batch: &BatchView, buf: &mut Buffers) -> f32 {
        let b = batch.reward.len();
        let alpha = self.alpha();
        let inv_b = 1.0 / b as f32;
        concat_rows(
            buf.policy_ws.input_mut(),
            &[(batch.obs, self.obs_dim), (batch.goal, self.goal_dim)],
        );
        self.policy.forward(&mut buf.policy_ws);
        buf.head.sample_with_current_noise(buf.policy_ws.output());
        // d L / d min Q = -1/B.
        let q_min_sum = self.critic.min_q_action_grad(
            &mut buf.twin,
            batch.obs,
            buf.head.action.as_slice(),
            batch.goal,
            -inv_b,
        );
        let log_prob_sum: f32 = buf.head.log_prob.iter().sum();
        buf.d_log_prob.fill(alpha * inv_b);
        buf.head
            .backward(&buf.twin.d_action, &buf.d_log_prob, &mut buf.d_policy_out);
        self.policy.backward(
            &mut buf.policy_ws,
            &buf.d_policy_out,
            Some(&mut self.policy_grads),
            false,
        );
        (alpha * log_prob_sum - q_min_sum) * inv_b
    }

    /// One iteration (critic and its targets, actor, temperature) whose critic regresses onto the
    /// target `target` writes from the next state's values; SAC's own is the soft Bellman
    /// target, ODAC's its outcome-driven one.
    pub fn update_with_target(
        &mut self,
        batch: &BatchView,
        target: impl FnOnce(NextValues<'_>, &mut [f32]),
    ) -> Scalars {
        let b = batch.reward.len();
        let mut buf = self.buffers(b);
        let alpha = self.alpha();
        let inv_b = 1.0 / b as f32;

        // ---- Critic: regress both Q_i(s, a, g) onto the target, from a' ~ pi(.|s', g).
        self.critic.next_target_min(
            &mut buf.twin,
            (&self.policy, &mut buf.policy_ws, &mut buf.head),
            &mut self.rng,
            batch,
            &mut buf.q_min,
        );
        target(
            NextValues {
                q_min: &buf.q_min,
                log_prob: &buf.head.log_prob,
                alpha,
            },
            &mut buf.y,
        );
        // The targets' Polyak step too.
        let (critic_loss, q_mean) = self.critic.regress(
            &mut buf.twin,
            batch.obs,
            batch.action,
            batch.goal,
            &buf.y,
            Some(self.config.tau),
        );

        // ---- Actor: maximise min_i Q_i(s, a, g) - alpha log pi(a | s, g).
        buf.head.draw_noise(&mut self.rng);
        let actor_loss = self.actor_loss_and_grad(batch, &mut buf);
        self.policy_opt
            .step(&mut self.policy.params, &self.policy_grads);

        // ---- Temperature: move the entropy toward its target.
        let mean_log_prob = buf.head.log_prob.iter().sum::<f32>() * inv_b;
        let alpha_grad = -(mean_log_prob + self.target_entropy);
        let mut log_alpha = [self.log_alpha];
        self.alpha_opt.step(&mut log_alpha, &[alpha_grad]);
        self.log_alpha = log_alpha[0];

        self.buffers = Some(buf);
        Scalars::new(&[
            ("critic_loss", critic_loss),
            ("actor_loss", actor_loss),
            ("alpha", self.alpha()),
            ("entropy", -mean_log_prob),
            ("q_mean", q_mean),
        ])
    }
}

impl Algorithm for Sac {
    fn batch_spec(&self) -> BatchSpec {
        BatchSpec::default()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        if self.reward_scale.is_some() {
            SCALARS_NORMALISED
        } else {
            SCALARS
        }
    }

    /// One SAC iteration on a batch.
    fn update(&mut self, batch: &BatchView) -> Scalars {
        let gamma = self.config.gamma;
        let inv_c = 1.0 / self.reward_scale.map_or(1.0, |c| c.value);
        // y = r / C + gamma (1 - done) (min_i Qtarg_i(s', a', g) - alpha log pi(a'|s', g)).
        let scalars = self.update_with_target(batch, |next, y| {
            for (j, y) in y.iter_mut().enumerate() {
                let next_v = next.q_min[j] - next.alpha * next.log_prob[j];
                *y = batch.reward[j] * inv_c + gamma * (1.0 - batch.done[j]) * next_v;
            }
        });
        match self.reward_scale.as_mut() {
            Some(c) => {
                c.observe(batch.reward);
                let mut values: Vec<(&'static str, f32)> = scalars.iter().collect();
                values.push(("reward_scale", c.value));
                Scalars::new(&values)
            }
            None => scalars,
        }
    }

    fn actor_params(&self) -> ActorParams<'_> {
        ActorParams::policy(&self.policy.params)
    }

    fn update_flops(&self, batch: usize) -> Option<f64> {
        let p = &self.policy;
        // Critic: a' on s', both targets, the regression. Actor: the policy forward, min Q's
        // gradient to the action, the policy backward to its weights.
        let critic = p.forward_flops() + self.critic.min_flops() + self.critic.regress_flops();
        let actor =
            p.forward_flops() + self.critic.min_q_action_grad_flops() + p.weight_backward_flops();
        Some(batch as f64 * (critic + actor))
    }

    /// Every network and the temperature as named tensors (PyTorch layout), with the
    /// optimiser moments and the noise generator's position (everything a resumed run needs).
    fn export(&self, out: &mut Tensors) {
        self.policy.export("policy", out);
        self.policy_opt.export("policy.adam", out);
        self.critic.export(out);
        out.insert_scalar("log_alpha", self.log_alpha);
        self.alpha_opt.export("log_alpha.adam", out);
        if let Some(c) = &self.reward_scale {
            c.export(out);
        }
        out.insert_rng("rng", &self.rng);
    }

    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        self.policy.import("policy", tensors)?;
        self.policy_opt.import("policy.adam", tensors)?;
        self.critic.import(tensors)?;
        self.log_alpha = tensors.scalar("log_alpha")?;
        self.alpha_opt.import("log_alpha.adam", tensors)?;
        if let Some(c) = self.reward_scale.as_mut() {
            c.import(tensors)?;
        }
        self.rng = tensors.rng("rng")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algorithms::test_batches;
    use nets::gradcheck::{check_in, Tolerance};

    fn layout(b: u32) -> wire::layout::BatchLayout {
        test_batches::layout(b, 0)
    }

    fn random_batch(b: u32, rng: &mut Rng) -> Vec<f32> {
        test_batches::random_batch(layout(b), 0.1, rng)
    }

    /// Critic loss on a batch without updating anything, recomputed from scratch, with the
    /// rewards divided by `c`.
    fn critic_loss(
        sac: &Sac,
        batch: &BatchView,
        next_actions: &[f32],
        next_log_prob: &[f32],
        c: f32,
    ) -> f32 {
        let b = batch.reward.len();
        let mut total = 0.0;
        let q = |net: &Mlp, obs: &[f32], act: &[f32]| {
            let mut ws = net.workspace(b);
            concat_rows(ws.input_mut(), &[(obs, 2), (act, 2), (batch.goal, 2)]);
            net.forward(&mut ws);
            ws.output().as_slice().to_vec()
        };
        let (t1, t2) = (
            q(&sac.critic.targets[0], batch.next_obs, next_actions),
            q(&sac.critic.targets[1], batch.next_obs, next_actions),
        );
        for critic in &sac.critic.nets {
            let qs = q(critic, batch.obs, batch.action);
            for j in 0..b {
                let y = batch.reward[j] / c
                    + sac.config.gamma
                        * (1.0 - batch.done[j])
                        * (t1[j].min(t2[j]) - sac.alpha() * next_log_prob[j]);
                total += 0.5 * (qs[j] - y).powi(2) / b as f32;
            }
        }
        total
    }

    /// The critic loss `sac.update` reports on a fresh batch against [`critic_loss`] with
    /// the rewards divided by `c`.
    fn check_reported_critic_loss(mut sac: Sac, c: f32) {
        let mut rng = Rng::seed_from_u64(5);
        let mut data = random_batch(32, &mut rng);
        let split = layout(32).split_mut(&mut data).unwrap();
        for (k, r) in split.reward.iter_mut().enumerate() {
            *r = -(k as f32) / 4.0; // large enough for the scale to matter
        }
        let batch = layout(32).split(&data).unwrap();
        let before = clone_sac(&sac);
        // Reproduce the next-action sample the update will draw (same RNG stream).
        let mut probe = clone_sac(&sac);
        let mut ws = probe.policy.workspace(32);
        concat_rows(ws.input_mut(), &[(batch.next_obs, 2), (batch.goal, 2)]);
        probe.policy.forward(&mut ws);
        let mut head = TanhGaussian::new(2, 32);
        head.sample(ws.output(), &mut probe.rng);
        let expected = critic_loss(&before, &batch, head.action.as_slice(), &head.log_prob, c);
        let loss = sac.update(&batch).get("critic_loss").unwrap();
        assert!(
            (loss - expected).abs() < 1e-4 * expected.max(1.0),
            "{loss} vs {expected}"
        );
    }

    #[test]
    fn reported_critic_loss_matches_an_independent_computation() {
        check_reported_critic_loss(Sac::new(SacConfig::default(), 2, 2, 2, &[16, 16], 3), 1.0);
    }

    #[test]
    fn normalised_rewards_enter_the_target_divided_by_the_running_scale() {
        let config = SacConfig {
            normalise_rewards: true,
            reward_scale_rate: 0.5,
            ..SacConfig::default()
        };
        let mut sac = Sac::new(config.clone(), 2, 2, 2, &[16, 16], 3);
        sac.reward_scale.as_mut().unwrap().value = 4.0;
        check_reported_critic_loss(clone_sac(&sac), 4.0);
        // After the update C moves halfway to the batch's largest |r| (31 / 4).
        let mut rng = Rng::seed_from_u64(6);
        let mut data = random_batch(8, &mut rng);
        let split = layout(8).split_mut(&mut data).unwrap();
        split
            .reward
            .copy_from_slice(&[0.0, -1.0, -7.0, -2.0, 0.0, -3.0, -1.0, 0.0]);
        let s = sac.update(&layout(8).split(&data).unwrap());
        assert_eq!(sac.reward_scale.unwrap().value, 0.5 * 4.0 + 0.5 * 7.0);
        assert_eq!(s.get("reward_scale"), Some(5.5));
        assert_eq!(sac.scalar_names().last(), Some(&"reward_scale"));
        // The scale is part of a checkpoint.
        let mut tensors = Tensors::default();
        sac.export(&mut tensors);
        let mut restored = Sac::new(config, 2, 2, 2, &[16, 16], 4);
        restored.import(&tensors).unwrap();
        assert_eq!(restored.reward_scale, sac.reward_scale);
    }

    fn clone_sac(s: &Sac) -> Sac {
        Sac {
            config: s.config.clone(),
            obs_dim: s.obs_dim,
            goal_dim: s.goal_dim,
            act_dim: s.act_dim,
            target_entropy: s.target_entropy,
            policy: s.policy.clone(),
            critic: s.critic.clone(),
            log_alpha: s.log_alpha,
            reward_scale: s.reward_scale,
            policy_opt: s.policy_opt.clone(),
            alpha_opt: s.alpha_opt.clone(),
            policy_grads: s.policy_grads.clone(),
            rng: s.rng.clone(),
            buffers: None,
        }
    }

    #[test]
    fn critic_learns_the_value_of_a_constant_minus_one_reward() {
        // With done = 1 everywhere the target is exactly r = -1: Q must converge to -1.
        let mut rng = Rng::seed_from_u64(9);
        let mut sac = Sac::new(SacConfig::default(), 2, 2, 2, &[32, 32], 1);
        let mut last = Scalars::default();
        for _ in 0..400 {
            let mut data = random_batch(64, &mut rng);
            layout(64).split_mut(&mut data).unwrap().done.fill(1.0);
            last = sac.update(&layout(64).split(&data).unwrap());
        }
        let (q_mean, critic_loss) = (
            last.get("q_mean").unwrap(),
            last.get("critic_loss").unwrap(),
        );
        assert!((q_mean + 1.0).abs() < 0.05, "q_mean {q_mean}");
        assert!(critic_loss < 1e-2, "critic loss {critic_loss}");
    }

    #[test]
    fn actor_moves_toward_the_critics_preferred_action_and_alpha_tracks_entropy() {
        // Reward only depends on the batch, so make Q prefer a = +1 by training the critic on
        // transitions whose reward grows with the first action coordinate.
        let mut rng = Rng::seed_from_u64(2);
        let mut sac = Sac::new(
            SacConfig {
                initial_alpha: 0.01,
                ..SacConfig::default()
            },
            2,
            2,
            2,
            &[32, 32],
            4,
        );
        for _ in 0..1500 {
            let mut data = random_batch(128, &mut rng);
            let v = layout(128).split_mut(&mut data).unwrap();
            for j in 0..128 {
                v.reward[j] = v.action[2 * j];
            }
            v.done.fill(1.0);
            sac.update(&layout(128).split(&data).unwrap());
        }
        let mut policy = nets::Policy::new(2, 2, 2, &[32, 32], &mut rng);
        policy.load_flat(&sac.policy.params).unwrap();
        let mut a = [0.0; 2];
        policy.act(&[0.5, 0.5], &[1.0, -1.0], 0, true, &mut rng, &mut a);
        assert!(
            a[0] > 0.8,
            "deterministic action {a:?} should push the rewarded coordinate up"
        );
    }

    #[test]
    fn actor_gradient_matches_finite_differences_of_the_actor_loss() {
        let mut rng = Rng::seed_from_u64(8);
        let data = random_batch(8, &mut rng);
        let batch = layout(8).split(&data).unwrap();
        let mut sac = Sac::new(SacConfig::default(), 2, 2, 2, &[16, 16], 6);
        let mut buf = sac.buffers(8);
        buf.head.draw_noise(&mut rng);
        // Moderate noise keeps tanh away from saturation, where f32 differences lose precision.
        buf.head.noise.apply(|e| *e = e.clamp(-1.5, 1.5));
        sac.actor_loss_and_grad(&batch, &mut buf);
        let grad = sac.policy_grads.clone();
        let tol = Tolerance {
            abs: 2e-3,
            rel: 2e-2,
        };
        check_in(
            &mut sac,
            |s| &mut s.policy.params[..],
            &grad,
            1e-3,
            tol,
            |s| s.actor_loss_and_grad(&batch, &mut buf) as f64,
        )
        .unwrap_or_else(|m| panic!("policy param {m}"));
        let nonzero = grad.iter().filter(|&&g| g != 0.0).count();
        assert!(
            nonzero > grad.len() / 2,
            "most parameters should get a gradient"
        );
    }

    #[test]
    fn checkpoint_round_trip_restores_every_network() {
        let a = Sac::new(SacConfig::default(), 2, 2, 2, &[8], 1);
        let mut t = Tensors::default();
        a.export(&mut t);
        let mut b = Sac::new(SacConfig::default(), 2, 2, 2, &[8], 2);
        b.import(&Tensors::from_bytes(&t.to_bytes().unwrap(), "mem").unwrap())
            .unwrap();
        assert_eq!(a.policy, b.policy);
        assert_eq!(a.critic.nets, b.critic.nets);
        assert_eq!(a.critic.targets, b.critic.targets);
        assert_eq!(a.log_alpha, b.log_alpha);
    }
}

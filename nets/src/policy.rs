//! The goal-conditioned policy pi(a | s, g) as the actors run it: one MLP on concat(s, g)
//! with a tanh-Gaussian head (SAC, RIS) or a deterministic tanh head with Gaussian
//! exploration noise (TD3), evaluated one observation at a time. A TDM policy
//! pi(a | s, g, tau) also reads the horizon tau, counted down within the episode.

use crate::gaussian::TanhGaussian;
use crate::mlp::{concat_rows, Mlp, MlpWorkspace};
use rand::Rng;

/// Layer sizes of the policy network: `[obs + goal, hidden..., 2 * act]`.
pub fn policy_sizes(
    obs_dim: usize,
    goal_dim: usize,
    act_dim: usize,
    hidden: &[usize],
) -> Vec<usize> {
    let mut sizes = vec![obs_dim + goal_dim];
    sizes.extend_from_slice(hidden);
    sizes.push(2 * act_dim);
    sizes
}

/// Layer sizes of one critic: `[obs + act + goal, hidden..., 1]`.
pub fn critic_sizes(
    obs_dim: usize,
    goal_dim: usize,
    act_dim: usize,
    hidden: &[usize],
) -> Vec<usize> {
    let mut sizes = vec![obs_dim + act_dim + goal_dim];
    sizes.extend_from_slice(hidden);
    sizes.push(1);
    sizes
}

/// How the policy network's outputs become an action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PolicyHead {
    /// `2 A` outputs (mean, log-std) of a tanh-squashed Gaussian.
    TanhGaussian,
    /// `A` outputs u, the action tanh(u); exploring, tanh(u) + N(0, noise_std^2) per
    /// coordinate, clipped to [-1, 1] (TD3, Fujimoto et al. 2018, §6.1).
    Deterministic { noise_std: f32 },
}

impl PolicyHead {
    /// The network's output size for `act_dim` actions.
    pub fn outputs(self, act_dim: usize) -> usize {
        match self {
            PolicyHead::TanhGaussian => 2 * act_dim,
            PolicyHead::Deterministic { .. } => act_dim,
        }
    }
}

/// The horizon a TDM policy conditions on at step `step` of an episode: tau_max at the
/// first step, one less at each next one, back to tau_max after 0 (thesis §4.1; the
/// rollout of LEAP's and rlkit's code).
pub fn countdown(max_horizon: u32, step: usize) -> u32 {
    max_horizon - (step % (max_horizon as usize + 1)) as u32
}

pub struct Policy {
    pub net: Mlp,
    obs_dim: usize,
    goal_dim: usize,
    /// > 0: the network's last input is the horizon [`countdown`] gives.
    max_horizon: u32,
    ws: MlpWorkspace,
    kind: PolicyHead,
    head: TanhGaussian,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("policy has {expected} parameters, got {got}")]
pub struct ParamCountError {
    pub expected: usize,
    pub got: usize,
}

impl Policy {
    pub fn new(
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        rng: &mut impl Rng,
    ) -> Self {
        Self::with_head(
            obs_dim,
            goal_dim,
            act_dim,
            hidden,
            PolicyHead::TanhGaussian,
            rng,
        )
    }

    /// A policy with the given head (its network's last layer sized for it).
    pub fn with_head(
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        kind: PolicyHead,
        rng: &mut impl Rng,
    ) -> Self {
        Self::with_horizon(obs_dim, goal_dim, act_dim, hidden, kind, 0, rng)
    }

    /// A policy on (s, g, tau) when `max_horizon > 0` (TDM), else on (s, g).
    pub fn with_horizon(
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        kind: PolicyHead,
        max_horizon: u32,
        rng: &mut impl Rng,
    ) -> Self {
        let horizon_inputs = usize::from(max_horizon > 0);
        let mut sizes = policy_sizes(obs_dim, goal_dim + horizon_inputs, act_dim, hidden);
        *sizes.last_mut().expect("sizes end with the output") = kind.outputs(act_dim);
        let net = Mlp::new(&sizes, rng);
        let ws = net.workspace(1);
        Self {
            kind,
            net,
            obs_dim,
            goal_dim,
            max_horizon,
            ws,
            head: TanhGaussian::new(act_dim, 1),
        }
    }

    /// The largest horizon the policy reads (0: none).
    pub fn max_horizon(&self) -> u32 {
        self.max_horizon
    }

    pub fn param_count(&self) -> usize {
        self.net.params.len()
    }

    /// Replaces the parameters (a received weight broadcast).
    pub fn load_flat(&mut self, params: &[f32]) -> Result<(), ParamCountError> {
        if params.len() != self.net.params.len() {
            return Err(ParamCountError {
                expected: self.net.params.len(),
                got: params.len(),
            });
        }
        self.net.params.copy_from_slice(params);
        Ok(())
    }

    /// Writes an action for (obs, goal) at step `step` of the episode into `action`: a
    /// sample, or tanh(mean) (`step` sets a TDM policy's horizon through [`countdown`];
    /// others ignore it).
    pub fn act(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        step: usize,
        deterministic: bool,
        rng: &mut impl Rng,
        action: &mut [f32],
    ) {
        let tau = countdown(self.max_horizon, step);
        self.act_with_horizon(obs, goal, tau, deterministic, rng, action)
    }

    /// [`Self::act`] with the horizon tau given (a TDM policy following a planned subgoal);
    /// a policy without a horizon input ignores it.
    pub fn act_with_horizon(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        tau: u32,
        deterministic: bool,
        rng: &mut impl Rng,
        action: &mut [f32],
    ) {
        debug_assert_eq!(obs.len(), self.obs_dim);
        debug_assert_eq!(goal.len(), self.goal_dim);
        let tau = [tau as f32];
        let horizon_inputs = usize::from(self.max_horizon > 0);
        concat_rows(
            self.ws.input_mut(),
            &[
                (obs, self.obs_dim),
                (goal, self.goal_dim),
                (&tau[..horizon_inputs], horizon_inputs),
            ],
        );
        self.net.forward(&mut self.ws);
        match self.kind {
            PolicyHead::TanhGaussian => {
                if deterministic {
                    self.head.deterministic(self.ws.output());
                } else {
                    self.head.sample(self.ws.output(), rng);
                }
                action.copy_from_slice(self.head.action.as_slice());
            }
            PolicyHead::Deterministic { noise_std } => {
                for (a, &u) in action.iter_mut().zip(self.ws.output().as_slice()) {
                    let noise = if deterministic {
                        0.0
                    } else {
                        noise_std * rng.sample::<f32, _>(rand_distr::StandardNormal)
                    };
                    *a = (u.tanh() + noise).clamp(-1.0, 1.0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::tests::rng;

    #[test]
    fn actions_are_bounded_and_deterministic_mode_repeats() {
        let mut rng = rng();
        let mut p = Policy::new(2, 2, 2, &[8, 8], &mut rng);
        let mut a = [0.0; 2];
        let mut b = [0.0; 2];
        p.act(&[1.0, 2.0], &[0.0, 0.0], 0, true, &mut rng, &mut a);
        p.act(&[1.0, 2.0], &[0.0, 0.0], 0, true, &mut rng, &mut b);
        assert_eq!(a, b);
        for _ in 0..100 {
            p.act(&[1.0, 2.0], &[0.0, 0.0], 0, false, &mut rng, &mut a);
            assert!(a.iter().all(|v| v.abs() <= 1.0));
        }
        assert_eq!(
            p.load_flat(&[0.0; 3]),
            Err(ParamCountError {
                expected: p.param_count(),
                got: 3
            })
        );
    }

    #[test]
    fn a_deterministic_head_acts_tanh_of_the_output_and_explores_around_it() {
        let mut rng = rng();
        let head = PolicyHead::Deterministic { noise_std: 0.1 };
        let mut p = Policy::with_head(2, 2, 3, &[8], head, &mut rng);
        assert_eq!(p.net.outputs(), 3);
        let (obs, goal) = ([0.5, -1.0], [1.0, 2.0]);
        let mut ws = p.net.workspace(1);
        concat_rows(ws.input_mut(), &[(&obs, 2), (&goal, 2)]);
        p.net.forward(&mut ws);
        let expected: Vec<f32> = ws.output().iter().map(|u| u.tanh()).collect();
        let mut a = [0.0; 3];
        p.act(&obs, &goal, 0, true, &mut rng, &mut a);
        assert_eq!(a.to_vec(), expected);
        let (mut sum, n) = ([0.0f64; 3], 2000);
        for _ in 0..n {
            p.act(&obs, &goal, 0, false, &mut rng, &mut a);
            assert!(a.iter().all(|v| v.abs() <= 1.0));
            for (s, &v) in sum.iter_mut().zip(&a) {
                *s += f64::from(v);
            }
        }
        for (k, s) in sum.iter().enumerate() {
            let mean = s / n as f64;
            // Clipping at +-1 biases the mean a little where tanh(u) is near the bound.
            assert!(
                (mean - f64::from(expected[k])).abs() < 0.02,
                "{k}: {mean} vs {}",
                expected[k]
            );
        }
    }

    #[test]
    fn the_horizon_counts_down_from_its_maximum_and_wraps() {
        let taus: Vec<u32> = (0..7).map(|t| countdown(2, t)).collect();
        assert_eq!(taus, [2, 1, 0, 2, 1, 0, 2]);
        assert_eq!(countdown(0, 5), 0);
    }

    #[test]
    fn a_horizon_policy_reads_the_countdown_as_its_last_input() {
        let mut rng = rng();
        let head = PolicyHead::Deterministic { noise_std: 0.0 };
        let mut p = Policy::with_horizon(2, 2, 2, &[8], head, 3, &mut rng);
        assert_eq!(p.net.inputs(), 5);
        let (obs, goal) = ([0.5, -1.0], [1.0, 2.0]);
        let mut ws = p.net.workspace(1);
        let mut a = [0.0; 2];
        for (step, tau) in [(0, 3.0), (1, 2.0), (4, 3.0), (7, 0.0)] {
            concat_rows(ws.input_mut(), &[(&obs, 2), (&goal, 2), (&[tau], 1)]);
            p.net.forward(&mut ws);
            let expected: Vec<f32> = ws.output().iter().map(|u| u.tanh()).collect();
            p.act(&obs, &goal, step, true, &mut rng, &mut a);
            assert_eq!(a.to_vec(), expected, "step {step}");
        }
    }
}

//! The goal-conditioned Gaussian policy pi(a | s, g) as the actors run it: one MLP on
//! concat(s, g) with a tanh-Gaussian head, evaluated one observation at a time.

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

pub struct Policy {
    pub net: Mlp,
    obs_dim: usize,
    goal_dim: usize,
    ws: MlpWorkspace,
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
        let net = Mlp::new(&policy_sizes(obs_dim, goal_dim, act_dim, hidden), rng);
        let ws = net.workspace(1);
        Self {
            net,
            obs_dim,
            goal_dim,
            ws,
            head: TanhGaussian::new(act_dim, 1),
        }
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

    /// Writes an action for (obs, goal) into `action`: a sample, or tanh(mean).
    pub fn act(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        deterministic: bool,
        rng: &mut impl Rng,
        action: &mut [f32],
    ) {
        debug_assert_eq!(obs.len(), self.obs_dim);
        debug_assert_eq!(goal.len(), self.goal_dim);
        concat_rows(
            self.ws.input_mut(),
            &[(obs, self.obs_dim), (goal, self.goal_dim)],
        );
        self.net.forward(&mut self.ws);
        if deterministic {
            self.head.deterministic(self.ws.output());
        } else {
            self.head.sample(self.ws.output(), rng);
        }
        action.copy_from_slice(self.head.action.as_slice());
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
        p.act(&[1.0, 2.0], &[0.0, 0.0], true, &mut rng, &mut a);
        p.act(&[1.0, 2.0], &[0.0, 0.0], true, &mut rng, &mut b);
        assert_eq!(a, b);
        for _ in 0..100 {
            p.act(&[1.0, 2.0], &[0.0, 0.0], false, &mut rng, &mut a);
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
}

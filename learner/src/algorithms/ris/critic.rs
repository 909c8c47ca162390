//! The RIS critic step (paper §3.1, Eq. 1): the twin critics regress onto a Bellman target
//! without an entropy term (the policy's regulariser is the KL to the subgoal prior, which
//! lives in the actor loss alone):
//!
//!   y = r + gamma (1 - done) min_i Qtarg_i(s', a', g),  a' ~ pi(.|s', g)
//!   L_Q = 0.5 sum_i mean_b (Q_i(s, a, g) - y)^2

use super::{Buffers, Ris};
use crate::twin::EntropyTerm;
use wire::layout::BatchView;

impl Ris {
    /// One Adam step of both critics, then their targets' Polyak step. Returns (L_Q, mean Q).
    pub(super) fn critic_step(&mut self, batch: &BatchView, buf: &mut Buffers) -> (f32, f32) {
        self.critic.bellman_target(
            &mut buf.target_twin,
            (&self.policy, &mut buf.policy_ws, &mut buf.head),
            &mut self.rng,
            batch,
            self.config.gamma,
            EntropyTerm::None,
            &mut buf.y,
        );
        self.critic.regress(
            &mut buf.twin,
            batch.obs,
            batch.action,
            batch.goal,
            &buf.y,
            Some(self.config.tau),
        )
    }
}

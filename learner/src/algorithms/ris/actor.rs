//! The RIS actor loss (paper §3.3, Eq. 9; estimates Eqs. 18-19, appendix B): a reparameterised sample u ~ N(mean, std),
//! a = tanh(u), and
//!
//!   L_pi = mean_b(alpha (log N(u; mean, std) - log prior(u)) - min_i Q_i(s, a, g))
//!
//! with the prior of `prior.rs`. The KL is the one-sample estimate mean_b(log pi - log prior).

use super::{Buffers, Ris};
use nets::concat_rows;
use wire::layout::BatchView;

impl Ris {
    /// Actor loss at the noise in `buf.head.noise`, its gradient left in `policy_grads`.
    /// With `draw_subgoals` the prior's subgoals are drawn afresh; otherwise the ones of the
    /// last call are reused (finite-difference tests hold them fixed). Returns (L_pi, KL).
    pub(super) fn actor_loss_and_grad(
        &mut self,
        batch: &BatchView,
        buf: &mut Buffers,
        draw_subgoals: bool,
    ) -> (f32, f32) {
        let d = self.dim;
        let b = buf.batch;
        let inv_b = 1.0 / b as f32;
        let alpha = self.config.alpha;
        concat_rows(
            buf.policy_ws.input_mut(),
            &[(batch.obs, d), (batch.goal, d)],
        );
        self.policy.forward(&mut buf.policy_ws);
        buf.head.sample_with_current_noise(buf.policy_ws.output());

        // - alpha log prior(u), without gradient to the prior's networks.
        buf.d_u.fill(0.0);
        self.log_prior_and_grad(batch, buf, draw_subgoals);

        // alpha log N(u; mean, std): d/du = -eps/std, d/dmean|u = eps/std,
        // d/dlog_std|u = eps^2 - 1.
        buf.head.pre_tanh_log_prob(&mut buf.log_pi);
        nets::kernels::gaussian_log_density_partials(
            (buf.head.noise.as_slice(), buf.head.std.as_slice()),
            alpha * inv_b,
            (
                buf.d_u.as_mut_slice(),
                buf.d_mean.as_mut_slice(),
                buf.d_log_std.as_mut_slice(),
            ),
        );

        // - min_i Q_i(s, tanh(u), g): gradient to the action through the smaller critic.
        let q_min_sum = self.critic.min_q_action_grad(
            &mut buf.twin,
            batch.obs,
            buf.head.action.as_slice(),
            batch.goal,
            -inv_b,
        );
        nets::kernels::add_tanh_backward(
            buf.d_u.as_mut_slice(),
            buf.twin.d_action.as_slice(),
            buf.head.action.as_slice(),
        );
        buf.head
            .backward_partials(&buf.d_u, &buf.d_mean, &buf.d_log_std, &mut buf.d_policy_out);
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
}

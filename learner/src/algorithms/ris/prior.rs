//! The action prior of the RIS actor loss (paper §3.3, Eq. 8 and appendix B, Eq. 18) and its ablations
//! (Figure 5), one function each. Densities live in pre-tanh space u, where the tanh
//! Jacobians of policy and prior cancel in the KL:
//!
//!   subgoals (RIS): s_g^i ~ pi_H(.|s, g), i = 1..I,
//!                   log prior(u) = log((1/I) sum_i N(u; mean'(s, s_g^i), std'(s, s_g^i)) + eps)
//!   oracle:         s_g^i ~ Laplace(shortest-path midpoint of (s, g), oracle_scale)
//!   ema_policy:     one component, pi'(.|s, g) itself (no subgoals)
//!   uniform:        a ~ U[-1, 1]^A seen in u-space
//!
//! with pi' the EMA of the policy. Each fills `buf.log_prior` and adds d(-alpha/B log
//! prior)/du into `buf.d_u`.

use super::{log_add_exp, row, set_column, Buffers, Ris};
use config::algorithms::ris::RisPrior;
use nets::{concat_rows, kernels};
use wire::layout::BatchView;

/// One thread's part of the mixture: its columns of log_prior and d_u, its scratch l and
/// `terms`.
type MixturePart<'a> = (&'a mut [f32], &'a mut [f32], &'a mut [f32], &'a mut [f32]);

/// Fills `buf.subgoals` (I columns per batch column, column i B + j).
type SubgoalSource = fn(&mut Ris, &BatchView, &mut Buffers);

impl Ris {
    /// The configured prior's log-density at the actor's u (`buf.head.u`) and its gradient.
    /// With `draw` its subgoals (and the EMA policy's components at them) are drawn afresh;
    /// otherwise the last call's are reused (finite-difference tests hold them fixed).
    pub(super) fn log_prior_and_grad(&mut self, batch: &BatchView, buf: &mut Buffers, draw: bool) {
        let n_sub = self.config.n_subgoals as usize;
        match self.config.prior {
            RisPrior::Subgoals => self.ema_mixture(batch, buf, draw, n_sub, Self::policy_subgoals),
            RisPrior::Oracle => self.ema_mixture(batch, buf, draw, n_sub, Self::oracle_subgoals),
            RisPrior::EmaPolicy => self.ema_mixture(batch, buf, draw, 1, Self::goal_as_subgoal),
            RisPrior::Uniform => self.uniform_prior(buf),
        }
    }

    /// I subgoals per (s, g) from pi_H.
    fn policy_subgoals(&mut self, batch: &BatchView, buf: &mut Buffers) {
        let d = self.dim;
        concat_rows(buf.high_ws.input_mut(), &[(batch.obs, d), (batch.goal, d)]);
        self.high.forward(&mut buf.high_ws);
        buf.laplace.set(buf.high_ws.output());
        let n_sub = self.config.n_subgoals as usize;
        buf.laplace
            .sample_into(n_sub, &mut self.rng, &mut buf.subgoals);
    }

    /// I draws per column from a Laplace of scale `oracle_scale` around the shortest-path
    /// midpoint between s and g (g itself when no path joins them, e.g. a state rounded
    /// into a wall cell).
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

    /// The goal itself in every subgoal column: the prior is pi'(.|s, g).
    fn goal_as_subgoal(&mut self, batch: &BatchView, buf: &mut Buffers) {
        let d = self.dim;
        for c in 0..buf.subgoals.ncols() {
            let j = c % buf.batch;
            set_column(&mut buf.subgoals, c, row(batch.goal, j, d));
        }
    }

    /// A mixture of `components` EMA-policy Gaussians pi'(.|s, s_g^i) at the subgoals of
    /// `source`, without gradient to pi' or the subgoals.
    fn ema_mixture(
        &mut self,
        batch: &BatchView,
        buf: &mut Buffers,
        draw: bool,
        components: usize,
        source: SubgoalSource,
    ) {
        if draw {
            source(self, batch, buf);
            let ws = &mut buf.prior_ws;
            ws.prefix_input_mut()
                .as_mut_slice()
                .copy_from_slice(batch.obs);
            // The subgoals are the input: lent to the workspace for the pass rather than
            // copied (I x B columns), and taken back (a forward-only pass keeps no input).
            std::mem::swap(ws.input_mut(), &mut buf.subgoals);
            self.prior.forward(ws);
            std::mem::swap(ws.input_mut(), &mut buf.subgoals);
            buf.prior_head.set_params(buf.prior_ws.output());
        }
        let (a, b) = (self.act_dim, buf.batch);
        let (alpha, prior_eps) = (self.config.alpha, self.config.prior_eps);
        let ph = &buf.prior_head;
        let (mean, std, log_std) = (ph.mean.as_slice(), ph.std.as_slice(), ph.log_std.as_slice());
        let u = buf.head.u.as_slice();
        let coeff = alpha * (1.0 / b as f32);
        // The columns split over the threads; each part writes its columns of log_prior and
        // d_u, and uses its share of two scratch buffers: l (I values per column) and `terms`
        // (one component's a x cols elementwise terms).
        let (parts, cols) = nets::parallel::split_with(b, 32);
        let mut work: [MixturePart; nets::parallel::MAX_SPLIT] = Default::default();
        let pieces = buf
            .log_prior
            .chunks_mut(cols)
            .zip(buf.d_u.as_mut_slice().chunks_mut(cols * a))
            .zip(buf.component_log_p.chunks_mut(cols * components))
            .zip(buf.mixture_terms.chunks_mut(cols * a));
        for (k, (((lp, du), l), terms)) in pieces.enumerate() {
            work[k] = (lp, du, l, terms);
        }
        nets::parallel::for_each_mut(&mut work[..parts], |part, (log_prior, d_u, l, terms)| {
            let (j0, n) = (part * cols, log_prior.len());
            let u = &u[j0 * a..(j0 + n) * a];
            // Component i's parameters at the part's columns: the prior's columns i B + j.
            let at = |i: usize| (i * b + j0) * a..(i * b + j0 + n) * a;
            // l_ij = log N(u_j; mean'_c, std'_c) of component i at the prior's column c.
            for i in 0..components {
                let e = at(i);
                let params = (&mean[e.clone()], &std[e.clone()], &log_std[e]);
                kernels::gaussian_log_terms(u, params, &mut terms[..n * a]);
                for (jj, col) in terms[..n * a].chunks_exact(a).enumerate() {
                    let sum = col.iter().fold(0.0, |s, t| s + t);
                    l[jj * components + i] = sum - a as f32 * kernels::HALF_LN_2PI;
                }
            }
            // log prior(u_j) = log((1/m) sum_i exp(l_ij) + eps), by log-sum-exp around the
            // largest term; d/du_j = -sum_i r_ij g_ij with r_ij = exp(l_ij) / (sum_i exp(l_ij)
            // + m eps) and g_ij = (u_j - mean'_c) / std'_c^2. l_ij is replaced by r_ij.
            for (lp, l) in log_prior.iter_mut().zip(l.chunks_exact_mut(components)) {
                let max = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let sum: f32 = l.iter().map(|&l_ij| kernels::exp(l_ij - max)).sum();
                let floor = (components as f32 * prior_eps).ln() - max;
                // log(sum exp(l) + m eps) - log m, computed around the largest term.
                let log_total = max + log_add_exp(sum.ln(), floor);
                *lp = log_total - (components as f32).ln();
                for l_ij in l.iter_mut() {
                    *l_ij = kernels::exp(*l_ij - log_total);
                }
            }
            // The KL term is alpha * mean_j(log pi - log prior): d/du_j of -log prior, summed
            // over the components in order.
            for i in 0..components {
                let scale = &mut terms[..n];
                for (c, r) in scale.iter_mut().zip(l.chunks_exact(components)) {
                    *c = coeff * r[i];
                }
                let e = at(i);
                let params = (&mean[e.clone()], &std[e]);
                kernels::add_scaled_gaussian_scores(d_u, u, params, &terms[..n], a);
            }
        });
    }

    /// a ~ U[-1, 1]^A seen in u-space: log p(u) = sum_k [-ln 2 + ln(1 - tanh(u_k)^2)].
    fn uniform_prior(&self, buf: &mut Buffers) {
        let (a, b) = (self.act_dim, buf.batch);
        let (alpha, inv_b) = (self.config.alpha, 1.0 / b as f32);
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

//! The high-level policy pi_H(s_g | s, g) (RIS paper §3.2 and appendix B) and the values it is trained on:
//!
//!   V(x, y) = min_i Q_i(x, tanh(mean_pi(x, y)), y)
//!   C(s_g | s, g) = max(|clip(V(s, s_g), -100, 0)|, |clip(V(s_g, g), -100, 0)|)   (Eq. 3; clip from appendix B)
//!   adv = baseline - C(s_g),  w = softmax_b(adv / lambda)
//!   L_H = -mean_b(w_b log pi_H(s_g,b | s_b, g_b)),  s_g = the replay's stored states  (Eq. 7; softmax weights from appendix B)
//!
//! The baseline defaults to C at the mean of pi_H (the reference code); `baseline =
//! "expectation"` uses the paper's E_{pi_H}[C] with I samples. The "no implicit
//! regularisation" ablation (Figure 5) minimises C directly instead.

use super::{row, Buffers, Ris, ValueBuffers};
use config::algorithms::ris::{RisBaseline, RisHighLevel};
use nets::concat_rows;
use wire::layout::BatchView;

impl ValueBuffers {
    /// Pair k = `pair(k)` = (x_k, y_k), each of `d` values, for every column k: into `x`,
    /// `y` and the policy's input [x; y], the columns split over the threads.
    fn set_pairs<'a>(&mut self, d: usize, pair: impl Fn(usize) -> (&'a [f32], &'a [f32]) + Sync) {
        let n = self.x.ncols();
        let (parts, cols) = nets::parallel::split_with(n, 64);
        let mut work: [(&mut [f32], &mut [f32], &mut [f32]); nets::parallel::MAX_SPLIT] =
            Default::default();
        let pieces = self
            .x
            .as_mut_slice()
            .chunks_mut(cols * d)
            .zip(self.y.as_mut_slice().chunks_mut(cols * d))
            .zip(
                self.policy_ws
                    .input_mut()
                    .as_mut_slice()
                    .chunks_mut(cols * 2 * d),
            );
        for (w, ((x, y), xy)) in work.iter_mut().zip(pieces) {
            *w = (x, y, xy);
        }
        nets::parallel::for_each_mut(&mut work[..parts], |part, (x, y, xy)| {
            let columns = x.chunks_exact_mut(d).zip(y.chunks_exact_mut(d));
            for (i, ((x, y), xy)) in columns.zip(xy.chunks_exact_mut(2 * d)).enumerate() {
                let (xk, yk) = pair(part * cols + i);
                x.copy_from_slice(xk);
                y.copy_from_slice(yk);
                xy[..d].copy_from_slice(xk);
                xy[d..].copy_from_slice(yk);
            }
        });
    }
}

/// C uses values clipped to [-100, 0] (about the horizon of the RIS tasks).
const VALUE_CLIP: f32 = 100.0;

/// C(s_g | s, g) from V(s, s_g) and V(s_g, g).
fn subgoal_cost(v1: f32, v2: f32) -> f32 {
    v1.clamp(-VALUE_CLIP, 0.0)
        .abs()
        .max(v2.clamp(-VALUE_CLIP, 0.0).abs())
}

impl Ris {
    /// V(x_k, y_k) for every pair k of [`ValueBuffers::set_pairs`] into `vb.v` (the
    /// workspaces keep the activations, for a backward pass when they were made for one).
    pub(super) fn values(&self, vb: &mut ValueBuffers) {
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

    /// `high_grads` = the gradient of L_H in pi_H's parameters, from `buf.d_high_out`.
    fn high_backward(&mut self, buf: &mut Buffers) {
        self.high.backward(
            &mut buf.high_ws,
            &buf.d_high_out,
            Some(&mut self.high_grads),
            false,
        );
    }

    /// One step of pi_H by the configured rule. Returns its loss.
    pub(super) fn high_level_step(&mut self, batch: &BatchView, buf: &mut Buffers) -> f32 {
        match self.config.high_level {
            RisHighLevel::AdvantageWeighted => self.advantage_weighted_step(batch, buf),
            RisHighLevel::MinimiseCost => self.minimise_cost_step(batch, buf),
        }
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
        let candidates = buf.candidates.as_slice();
        let points = buf.baseline_points.as_slice();
        let vb = &mut buf.values;
        vb.set_pairs(d, |c| {
            let j = c % b;
            match c / b {
                0 => (row(batch.obs, j, d), row(candidates, j, d)),
                1 => (row(candidates, j, d), row(batch.goal, j, d)),
                n if n < 2 + k => (row(batch.obs, j, d), row(points, c - 2 * b, d)),
                _ => (row(points, c - (2 + k) * b, d), row(batch.goal, j, d)),
            }
        });
        self.values(vb);
        let v = &vb.v;
        for j in 0..b {
            buf.cost[j] = subgoal_cost(v[j], v[b + j]);
            // Baseline per (s, g): C at the mean of pi_H, or its mean over k samples of pi_H.
            buf.baseline[j] = (0..k)
                .map(|s| subgoal_cost(v[2 * b + s * b + j], v[2 * b + k * b + s * b + j]))
                .sum::<f32>()
                / k as f32;
        }
        advantage_weights(
            &buf.cost,
            &buf.baseline,
            self.config.lambda,
            &mut buf.weights,
        );
        // L_H = -(1/B) sum_b w_b log pi_H(s_g,b): coefficient of each log-likelihood -w_b / B.
        buf.laplace.log_prob(&buf.candidates, &mut buf.log_p);
        let loss = -buf
            .log_p
            .iter()
            .zip(&buf.weights)
            .map(|(l, w)| l * w)
            .sum::<f32>()
            / b as f32;
        for (c, w) in buf.log_p_coeff.iter_mut().zip(&buf.weights) {
            *c = -*w / b as f32;
        }
        buf.laplace
            .log_prob_backward(&buf.candidates, &buf.log_p_coeff, &mut buf.d_high_out);
        self.high_backward(buf);
        self.high_opt.step(&mut self.high.params, &self.high_grads);
        loss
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
    pub(super) fn minimise_cost_grad(
        &mut self,
        batch: &BatchView,
        buf: &mut Buffers,
        draw: bool,
    ) -> f32 {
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
        let vb = &mut db.values;
        vb.set_pairs(d, |c| {
            if c < b {
                (row(batch.obs, c, d), row(sg, c, d))
            } else {
                (row(sg, c - b, d), row(batch.goal, c - b, d))
            }
        });
        self.values(vb);
        // C = max(|clip(v1)|, |clip(v2)|): the gradient goes to the larger term, where
        // d|clip(v)|/dv = -1 inside (-100, 0) and 0 where clipped.
        let v = &vb.v;
        let mut loss = 0.0;
        db.d_v.fill(0.0);
        for j in 0..b {
            let (c1, c2) = (
                v[j].clamp(-VALUE_CLIP, 0.0).abs(),
                v[b + j].clamp(-VALUE_CLIP, 0.0).abs(),
            );
            loss += c1.max(c2) / b as f32;
            let k = if c1 >= c2 { j } else { b + j };
            let inside = v[k] > -VALUE_CLIP && v[k] < 0.0;
            db.d_v[k] = if inside { -1.0 / b as f32 } else { 0.0 };
        }
        // Back through the critics to [x; a; y], and through a = tanh(mean(x, y)).
        self.critic.min_input_grad(&mut vb.twin, &db.d_v);
        let dq = &vb.twin.d_input;
        db.d_policy_out.fill(0.0);
        for c in 0..2 * b {
            for k in 0..a {
                let t = vb.head.action[(k, c)];
                db.d_policy_out[(k, c)] = dq[(d + k, c)] * (1.0 - t * t);
            }
        }
        self.policy
            .backward(&mut vb.policy_ws, &db.d_policy_out, None, true);
        let dp = vb.policy_ws.input_grad();
        // s_g is y of the first pair and x of the second.
        for j in 0..b {
            for i in 0..d {
                db.d_subgoal[(i, j)] =
                    dq[(d + a + i, j)] + dp[(d + i, j)] + dq[(i, b + j)] + dp[(i, b + j)];
            }
        }
        buf.laplace
            .sample_backward(&buf.candidates, &db.d_subgoal, &mut buf.d_high_out);
        self.high_backward(buf);
        loss
    }
}

/// The high-level policy's weights w = softmax_b((baseline_b - cost_b) / lambda) into
/// `weights`. They sum to 1 and favour cheap candidates.
pub fn advantage_weights(cost: &[f32], baseline: &[f32], lambda: f32, weights: &mut [f32]) {
    for ((w, c), base) in weights.iter_mut().zip(cost).zip(baseline) {
        *w = (*base - c) / lambda;
    }
    softmax_in_place(weights);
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

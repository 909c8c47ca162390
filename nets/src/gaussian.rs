//! The tanh-squashed diagonal Gaussian policy head (SAC / RIS: RIS paper §3.4 and appendix B).
//!
//! The policy network outputs `2A x B`: rows `0..A` the mean, rows `A..2A` the log-std,
//! clamped to [-20, 2] (zero gradient outside, as `torch.clamp`). Sampling is
//! reparameterised, `u = mean + std * eps`, `a = tanh(u)`, and
//! `log pi(a) = sum_i [log N(u_i; mean_i, std_i) - log(1 - a_i^2 + 1e-6)]`.

use crate::kernels;
use nalgebra::DMatrix;
use rand::Rng;

pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;
const TANH_EPS: f32 = 1e-6;

/// Sample buffers of the head for one batch size (reused across steps).
#[derive(Debug, Clone)]
pub struct TanhGaussian {
    act_dim: usize,
    pub noise: DMatrix<f32>,
    pub mean: DMatrix<f32>,
    pub log_std: DMatrix<f32>,
    pub std: DMatrix<f32>,
    /// Pre-tanh sample.
    pub u: DMatrix<f32>,
    /// Action, tanh(u).
    pub action: DMatrix<f32>,
    /// Per-sample log-probability of `action`.
    pub log_prob: Vec<f32>,
    /// 1 where the raw log-std was inside the clamp range (gradient passes), else 0.
    clamp_mask: DMatrix<f32>,
    /// Each element's term of `log_prob` (scratch of the sampler).
    log_terms: DMatrix<f32>,
}

impl TanhGaussian {
    pub fn new(act_dim: usize, batch: usize) -> Self {
        let z = || DMatrix::zeros(act_dim, batch);
        Self {
            act_dim,
            noise: z(),
            mean: z(),
            log_std: z(),
            std: z(),
            u: z(),
            action: z(),
            log_prob: vec![0.0; batch],
            clamp_mask: z(),
            log_terms: z(),
        }
    }

    pub fn batch(&self) -> usize {
        self.log_prob.len()
    }

    /// Draws fresh noise and samples from the distribution the network output describes.
    pub fn sample(&mut self, net_out: &DMatrix<f32>, rng: &mut impl Rng) {
        self.draw_noise(rng);
        self.sample_with_current_noise(net_out);
    }

    /// Draws fresh standard-normal noise for the next [`Self::sample_with_current_noise`]:
    /// one 32-bit word of `rng` per value ([`kernels::standard_normal`]).
    pub fn draw_noise(&mut self, rng: &mut impl Rng) {
        const CHUNK: usize = 1024;
        let mut bits = [0u32; CHUNK];
        for chunk in self.noise.as_mut_slice().chunks_mut(CHUNK) {
            let bits = &mut bits[..chunk.len()];
            rng.fill(bits);
            kernels::standard_normal(bits, chunk);
        }
    }

    /// The deterministic action tanh(mean); `log_prob` is that of u = mean.
    pub fn deterministic(&mut self, net_out: &DMatrix<f32>) {
        self.noise.fill(0.0);
        self.sample_with_current_noise(net_out);
    }

    /// Only `action = tanh(mean)`, for evaluating V(s, g) = Q(s, tanh(mean), g): the other
    /// fields keep their previous values.
    pub fn mean_action(&mut self, net_out: &DMatrix<f32>) {
        let a_dim = self.act_dim;
        assert_eq!(
            net_out.shape(),
            (2 * a_dim, self.batch()),
            "policy output shape"
        );
        // Split over the threads (V is evaluated on 2B + 2kB pairs: 1024 at batch 256 with
        // RIS's default baseline, k = 1).
        let (parts, cols) = crate::parallel::split_with(self.batch(), 256);
        let mut work: [(&[f32], &mut [f32]); crate::parallel::MAX_SPLIT] = Default::default();
        let pieces = (net_out.as_slice().chunks(cols * 2 * a_dim))
            .zip(self.action.as_mut_slice().chunks_mut(cols * a_dim));
        for (w, piece) in work.iter_mut().zip(pieces) {
            *w = piece;
        }
        crate::parallel::for_each_mut(&mut work[..parts], |_, (out, action)| {
            kernels::tanh_of_means(out, action, a_dim)
        });
    }

    /// Only the distribution parameters `mean`, `log_std` (clamped), `std` and the clamp
    /// mask, for using the Gaussians as densities (the RIS prior): no sample, action or
    /// log-probability.
    ///
    /// Many columns (the prior's I x B) split over the threads, elementwise: the same values
    /// with any thread count.
    pub fn set_params(&mut self, net_out: &DMatrix<f32>) {
        let a = self.act_dim;
        assert_eq!(
            net_out.shape(),
            (2 * a, self.batch()),
            "policy output shape"
        );
        type Part<'a> = (&'a [f32], [&'a mut [f32]; 4]);
        let (parts, cols) = crate::parallel::split_with(self.batch(), 1024);
        let mut work: [Part; crate::parallel::MAX_SPLIT] = Default::default();
        let pieces = net_out.as_slice().chunks(cols * 2 * a).zip(
            self.mean
                .as_mut_slice()
                .chunks_mut(cols * a)
                .zip(self.log_std.as_mut_slice().chunks_mut(cols * a))
                .zip(self.std.as_mut_slice().chunks_mut(cols * a))
                .zip(self.clamp_mask.as_mut_slice().chunks_mut(cols * a)),
        );
        for (k, (out, (((mean, log_std), std), mask))) in pieces.enumerate() {
            work[k] = (out, [mean, log_std, std, mask]);
        }
        crate::parallel::for_each_mut(
            &mut work[..parts],
            |_, (out, [mean, log_std, std, mask])| {
                let bounds = (LOG_STD_MIN, LOG_STD_MAX);
                kernels::location_scale_params(out, a, bounds, (mean, log_std, std), mask);
            },
        );
    }

    /// Samples with the noise already in [`Self::noise`].
    pub fn sample_with_current_noise(&mut self, net_out: &DMatrix<f32>) {
        let a_dim = self.act_dim;
        self.set_params(net_out);
        kernels::tanh_gaussian_sample(
            (
                self.mean.as_slice(),
                self.log_std.as_slice(),
                self.std.as_slice(),
            ),
            self.noise.as_slice(),
            TANH_EPS,
            self.u.as_mut_slice(),
            self.action.as_mut_slice(),
            self.log_terms.as_mut_slice(),
        );
        // Summed per sample in element order.
        kernels::column_sums(self.log_terms.as_slice(), a_dim, &mut self.log_prob);
    }

    /// Gradient of a loss w.r.t. the network output (`2A x B`, overwritten), given
    /// d loss / d action (`A x B`) and d loss / d log_prob (`B`), both along the
    /// reparameterised sample of the last call.
    pub fn backward(
        &self,
        d_action: &DMatrix<f32>,
        d_log_prob: &[f32],
        d_net_out: &mut DMatrix<f32>,
    ) {
        let a_dim = self.act_dim;
        let b = self.batch();
        assert_eq!(d_action.shape(), (a_dim, b), "d_action shape");
        assert_eq!(d_log_prob.len(), b, "d_log_prob length");
        assert_eq!(d_net_out.shape(), (2 * a_dim, b), "d_net_out shape");
        for j in 0..b {
            let dlp = d_log_prob[j];
            for i in 0..a_dim {
                let a = self.action[(i, j)];
                let one_minus = 1.0 - a * a;
                // d log pi / d u through the tanh correction: 2a(1-a^2) / (1-a^2+1e-6).
                let dlogp_du = 2.0 * a * one_minus / (one_minus + TANH_EPS);
                let du = d_action[(i, j)] * one_minus + dlp * dlogp_du;
                // With eps fixed, log N(u) = -eps^2/2 - log_std - c: d/dmean = 0, d/dlog_std = -1.
                let dlog_std = du * self.std[(i, j)] * self.noise[(i, j)] - dlp;
                d_net_out[(i, j)] = du;
                d_net_out[(a_dim + i, j)] = dlog_std * self.clamp_mask[(i, j)];
            }
        }
    }

    /// The general form of [`Self::backward`]: d loss / d output from the partial
    /// derivatives of a loss that depends on the sample `u` (`d_u`, through every path such
    /// as the action or a prior density) and directly on the distribution parameters with `u`
    /// held fixed (`d_mean_at_u`, `d_log_std_at_u`, e.g. from log N(u; mean, std)). All
    /// `A x B`; overwrites `d_net_out` (`2A x B`).
    pub fn backward_partials(
        &self,
        d_u: &DMatrix<f32>,
        d_mean_at_u: &DMatrix<f32>,
        d_log_std_at_u: &DMatrix<f32>,
        d_net_out: &mut DMatrix<f32>,
    ) {
        let a_dim = self.act_dim;
        let b = self.batch();
        for m in [d_u, d_mean_at_u, d_log_std_at_u] {
            assert_eq!(m.shape(), (a_dim, b), "partial derivative shape");
        }
        assert_eq!(d_net_out.shape(), (2 * a_dim, b), "d_net_out shape");
        // u = mean + std * eps: du/dmean = 1, du/dlog_std = std * eps.
        kernels::location_scale_grad(
            (
                d_u.as_slice(),
                d_mean_at_u.as_slice(),
                d_log_std_at_u.as_slice(),
            ),
            (
                self.std.as_slice(),
                self.noise.as_slice(),
                self.clamp_mask.as_slice(),
            ),
            a_dim,
            d_net_out.as_mut_slice(),
        );
    }

    /// Per-sample log N(u; mean, std) of the pre-tanh sample (no tanh correction), its
    /// terms summed in row order. Uses the sampler's scratch of per-element terms.
    pub fn pre_tanh_log_prob(&mut self, out: &mut [f32]) {
        assert_eq!(out.len(), self.batch(), "output length");
        let terms = self.log_terms.as_mut_slice();
        kernels::gaussian_noise_log_terms(self.noise.as_slice(), self.log_std.as_slice(), terms);
        kernels::column_sums(terms, self.act_dim, out);
    }

    /// Mean over the batch of -log pi (a one-sample entropy estimate).
    pub fn entropy_estimate(&self) -> f32 {
        -self.log_prob.iter().sum::<f32>() / self.batch() as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check, Tolerance};
    use crate::mlp::tests::{random_matrix, rng};

    /// Finite differences of `loss` (after sampling with the current noise) in each network
    /// output against `grad`.
    fn check_outputs(
        head: &mut TanhGaussian,
        out: &DMatrix<f32>,
        grad: &DMatrix<f32>,
        loss: impl Fn(&mut TanhGaussian) -> f64,
    ) {
        let tol = Tolerance {
            abs: 3e-3,
            rel: 1e-2,
        };
        let mut o = out.clone();
        let (rows, cols) = out.shape();
        check(o.as_mut_slice(), grad.as_slice(), 1e-3, tol, |o| {
            head.sample_with_current_noise(&DMatrix::from_column_slice(rows, cols, o));
            loss(head)
        })
        .unwrap_or_else(|m| panic!("network output {m}"));
    }

    #[test]
    fn log_prob_matches_the_change_of_variables_formula() {
        let mut rng = rng();
        let mut head = TanhGaussian::new(1, 1);
        let out = DMatrix::from_column_slice(2, 1, &[0.3, -0.7]);
        head.sample(&out, &mut rng);
        let (u, std) = (head.u[(0, 0)] as f64, (-0.7f64).exp());
        let normal =
            -0.5 * ((u - 0.3) / std).powi(2) - std.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
        let expected = normal - (1.0 - u.tanh().powi(2) + 1e-6).ln();
        assert!((head.log_prob[0] as f64 - expected).abs() < 1e-4);
    }

    #[test]
    fn backward_partials_reduces_to_backward_and_matches_finite_differences() {
        let mut rng = rng();
        let (a_dim, b) = (2, 3);
        let mut head = TanhGaussian::new(a_dim, b);
        let out = random_matrix(2 * a_dim, b, &mut rng) * 0.5;
        head.sample(&out, &mut rng);
        head.noise.apply(|e| *e = e.clamp(-1.5, 1.5));
        head.sample_with_current_noise(&out);
        // Loss = sum(R .* u) + sum_j c_j log N(u_j; mean_j, std_j): its partials are
        // d_u = R - c eps / std, d_mean|u = c eps / std, d_log_std|u = c (eps^2 - 1).
        let r = random_matrix(a_dim, b, &mut rng);
        let c = [0.7f32, -0.4, 1.1];
        let loss = |h: &mut TanhGaussian| -> f64 {
            let mut lp = vec![0.0; b];
            h.pre_tanh_log_prob(&mut lp);
            let lu: f64 =
                h.u.iter()
                    .zip(r.iter())
                    .map(|(u, r)| (*u as f64) * (*r as f64))
                    .sum();
            lu + lp
                .iter()
                .zip(&c)
                .map(|(l, c)| (*l as f64) * (*c as f64))
                .sum::<f64>()
        };
        let mut d_u = r.clone();
        let mut d_mean = DMatrix::zeros(a_dim, b);
        let mut d_ls = DMatrix::zeros(a_dim, b);
        for j in 0..b {
            for i in 0..a_dim {
                let e = head.noise[(i, j)];
                d_u[(i, j)] -= c[j] * e / head.std[(i, j)];
                d_mean[(i, j)] = c[j] * e / head.std[(i, j)];
                d_ls[(i, j)] = c[j] * (e * e - 1.0);
            }
        }
        let mut grad = DMatrix::zeros(2 * a_dim, b);
        head.backward_partials(&d_u, &d_mean, &d_ls, &mut grad);
        check_outputs(&mut head, &out, &grad, loss);
    }

    #[test]
    fn log_std_is_clamped() {
        let mut head = TanhGaussian::new(1, 2);
        let out = DMatrix::from_column_slice(2, 2, &[0.0, 50.0, 0.0, -50.0]);
        head.deterministic(&out);
        assert_eq!(head.log_std.as_slice(), &[LOG_STD_MAX, LOG_STD_MIN]);
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = rng();
        let (a_dim, b) = (3, 4);
        let mut head = TanhGaussian::new(a_dim, b);
        // Moderate |u| keeps 1 - tanh(u)^2 well resolved in f32 for the finite differences.
        let out = random_matrix(2 * a_dim, b, &mut rng) * 0.5;
        head.sample(&out, &mut rng);
        head.noise.apply(|e| *e = e.clamp(-1.5, 1.5));
        head.sample_with_current_noise(&out);
        let r = random_matrix(a_dim, b, &mut rng);
        let c: Vec<f32> = (0..b).map(|j| 0.3 + 0.2 * j as f32).collect();
        let loss = |h: &mut TanhGaussian| -> f64 {
            let la: f64 = h
                .action
                .iter()
                .zip(r.iter())
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum();
            la + h
                .log_prob
                .iter()
                .zip(&c)
                .map(|(l, c)| (*l as f64) * (*c as f64))
                .sum::<f64>()
        };
        let mut grad = DMatrix::zeros(2 * a_dim, b);
        head.backward(&r, &c, &mut grad);
        check_outputs(&mut head, &out, &grad, loss);
    }
}

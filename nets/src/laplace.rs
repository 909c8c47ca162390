//! The diagonal Laplace head of the high-level (subgoal) policy pi_H(s_g | s, g) of RIS
//! (RIS paper §3.4 and appendix B): the network outputs `2D x B`, rows `0..D` the location,
//! rows `D..2D` the log-scale, clamped to [-20, 2] (zero gradient outside).
//!
//!   log p(x) = sum_d [-ln 2 - log_scale_d - |x_d - loc_d| / scale_d]

use nalgebra::DMatrix;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub const LOG_SCALE_MIN: f32 = -20.0;
pub const LOG_SCALE_MAX: f32 = 2.0;

/// Location, clamped log-scale and scale of a batch of diagonal Laplace distributions.
#[derive(Debug, Clone)]
pub struct Laplace {
    dim: usize,
    pub loc: DMatrix<f32>,
    pub log_scale: DMatrix<f32>,
    pub scale: DMatrix<f32>,
    clamp_mask: DMatrix<f32>,
    /// Each element's term of `log_prob` (scratch).
    log_terms: DMatrix<f32>,
}

impl Laplace {
    pub fn new(dim: usize, batch: usize) -> Self {
        let z = || DMatrix::zeros(dim, batch);
        Self {
            dim,
            loc: z(),
            log_scale: z(),
            scale: z(),
            clamp_mask: z(),
            log_terms: z(),
        }
    }

    pub fn batch(&self) -> usize {
        self.loc.ncols()
    }

    /// Reads the distribution parameters from the network output.
    pub fn set(&mut self, net_out: &DMatrix<f32>) {
        let d = self.dim;
        assert_eq!(
            net_out.shape(),
            (2 * d, self.batch()),
            "high-level policy output shape"
        );
        // Same layout as the Gaussian head's (location rows, then raw log-scale rows).
        crate::kernels::location_scale_params(
            net_out.as_slice(),
            d,
            (LOG_SCALE_MIN, LOG_SCALE_MAX),
            (
                self.loc.as_mut_slice(),
                self.log_scale.as_mut_slice(),
                self.scale.as_mut_slice(),
            ),
            self.clamp_mask.as_mut_slice(),
        );
    }

    /// Log-density of column j of `x` under column j of the distribution, per column (its
    /// terms summed in row order).
    pub fn log_prob(&mut self, x: &DMatrix<f32>, out: &mut [f32]) {
        assert_eq!(x.shape(), self.loc.shape(), "log_prob input shape");
        assert_eq!(out.len(), self.batch(), "log_prob output length");
        let terms = self.log_terms.as_mut_slice();
        crate::kernels::laplace_log_terms(
            x.as_slice(),
            (
                self.loc.as_slice(),
                self.log_scale.as_slice(),
                self.scale.as_slice(),
            ),
            terms,
        );
        crate::kernels::column_sums(terms, self.dim, out);
    }

    /// Gradient of `sum_j c_j log p(x_j)` w.r.t. the network output (overwrites `d_net_out`).
    pub fn log_prob_backward(&self, x: &DMatrix<f32>, c: &[f32], d_net_out: &mut DMatrix<f32>) {
        let d = self.dim;
        assert_eq!(d_net_out.shape(), (2 * d, self.batch()), "d_net_out shape");
        assert_eq!(x.shape(), self.loc.shape(), "log_prob_backward input shape");
        assert_eq!(c.len(), self.batch(), "log_prob_backward coefficients");
        crate::kernels::laplace_log_prob_grad(
            x.as_slice(),
            (
                self.loc.as_slice(),
                self.scale.as_slice(),
                self.clamp_mask.as_slice(),
            ),
            c,
            d,
            d_net_out.as_mut_slice(),
        );
    }

    /// Gradient w.r.t. the network output (overwrites `d_net_out`) of a loss whose gradient
    /// w.r.t. reparameterised samples `x = loc + scale * n` (one per column, from
    /// [`Self::sample_into`] with 1 sample) is `d_x`: d/dloc = d_x, d/dlog_scale =
    /// d_x * (x - loc) (zero where the log-scale is clamped).
    pub fn sample_backward(
        &self,
        x: &DMatrix<f32>,
        d_x: &DMatrix<f32>,
        d_net_out: &mut DMatrix<f32>,
    ) {
        let d = self.dim;
        assert_eq!(x.shape(), self.loc.shape(), "sample shape");
        assert_eq!(d_x.shape(), self.loc.shape(), "sample gradient shape");
        assert_eq!(d_net_out.shape(), (2 * d, self.batch()), "d_net_out shape");
        for j in 0..self.batch() {
            for i in 0..d {
                let g = d_x[(i, j)];
                d_net_out[(i, j)] = g;
                d_net_out[(d + i, j)] =
                    g * (x[(i, j)] - self.loc[(i, j)]) * self.clamp_mask[(i, j)];
            }
        }
    }

    /// Writes `samples` draws per column into `out` (`dim x (samples * B)`, draw k of column j
    /// at column `k * B + j`): x = loc + scale * n with n standard Laplace from 32 random
    /// bits each ([`crate::kernels::standard_laplace`], vectorised: rand_distr's ziggurat
    /// for Exp(1), one call per element, was 4.6% of a RIS update).
    ///
    /// Long draws split over the threads ([`crate::parallel::split`]), each part reading its
    /// own stretch of the generator's stream (ChaCha's word position), so the values and the
    /// generator's position afterwards are those of one thread, whatever the thread count.
    pub fn sample_into(&self, samples: usize, rng: &mut ChaCha8Rng, out: &mut DMatrix<f32>) {
        const CHUNK: usize = 1024;
        let (b, d) = (self.batch(), self.dim);
        assert_eq!(out.shape(), (d, samples * b), "sample buffer shape");
        let total = out.len();
        // Parts of whole columns, for the shift and scale.
        let (parts, len) = crate::parallel::split(total);
        let len = len.div_ceil(d.max(1)) * d.max(1);
        let start = rng.get_word_pos();
        let mut work: [(&mut [f32], usize); crate::parallel::MAX_SPLIT] = Default::default();
        for (k, part) in out.as_mut_slice().chunks_mut(len).enumerate() {
            work[k] = (part, k * len);
        }
        let (loc, scale) = (self.loc.as_slice(), self.scale.as_slice());
        crate::parallel::for_each_mut(&mut work[..parts], |_, (part, first)| {
            let mut rng = rng.clone();
            // One 32-bit word per value.
            rng.set_word_pos(start + *first as u128);
            let mut bits = [0u32; CHUNK];
            for chunk in part.chunks_mut(CHUNK) {
                let bits = &mut bits[..chunk.len()];
                rng.fill(bits);
                crate::kernels::standard_laplace(bits, chunk);
            }
            crate::kernels::shift_and_scale_columns(part, loc, scale, d, *first / d.max(1));
        });
        rng.set_word_pos(start + total as u128);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check, Tolerance};
    use crate::mlp::tests::{random_matrix, rng};

    #[test]
    fn log_prob_matches_the_closed_form() {
        let mut l = Laplace::new(2, 1);
        l.set(&DMatrix::from_column_slice(4, 1, &[0.5, -1.0, 0.3, -0.2]));
        let x = DMatrix::from_column_slice(2, 1, &[1.0, 0.0]);
        let mut lp = [0.0];
        l.log_prob(&x, &mut lp);
        let one = |x: f64, m: f64, ls: f64| -(2.0f64).ln() - ls - (x - m).abs() / ls.exp();
        let expected = one(1.0, 0.5, 0.3) + one(0.0, -1.0, -0.2);
        assert!(
            (lp[0] as f64 - expected).abs() < 1e-5,
            "{} vs {expected}",
            lp[0]
        );
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = rng();
        let (d, b) = (3, 4);
        let out = random_matrix(2 * d, b, &mut rng);
        let x = random_matrix(d, b, &mut rng) * 2.0;
        let c: Vec<f32> = (0..b).map(|j| 0.5 - 0.3 * j as f32).collect();
        let mut l = Laplace::new(d, b);
        let loss = |l: &mut Laplace, o: &DMatrix<f32>| -> f64 {
            l.set(o);
            let mut lp = vec![0.0; b];
            l.log_prob(&x, &mut lp);
            lp.iter()
                .zip(&c)
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum()
        };
        loss(&mut l, &out);
        let mut grad = DMatrix::zeros(2 * d, b);
        l.log_prob_backward(&x, &c, &mut grad);
        let tol = Tolerance {
            abs: 2e-3,
            rel: 1e-2,
        };
        let mut o = out.clone();
        check(o.as_mut_slice(), grad.as_slice(), 1e-3, tol, |o| {
            loss(&mut l, &DMatrix::from_column_slice(2 * d, b, o))
        })
        .unwrap_or_else(|m| panic!("network output {m}"));
    }

    #[test]
    fn samples_have_the_right_location_and_scale() {
        let mut rng = rng();
        let mut l = Laplace::new(1, 1);
        l.set(&DMatrix::from_column_slice(2, 1, &[2.0, (0.5f32).ln()]));
        let n = 100_000;
        let mut s = DMatrix::zeros(1, n);
        l.sample_into(n, &mut rng, &mut s);
        let mut v: Vec<f32> = s.iter().copied().collect();
        v.sort_by(|a, b| a.total_cmp(b));
        let median = v[n / 2];
        // Mean absolute deviation of a Laplace is its scale.
        let mad = v.iter().map(|x| (x - 2.0).abs()).sum::<f32>() / n as f32;
        assert!((median - 2.0).abs() < 0.02, "median {median}");
        assert!((mad - 0.5).abs() < 0.01, "mean absolute deviation {mad}");
        // The tail: P(|x - loc| > 2 scale) = e^-2, and both sides equally often.
        let tail = v.iter().filter(|x| (*x - 2.0).abs() > 1.0).count() as f32 / n as f32;
        assert!((tail - (-2.0f32).exp()).abs() < 0.005, "tail mass {tail}");
        let above = v.iter().filter(|&&x| x > 2.0).count() as f32 / n as f32;
        assert!(
            (above - 0.5).abs() < 0.01,
            "fraction above the location {above}"
        );
    }
}

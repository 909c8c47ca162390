//! DisCo RL's goal distributions (thesis §5.1.2-5.1.3 and appendix E.1.4.2): a Gaussian
//! over states, omega = (mu, Sigma^-1), fitted from K example states, or conditioned on a
//! final state through a joint Gaussian fitted from (state, final state) pairs; its reward
//! is the log-likelihood without constants, r(s; omega) = -1/2 (s - mu)^T Sigma^-1 (s - mu)
//! (§5.1.2.2).
//!
//! Smoothing, in the appendix's order: i.i.d. Gaussian noise is added to the examples
//! (Table E.2: std 0.01 for Flat World), mu and Sigma are the maximum-likelihood estimates
//! (covariance normalised by K), Sigma's condition number is capped at 100 by adding c I,
//! it is inverted, the inverse is scaled so that its largest absolute entry is 1, and
//! entries below 0.25 in absolute value are set to 0. The conditional variant applies the
//! same post-processing to the conditional covariance of eq E.1.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::{Distribution, Normal};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DistributionError {
    #[error("{got} examples cannot fit a Gaussian: at least 2 are needed")]
    TooFewExamples { got: usize },
    #[error("example {index} has {got} values, expected {expected}")]
    Shape {
        index: usize,
        got: usize,
        expected: usize,
    },
    #[error("example {index} has a non-finite value")]
    NonFinite { index: usize },
    #[error("the final states' covariance is singular: the examples do not vary them")]
    Singular,
    #[error("the smoothing setting `{0}` is out of range")]
    Setting(&'static str),
}

/// How fitted covariances become the precisions rewards use (appendix E.1.4.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothing {
    /// Std of the Gaussian noise added to every example value before fitting.
    pub noise_std: f64,
    /// The largest condition number a covariance keeps (c I is added beyond it).
    pub max_condition: f64,
    /// After scaling the precision to a largest absolute entry of 1, entries below this in
    /// absolute value become 0.
    pub threshold: f64,
}

impl Smoothing {
    /// The thesis' values for Flat World (and Sawyer): noise 0.01, condition 100, 0.25.
    pub const THESIS: Smoothing = Smoothing {
        noise_std: 0.01,
        max_condition: 100.0,
        threshold: 0.25,
    };

    fn check(&self) -> Result<(), DistributionError> {
        if !(self.noise_std.is_finite() && self.noise_std >= 0.0) {
            return Err(DistributionError::Setting("noise_std"));
        }
        if !(self.max_condition.is_finite() && self.max_condition >= 1.0) {
            return Err(DistributionError::Setting("max_condition"));
        }
        if !(0.0..1.0).contains(&self.threshold) {
            return Err(DistributionError::Setting("threshold"));
        }
        Ok(())
    }
}

/// A goal distribution omega = (mu, Sigma^-1) over n-dimensional states.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalDistribution {
    pub mean: DVector<f64>,
    pub precision: DMatrix<f64>,
}

impl GoalDistribution {
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// r(s; omega) = -1/2 (s - mu)^T Sigma^-1 (s - mu).
    pub fn reward(&self, state: &[f32]) -> f64 {
        let d = DVector::from_iterator(
            self.dim(),
            state
                .iter()
                .zip(self.mean.iter())
                .map(|(&s, m)| f64::from(s) - m),
        );
        -0.5 * d.dot(&(&self.precision * &d))
    }

    /// The distribution as a goal vector: mu, then the precision's upper triangle row by
    /// row (n + n (n + 1) / 2 values).
    pub fn to_goal(&self) -> Vec<f32> {
        let n = self.dim();
        let mut g: Vec<f32> = self.mean.iter().map(|&m| m as f32).collect();
        for i in 0..n {
            for j in i..n {
                g.push(self.precision[(i, j)] as f32);
            }
        }
        g
    }

    /// Reads [`GoalDistribution::to_goal`]'s layout back; `None` when `goal` is not
    /// n + n (n + 1) / 2 long.
    pub fn from_goal(n: usize, goal: &[f32]) -> Option<Self> {
        if goal.len() != goal_len(n) {
            return None;
        }
        let mean = DVector::from_iterator(n, goal[..n].iter().map(|&v| f64::from(v)));
        let mut precision = DMatrix::zeros(n, n);
        let mut k = n;
        for i in 0..n {
            for j in i..n {
                precision[(i, j)] = f64::from(goal[k]);
                precision[(j, i)] = f64::from(goal[k]);
                k += 1;
            }
        }
        Some(Self { mean, precision })
    }
}

/// Length of the goal vector of a distribution over n-dimensional states.
pub const fn goal_len(n: usize) -> usize {
    n + n * (n + 1) / 2
}

/// Rows of `examples` as a K x n matrix, each value plus N(0, noise_std^2).
fn noisy_rows(
    examples: &[Vec<f32>],
    n: usize,
    noise_std: f64,
    rng: &mut impl Rng,
) -> Result<DMatrix<f64>, DistributionError> {
    if examples.len() < 2 {
        return Err(DistributionError::TooFewExamples {
            got: examples.len(),
        });
    }
    let noise = Normal::new(0.0, noise_std).map_err(|_| DistributionError::Setting("noise_std"))?;
    let mut x = DMatrix::zeros(examples.len(), n);
    for (index, e) in examples.iter().enumerate() {
        if e.len() != n {
            return Err(DistributionError::Shape {
                index,
                got: e.len(),
                expected: n,
            });
        }
        if e.iter().any(|v| !v.is_finite()) {
            return Err(DistributionError::NonFinite { index });
        }
        for (j, &v) in e.iter().enumerate() {
            let eps = if noise_std > 0.0 {
                noise.sample(rng)
            } else {
                0.0
            };
            x[(index, j)] = f64::from(v) + eps;
        }
    }
    Ok(x)
}

/// Maximum-likelihood mean and covariance (normalised by K) of the rows of `x`.
pub fn mean_and_covariance(x: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let k = x.nrows() as f64;
    let mean = x.row_mean().transpose();
    let mut centred = x.clone();
    for mut row in centred.row_iter_mut() {
        row -= mean.transpose();
    }
    let cov = centred.transpose() * &centred / k;
    (mean, cov)
}

/// The smoothed precision of a covariance: condition capped, inverted, scaled to a largest
/// absolute entry of 1, small entries zeroed.
pub fn smoothed_precision(cov: &DMatrix<f64>, smoothing: &Smoothing) -> DMatrix<f64> {
    let n = cov.nrows();
    let symmetric = (cov + cov.transpose()) * 0.5;
    let eig = symmetric.clone().symmetric_eigen();
    let (lo, hi) = eig
        .eigenvalues
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    // (hi + c) / (lo + c) = max_condition when the cap binds.
    let cap = smoothing.max_condition;
    let c = if hi > cap * lo {
        (hi - cap * lo) / (cap - 1.0).max(f64::MIN_POSITIVE)
    } else {
        0.0
    };
    let regularised = symmetric + DMatrix::identity(n, n) * c;
    // Inverted through the eigenbasis: the matrix is symmetric positive definite now.
    let eig = regularised.symmetric_eigen();
    let inv_values = eig.eigenvalues.map(|v| 1.0 / v.max(f64::MIN_POSITIVE));
    let mut precision =
        &eig.eigenvectors * DMatrix::from_diagonal(&inv_values) * eig.eigenvectors.transpose();
    let largest = precision.amax();
    if largest > 0.0 {
        precision /= largest;
    }
    precision.apply(|v| {
        if v.abs() < smoothing.threshold {
            *v = 0.0
        }
    });
    precision
}

/// DisCo's unconditional distribution from K example states in which the task is done
/// (eq 5.3 with the appendix's smoothing).
pub fn fit(
    examples: &[Vec<f32>],
    smoothing: &Smoothing,
    rng: &mut impl Rng,
) -> Result<GoalDistribution, DistributionError> {
    smoothing.check()?;
    let n = examples.first().map_or(0, Vec::len);
    let x = noisy_rows(examples, n, smoothing.noise_std, rng)?;
    let (mean, cov) = mean_and_covariance(&x);
    Ok(GoalDistribution {
        precision: smoothed_precision(&cov, smoothing),
        mean,
    })
}

/// A joint Gaussian over (s, s_f), fitted from pairs (eq 5.5), conditioned on a final state
/// by eq E.1.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionalGoal {
    mean_s: DVector<f64>,
    mean_f: DVector<f64>,
    /// Sigma_sf Sigma_ff^-1.
    gain: DMatrix<f64>,
    /// The conditional precision (smoothed), the same for every s_f.
    precision: DMatrix<f64>,
}

impl ConditionalGoal {
    /// Fits the joint from `pairs` of (state with the sub-task done, the final state).
    pub fn fit(
        pairs: &[(Vec<f32>, Vec<f32>)],
        smoothing: &Smoothing,
        rng: &mut impl Rng,
    ) -> Result<Self, DistributionError> {
        smoothing.check()?;
        let n = pairs.first().map_or(0, |p| p.0.len());
        let joined: Vec<Vec<f32>> = pairs
            .iter()
            .map(|(s, f)| s.iter().chain(f).copied().collect())
            .collect();
        let x = noisy_rows(&joined, 2 * n, smoothing.noise_std, rng)?;
        let (mean, cov) = mean_and_covariance(&x);
        Self::from_joint(&mean, &cov, n, smoothing)
    }

    /// Conditions a joint N(mean, cov) over (s, s_f), both n-dimensional.
    pub fn from_joint(
        mean: &DVector<f64>,
        cov: &DMatrix<f64>,
        n: usize,
        smoothing: &Smoothing,
    ) -> Result<Self, DistributionError> {
        let s_ss = cov.view((0, 0), (n, n));
        let s_sf = cov.view((0, n), (n, n));
        let s_ff = cov.view((n, n), (n, n)).clone_owned();
        let ff_inv = s_ff
            .cholesky()
            .ok_or(DistributionError::Singular)?
            .inverse();
        let gain = s_sf * ff_inv;
        let conditional = s_ss - &gain * s_sf.transpose();
        Ok(Self {
            mean_s: mean.rows(0, n).clone_owned(),
            mean_f: mean.rows(n, n).clone_owned(),
            precision: smoothed_precision(&conditional, smoothing),
            gain,
        })
    }

    /// h as an affine map, mu(s_f) = offset + gain s_f, and the (fixed) precision.
    pub fn affine(&self) -> (DVector<f64>, &DMatrix<f64>, &DMatrix<f64>) {
        (
            &self.mean_s - &self.gain * &self.mean_f,
            &self.gain,
            &self.precision,
        )
    }

    /// omega = h(s_f): mean mu_s + Sigma_sf Sigma_ff^-1 (s_f - mu_f) and the smoothed
    /// inverse of Sigma_ss - Sigma_sf Sigma_ff^-1 Sigma_fs (eq E.1).
    pub fn given(&self, final_state: &[f32]) -> GoalDistribution {
        let f =
            DVector::from_iterator(self.mean_f.len(), final_state.iter().map(|&v| f64::from(v)));
        GoalDistribution {
            mean: &self.mean_s + &self.gain * (f - &self.mean_f),
            precision: self.precision.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EnvRng;
    use rand::SeedableRng;

    const EXACT: Smoothing = Smoothing {
        noise_std: 0.0,
        max_condition: 1e12,
        threshold: 0.0,
    };

    #[test]
    fn the_fit_is_the_sample_mean_and_the_k_normalised_covariance() {
        let examples = vec![vec![1.0, 2.0], vec![3.0, 2.0], vec![2.0, 5.0]];
        let x = noisy_rows(&examples, 2, 0.0, &mut EnvRng::seed_from_u64(0)).unwrap();
        let (mean, cov) = mean_and_covariance(&x);
        assert_eq!(mean.as_slice(), &[2.0, 3.0]);
        // By hand: deviations (-1, -1), (1, -1), (0, 2).
        let expected = [[2.0 / 3.0, 0.0], [0.0, 2.0]];
        for i in 0..2 {
            for j in 0..2 {
                assert!((cov[(i, j)] - expected[i][j]).abs() < 1e-12, "{cov}");
            }
        }
    }

    #[test]
    fn smoothing_caps_the_condition_inverts_scales_and_thresholds() {
        // diag(1, 1e-4): condition 1e4 > 100, so c = (1 - 100e-4) / 99 = 0.01 and the
        // covariance becomes diag(1.01, 0.0101); its inverse diag(0.990, 99.0) scaled by
        // 1/99.0 is diag(0.0100, 1), and 0.0100 < 0.25 becomes 0.
        let cov = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1e-4]));
        let p = smoothed_precision(&cov, &Smoothing::THESIS);
        assert_eq!(p[(0, 0)], 0.0);
        assert!((p[(1, 1)] - 1.0).abs() < 1e-12);
        let unthresholded = smoothed_precision(
            &cov,
            &Smoothing {
                threshold: 0.0,
                ..Smoothing::THESIS
            },
        );
        assert!(
            (unthresholded[(0, 0)] - 0.0101 / 1.01).abs() < 1e-12,
            "{unthresholded}"
        );
        // Below the cap nothing is added: the inverse of [[2, 1], [1, 2]] is
        // [[2, -1], [-1, 2]] / 3, scaled to [[1, -0.5], [-0.5, 1]].
        let cov = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 2.0]);
        let p = smoothed_precision(&cov, &Smoothing::THESIS);
        let expected = [1.0, -0.5, -0.5, 1.0];
        for (got, want) in p.iter().zip(expected) {
            assert!((got - want).abs() < 1e-12, "{p}");
        }
    }

    #[test]
    fn the_reward_is_minus_half_the_mahalanobis_distance_and_goals_round_trip() {
        let d = GoalDistribution {
            mean: DVector::from_vec(vec![1.0, -1.0]),
            precision: DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]),
        };
        // s - mu = (1, 2): d^T P d = 2 + 2 * 0.5 * 2 + 4 = 8.
        assert!((d.reward(&[2.0, 1.0]) + 4.0).abs() < 1e-12);
        assert_eq!(d.reward(&[1.0, -1.0]), 0.0);
        let g = d.to_goal();
        assert_eq!(g, vec![1.0, -1.0, 2.0, 0.5, 1.0]);
        assert_eq!(goal_len(2), 5);
        assert_eq!(GoalDistribution::from_goal(2, &g), Some(d));
        assert_eq!(GoalDistribution::from_goal(2, &g[..4]), None);
    }

    #[test]
    fn conditioning_matches_the_joint_precisions_closed_form() {
        // A joint over (s, s_f) in 2 + 2 dimensions, Sigma = A A^T + I.
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                1.0, 0.2, 0.0, 0.5, 0.3, 1.0, 0.4, 0.0, 0.0, 0.6, 1.0, 0.2, 0.7, 0.0, 0.1, 1.0,
            ],
        );
        let cov = &a * a.transpose() + DMatrix::identity(4, 4);
        let mean = DVector::from_vec(vec![0.5, -1.0, 2.0, 0.0]);
        let c = ConditionalGoal::from_joint(&mean, &cov, 2, &EXACT).unwrap();
        let f = [1.5f32, -0.5];
        let got = c.given(&f);
        // Through the joint precision Lambda = Sigma^-1: the conditional precision is
        // Lambda_ss and the mean mu_s - Lambda_ss^-1 Lambda_sf (s_f - mu_f).
        let lambda = cov.clone().try_inverse().unwrap();
        let l_ss = lambda.view((0, 0), (2, 2)).clone_owned();
        let l_sf = lambda.view((0, 2), (2, 2)).clone_owned();
        let df = DVector::from_vec(vec![1.5 - 2.0, -0.5 - 0.0]);
        let mean_s = DVector::from_vec(vec![0.5, -1.0]);
        let expected_mean = mean_s - l_ss.clone().try_inverse().unwrap() * l_sf * df;
        assert!(
            (&got.mean - &expected_mean).amax() < 1e-10,
            "{} vs {}",
            got.mean,
            expected_mean
        );
        // EXACT smoothing still scales the precision to a largest entry of 1.
        let expected_precision = &l_ss / l_ss.amax();
        assert!((&got.precision - expected_precision).amax() < 1e-10);
    }

    #[test]
    fn fitting_from_examples_recovers_what_varies_and_refuses_bad_sets() {
        // Examples where coordinate 0 is pinned at 3 and coordinate 1 is free: the precision
        // must weigh coordinate 0 only (coordinate 1's entry falls under the threshold).
        let mut rng = EnvRng::seed_from_u64(4);
        let examples: Vec<Vec<f32>> = (0..30)
            .map(|_| vec![3.0, rng.random_range(-4.0..4.0)])
            .collect();
        let d = fit(&examples, &Smoothing::THESIS, &mut rng).unwrap();
        assert!((d.mean[0] - 3.0).abs() < 0.01);
        assert_eq!(d.precision[(0, 0)], 1.0);
        assert_eq!(d.precision[(1, 1)], 0.0);
        assert_eq!(d.precision[(0, 1)], 0.0);
        assert!(d.reward(&[3.0, -3.5]) > d.reward(&[2.0, 0.0]));
        assert_eq!(
            fit(&examples[..1], &Smoothing::THESIS, &mut rng),
            Err(DistributionError::TooFewExamples { got: 1 })
        );
        let mut bad = examples.clone();
        bad[3] = vec![1.0];
        assert!(matches!(
            fit(&bad, &Smoothing::THESIS, &mut rng),
            Err(DistributionError::Shape { index: 3, .. })
        ));
        bad[3] = vec![f32::NAN, 0.0];
        assert_eq!(
            fit(&bad, &Smoothing::THESIS, &mut rng),
            Err(DistributionError::NonFinite { index: 3 })
        );
        let pairs: Vec<(Vec<f32>, Vec<f32>)> = examples
            .iter()
            .map(|e| (e.clone(), vec![0.0, 0.0]))
            .collect();
        let exact = Smoothing {
            noise_std: 0.0,
            ..Smoothing::THESIS
        };
        assert_eq!(
            ConditionalGoal::fit(&pairs, &exact, &mut rng),
            Err(DistributionError::Singular)
        );
    }
}

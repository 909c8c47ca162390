//! Central finite differences against a hand-written backward pass: the one checker the
//! gradient tests of this crate and of the learner share.
//!
//! For each parameter x_i the check evaluates the loss at x_i + eps and x_i - eps (the other
//! parameters untouched), restores x_i bit for bit, and requires
//!
//!   |fd_i - g_i| < tol.abs + tol.rel * |fd_i|,   fd_i = (f(x_i + eps) - f(x_i - eps)) / (2 eps)
//!
//! with g_i the backward pass's gradient. The loss is f64 (sum in f64 where the network is
//! f32), so the differences of two nearby losses keep their digits.

use std::fmt;

/// A finite difference `fd` and a gradient `g` agree when `|fd - g| < abs + rel * |fd|`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    pub abs: f64,
    pub rel: f64,
}

/// The first entry where the finite difference and the gradient disagree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    pub index: usize,
    pub finite_difference: f64,
    pub analytic: f64,
    pub tol: Tolerance,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "entry {}: finite difference {} vs backward {} (allowed {} + {} |fd|)",
            self.index, self.finite_difference, self.analytic, self.tol.abs, self.tol.rel
        )
    }
}

impl std::error::Error for Mismatch {}

/// Checks `analytic` against central differences of `loss` in the parameters that `params`
/// picks out of `state` (e.g. `|m: &mut Mlp| &mut m.params[..]`), so the loss can read the
/// very object that holds them. Every entry is perturbed, the loss evaluated, and the entry
/// restored before the next. Returns the number of entries checked (`analytic.len()`), or the
/// first mismatch.
pub fn check_in<T: ?Sized>(
    state: &mut T,
    params: impl Fn(&mut T) -> &mut [f32],
    analytic: &[f32],
    eps: f32,
    tol: Tolerance,
    mut loss: impl FnMut(&mut T) -> f64,
) -> Result<usize, Mismatch> {
    assert_eq!(
        params(state).len(),
        analytic.len(),
        "gradcheck: one gradient entry per parameter"
    );
    for (i, &g) in analytic.iter().enumerate() {
        let orig = params(state)[i];
        params(state)[i] = orig + eps;
        let up = loss(state);
        params(state)[i] = orig - eps;
        let down = loss(state);
        params(state)[i] = orig;
        let fd = (up - down) / (2.0 * eps as f64);
        let g = g as f64;
        // False when either side is NaN.
        let agree = (fd - g).abs() < tol.abs + tol.rel * fd.abs();
        if !agree {
            return Err(Mismatch {
                index: i,
                finite_difference: fd,
                analytic: g,
                tol,
            });
        }
    }
    Ok(analytic.len())
}

/// [`check_in`] for a free-standing parameter slice: `loss` gets the perturbed values.
pub fn check(
    params: &mut [f32],
    analytic: &[f32],
    eps: f32,
    tol: Tolerance,
    mut loss: impl FnMut(&[f32]) -> f64,
) -> Result<usize, Mismatch> {
    check_in(params, |p| p, analytic, eps, tol, |p| loss(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOL: Tolerance = Tolerance {
        abs: 1e-4,
        rel: 1e-3,
    };

    fn cubic(x: &[f32]) -> f64 {
        x.iter().map(|&v| (v as f64).powi(3)).sum()
    }

    #[test]
    fn accepts_the_right_gradient_and_restores_the_parameters() {
        let x0 = [0.5f32, -1.25, 2.0];
        let mut x = x0;
        let grad: Vec<f32> = x.iter().map(|v| 3.0 * v * v).collect();
        assert_eq!(check(&mut x, &grad, 1e-3, TOL, cubic), Ok(3));
        assert_eq!(x, x0);
    }

    #[test]
    fn reports_the_first_wrong_entry() {
        let mut x = [0.5f32, -1.25, 2.0];
        let mut grad: Vec<f32> = x.iter().map(|v| 3.0 * v * v).collect();
        grad[1] *= 1.01;
        grad[2] = 0.0;
        let m = check(&mut x, &grad, 1e-3, TOL, cubic).unwrap_err();
        assert_eq!(m.index, 1);
        assert!((m.finite_difference - 3.0 * 1.5625).abs() < 1e-3);
        assert_eq!(m.analytic, grad[1] as f64);
        let nan = check(&mut x, &[0.75, 4.6875, 12.0], 1e-3, TOL, |_| f64::NAN);
        assert_eq!(nan.unwrap_err().index, 0);
    }

    #[test]
    fn perturbs_parameters_inside_the_state_the_loss_reads() {
        struct Quadratic {
            scale: f64,
            w: Vec<f32>,
        }
        let mut q = Quadratic {
            scale: 2.0,
            w: vec![1.0, -3.0],
        };
        // Loss scale * sum w^2: gradient 2 scale w.
        let grad = [4.0f32, -12.0];
        let n = check_in(
            &mut q,
            |q| &mut q.w[..],
            &grad,
            1e-3,
            TOL,
            |q| q.scale * q.w.iter().map(|&v| (v as f64).powi(2)).sum::<f64>(),
        );
        assert_eq!(n, Ok(2));
        assert_eq!(q.w, vec![1.0, -3.0]);
    }
}

use super::*;
use crate::gradcheck::{check_in, Tolerance};
use rand::SeedableRng;

fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
    rand_chacha::ChaCha8Rng::seed_from_u64(seed)
}

#[test]
fn training_gradients_match_finite_differences() {
    let mut r = rng(1);
    let vae = Vae::new(3, &[6, 5], 2, 0.7, 0.5, 1e-3, &mut r);
    let b = 4;
    let mut t = VaeTrainer::new(vae, b, 1e-3);
    for x in t.input_mut().iter_mut() {
        *x = r.random_range(-1.0..1.0);
    }
    for e in t.eps.iter_mut() {
        *e = r.sample(StandardNormal);
    }
    t.loss_and_gradients();
    let (enc_g, dec_g) = (t.encoder_grads.clone(), t.decoder_grads.clone());
    let tol = Tolerance {
        abs: 3e-3,
        rel: 2e-2,
    };
    let loss = |t: &mut VaeTrainer| t.loss_and_gradients().loss as f64;
    check_in(
        &mut t,
        |t| &mut t.vae.encoder.params[..],
        &enc_g,
        1e-3,
        tol,
        loss,
    )
    .unwrap_or_else(|m| panic!("encoder param {m}"));
    check_in(
        &mut t,
        |t| &mut t.vae.decoder.params[..],
        &dec_g,
        1e-3,
        tol,
        loss,
    )
    .unwrap_or_else(|m| panic!("decoder param {m}"));
}

/// A linear-Gaussian VAE: x = W z + b + N(0, s^2 I) with W's columns orthogonal, so the
/// exact posterior is diagonal and log p(x) = log N(x; b, W W^T + s^2 I) is analytic.
fn linear_gaussian(exact_posterior: bool) -> (Vae, nalgebra::DMatrix<f64>, Vec<f64>) {
    let (d, l, s) = (3usize, 2usize, 0.4f32);
    let mut vae = Vae::new(d, &[], l, 1.0, s, 1e-4, &mut rng(2));
    // W (d x l) with orthogonal columns of norms 1.5 and 0.8, b = (0.3, -0.2, 0.1).
    let w = nalgebra::DMatrix::from_column_slice(3, 2, &[1.5, 0.0, 0.0, 0.0, 0.8, 0.0]);
    let rot = nalgebra::Rotation3::from_euler_angles(0.3, -0.5, 0.9);
    let w = nalgebra::DMatrix::from_iterator(3, 2, (rot.matrix() * w).iter().copied());
    let b = [0.3f32, -0.2, 0.1];
    // Decoder: a single linear layer, column-major W then b.
    vae.decoder.params[..6].copy_from_slice(w.as_slice());
    vae.decoder.params[6..9].copy_from_slice(&b);
    // Exact posterior: M = I + W^T W / s^2 (diagonal), mean = M^-1 W^T (x - b) / s^2.
    let s2 = s * s;
    let m_inv: Vec<f32> = (0..l)
        .map(|k| 1.0 / (1.0 + w.column(k).norm_squared() / s2))
        .collect();
    let mut a = nalgebra::DMatrix::<f32>::zeros(2 * l, d);
    for k in 0..l {
        for j in 0..d {
            a[(k, j)] = m_inv[k] * w[(j, k)] / s2;
        }
    }
    let mut bias = vec![0.0f32; 2 * l];
    for k in 0..l {
        bias[k] = -(0..d).map(|j| a[(k, j)] * b[j]).sum::<f32>();
        // log var = log(min_var) + |raw|.
        bias[l + k] = m_inv[k].ln() - vae.min_log_var;
    }
    if !exact_posterior {
        // A posterior 10% off in mean and 1.5x too wide: the estimate is then biased for
        // small N but consistent.
        for v in a.iter_mut().take(l) {
            *v *= 0.9;
        }
        for b in bias.iter_mut().skip(l) {
            *b += 1.5f32.ln();
        }
    }
    vae.encoder.params[..2 * l * d].copy_from_slice(a.as_slice());
    vae.encoder.params[2 * l * d..].copy_from_slice(&bias);
    let w64 = w.cast::<f64>();
    let cov = &w64 * w64.transpose() + nalgebra::DMatrix::<f64>::identity(d, d) * s2 as f64;
    (vae, cov, b.iter().map(|&v| v as f64).collect())
}

fn exact_log_density(cov: &nalgebra::DMatrix<f64>, mean: &[f64], x: &[f32]) -> f64 {
    let d = mean.len();
    let diff = nalgebra::DVector::from_iterator(d, (0..d).map(|j| x[j] as f64 - mean[j]));
    let chol = cov.clone().cholesky().unwrap();
    let sol = chol.solve(&diff);
    let log_det = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    -0.5 * (diff.dot(&sol) + log_det + d as f64 * (2.0 * std::f64::consts::PI).ln())
}

fn estimates(vae: &Vae, n: usize, estimator: LikelihoodEstimator, xs: &[f32]) -> Vec<f32> {
    let mut ws = vae.density_workspace(xs.len() / 3, n);
    let mut out = vec![0.0; xs.len() / 3];
    vae.log_likelihood(&mut ws, xs, estimator, &mut rng(3), &mut out);
    out
}

fn test_states() -> Vec<f32> {
    let mut r = rng(4);
    (0..3 * 64).map(|_| r.random_range(-2.0..2.0)).collect()
}

#[test]
fn importance_sampled_likelihood_matches_a_linear_gaussian_vae() {
    let xs = test_states();
    // With the exact posterior every importance weight equals p(x): any N is exact, up to
    // f32 rounding (tolerance 1e-3 nats).
    let (vae, cov, mean) = linear_gaussian(true);
    let est = estimates(&vae, 10, LikelihoodEstimator::LogSumExp, &xs);
    for (c, e) in est.iter().enumerate() {
        let exact = exact_log_density(&cov, &mean, &xs[3 * c..3 * c + 3]);
        assert!(
            (*e as f64 - exact).abs() < 1e-3,
            "state {c}: {e} vs {exact}"
        );
    }
    // With an inexact posterior, N = 10 stays within 0.2 nats on average (its Jensen gap;
    // measured 0.11) and within 1 nat everywhere (measured 0.53); the mean-log-weight variant lies below it everywhere (it is
    // the ELBO, the log-sum-exp estimate's lower bound sample for sample).
    let (vae, cov, mean) = linear_gaussian(false);
    let lse = estimates(&vae, 10, LikelihoodEstimator::LogSumExp, &xs);
    let elbo = estimates(&vae, 10, LikelihoodEstimator::MeanLogWeight, &xs);
    let mut gap = 0.0;
    for c in 0..lse.len() {
        let exact = exact_log_density(&cov, &mean, &xs[3 * c..3 * c + 3]);
        let err = lse[c] as f64 - exact;
        assert!(err.abs() < 1.0, "state {c}: {} vs {exact}", lse[c]);
        assert!(
            elbo[c] <= lse[c] + 1e-5,
            "state {c}: {} > {}",
            elbo[c],
            lse[c]
        );
        gap += err.abs() / lse.len() as f64;
    }
    assert!(gap < 0.2, "mean error {gap}");
    // More latents close the gap: the estimator is consistent.
    let many = estimates(&vae, 2000, LikelihoodEstimator::LogSumExp, &xs);
    let gap_many: f64 = (0..many.len())
        .map(|c| (many[c] as f64 - exact_log_density(&cov, &mean, &xs[3 * c..3 * c + 3])).abs())
        .sum::<f64>()
        / many.len() as f64;
    assert!(
        gap_many < gap / 3.0 && gap_many < 0.05,
        "{gap_many} vs {gap}"
    );
}

#[test]
fn training_fits_a_two_cluster_density() {
    // 90% of the data near (-1, 0), 10% near (1, 0): after training, the rare cluster's
    // density is lower, and both beat a point far from the data.
    let mut r = rng(5);
    let mut t = VaeTrainer::new(Vae::new(2, &[32, 32], 2, 1.0, 0.1, 1e-3, &mut r), 64, 3e-3);
    let mut first = None;
    let mut last = 0.0;
    for step in 0..1500 {
        for c in 0..64 {
            let center = if r.random::<f32>() < 0.9 { -1.0 } else { 1.0 };
            t.input_mut()[(0, c)] = center + 0.05 * r.sample::<f32, _>(StandardNormal);
            t.input_mut()[(1, c)] = 0.05 * r.sample::<f32, _>(StandardNormal);
        }
        let loss = t.step(&mut r).loss;
        assert!(loss.is_finite());
        if step < 50 {
            first = Some(first.unwrap_or(0.0) + loss / 50.0);
        }
        if step >= 1450 {
            last += loss / 50.0;
        }
    }
    assert!(last < first.unwrap() - 1.0, "loss {first:?} -> {last}");
    let xs = [-1.0, 0.0, 1.0, 0.0, 0.0, 1.5];
    let est = estimates_2d(&t.vae, &xs);
    assert!(est[0] > est[1] && est[1] > est[2], "{est:?}");
}

fn estimates_2d(vae: &Vae, xs: &[f32]) -> Vec<f32> {
    let mut ws = vae.density_workspace(xs.len() / 2, 64);
    let mut out = vec![0.0; xs.len() / 2];
    vae.log_likelihood(
        &mut ws,
        xs,
        LikelihoodEstimator::LogSumExp,
        &mut rng(6),
        &mut out,
    );
    out
}

#[test]
fn a_failed_trainer_import_changes_nothing() {
    let trainer = |seed| {
        let vae = Vae::new(3, &[6, 5], 2, 0.7, 0.5, 1e-3, &mut rng(seed));
        VaeTrainer::new(vae, 4, 1e-3)
    };
    let export = |t: &VaeTrainer| {
        let mut out = Tensors::default();
        t.export("vae", &mut out);
        out
    };
    let mut target = trainer(1);
    target.encoder_adam.step(
        &mut vec![0.0; target.encoder_grads.len()],
        &target.encoder_grads,
    );
    let before = export(&target);
    let other = export(&trainer(2));
    // Each part in turn is missing: the earlier parts would import, the error must undo them.
    for missing in ["vae.decoder.0.", "vae.encoder.adam.m", "vae.decoder.adam.v"] {
        let mut partial = Tensors::default();
        for (name, shape, data) in other.iter().filter(|(n, _, _)| !n.starts_with(missing)) {
            partial.insert(name.into(), shape.to_vec(), data.to_vec());
        }
        partial.metadata = other.metadata.clone();
        assert!(target.import("vae", &partial).is_err(), "{missing}");
        assert_eq!(export(&target), before, "{missing}");
    }
    target.import("vae", &other).unwrap();
    assert_eq!(export(&target), other);
}

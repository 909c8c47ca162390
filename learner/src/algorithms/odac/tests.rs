use super::*;
use crate::algorithms::test_batches::{self, forward};
use config::SacConfig;
use nets::gradcheck::{check_in, Tolerance};
use nets::TanhGaussian;
use rand::Rng as _;
use wire::layout::BatchLayout;

const DIMS: EnvDims = EnvDims {
    obs: 2,
    goal: 2,
    act: 2,
};

fn layout(b: u32) -> BatchLayout {
    BatchLayout {
        achieved: true,
        ..test_batches::layout(b, 0)
    }
}

/// Random transitions whose next achieved goal lies within 0.5 of the achieved one, and
/// whose goal is the achieved one for every fourth transition and within 0.1 of it for the
/// next but one (where the likelihood is high enough for the discount to fall below its
/// cap).
fn random_batch(b: u32, rng: &mut Rng) -> Vec<f32> {
    let mut data = test_batches::random_batch(layout(b), 0.3, rng);
    let v = layout(b).split_mut(&mut data).unwrap();
    for k in 0..b as usize {
        for j in 0..2 {
            let i = 2 * k + j;
            v.next_achieved[i] = v.achieved[i] + rng.random_range(-0.5..0.5);
            match k % 4 {
                0 => v.goal[i] = v.achieved[i],
                2 => v.goal[i] = v.achieved[i] + rng.random_range(-0.1..0.1),
                _ => {}
            }
        }
    }
    data
}

fn odac(config: OdacConfig, seed: u64) -> Odac {
    Odac::new(config, SacConfig::default(), DIMS, &[16, 16], seed)
}

/// log p(x | s, a) written out from the densities' textbook forms, in f64.
fn reference_log_p(o: &Odac, batch: &BatchView, x: &[f32]) -> Vec<f64> {
    let b = batch.reward.len();
    let c = &o.config;
    let out = o
        .model
        .net
        .as_ref()
        .map(|net| forward(net, &[(batch.obs, 2), (batch.action, 2)], b));
    (0..b)
        .map(|k| {
            (0..2)
                .map(|j| {
                    let (xj, s) = (
                        f64::from(x[2 * k + j]),
                        f64::from(batch.achieved[2 * k + j]),
                    );
                    match c.model {
                        OdacModel::Gaussian => {
                            let o = out.as_ref().unwrap();
                            let mu = s + o[4 * k + j].tanh();
                            let sigma = (f64::from(c.max_log_std) * o[4 * k + 2 + j].tanh()).exp();
                            let density = (-(xj - mu).powi(2) / (2.0 * sigma * sigma)).exp()
                                / (sigma * (2.0 * std::f64::consts::PI).sqrt());
                            density.ln()
                        }
                        OdacModel::Laplace => {
                            let o = out.as_ref().unwrap();
                            let b = f64::from(c.laplace_scale);
                            let mu = s + o[2 * k + j];
                            ((-(xj - mu).abs() / b).exp() / (2.0 * b)).ln()
                        }
                        OdacModel::Fixed => {
                            let b = f64::from(c.fixed_scale);
                            ((-(xj - s).abs() / b).exp() / (2.0 * b)).ln()
                        }
                    }
                })
                .sum()
        })
        .collect()
}

/// The thesis' target (eqs 2.15, 2.19, 2.22) per transition and the critic loss
/// 0.5 sum_i mean_b (Q_i - y)^2, from the networks' outputs; the next action is drawn as
/// the update will draw it. Also returns the mean q0.
fn reference_target_and_loss(o: &Odac, batch: &BatchView) -> (Vec<f64>, f64, f64) {
    let b = batch.reward.len();
    let sac = &o.sac;
    let mut rng = sac.rng.clone();
    let u = forward(&sac.policy, &[(batch.next_obs, 2), (batch.goal, 2)], b);
    let u: Vec<f32> = u.iter().map(|&v| v as f32).collect();
    let mut head = TanhGaussian::new(2, b);
    head.sample(&DMatrix::from_column_slice(4, b, &u), &mut rng);
    let next_a = head.action.as_slice().to_vec();
    let q_next: Vec<Vec<f64>> = sac
        .critic
        .targets
        .iter()
        .map(|net| {
            forward(
                net,
                &[(batch.next_obs, 2), (&next_a, 2), (batch.goal, 2)],
                b,
            )
        })
        .collect();
    let log_p = reference_log_p(o, batch, batch.goal);
    let prior = f64::from(o.config.prior_continue);
    let alpha = f64::from(sac.alpha());
    let (mut y, mut discount) = (Vec::new(), 0.0);
    for k in 0..b {
        let q = q_next[0][k].min(q_next[1][k]);
        let l = log_p[k] / f64::from(o.reward_scale.value);
        let q0 = if o.config.fixed_discount {
            prior
        } else {
            let a = q - l + (prior / (1.0 - prior)).ln();
            (a.exp() / (1.0 + a.exp())).min(prior)
        };
        let kl = if o.config.fixed_discount {
            0.0
        } else {
            q0 * (q0 / prior).ln() + (1.0 - q0) * ((1.0 - q0) / (1.0 - prior)).ln()
        };
        let r = (1.0 - q0) * l - kl;
        y.push(r + q0 * (q - alpha * f64::from(head.log_prob[k])));
        discount += q0 / b as f64;
    }
    let mut loss = 0.0;
    for net in &sac.critic.nets {
        let q = forward(
            net,
            &[(batch.obs, 2), (batch.action, 2), (batch.goal, 2)],
            b,
        );
        loss += (0..b).map(|k| 0.5 * (q[k] - y[k]).powi(2)).sum::<f64>() / b as f64;
    }
    (y, loss, discount)
}

#[test]
fn reported_loss_and_discount_match_the_thesis_equations_written_out() {
    for (model, fixed_discount) in [
        (OdacModel::Gaussian, false),
        (OdacModel::Laplace, false),
        (OdacModel::Fixed, false),
        (OdacModel::Gaussian, true),
    ] {
        let config = OdacConfig {
            model,
            fixed_discount,
            laplace_scale: 0.5,
            fixed_scale: 0.01,
            ..OdacConfig::default()
        };
        let mut o = odac(config, 3);
        let mut rng = Rng::seed_from_u64(5);
        // Some updates first, so that C, the critics and the model have moved.
        for _ in 0..20 {
            let data = random_batch(32, &mut rng);
            o.update(&layout(32).split(&data).unwrap());
        }
        assert!(o.reward_scale.value != 1.0);
        let data = random_batch(32, &mut rng);
        let batch = layout(32).split(&data).unwrap();
        let (_, loss, discount) = reference_target_and_loss(&o, &batch);
        let s = o.update(&batch);
        let (got_loss, got_discount) = (s.get("critic_loss").unwrap(), s.get("discount").unwrap());
        let label = format!("{model:?} fixed_discount={fixed_discount}");
        assert!(
            (f64::from(got_loss) - loss).abs() < 1e-4 * loss.max(1.0),
            "{label}: loss {got_loss} vs {loss}"
        );
        assert!(
            (f64::from(got_discount) - discount).abs() < 1e-5,
            "{label}: discount {got_discount} vs {discount}"
        );
        if fixed_discount {
            assert!((got_discount - 0.99).abs() < 1e-6);
        } else {
            // Goals near the mean are likely enough to pull q0 below its cap.
            assert!(got_discount < 0.9899, "{label}: {got_discount}");
        }
    }
}

#[test]
fn one_transitions_target_matches_the_thesis_equations_written_out() {
    // Across the capped and uncapped regimes of q0.
    for (l, q_next, alpha_log_pi) in [
        (0.5, -1.0, -0.2),
        (3.0, -0.5, 0.1),
        (-2.0, -4.0, 0.3),
        (8.0, 1.0, 0.0),
        (-0.3, -0.3, -0.1),
    ] {
        let prior: f64 = 0.99;
        let a = q_next - l + (prior / (1.0 - prior)).ln();
        let q0 = (a.exp() / (1.0 + a.exp())).min(prior);
        let kl = q0 * (q0 / prior).ln() + (1.0 - q0) * ((1.0 - q0) / (1.0 - prior)).ln();
        let r = (1.0 - q0) * l - kl;
        let y = r + q0 * (q_next - alpha_log_pi);
        let (got_y, got_q0, got_r) = outcome_target(l, q_next, alpha_log_pi, prior, false);
        assert!((got_y - y).abs() < 1e-12, "y at l = {l}: {got_y} vs {y}");
        assert!((got_q0 - q0).abs() < 1e-12 && (got_r - r).abs() < 1e-12);
        // "fix q_T": q0 = p0, no KL.
        let (fixed_y, fixed_q0, fixed_r) = outcome_target(l, q_next, alpha_log_pi, prior, true);
        assert_eq!(fixed_q0, prior);
        assert!((fixed_r - 0.01 * l).abs() < 1e-12);
        assert!((fixed_y - (0.01 * l + 0.99 * (q_next - alpha_log_pi))).abs() < 1e-12);
    }
    // The uncapped regime was exercised.
    assert!(outcome_target(8.0, 1.0, 0.0, 0.99, false).1 < 0.5);
}

#[test]
fn the_discount_is_capped_at_the_prior_and_the_kl_vanishes_there() {
    let (q0, kl) = dynamic_discount(50.0, 0.99);
    assert_eq!(q0, 0.99);
    assert!(kl.abs() < 1e-12);
    // Far below: q0 -> 0 and KL -> -ln(1 - p0) = ln 100.
    let (q0, kl) = dynamic_discount(-60.0, 0.99);
    assert!(q0 < 1e-20);
    assert!((kl - 100f64.ln()).abs() < 1e-9, "{kl}");
    // At Lambda = 0 the optimum sits exactly at the prior (sigmoid(logit p0) = p0).
    let (q0, _) = dynamic_discount(0.0, 0.9);
    assert!((q0 - 0.9).abs() < 1e-12);
    let (q0, kl) = dynamic_discount(-2.0, 0.9);
    let expected = 1.0 / (1.0 + (2.0 - 9f64.ln()).exp());
    assert!((q0 - expected).abs() < 1e-12);
    let by_hand = q0 * (q0 / 0.9).ln() + (1.0 - q0) * ((1.0 - q0) / 0.1).ln();
    assert!((kl - by_hand).abs() < 1e-12);
}

#[test]
fn the_environments_reward_and_done_are_not_used() {
    let mut rng = Rng::seed_from_u64(2);
    let data = random_batch(16, &mut rng);
    let mut other = data.clone();
    let v = layout(16).split_mut(&mut other).unwrap();
    v.reward.iter_mut().for_each(|r| *r = 5.0);
    v.done.iter_mut().for_each(|d| *d = 1.0 - *d);
    let (mut a, mut b) = (
        odac(OdacConfig::default(), 1),
        odac(OdacConfig::default(), 1),
    );
    let sa = a.update(&layout(16).split(&data).unwrap());
    let sb = b.update(&layout(16).split(&other).unwrap());
    assert_eq!(sa, sb);
    assert_eq!(a.sac.critic.nets, b.sac.critic.nets);
}

#[test]
fn model_gradients_match_finite_differences_of_the_negative_log_likelihood() {
    for model in [OdacModel::Gaussian, OdacModel::Laplace] {
        let config = OdacConfig {
            model,
            model_hidden: vec![16, 16],
            laplace_scale: 0.7,
            ..OdacConfig::default()
        };
        let mut o = odac(config, 4);
        let mut rng = Rng::seed_from_u64(8);
        let data = random_batch(8, &mut rng);
        let batch = layout(8).split(&data).unwrap();
        let mut log_p = vec![0.0; 8];
        let nll = |m: &mut GoalModel| {
            let mut lp = vec![0.0; 8];
            m.log_likelihood(&batch, batch.next_achieved, &mut lp, false);
            -lp.iter().map(|&v| f64::from(v)).sum::<f64>() / 8.0
        };
        // The analytic gradient: what `fit` hands to Adam, recomputed without stepping.
        o.model
            .log_likelihood(&batch, batch.next_achieved, &mut log_p, true);
        let (net, (ws, d_out)) = (
            o.model.net.as_ref().unwrap(),
            o.model.buffers.as_mut().unwrap(),
        );
        d_out.apply(|v| *v *= -1.0 / 8.0);
        let mut grad = vec![0.0; net.params.len()];
        net.backward(ws, d_out, Some(&mut grad), false);
        // The f32 forward pass limits the differences' precision to a few 1e-3 here.
        let tol = Tolerance {
            abs: 5e-3,
            rel: 5e-2,
        };
        check_in(
            &mut o.model,
            |m| &mut m.net.as_mut().unwrap().params[..],
            &grad,
            1e-3,
            tol,
            nll,
        )
        .unwrap_or_else(|m| panic!("{model:?}: param {m}"));
        // The reported NLL is the reference density's.
        let expected = -reference_log_p(&o, &batch, batch.next_achieved)
            .iter()
            .sum::<f64>()
            / 8.0;
        let got = o.model.fit(&batch, &mut log_p);
        assert!(
            (f64::from(got) - expected).abs() < 1e-4 * expected.abs().max(1.0),
            "{model:?}"
        );
    }
}

#[test]
fn the_gaussian_model_learns_a_known_noisy_step() {
    // s' = s + 0.5 a + N(0, 0.3^2) per coordinate: the model's mean must become s + 0.5 a
    // and its standard deviation 0.3.
    let mut o = odac(OdacConfig::default(), 6);
    let mut rng = Rng::seed_from_u64(7);
    let noise = rand_distr::Normal::new(0.0f32, 0.3).unwrap();
    let mut last = 0.0;
    for _ in 0..3000 {
        let mut data = random_batch(128, &mut rng);
        let v = layout(128).split_mut(&mut data).unwrap();
        for k in 0..256 {
            v.achieved[k] = v.obs[k];
            v.next_achieved[k] = v.obs[k] + 0.5 * v.action[k] + rng.sample(noise);
        }
        let batch = layout(128).split(&data).unwrap();
        let mut lp = vec![0.0; 128];
        last = o.model.fit(&batch, &mut lp);
    }
    // The entropy of N(0, 0.3^2) per coordinate is 0.5 ln(2 pi e 0.09) = 0.215.
    let optimum = 2.0 * 0.5 * (2.0 * std::f32::consts::PI * std::f32::consts::E * 0.09).ln();
    assert!((last - optimum).abs() < 0.1, "nll {last} vs {optimum}");
    let (s, a) = ([1.0f32, -1.0], [0.4f32, -0.6]);
    let out = forward(o.model.net.as_ref().unwrap(), &[(&s, 2), (&a, 2)], 1);
    for j in 0..2 {
        let mean = f64::from(s[j]) + out[j].tanh();
        let std = (2.0 * out[2 + j].tanh()).exp();
        assert!(
            (mean - f64::from(s[j] + 0.5 * a[j])).abs() < 0.1,
            "mean {mean}"
        );
        assert!((std - 0.3).abs() < 0.05, "std {std}");
    }
}

#[test]
fn the_reward_scale_tracks_the_largest_log_likelihood() {
    let config = OdacConfig {
        model: OdacModel::Fixed,
        reward_scale_rate: 0.5,
        ..OdacConfig::default()
    };
    let mut o = odac(config, 1);
    let mut rng = Rng::seed_from_u64(3);
    let data = random_batch(16, &mut rng);
    let batch = layout(16).split(&data).unwrap();
    let max = reference_log_p(&o, &batch, batch.goal)
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    o.update(&batch);
    assert!((f64::from(o.reward_scale.value) - (0.5 + 0.5 * max)).abs() < 1e-4 * max);
    let s = o.update(&batch);
    assert_eq!(s.get("reward_scale"), Some(o.reward_scale.value));
}

#[test]
fn checkpoint_round_trip_restores_the_model_and_the_reward_scale() {
    let mut a = odac(OdacConfig::default(), 1);
    let mut rng = Rng::seed_from_u64(4);
    let data = random_batch(16, &mut rng);
    a.update(&layout(16).split(&data).unwrap());
    let mut t = Tensors::default();
    a.export(&mut t);
    let mut b = odac(OdacConfig::default(), 2);
    b.import(&Tensors::from_bytes(&t.to_bytes().unwrap(), "mem").unwrap())
        .unwrap();
    assert_eq!(a.model.net, b.model.net);
    assert_eq!(a.reward_scale, b.reward_scale);
    assert_eq!(a.sac.critic.nets, b.sac.critic.nets);
    // Both continue identically.
    let data = random_batch(16, &mut rng);
    let batch = layout(16).split(&data).unwrap();
    assert_eq!(a.update(&batch), b.update(&batch));
    // A checkpoint without the model is refused.
    let mut fixed = Tensors::default();
    odac(
        OdacConfig {
            model: OdacModel::Fixed,
            ..OdacConfig::default()
        },
        1,
    )
    .export(&mut fixed);
    assert!(b.import(&fixed).is_err());
}

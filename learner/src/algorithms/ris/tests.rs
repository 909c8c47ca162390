use super::*;
use crate::algorithms::test_batches;
use nets::gradcheck::{check_in, Tolerance};
use rand::Rng as _;
use wire::layout::BatchLayout;

fn layout(b: u32) -> BatchLayout {
    test_batches::layout(b, b)
}

fn random_batch(b: u32, rng: &mut Rng) -> Vec<f32> {
    test_batches::random_batch(layout(b), 0.0, rng)
}

const D: usize = 2;

/// Finite differences of the RIS losses against their backward passes.
const FD_TOL: Tolerance = Tolerance {
    abs: 2e-3,
    rel: 2e-2,
};

fn ris(prior: RisPrior) -> Ris {
    let config = RisConfig {
        prior,
        n_subgoals: 4,
        ..RisConfig::default()
    };
    Ris::new(config, D, D, 2, &[16, 16], 3).unwrap()
}

#[test]
fn goals_must_live_in_the_state_space() {
    assert!(Ris::new(RisConfig::default(), 4, 2, 2, &[8], 0).is_err());
}

#[test]
fn weights_sum_to_one_and_favour_cheaper_candidates() {
    let cost = [10.0, 2.0, 5.0, 5.0];
    let mut w = [0.0; 4];
    advantage_weights(&cost, &[5.0; 4], 1.0, &mut w);
    assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    assert!(w[1] > w[2] && w[2] > w[0]);
    assert_eq!(w[2], w[3]);
    // A lower temperature concentrates the weights on the cheapest candidate.
    let mut sharp = [0.0; 4];
    advantage_weights(&cost, &[5.0; 4], 0.1, &mut sharp);
    assert!(sharp[1] > 0.999);
}

#[test]
fn kl_is_zero_when_the_prior_is_the_policy() {
    // The EMA prior starts equal to the policy; at (s, g) it is the same distribution.
    let mut rng = Rng::seed_from_u64(1);
    let data = random_batch(16, &mut rng);
    let batch = layout(16).split(&data).unwrap();
    let mut r = ris(RisPrior::EmaPolicy);
    let mut buf = r.buffers(16);
    buf.head.draw_noise(&mut rng);
    let (_, kl) = r.actor_loss_and_grad(&batch, &mut buf, true);
    assert!(kl.abs() < 1e-5, "KL to itself is {kl}");
    // With subgoals in place of g the prior differs, and the estimate moves away from 0.
    let mut r = ris(RisPrior::Subgoals);
    let mut buf = r.buffers(16);
    buf.head.draw_noise(&mut rng);
    let (_, kl) = r.actor_loss_and_grad(&batch, &mut buf, true);
    assert!(kl.abs() > 1e-3, "KL to a different prior is {kl}");
}

#[test]
fn actor_gradient_matches_finite_differences_for_every_prior() {
    for prior in [RisPrior::Subgoals, RisPrior::EmaPolicy, RisPrior::Uniform] {
        let mut rng = Rng::seed_from_u64(2);
        let data = random_batch(6, &mut rng);
        let batch = layout(6).split(&data).unwrap();
        let mut r = ris(prior);
        // Make the prior differ from the policy so its gradient matters.
        for p in r.prior.params.iter_mut() {
            *p += rng.random_range(-0.2..0.2);
        }
        let mut buf = r.buffers(6);
        buf.head.draw_noise(&mut rng);
        buf.head.noise.apply(|e| *e = e.clamp(-1.5, 1.5));
        r.actor_loss_and_grad(&batch, &mut buf, true);
        let grad = r.policy_grads.clone();
        check_in(
            &mut r,
            |r| &mut r.policy.params[..],
            &grad,
            1e-3,
            FD_TOL,
            |r| r.actor_loss_and_grad(&batch, &mut buf, false).0 as f64,
        )
        .unwrap_or_else(|m| panic!("{prior:?} policy param {m}"));
    }
}

#[test]
fn with_equal_costs_the_high_level_policy_fits_the_candidates() {
    // A zero critic gives V = 0, so every candidate costs the same: the weights are
    // uniform, the weighted likelihood is plain maximum likelihood, and pi_H's location
    // moves to the candidates' centre (the median, for a Laplace).
    let mut rng = Rng::seed_from_u64(5);
    let mut r = Ris::new(
        RisConfig {
            high_lr: 1e-3,
            ..RisConfig::default()
        },
        D,
        D,
        2,
        &[32, 32],
        4,
    )
    .unwrap();
    for c in r.critic.nets.iter_mut() {
        c.params.fill(0.0);
    }
    let l = layout(128);
    let mut data = random_batch(128, &mut rng);
    {
        let v = l.split_mut(&mut data).unwrap();
        for j in 0..128 {
            v.obs[2 * j] = 0.0;
            v.obs[2 * j + 1] = 0.0;
            v.goal[2 * j] = 4.0;
            v.goal[2 * j + 1] = 0.0;
            // Candidates centred at (2.5, 1.5), away from where an untrained pi_H points.
            v.subgoals[2 * j] = rng.random_range(1.0..4.0);
            v.subgoals[2 * j + 1] = rng.random_range(0.0..3.0);
        }
    }
    let batch = l.split(&data).unwrap();
    let centre = |k: usize| batch.subgoals.chunks(2).map(|s| s[k]).sum::<f32>() / 128.0;
    let error = |r: &Ris| {
        let sub = r.predict_subgoals(&batch.obs[..2], &batch.goal[..2]);
        ((sub[0] - centre(0)).powi(2) + (sub[1] - centre(1)).powi(2)).sqrt()
    };
    assert!(
        error(&r) > 1.5,
        "untrained pi_H already fits: {}",
        error(&r)
    );
    let mut buf = r.buffers(128);
    for _ in 0..300 {
        r.high_level_step(&batch, &mut buf);
    }
    let uniform_weights = buf.weights.iter().all(|w| (w - 1.0 / 128.0).abs() < 1e-6);
    assert!(uniform_weights, "equal costs must give equal weights");
    let coeff_ok = buf
        .log_p_coeff
        .iter()
        .all(|c| (c + 1.0 / 128.0 / 128.0).abs() < 1e-7);
    assert!(coeff_ok, "d L_H / d log pi_H must be -w_b / B");
    let sub = r.predict_subgoals(&batch.obs[..2], &batch.goal[..2]);
    assert!(
        error(&r) < 0.6,
        "predicted {sub:?}, candidates centred at ({}, {})",
        centre(0),
        centre(1)
    );
}

#[test]
fn minimise_cost_gradient_matches_finite_differences() {
    let mut rng = Rng::seed_from_u64(7);
    let data = random_batch(5, &mut rng);
    let batch = layout(5).split(&data).unwrap();
    let config = RisConfig {
        high_level: RisHighLevel::MinimiseCost,
        ..RisConfig::default()
    };
    let mut r = Ris::new(config, D, D, 2, &[16, 16], 3).unwrap();
    // Values well inside (-100, 0), so no clipping hides the gradient.
    for c in r.critic.nets.iter_mut() {
        let last = c.params.len() - 1;
        c.params[last] -= 5.0;
    }
    let mut buf = r.buffers(5);
    r.minimise_cost_grad(&batch, &mut buf, true);
    let grad = r.high_grads.clone();
    assert!(
        grad.iter().any(|g| g.abs() > 1e-4),
        "some gradient reaches pi_H"
    );
    check_in(
        &mut r,
        |r| &mut r.high.params[..],
        &grad,
        1e-3,
        FD_TOL,
        |r| r.minimise_cost_grad(&batch, &mut buf, false) as f64,
    )
    .unwrap_or_else(|m| panic!("pi_H param {m}"));
}

#[test]
fn oracle_prior_needs_the_maze_and_draws_subgoals_around_the_midpoint() {
    let config = RisConfig {
        prior: RisPrior::Oracle,
        oracle_scale: 0.1,
        n_subgoals: 4,
        ..RisConfig::default()
    };
    assert_eq!(
        Ris::new(config.clone(), D, D, 2, &[8], 0).err(),
        Some(RisError::Oracle(D))
    );
    let maze = envs::Maze::resolve("U").unwrap();
    let oracle = || envs::raster::OracleMidpoints::new(&maze).unwrap();
    assert!(Ris::with_oracle(config.clone(), 4, 2, &[8], 0, oracle()).is_err());
    let mut r = Ris::with_oracle(config, D, 2, &[16, 16], 0, oracle()).unwrap();
    // Both sides of the U's wall: the midpoint is down in the bottom passage.
    let l = layout(8);
    let mut data = random_batch(8, &mut Rng::seed_from_u64(8));
    {
        let v = l.split_mut(&mut data).unwrap();
        for j in 0..8 {
            v.obs[2 * j..2 * j + 2].copy_from_slice(&[-2.25, 7.5]);
            v.goal[2 * j..2 * j + 2].copy_from_slice(&[2.25, 7.5]);
        }
    }
    let m = r.update(&l.split(&data).unwrap());
    assert!(m.get("actor_loss").unwrap().is_finite() && m.get("kl").unwrap().is_finite());
    let buf = r.buffers.as_ref().unwrap();
    let expected = envs::raster::Raster::new(&maze)
        .midpoint([-2.25, 7.5], [2.25, 7.5])
        .unwrap();
    for c in 0..4 * 8 {
        let sg = buf.subgoals.column(c);
        let dist = ((sg[0] - expected[0]).powi(2) + (sg[1] - expected[1]).powi(2)).sqrt();
        assert!(
            dist < 1.5,
            "subgoal {sg:?} far from the midpoint {expected:?}"
        );
    }
}

#[test]
fn update_runs_and_reports_finite_metrics() {
    let mut rng = Rng::seed_from_u64(6);
    let mut r = ris(RisPrior::Subgoals);
    for _ in 0..20 {
        let data = random_batch(32, &mut rng);
        let m = r.update(&layout(32).split(&data).unwrap());
        for (name, v) in [
            ("critic", m.get("critic_loss").unwrap()),
            ("actor", m.get("actor_loss").unwrap()),
            ("high", m.get("high_loss").unwrap()),
            ("kl", m.get("kl").unwrap()),
            ("q", m.get("q_mean").unwrap()),
        ] {
            assert!(v.is_finite(), "{name} loss is {v}");
        }
    }
    // The EMA prior trails the policy: it moved, but less than the policy.
    assert_ne!(r.prior.params, r.policy.params);
}

// ---- The RIS losses against plain f64 computations written apart from the networks' code.

/// Batch size, action size and subgoals per state of the reference tests (I > 1, so that a
/// slip between the mixture's mean and sum, i.e. in its log I, shows).
const RB: usize = 5;
const RA: usize = 2;
const RI: usize = 3;

/// Relative tolerance of the reference tests (the f32 code is within about 3e-7 of f64 here).
const REF_TOL: f64 = 1e-4;

fn close(got: f64, expected: f64) -> bool {
    (got - expected).abs() < REF_TOL * expected.abs().max(1.0)
}

fn to64(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| v as f64).collect()
}

fn cat(parts: &[&[f64]]) -> Vec<f64> {
    parts.concat()
}

/// One input through `net` in f64: per layer the weight as a column-major `out x in` matrix
/// followed by the bias (nets/src/mlp.rs), ReLU after every layer but the last.
fn mlp64(net: &Mlp, x: &[f64]) -> Vec<f64> {
    let sizes = net.sizes();
    assert_eq!(x.len(), sizes[0]);
    let (p, mut at, mut h) = (&net.params, 0, x.to_vec());
    for (l, w) in sizes.windows(2).enumerate() {
        let (n_in, n_out) = (w[0], w[1]);
        let (weight, bias) = (&p[at..at + n_in * n_out], &p[at + n_in * n_out..]);
        let mut y: Vec<f64> = (0..n_out)
            .map(|o| {
                let wx: f64 = (0..n_in).map(|i| weight[i * n_out + o] as f64 * h[i]).sum();
                bias[o] as f64 + wx
            })
            .collect();
        if l + 2 < sizes.len() {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        at += n_in * n_out + n_out;
        h = y;
    }
    assert_eq!(at, p.len());
    h
}

/// A location-scale head's (location, log-scale, scale) from a network output of 2n values:
/// n locations, then n raw log-scales clamped to [-20, 2] (Gaussian and Laplace alike).
fn loc_scale64(out: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = out.len() / 2;
    let log_scale: Vec<f64> = out[n..].iter().map(|v| v.clamp(-20.0, 2.0)).collect();
    let scale = log_scale.iter().map(|v| v.exp()).collect();
    (out[..n].to_vec(), log_scale, scale)
}

/// log N(u; mean, exp(log_std)) of a diagonal Gaussian.
fn log_normal64(u: &[f64], mean: &[f64], log_std: &[f64]) -> f64 {
    (0..u.len())
        .map(|k| {
            let z = (u[k] - mean[k]) / log_std[k].exp();
            -0.5 * z * z - log_std[k] - 0.5 * (2.0 * std::f64::consts::PI).ln()
        })
        .sum()
}

/// min over the pair of Q(x, a, y).
fn min_q64(critics: &[Mlp; 2], x: &[f64], a: &[f64], y: &[f64]) -> f64 {
    let input = cat(&[x, a, y]);
    mlp64(&critics[0], &input)[0].min(mlp64(&critics[1], &input)[0])
}

/// V(x, y) = min_i Q_i(x, tanh(mean_pi(x, y)), y).
fn value64(policy: &Mlp, critics: &[Mlp; 2], x: &[f64], y: &[f64]) -> f64 {
    let out = mlp64(policy, &cat(&[x, y]));
    let a: Vec<f64> = out[..RA].iter().map(|m| m.tanh()).collect();
    min_q64(critics, x, &a, y)
}

fn row64(m: &[f32], j: usize) -> Vec<f64> {
    to64(row(m, j, D))
}

/// RIS with I = 3 subgoals and hidden [8, 8] on a batch of 5 (one terminal transition, one
/// zero reward), with online critics lowered into (-100, 0) so V is not clipped, targets
/// lowered by a different amount (so mixing them up shows), and the EMA prior moved away
/// from the policy.
fn reference_setup(seed: u64) -> (Ris, Vec<f32>) {
    let config = RisConfig {
        n_subgoals: RI as u32,
        ..RisConfig::default()
    };
    let mut r = Ris::new(config, D, D, RA, &[8, 8], seed).unwrap();
    let mut rng = Rng::seed_from_u64(seed + 100);
    for (c, shift) in r.critic.nets.iter_mut().zip([-5.0, -5.5]) {
        let n = c.params.len();
        // The output layer (8 weights and the bias): a wider spread of values, then lower.
        c.params[n - 9..].iter_mut().for_each(|p| *p *= 4.0);
        c.params[n - 1] += shift;
    }
    for t in r.critic.targets.iter_mut() {
        let last = t.params.len() - 1;
        t.params[last] -= 3.0;
    }
    for p in r.prior.params.iter_mut() {
        *p += rng.random_range(-0.2..0.2);
    }
    let mut data = random_batch(RB as u32, &mut rng);
    {
        let v = layout(RB as u32).split_mut(&mut data).unwrap();
        v.done[1] = 1.0;
        v.reward[3] = 0.0;
    }
    (r, data)
}

#[test]
fn critic_target_without_entropy_and_loss_match_a_plain_f64_computation() {
    let (mut r, data) = reference_setup(21);
    let batch = layout(RB as u32).split(&data).unwrap();
    let (policy, nets, targets) = (
        r.policy.clone(),
        r.critic.nets.clone(),
        r.critic.targets.clone(),
    );
    // The update's first draw is a' ~ pi(.|s', g): its noise, from a copy of the stream.
    let mut probe = TanhGaussian::new(RA, RB);
    probe.draw_noise(&mut r.rng.clone());
    let noise = to64(probe.noise.as_slice());
    let reported = r.update(&batch).get("critic_loss").unwrap() as f64;

    let (gamma, alpha) = (r.config.gamma as f64, r.config.alpha as f64);
    let (mut y, mut y_soft) = (vec![0.0; RB], vec![0.0; RB]);
    for j in 0..RB {
        let (s2, g) = (row64(batch.next_obs, j), row64(batch.goal, j));
        let (mean, log_std, std) = loc_scale64(&mlp64(&policy, &cat(&[&s2, &g])));
        let u: Vec<f64> = (0..RA)
            .map(|k| mean[k] + std[k] * noise[j * RA + k])
            .collect();
        let a2: Vec<f64> = u.iter().map(|u| u.tanh()).collect();
        let next_q = min_q64(&targets, &s2, &a2, &g);
        let log_pi = log_normal64(&u, &mean, &log_std)
            - a2.iter().map(|a| (1.0 - a * a + 1e-6).ln()).sum::<f64>();
        let (reward, live) = (batch.reward[j] as f64, 1.0 - batch.done[j] as f64);
        y[j] = reward + gamma * live * next_q;
        // SAC's soft target, for the check below that the entropy term would show.
        y_soft[j] = reward + gamma * live * (next_q - alpha * log_pi);
    }
    // L_Q = 0.5 sum_i mean_b (Q_i(s, a, g) - y)^2 with the critics before their step.
    let loss = |y: &[f64]| -> f64 {
        let mut total = 0.0;
        for net in &nets {
            for (j, yj) in y.iter().enumerate() {
                let q = mlp64(
                    net,
                    &cat(&[
                        &row64(batch.obs, j),
                        &to64(&batch.action[j * RA..(j + 1) * RA]),
                        &row64(batch.goal, j),
                    ]),
                )[0];
                total += 0.5 * (q - yj).powi(2) / RB as f64;
            }
        }
        total
    };
    let buf = r.buffers.as_ref().unwrap();
    for (j, (&got, &want)) in buf.y.iter().zip(&y).enumerate() {
        assert!(close(got as f64, want), "y_{j}: {got} vs {want}");
    }
    let expected = loss(&y);
    assert!(close(reported, expected), "L_Q {reported} vs {expected}");
    let soft = loss(&y_soft);
    assert!(
        !close(soft, expected) && (soft - expected).abs() > 100.0 * REF_TOL * expected.max(1.0),
        "an entropy term in the target would go unnoticed: {soft} vs {expected}"
    );
}

#[test]
fn high_level_awr_loss_matches_a_plain_f64_computation() {
    let (mut r, data) = reference_setup(22);
    let batch = layout(RB as u32).split(&data).unwrap();
    assert_eq!(r.config.baseline, RisBaseline::Mean);
    let (high, policy, nets) = (r.high.clone(), r.policy.clone(), r.critic.nets.clone());
    let mut buf = r.buffers(RB);
    let reported = r.high_level_step(&batch, &mut buf) as f64;

    // C(s_g | s, g) = max(|clip(V(s, s_g), -100, 0)|, |clip(V(s_g, g), -100, 0)|).
    let cost = |s: &[f64], sg: &[f64], g: &[f64]| {
        let c = |v: f64| v.clamp(-100.0, 0.0).abs();
        c(value64(&policy, &nets, s, sg)).max(c(value64(&policy, &nets, sg, g)))
    };
    let (mut c, mut base, mut log_p) = (vec![0.0; RB], vec![0.0; RB], vec![0.0; RB]);
    for j in 0..RB {
        let (s, g, sg) = (
            row64(batch.obs, j),
            row64(batch.goal, j),
            row64(batch.subgoals, j),
        );
        let (loc, log_scale, scale) = loc_scale64(&mlp64(&high, &cat(&[&s, &g])));
        c[j] = cost(&s, &sg, &g);
        // The default baseline: C at pi_H's location.
        base[j] = cost(&s, &loc, &g);
        log_p[j] = (0..D)
            .map(|k| -(2.0f64).ln() - log_scale[k] - (sg[k] - loc[k]).abs() / scale[k])
            .sum();
    }
    // w = softmax_b((baseline_b - C_b) / lambda), L_H = -mean_b(w_b log pi_H(s_g,b)).
    let lambda = r.config.lambda as f64;
    let awr = |base: &[f64]| -> (Vec<f64>, f64) {
        let adv: Vec<f64> = (0..RB).map(|j| (base[j] - c[j]) / lambda).collect();
        let max = adv.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = adv.iter().map(|a| (a - max).exp()).collect();
        let w: Vec<f64> = e.iter().map(|v| v / e.iter().sum::<f64>()).collect();
        let loss = -(0..RB).map(|j| w[j] * log_p[j]).sum::<f64>() / RB as f64;
        (w, loss)
    };
    let (w, expected) = awr(&base);
    for j in 0..RB {
        assert!(
            close(buf.cost[j] as f64, c[j]),
            "C_{j}: {} vs {}",
            buf.cost[j],
            c[j]
        );
        assert!(
            close(buf.baseline[j] as f64, base[j]),
            "baseline_{j}: {} vs {}",
            buf.baseline[j],
            base[j]
        );
        assert!(
            (buf.weights[j] as f64 - w[j]).abs() < REF_TOL,
            "w_{j}: {} vs {}",
            buf.weights[j],
            w[j]
        );
        // Unclipped values: the costs say something.
        assert!(c[j] > 1.0 && c[j] < 99.0, "C_{j} = {}", c[j]);
    }
    assert!(close(reported, expected), "L_H {reported} vs {expected}");
    // The weights are far from uniform, and a baseline of the wrong sign would show.
    assert!(
        w.iter().any(|&w| (w - 1.0 / RB as f64).abs() > 0.05),
        "{w:?}"
    );
    let flipped: Vec<f64> = base.iter().map(|b| -b).collect();
    let (_, wrong) = awr(&flipped);
    assert!(
        (wrong - expected).abs() > 100.0 * REF_TOL * expected.abs().max(1.0),
        "the baseline's sign is invisible here: {wrong} vs {expected}"
    );
}

#[test]
fn prior_log_density_kl_and_actor_loss_match_a_plain_f64_computation() {
    let (mut r, data) = reference_setup(23);
    let batch = layout(RB as u32).split(&data).unwrap();
    assert_eq!(r.config.prior, RisPrior::Subgoals);
    let (policy, prior, nets) = (r.policy.clone(), r.prior.clone(), r.critic.nets.clone());
    let mut buf = r.buffers(RB);
    buf.head.draw_noise(&mut Rng::seed_from_u64(24));
    let (loss, kl) = r.actor_loss_and_grad(&batch, &mut buf, true);

    let (alpha, eps) = (r.config.alpha as f64, r.config.prior_eps as f64);
    let noise = to64(buf.head.noise.as_slice());
    let (mut loss_sum, mut kl_sum) = (0.0, 0.0);
    for j in 0..RB {
        let (s, g) = (row64(batch.obs, j), row64(batch.goal, j));
        let (mean, log_std, std) = loc_scale64(&mlp64(&policy, &cat(&[&s, &g])));
        let u: Vec<f64> = (0..RA)
            .map(|k| mean[k] + std[k] * noise[j * RA + k])
            .collect();
        let log_pi = log_normal64(&u, &mean, &log_std);
        // log prior(u) = log((1/I) sum_i N(u; mean'(s, s_g^i), std'(s, s_g^i)) + eps), at
        // the subgoals the call drew (component i of sample j in column i B + j).
        let mut density = 0.0;
        for i in 0..RI {
            let sg = to64(buf.subgoals.column(i * RB + j).as_slice());
            let (m, ls, _) = loc_scale64(&mlp64(&prior, &cat(&[&s, &sg])));
            density += log_normal64(&u, &m, &ls).exp();
        }
        let log_prior = (density / RI as f64 + eps).ln();
        let got = buf.log_prior[j] as f64;
        assert!(close(got, log_prior), "log prior_{j}: {got} vs {log_prior}");
        let a: Vec<f64> = u.iter().map(|u| u.tanh()).collect();
        loss_sum += alpha * (log_pi - log_prior) - min_q64(&nets, &s, &a, &g);
        kl_sum += log_pi - log_prior;
    }
    let (expected_loss, expected_kl) = (loss_sum / RB as f64, kl_sum / RB as f64);
    assert!(close(kl as f64, expected_kl), "KL {kl} vs {expected_kl}");
    assert!(
        close(loss as f64, expected_loss),
        "L_pi {loss} vs {expected_loss}"
    );
    // The I components differ (distinct subgoals), and a log I slip in the mixture moves
    // the actor loss by alpha ln I, far outside the tolerance.
    for j in 0..RB {
        let sg = |i: usize| buf.subgoals.column(i * RB + j).into_owned();
        assert!(sg(0) != sg(1) && sg(1) != sg(2) && sg(0) != sg(2));
    }
    assert!(alpha * (RI as f64).ln() > 100.0 * REF_TOL * expected_loss.abs().max(1.0));
}

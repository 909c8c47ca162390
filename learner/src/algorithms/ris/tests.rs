use super::*;
use rand::Rng as _;
use wire::layout::BatchLayout;

const D: usize = 2;

fn layout(b: u32) -> BatchLayout {
    BatchLayout {
        batch: b,
        obs_dim: D as u32,
        goal_dim: D as u32,
        act_dim: 2,
        subgoals: b,
    }
}

fn random_batch(b: u32, rng: &mut Rng) -> Vec<f32> {
    let l = layout(b);
    let mut data = vec![0.0; l.payload_len()];
    let v = l.split_mut(&mut data).unwrap();
    for x in v
        .obs
        .iter_mut()
        .chain(v.next_obs.iter_mut())
        .chain(v.goal.iter_mut())
        .chain(v.subgoals.iter_mut())
    {
        *x = rng.random_range(-3.0..3.0);
    }
    for x in v.action.iter_mut() {
        *x = rng.random_range(-1.0..1.0);
    }
    v.reward.fill(-1.0);
    data
}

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
        let eps = 1e-3;
        for (i, &g) in grad.iter().enumerate() {
            let orig = r.policy.params[i];
            r.policy.params[i] = orig + eps;
            let up = r.actor_loss_and_grad(&batch, &mut buf, false).0 as f64;
            r.policy.params[i] = orig - eps;
            let down = r.actor_loss_and_grad(&batch, &mut buf, false).0 as f64;
            r.policy.params[i] = orig;
            let fd = (up - down) / (2.0 * eps as f64);
            assert!(
                (fd - g as f64).abs() < 2e-3 + 2e-2 * fd.abs(),
                "{prior:?} param {i}: fd {fd} vs backward {g}"
            );
        }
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
    let eps = 1e-3;
    for (i, &g) in grad.iter().enumerate() {
        let orig = r.high.params[i];
        r.high.params[i] = orig + eps;
        let up = r.minimise_cost_grad(&batch, &mut buf, false) as f64;
        r.high.params[i] = orig - eps;
        let down = r.minimise_cost_grad(&batch, &mut buf, false) as f64;
        r.high.params[i] = orig;
        let fd = (up - down) / (2.0 * eps as f64);
        assert!(
            (fd - g as f64).abs() < 2e-3 + 2e-2 * fd.abs(),
            "param {i}: fd {fd} vs backward {g}"
        );
    }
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
    let oracle = || envs::raster::OracleMidpoints::new(&maze);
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

use super::*;
use crate::algorithms::test_batches::{self, forward};
use nets::gradcheck::{check_in, Tolerance};
use rand::Rng as _;
use wire::layout::BatchLayout;

const DIMS: EnvDims = EnvDims {
    obs: 2,
    goal: 2,
    act: 2,
};
const MAX_HORIZON: u32 = 3;

fn layout(b: u32) -> BatchLayout {
    BatchLayout {
        batch: b,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
        subgoals: 0,
        max_horizon: MAX_HORIZON,
        achieved: true,
    }
}

fn random_batch(b: u32, rng: &mut Rng) -> Vec<f32> {
    test_batches::random_batch(layout(b), 0.0, rng)
}

fn tdm(vector: bool, seed: u64) -> Tdm {
    let config = TdmConfig {
        max_horizon: MAX_HORIZON,
        vector,
        reward_scale: 2.0,
    };
    Tdm::new(config, Td3Config::default(), DIMS, &[16, 16], seed)
}

/// The paper's target and loss, written out per transition in f64 from the networks'
/// outputs: y_j = -r_s |s'_j - g_j| at tau = 0, else min_i Q'_ij(s', a', g, tau - 1), and
/// L = 0.5 sum_i mean_b sum_j (Q_ij - y_j)^2, with Q = -|f - g| (vector) or f (scalar).
fn reference_target_and_loss(t: &Tdm, batch: &BatchView, noise: &mut Rng) -> (Vec<f64>, f64) {
    let b = batch.reward.len();
    let tau_next: Vec<f32> = batch.horizon.iter().map(|&h| (h - 1.0).max(0.0)).collect();
    let u = forward(
        &t.target_policy,
        &[(batch.next_obs, 2), (batch.goal, 2), (&tau_next, 1)],
        b,
    );
    let next_actions: Vec<f32> = u
        .iter()
        .map(|&u| {
            let eps: f32 = 0.2 * noise.sample::<f32, _>(rand_distr::StandardNormal);
            ((u as f32).tanh() + eps.clamp(-0.5, 0.5)).clamp(-1.0, 1.0)
        })
        .collect();
    let width = if t.config.vector { 2 } else { 1 };
    let q = |f: &[f64], j: usize, k: usize| {
        if t.config.vector {
            -(f[j * 2 + k] - f64::from(batch.goal[j * 2 + k])).abs()
        } else {
            f[j]
        }
    };
    let targets: Vec<Vec<f64>> = t
        .target_critics
        .iter()
        .map(|net| {
            let parts = [
                (batch.next_obs, 2),
                (&next_actions[..], 2),
                (batch.goal, 2),
                (&tau_next[..], 1),
            ];
            forward(net, &parts, b)
        })
        .collect();
    let mut y = vec![0.0; width * b];
    for j in 0..b {
        let dist: Vec<f64> = (0..2)
            .map(|k| f64::from((batch.next_achieved[j * 2 + k] - batch.goal[j * 2 + k]).abs()))
            .collect();
        for k in 0..width {
            y[j * width + k] = if batch.horizon[j] == 0.0 {
                let d = if t.config.vector {
                    dist[k]
                } else {
                    dist[0] + dist[1]
                };
                -2.0 * d
            } else {
                q(&targets[0], j, k).min(q(&targets[1], j, k))
            };
        }
    }
    let mut loss = 0.0;
    for net in &t.critics {
        let parts = [
            (batch.obs, 2),
            (batch.action, 2),
            (batch.goal, 2),
            (batch.horizon, 1),
        ];
        let f = forward(net, &parts, b);
        for j in 0..b {
            for k in 0..width {
                loss += 0.5 * (q(&f, j, k) - y[j * width + k]).powi(2) / b as f64;
            }
        }
    }
    (y, loss)
}

/// Moves the target networks away from the online ones, so a slip between them shows.
fn perturb_targets(t: &mut Tdm, rng: &mut Rng) {
    for net in t.target_critics.iter_mut().chain([&mut t.target_policy]) {
        for p in net.params.iter_mut() {
            *p += rng.random_range(-0.1..0.1);
        }
    }
}

#[test]
fn critic_targets_and_loss_match_the_papers_formula_for_both_variants() {
    for vector in [true, false] {
        let mut rng = Rng::seed_from_u64(5);
        let data = random_batch(32, &mut rng);
        let batch = layout(32).validate(&data).unwrap();
        assert!(batch.horizon.contains(&0.0) && batch.horizon.contains(&3.0));
        let mut t = tdm(vector, 3);
        perturb_targets(&mut t, &mut rng);
        let (y, expected) = reference_target_and_loss(&t, &batch, &mut t.rng.clone());
        let got = t.update(&batch).get("critic_loss").unwrap();
        assert!(
            (f64::from(got) - expected).abs() < 1e-5 * expected.max(1.0),
            "vector {vector}: {got} vs {expected}"
        );
        let buf = t.buffers.as_ref().unwrap();
        assert_eq!(buf.y.len(), y.len());
        for (j, (got, want)) in buf.y.iter().zip(&y).enumerate() {
            assert!(
                (f64::from(*got) - want).abs() < 1e-5,
                "vector {vector}, y[{j}]: {got} vs {want}"
            );
        }
    }
}

#[test]
fn at_horizon_zero_the_target_is_the_scaled_distance_whatever_the_networks_say() {
    let mut rng = Rng::seed_from_u64(2);
    let mut data = random_batch(8, &mut rng);
    layout(8).split_mut(&mut data).unwrap().horizon.fill(0.0);
    let batch = layout(8).validate(&data).unwrap();
    let mut t = tdm(true, 1);
    for p in t.target_critics[0].params.iter_mut() {
        *p = 100.0;
    }
    let mut buf = t.buffers(8);
    t.targets(&batch, &mut buf);
    for j in 0..8 {
        for k in 0..2 {
            let d = (batch.next_achieved[2 * j + k] - batch.goal[2 * j + k]).abs();
            assert_eq!(buf.y[(k, j)], -2.0 * d);
        }
    }
}

#[test]
fn critic_and_actor_gradients_match_finite_differences() {
    // Small steps: |f - g| and the ReLUs have kinks a step of 1e-3 crosses here (the
    // losses are summed in f64, so 3e-4 keeps its digits).
    const EPS: f32 = 3e-4;
    let tol = Tolerance {
        abs: 2e-3,
        rel: 2e-2,
    };
    for vector in [true, false] {
        let mut rng = Rng::seed_from_u64(10 + vector as u64);
        let data = random_batch(8, &mut rng);
        let batch = layout(8).validate(&data).unwrap();
        let mut t = tdm(vector, 6);
        let mut buf = t.buffers(8);
        t.targets(&batch, &mut buf);
        t.critic_loss_and_grad(1, &batch, &mut buf);
        let grad = t.critic_grads[1].clone();
        check_in(
            &mut t,
            |t| &mut t.critics[1].params[..],
            &grad,
            EPS,
            tol,
            |t| t.critic_loss_and_grad(1, &batch, &mut buf),
        )
        .unwrap_or_else(|m| panic!("vector {vector}: critic param {m}"));
        t.actor_loss_and_grad(&batch, &mut buf);
        let grad = t.policy_grads.clone();
        check_in(
            &mut t,
            |t| &mut t.policy.params[..],
            &grad,
            EPS,
            tol,
            |t| t.actor_loss_and_grad(&batch, &mut buf),
        )
        .unwrap_or_else(|m| panic!("vector {vector}: policy param {m}"));
        let nonzero = grad.iter().filter(|&&g| g != 0.0).count();
        assert!(nonzero > grad.len() / 2, "most parameters get a gradient");
    }
}

#[test]
fn the_vector_critic_learns_where_one_step_leads_and_the_actor_steers_toward_the_goal() {
    // Dynamics s' = s + 0.5 a in goal space. At tau = 0 the critic's outputs must become
    // the next state itself (f = s + 0.5 a), and the policy must step toward the goal.
    let mut rng = Rng::seed_from_u64(9);
    let config = TdmConfig {
        max_horizon: 0,
        vector: true,
        reward_scale: 1.0,
    };
    let mut t = Tdm::new(config, Td3Config::default(), DIMS, &[64, 64], 4);
    let l = layout(128);
    let step = |v: &mut wire::layout::BatchViewMut| {
        v.horizon.fill(0.0);
        for k in 0..v.obs.len() {
            v.next_obs[k] = v.obs[k] + 0.5 * v.action[k];
            v.next_achieved[k] = v.next_obs[k];
        }
    };
    for _ in 0..3000 {
        let mut data = random_batch(128, &mut rng);
        step(&mut l.split_mut(&mut data).unwrap());
        t.update(&l.validate(&data).unwrap());
    }
    let mut data = random_batch(128, &mut rng);
    step(&mut l.split_mut(&mut data).unwrap());
    let batch = l.validate(&data).unwrap();
    let f = forward(
        &t.critics[0],
        &[
            (batch.obs, 2),
            (batch.action, 2),
            (batch.goal, 2),
            (batch.horizon, 1),
        ],
        128,
    );
    let error: f64 = f
        .iter()
        .zip(batch.next_obs)
        .map(|(f, &s)| (f - f64::from(s)).abs())
        .sum::<f64>()
        / f.len() as f64;
    assert!(error < 0.1, "mean |f - s'| = {error}");
    // From the origin with the goal at (+2, -2) the best one-step action is (+1, -1).
    let mut policy = nets::Policy::with_horizon(
        2,
        2,
        2,
        &[64, 64],
        PolicyHead::Deterministic { noise_std: 0.0 },
        1,
        &mut rng,
    );
    policy.load_flat(t.actor_params().policy).unwrap();
    let mut a = [0.0; 2];
    // Step 1 of a countdown from 1 is tau = 0.
    policy.act(&[0.0, 0.0], &[2.0, -2.0], 1, true, &mut rng, &mut a);
    assert!(a[0] > 0.7 && a[1] < -0.7, "action {a:?}");
}

#[test]
fn checkpoint_round_trip_restores_every_network_and_the_delay_phase() {
    let mut rng = Rng::seed_from_u64(3);
    let mut a = tdm(true, 1);
    let data = random_batch(8, &mut rng);
    a.update(&layout(8).validate(&data).unwrap());
    let mut saved = Tensors::default();
    a.export(&mut saved);
    let mut b = tdm(true, 2);
    b.import(&Tensors::from_bytes(&saved.to_bytes().unwrap(), "mem").unwrap())
        .unwrap();
    assert_eq!(a.policy, b.policy);
    assert_eq!(a.target_policy, b.target_policy);
    assert_eq!(a.critics, b.critics);
    assert_eq!(a.target_critics, b.target_critics);
    assert_eq!((a.delay_phase, b.delay_phase), (1, 1));
    // Both continue identically: the noise generator came back too.
    let data = random_batch(8, &mut rng);
    let batch = layout(8).validate(&data).unwrap();
    assert_eq!(a.update(&batch), b.update(&batch));
}

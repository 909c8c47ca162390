use super::*;
use crate::algorithms::test_batches;
use nets::gradcheck::{check_in, Tolerance};
use wire::layout::BatchLayout;

const DIMS: EnvDims = EnvDims {
    obs: 2,
    goal: 2,
    act: 2,
};

fn layout(b: u32) -> BatchLayout {
    test_batches::layout(b, 0)
}

fn random_batch(b: u32, rng: &mut Rng) -> Vec<f32> {
    test_batches::random_batch(layout(b), 0.2, rng)
}

fn td3(seed: u64) -> Td3 {
    Td3::new(Td3Config::default(), DIMS, &[16, 16], seed)
}

/// Outputs of `net` on the columns `[x_1; x_2; ...]` of the row-major parts.
fn forward(net: &Mlp, parts: &[(&[f32], usize)], b: usize) -> Vec<f32> {
    let mut ws = net.workspace(b);
    concat_rows(ws.input_mut(), parts);
    net.forward(&mut ws);
    ws.output().as_slice().to_vec()
}

#[test]
fn critic_target_is_clipped_double_q_with_smoothed_target_actions() {
    let mut rng = Rng::seed_from_u64(5);
    let data = random_batch(16, &mut rng);
    let batch = layout(16).split(&data).unwrap();
    let mut t = td3(3);
    // Targets apart from the online networks, so a slip between them shows.
    for net in t.critic.targets.iter_mut() {
        for p in net.params.iter_mut() {
            *p += rng.random_range(-0.1..0.1);
        }
    }
    let mut noise = t.rng.clone();
    // The smoothed target actions, written out from the paper's formula.
    let u = forward(
        &t.target_policy,
        &[(batch.next_obs, 2), (batch.goal, 2)],
        16,
    );
    let next_actions: Vec<f32> = u
        .iter()
        .map(|&u| {
            let eps: f32 = 0.2 * noise.sample::<f32, _>(rand_distr::StandardNormal);
            (u.tanh() + eps.clamp(-0.5, 0.5)).clamp(-1.0, 1.0)
        })
        .collect();
    let q = |net: &Mlp, obs: &[f32], act: &[f32]| {
        forward(net, &[(obs, 2), (act, 2), (batch.goal, 2)], 16)
    };
    let (t1, t2) = (
        q(&t.critic.targets[0], batch.next_obs, &next_actions),
        q(&t.critic.targets[1], batch.next_obs, &next_actions),
    );
    let y: Vec<f32> = (0..16)
        .map(|j| batch.reward[j] + 0.99 * (1.0 - batch.done[j]) * t1[j].min(t2[j]))
        .collect();
    let mut expected = 0.0;
    for critic in &t.critic.nets {
        let qs = q(critic, batch.obs, batch.action);
        for j in 0..16 {
            expected += 0.5 * (qs[j] - y[j]).powi(2) / 16.0;
        }
    }
    let got = t.update(&batch).get("critic_loss").unwrap();
    assert!(
        (got - expected).abs() < 1e-5 * expected.max(1.0),
        "{got} vs {expected}"
    );
    let buf = t.buffers.as_ref().unwrap();
    for (j, (got, want)) in buf.y.iter().zip(&y).enumerate() {
        assert!((got - want).abs() < 1e-5, "y[{j}]: {got} vs {want}");
    }
    // The smoothed target actions stay valid actions.
    assert!(next_actions.iter().all(|a| a.abs() <= 1.0));
}

#[test]
fn the_actor_and_the_targets_move_every_policy_delay_iterations_only() {
    let mut rng = Rng::seed_from_u64(1);
    let mut t = td3(2);
    let l = layout(32);
    let snapshot = |t: &Td3| {
        (
            t.policy.params.clone(),
            t.target_policy.params.clone(),
            t.critic.targets[0].params.clone(),
        )
    };
    let start = snapshot(&t);
    let data = random_batch(32, &mut rng);
    let first = t.update(&l.split(&data).unwrap());
    assert_eq!(
        snapshot(&t),
        start,
        "the first iteration moves only the critics"
    );
    assert!(
        first.get("actor_loss").unwrap().is_nan(),
        "no actor step yet"
    );
    let data = random_batch(32, &mut rng);
    let second = t.update(&l.split(&data).unwrap());
    let after = snapshot(&t);
    assert!(after.0 != start.0 && after.1 != start.1 && after.2 != start.2);
    assert!(second.get("actor_loss").unwrap().is_finite());
}

#[test]
fn actor_gradient_matches_finite_differences_of_the_actor_loss() {
    let mut rng = Rng::seed_from_u64(8);
    let data = random_batch(8, &mut rng);
    let batch = layout(8).split(&data).unwrap();
    let mut t = td3(6);
    let mut buf = t.buffers(8);
    t.actor_loss_and_grad(&batch, &mut buf);
    let grad = t.policy_grads.clone();
    let tol = Tolerance {
        abs: 2e-3,
        rel: 2e-2,
    };
    check_in(
        &mut t,
        |t| &mut t.policy.params[..],
        &grad,
        1e-3,
        tol,
        |t| t.actor_loss_and_grad(&batch, &mut buf) as f64,
    )
    .unwrap_or_else(|m| panic!("policy param {m}"));
    let nonzero = grad.iter().filter(|&&g| g != 0.0).count();
    assert!(nonzero > grad.len() / 2, "most parameters get a gradient");
}

#[test]
fn the_actor_loss_is_minus_q1_at_the_policys_action() {
    // Q_1 alone (not the min of the pair), at a = tanh(mu(s, g)).
    let mut rng = Rng::seed_from_u64(4);
    let data = random_batch(8, &mut rng);
    let batch = layout(8).split(&data).unwrap();
    let mut t = td3(9);
    for p in t.critic.nets[1].params.iter_mut() {
        *p -= 0.3; // Q_2 far below Q_1: the min would pick it.
    }
    let u = forward(&t.policy, &[(batch.obs, 2), (batch.goal, 2)], 8);
    let a: Vec<f32> = u.iter().map(|u| u.tanh()).collect();
    let q1 = forward(
        &t.critic.nets[0],
        &[(batch.obs, 2), (&a, 2), (batch.goal, 2)],
        8,
    );
    let expected = -q1.iter().sum::<f32>() / 8.0;
    let mut buf = t.buffers(8);
    let got = t.actor_loss_and_grad(&batch, &mut buf);
    assert!((got - expected).abs() < 1e-5, "{got} vs {expected}");
}

#[test]
fn critic_learns_the_value_of_a_constant_minus_one_reward() {
    let mut rng = Rng::seed_from_u64(9);
    let mut t = Td3::new(Td3Config::default(), DIMS, &[32, 32], 1);
    let mut last = Scalars::default();
    for _ in 0..400 {
        let mut data = random_batch(64, &mut rng);
        layout(64).split_mut(&mut data).unwrap().done.fill(1.0);
        last = t.update(&layout(64).split(&data).unwrap());
    }
    let (q, loss) = (
        last.get("q_mean").unwrap(),
        last.get("critic_loss").unwrap(),
    );
    assert!((q + 1.0).abs() < 0.05, "q_mean {q}");
    assert!(loss < 1e-2, "critic loss {loss}");
}

#[test]
fn the_actor_moves_toward_the_critics_preferred_action() {
    // Reward grows with the first action coordinate and episodes end at once: Q prefers
    // a_0 = +1, and the deterministic policy must follow.
    let mut rng = Rng::seed_from_u64(2);
    let mut t = Td3::new(Td3Config::default(), DIMS, &[32, 32], 4);
    for _ in 0..1500 {
        let mut data = random_batch(128, &mut rng);
        let v = layout(128).split_mut(&mut data).unwrap();
        for j in 0..128 {
            v.reward[j] = v.action[2 * j];
        }
        v.done.fill(1.0);
        t.update(&layout(128).split(&data).unwrap());
    }
    let head = PolicyHead::Deterministic { noise_std: 0.1 };
    let mut policy = nets::Policy::with_head(2, 2, 2, &[32, 32], head, &mut rng);
    policy.load_flat(t.actor_params().policy).unwrap();
    let mut a = [0.0; 2];
    policy.act(&[0.5, 0.5], &[1.0, -1.0], 0, true, &mut rng, &mut a);
    assert!(
        a[0] > 0.8,
        "action {a:?} should push the rewarded coordinate up"
    );
}

#[test]
fn checkpoint_round_trip_restores_every_network_and_the_delay_phase() {
    let mut rng = Rng::seed_from_u64(3);
    let mut a = td3(1);
    let data = random_batch(8, &mut rng);
    a.update(&layout(8).split(&data).unwrap());
    let mut t = Tensors::default();
    a.export(&mut t);
    let mut b = td3(2);
    b.import(&Tensors::from_bytes(&t.to_bytes().unwrap(), "mem").unwrap())
        .unwrap();
    assert_eq!(a.policy, b.policy);
    assert_eq!(a.target_policy, b.target_policy);
    assert_eq!(a.critic.nets, b.critic.nets);
    assert_eq!(a.critic.targets, b.critic.targets);
    assert_eq!(a.delay_phase, b.delay_phase);
    assert_eq!(b.delay_phase, 1);
    // A run may resume with another delay: the phase is taken modulo it; a phase no
    // config's delay allows is refused, naming it.
    let mut once = Td3::new(
        Td3Config {
            policy_delay: 1,
            ..Td3Config::default()
        },
        DIMS,
        &[16, 16],
        4,
    );
    once.import(&t).unwrap();
    assert_eq!(once.delay_phase, 0);
    t.insert_scalar("td3.delay_phase", config::MAX_POLICY_DELAY as f32);
    let err = b.import(&t).unwrap_err().to_string();
    assert!(err.contains("td3.delay_phase"), "{err}");
}

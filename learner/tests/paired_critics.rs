//! With two threads the twin critics run side by side, one thread each (`TwinCritic`); every
//! pass must then give the bits of one thread, and with three threads (each critic splitting
//! its columns) the same values up to rounding. (Its own test binary: it sets the
//! process-wide thread count.)

use learner::twin::{Dims, TwinCritic};
use rand::{Rng, SeedableRng};

const DIMS: Dims = Dims {
    obs: 5,
    act: 3,
    goal: 5,
};

/// Every output of two regression steps, the target and online minima and both input
/// gradients at batch 150 (three threads: shards of 50 columns), from fixed seeds.
fn passes(threads: usize) -> Vec<f32> {
    nets::parallel::set_threads(threads);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut twin = TwinCritic::new(&[13, 32, 32, 1], DIMS, 1e-3, &mut rng);
    let b = 150;
    let mut data =
        |rows: usize| -> Vec<f32> { (0..rows * b).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let (obs, act, goal, y) = (data(DIMS.obs), data(DIMS.act), data(DIMS.goal), data(1));
    let coeff = data(1);
    let mut out = Vec::new();
    let mut ws = twin.workspace(b);
    // The second step also moves the targets (inside the critics' tasks).
    for tau in [None, Some(0.005)] {
        let (loss, q_mean) = twin.regress(&mut ws, &obs, &act, &goal, &y, tau);
        out.extend([loss, q_mean]);
    }
    let mut fwd = twin.forward_workspace(b);
    let mut min = vec![0.0; b];
    twin.target_min(&mut fwd, &obs, &act, &goal, &mut min);
    out.extend(&min);
    twin.online_min(&mut ws, &obs, &act, &goal, &mut min);
    out.extend(&min);
    twin.min_input_grad(&mut ws, &coeff);
    out.extend(ws.d_input.iter());
    out.push(twin.min_q_action_grad(&mut ws, &obs, &act, &goal, -0.5));
    out.extend(ws.d_action.iter());
    out
}

#[test]
fn side_by_side_critics_give_the_one_thread_bits() {
    let one = passes(1);
    let two = passes(2);
    assert_eq!(one.len(), two.len());
    for (i, (a, b)) in one.iter().zip(&two).enumerate() {
        assert_eq!(
            a.to_bits(),
            b.to_bits(),
            "value {i}: {a} with one thread, {b} with two"
        );
    }
    let three = passes(3);
    for (i, (a, b)) in one.iter().zip(&three).enumerate() {
        assert!(
            (a - b).abs() <= 1e-5 * (1.0 + a.abs()),
            "value {i}: {a} vs {b} (3 threads)"
        );
    }
    assert!(one.iter().all(|v| v.is_finite()) && one.iter().any(|&v| v != 0.0));
}

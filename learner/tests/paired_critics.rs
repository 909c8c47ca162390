//! With two threads the twin critics run side by side, one thread each (`TwinCritic`); every
//! pass must then give the bits of one thread, but for the input gradients through the
//! smaller critic (their columns are cut evenly between the threads, so a product may run
//! over fewer columns and round differently), which must give its values; with three threads
//! (each critic splitting its columns) every value up to rounding. (Its own test binary: it
//! sets the process-wide thread count.)

use learner::twin::{Dims, TwinCritic};
use rand::{Rng, SeedableRng};

const DIMS: Dims = Dims {
    obs: 5,
    act: 3,
    goal: 5,
};

/// Every output of two regression steps and the target and online minima, then both input
/// gradients through the smaller critic, at batch 150 (three threads: shards of 50
/// columns), from fixed seeds, with `shift` added to critic 2's output bias (large: one
/// critic is the smaller on every column).
fn passes(threads: usize, shift: f32) -> (Vec<f32>, Vec<f32>) {
    nets::parallel::set_threads(threads);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut twin = TwinCritic::new(&[13, 32, 32, 1], DIMS, 1e-3, &mut rng);
    *twin.nets[1].params.last_mut().unwrap() += shift;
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
    out.push(twin.min_q_action_grad(&mut ws, &obs, &act, &goal, -0.5));
    let mut grads = ws.d_action.as_slice().to_vec();
    twin.min_input_grad(&mut ws, &coeff);
    grads.extend(ws.d_input.iter());
    (out, grads)
}

fn assert_close(one: &[f32], other: &[f32], what: &str) {
    assert_eq!(one.len(), other.len());
    for (i, (a, b)) in one.iter().zip(other).enumerate() {
        assert!(
            (a - b).abs() <= 1e-5 * (1.0 + a.abs()),
            "{what} {i}: {a} with one thread, {b}"
        );
    }
}

#[test]
fn side_by_side_critics_give_the_one_thread_bits() {
    let (one, one_grads) = passes(1, 0.0);
    let (two, two_grads) = passes(2, 0.0);
    assert_eq!(one.len(), two.len());
    for (i, (a, b)) in one.iter().zip(&two).enumerate() {
        assert_eq!(
            a.to_bits(),
            b.to_bits(),
            "value {i}: {a} with one thread, {b} with two"
        );
    }
    assert_close(&one_grads, &two_grads, "gradient (2 threads)");
    let (three, three_grads) = passes(3, 0.0);
    assert_close(&one, &three, "value (3 threads)");
    assert_close(&one_grads, &three_grads, "gradient (3 threads)");
    assert!(one.iter().all(|v| v.is_finite()) && one.iter().any(|&v| v != 0.0));
    assert!(one_grads.iter().any(|&v| v != 0.0));
    // (One test: the thread count is process-wide.) The gradient when one critic is the
    // smaller everywhere: critic 2 far above (critic 1 the smaller on all 150 columns), then
    // far below.
    for shift in [50.0, -50.0] {
        let (_, one) = passes(1, shift);
        let (_, two) = passes(2, shift);
        assert!(one.iter().any(|&v| v != 0.0));
        assert_close(
            &one,
            &two,
            &format!("gradient with critic 2 shifted by {shift}"),
        );
    }
}

//! Synthetic batches for the methods' tests: 2-d states, goals and actions.

use nets::{concat_rows, Mlp};
use rand::Rng;
use wire::layout::BatchLayout;

/// B transitions of 2-d states, goals and actions, with `subgoals` candidates.
pub fn layout(b: u32, subgoals: u32) -> BatchLayout {
    BatchLayout {
        batch: b,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
        subgoals,
        max_horizon: 0,
        achieved: false,
    }
}

/// A batch of `l`: states, goals, subgoal candidates and achieved goals uniform in
/// [-3, 3], actions in [-1, 1], horizons uniform in `0..=l.max_horizon`, reward -1, and done
/// with probability `done` (no draws when it is 0).
pub fn random_batch(l: BatchLayout, done: f32, rng: &mut impl Rng) -> Vec<f32> {
    let mut data = vec![0.0; l.payload_len()];
    let v = l.split_mut(&mut data).unwrap();
    for x in v
        .obs
        .iter_mut()
        .chain(v.next_obs.iter_mut())
        .chain(v.goal.iter_mut())
        .chain(v.subgoals.iter_mut())
        .chain(v.next_achieved.iter_mut())
    {
        *x = rng.random_range(-3.0..3.0);
    }
    for x in v.action.iter_mut() {
        *x = rng.random_range(-1.0..1.0);
    }
    for tau in v.horizon.iter_mut() {
        *tau = rng.random_range(0..=l.max_horizon) as f32;
    }
    v.reward.fill(-1.0);
    if done > 0.0 {
        for d in v.done.iter_mut() {
            *d = (rng.random::<f32>() < done) as u8 as f32;
        }
    }
    // Drawn last, so that the other fields' draws do not depend on the layout's flags.
    for x in v.achieved.iter_mut() {
        *x = rng.random_range(-3.0..3.0);
    }
    data
}

/// Outputs of `net` on the columns `[x_1; x_2; ...]` of the row-major parts, in f64 (the
/// methods' tests recompute their targets from these).
pub fn forward(net: &Mlp, parts: &[(&[f32], usize)], b: usize) -> Vec<f64> {
    let mut ws = net.workspace(b);
    concat_rows(ws.input_mut(), parts);
    net.forward(&mut ws);
    ws.output().iter().map(|&x| f64::from(x)).collect()
}

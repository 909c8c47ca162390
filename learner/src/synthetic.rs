//! Synthetic batches for the update benchmark and the tests that run whole updates: every
//! field uniform in [-1, 1], reward -1, done where its draw exceeds 0.8, as many subgoal
//! candidates as transitions.

use rand::Rng;
use wire::layout::BatchLayout;

/// A batch of `b` transitions with states and goals of `dim` numbers and actions of `act`.
pub fn batch(b: u32, dim: u32, act: u32, rng: &mut impl Rng) -> (BatchLayout, Vec<f32>) {
    let l = BatchLayout {
        batch: b,
        obs_dim: dim,
        goal_dim: dim,
        act_dim: act,
        subgoals: b,
        max_horizon: 0,
        achieved: false,
    };
    let mut data: Vec<f32> = (0..l.payload_len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let v = l.split_mut(&mut data).expect("a layout's own payload");
    v.reward.fill(-1.0);
    v.done.iter_mut().for_each(|d| *d = (*d > 0.8) as u8 as f32);
    (l, data)
}

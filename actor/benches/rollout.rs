//! Environment steps per second of one actor's rollout loop on the point U-maze, one thread:
//! the bare environment, random actions, and the [256, 256] policy's forward pass per step.
//! Run: `cargo bench -p actor --bench rollout`.

use actor::run_episode;
use envs::{EnvRng, GoalEnv};
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn steps_per_s(
    env: &mut dyn GoalEnv,
    rng: &mut EnvRng,
    mut choose: impl FnMut(&[f32], &[f32], &mut [f32], &mut EnvRng),
) -> f64 {
    let mut rates = Vec::new();
    for _ in 0..5 {
        let (t, mut steps) = (Instant::now(), 0usize);
        while t.elapsed().as_secs_f64() < 0.5 {
            let task = env.sample_task(rng);
            let mut r = EnvRng::seed_from_u64(rng.random());
            steps += run_episode(env, &task, |_, o, g, a| choose(o, g, a, &mut r))
                .unwrap()
                .actions
                .len()
                / 2;
        }
        rates.push(steps as f64 / t.elapsed().as_secs_f64());
    }
    rates.sort_by(|a, b| a.total_cmp(b));
    rates[2]
}

fn main() {
    let config = config::EnvConfig::default();
    let mut env = envs::make(&config).unwrap();
    let mut rng = EnvRng::seed_from_u64(0);
    let mut policy = nets::Policy::new(2, 2, 2, &[256, 256], &mut rng);
    let random = steps_per_s(env.as_mut(), &mut rng, |_, _, a, r| {
        a.iter_mut().for_each(|v| *v = r.random_range(-1.0..=1.0))
    });
    let sampled = steps_per_s(env.as_mut(), &mut rng, |o, g, a, r| {
        policy.act(o, g, 0, false, r, a)
    });
    println!("point U-maze actor, 1 thread: {random:.0} steps/s with random actions, {sampled:.0} steps/s with the [256,256] policy (sampled), median of 5 x 0.5 s");
}

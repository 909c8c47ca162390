//! Environment steps per second of one environment on one core: the rapier3d ant in the U-maze
//! and push-and-reach, with uniformly random actions (drawn before timing) and resets at the
//! end of every episode (ant 600 steps, push 100), as a training actor runs them.
//!
//!   cargo bench -p envs --bench throughput -- [SECONDS]
//!
//! Prints one CSV line per environment: `env,steps,seconds,steps_per_s`.
//! `bench/env_throughput.sh` runs it in rounds interleaved with MuJoCo's Ant-v5.

use envs::{EnvRng, GoalEnv};
use rand::{Rng, SeedableRng};
use std::time::{Duration, Instant};

fn measure(name: &str, env: &mut dyn GoalEnv, seconds: f64) {
    let spec = env.spec();
    let mut rng = EnvRng::seed_from_u64(0);
    let actions: Vec<f32> = (0..4096 * spec.act_dim)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let budget = Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let mut steps = 0usize;
    while start.elapsed() < budget {
        let task = env.sample_task(&mut rng);
        env.reset(&task).expect("sampled tasks are valid");
        for t in 0..spec.max_episode_steps {
            let k = (steps + t) % 4096;
            env.step(&actions[k * spec.act_dim..(k + 1) * spec.act_dim]);
        }
        steps += spec.max_episode_steps;
    }
    let secs = start.elapsed().as_secs_f64();
    println!("{name},{steps},{secs:.3},{:.1}", steps as f64 / secs);
}

fn main() {
    let seconds: f64 = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .map_or(3.0, |a| a.parse().expect("SECONDS must be a number"));
    let maze = envs::Maze::resolve("U").expect("built-in maze");
    let mut ant = envs::AntMaze::new(maze, envs::ant::AntParams::default(), None);
    measure("rapier_ant_maze_u", &mut ant, seconds);
    let mut push = envs::PushAndReach::new(envs::push::PushParams::default(), None);
    measure("rapier_push_and_reach", &mut push, seconds);
}

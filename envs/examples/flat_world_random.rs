//! How much credit Flat World's single-object task gives a uniformly random policy: the
//! share of episodes in which the agent holds object 0 at some step, for how many steps, and
//! how far object 0 moves. `cargo run --release -p envs --example flat_world_random [EPISODES]`

use config::FlatWorldTask;
use envs::{flat_world, EnvRng, FlatWorld, GoalEnv};
use rand::{Rng, SeedableRng};

fn main() {
    let episodes: usize = match std::env::args().nth(1).map(|a| a.parse()) {
        None => 2000,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("usage: flat_world_random [EPISODES > 0]");
            std::process::exit(2);
        }
    };
    let mut env = FlatWorld::new(None, FlatWorldTask::FirstObject, flat_world::OBJECTS);
    let steps = env.spec().max_episode_steps;
    let mut rng = EnvRng::seed_from_u64(0);
    let (mut holding, mut held_steps, mut moved) = (0usize, 0usize, 0.0f64);
    for _ in 0..episodes {
        let task = env.sample_task(&mut rng);
        env.reset(&task).expect("a sampled task is valid");
        let start = [env.observation()[0], env.observation()[1]];
        let mut held = 0;
        for _ in 0..steps {
            let action: [f32; flat_world::ACT_DIM] =
                std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            env.step(&action);
            held += usize::from(env.held() == Some(0));
        }
        holding += usize::from(held > 0);
        held_steps += held;
        let end = env.observation();
        moved += f64::from((end[0] - start[0]).hypot(end[1] - start[1]));
    }
    let n = episodes as f64;
    println!(
        "{episodes} random episodes of {steps} steps: object 0 held in {:.1}% of them, \
         {:.2} steps per episode on average; it moved {:.2} on average",
        100.0 * holding as f64 / n,
        held_steps as f64 / n,
        moved / n
    );
}

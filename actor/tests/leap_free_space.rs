//! LEAP's planner on a trained case: the TDM policy, critic f_1 and VAE decoder of a 40k-step
//! LEAP run on the point U-maze (`deploy/configs/point-u-leap.toml`, seed 1, commit f89ad3b,
//! where this run solved the hard test from 15k steps), exported by `leap_probe` into
//! `tests/fixtures/leap_point_u.safetensors`, plan the hard test's tasks (one arm's end to the
//! other's, around the wall) at the config's CEM size (250 x 10).
//!
//! What it holds to, measured here (30 hard tasks, 330 subgoals): 250 (76%) of the first
//! plans' subgoals in free space and 297 (90%) within the success radius (0.5) of it, about
//! as often as the decoder's own prior samples lie in free space (88%); the rest sit mostly in
//! segments that are not the plan's longest, where LEAP's cost (the longest segment, plus the
//! prior) asks nothing of them. With the critic's term removed from the cost (the prior alone
//! choosing), 206 (62%) are in free space, and the first bound fails. (`leap_probe` on the
//! same networks at the paper's CEM size, 1000 x 15: 75% and 88% of 110.) Planned episodes
//! solve 10 of 10 hard tasks; the TDM policy alone 0 of 10.

use actor::leap::{segment_lengths, LeapAgent, PlannerConfig, SubgoalPlanner};
use config::ExperimentConfig;
use envs::maze::Maze;
use envs::EnvRng;
use nets::checkpoint::Tensors;
use rand::SeedableRng;
use std::path::Path;

#[test]
fn a_trained_planners_subgoals_lie_in_the_mazes_free_space_and_solve_the_hard_test() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config =
        ExperimentConfig::from_file(&root.join("../deploy/configs/point-u-leap.toml")).unwrap();
    let tensors = Tensors::load(&root.join("tests/fixtures/leap_point_u.safetensors")).unwrap();
    let mut env = envs::make(&config.env).unwrap();
    let spec = env.spec();
    let mut rng = EnvRng::seed_from_u64(3);
    let mut leap = LeapAgent::new(&config, &spec, &mut rng);
    leap.nets.policy.import("policy", &tensors).unwrap();
    leap.nets.critic.import("critic1", &tensors).unwrap();
    leap.nets.decoder.import("vae.decoder", &tensors).unwrap();
    let maze = Maze::resolve(&config.env.maze).unwrap();

    let k = config.leap.subgoals as usize;
    let mut planner = SubgoalPlanner::new(&leap.nets, PlannerConfig::new(&config.leap, k));
    let taus: Vec<u32> = segment_lengths(spec.max_episode_steps, k + 1, config.tdm.max_horizon)
        .into_iter()
        .map(|n| n as u32 - 1)
        .collect();
    let radius = envs::point_maze::SUCCESS_RADIUS;
    let (mut free, mut near, mut total) = (0, 0, 0);
    for _ in 0..30 {
        let task = env.sample_hard_task(&mut rng);
        let plan = planner.plan(&leap.nets, &task.start, &task.goal, &taus, None, &mut rng);
        for x in plan.subgoals.chunks(2) {
            total += 1;
            free += usize::from(maze.is_free([x[0], x[1]]));
            near += usize::from(maze.free_within([x[0], x[1]], radius));
        }
    }
    println!("of {total} subgoals {free} in free space, {near} within {radius} of it");
    assert!(
        free * 10 >= total * 7 && near * 20 >= total * 17,
        "of {total} subgoals {free} in free space, {near} within {radius} of it"
    );

    let mut solved = 0;
    for _ in 0..10 {
        let task = env.sample_hard_task(&mut rng);
        solved += usize::from(
            leap.episode(env.as_mut(), &task, k, &mut rng)
                .unwrap()
                .0
                .success,
        );
    }
    println!("planned episodes solved {solved} of 10 hard tasks");
    assert!(
        solved >= 9,
        "planned episodes solved {solved} of 10 hard tasks"
    );
}

//! The actor's rollout logic, independent of any transport (the binary ships its episodes).

use anyhow::{Context, Result};
use envs::{GoalEnv, Task};

/// One episode's data, laid out as the episode payload.
pub struct Episode {
    pub observations: Vec<f32>,
    pub achieved: Vec<f32>,
    pub actions: Vec<f32>,
    pub goal: Vec<f32>,
    pub success: bool,
    pub final_distance: f32,
}

/// Runs one episode of `task`, choosing actions with `choose(obs, goal, action)`; it ends
/// at success or after the environment's horizon.
pub fn run_episode(
    env: &mut dyn GoalEnv,
    task: &Task,
    mut choose: impl FnMut(&[f32], &[f32], &mut [f32]),
) -> Result<Episode> {
    env.reset(task).context("resetting the environment")?;
    let spec = env.spec();
    let mut ep = Episode {
        observations: env.observation().to_vec(),
        achieved: env.achieved_goal().to_vec(),
        actions: Vec::with_capacity(spec.max_episode_steps * spec.act_dim),
        goal: env.desired_goal().to_vec(),
        success: false,
        final_distance: 0.0,
    };
    let mut action = vec![0.0; spec.act_dim];
    for _ in 0..spec.max_episode_steps {
        choose(env.observation(), env.desired_goal(), &mut action);
        env.step(&action);
        ep.actions.extend_from_slice(&action);
        ep.observations.extend_from_slice(env.observation());
        ep.achieved.extend_from_slice(env.achieved_goal());
        if env.is_success() {
            ep.success = true;
            break;
        }
    }
    ep.final_distance = env
        .goal_reward()
        .distance(env.achieved_goal(), env.desired_goal());
    Ok(ep)
}

//! A point mass of radius 0.75 (the ant's footprint) moved by a clipped 2-D velocity action
//! in one of the mazes. Observation = achieved goal = desired-goal layout = xy.

use crate::maze::Maze;
use crate::{
    action_entry, EnvDescription, EnvError, EnvRng, EnvSpec, GoalEnv, GoalReward, Task, TaskSampler,
};

/// Success radius of every maze task (RIS paper).
pub const SUCCESS_RADIUS: f32 = 0.5;

pub struct PointMaze {
    maze: Maze,
    step_size: f32,
    description: EnvDescription,
    pos: [f32; 2],
    goal: [f32; 2],
}

impl PointMaze {
    /// `step_size` is the displacement per axis at |a| = 1; `max_episode_steps` overrides
    /// the maze's horizon.
    pub fn new(maze: Maze, step_size: f32, max_episode_steps: Option<u32>) -> Self {
        let pos = maze.hard_test.start.center();
        let goal = maze.hard_test.goal.center();
        Self {
            description: describe(&maze, max_episode_steps),
            maze,
            step_size,
            pos,
            goal,
        }
    }

    pub fn maze(&self) -> &Maze {
        &self.maze
    }

    pub fn position(&self) -> [f32; 2] {
        self.pos
    }
}

fn point(values: &[f32], what: &'static str) -> Result<[f32; 2], EnvError> {
    match values {
        [x, y] => Ok([*x, *y]),
        _ => Err(EnvError::Shape {
            what,
            got: values.len(),
            expected: 2,
        }),
    }
}

/// A training task: start and goal uniform over the maze's free space.
pub(crate) fn task(maze: &Maze, rng: &mut EnvRng) -> Task {
    Task {
        start: maze.sample_free(rng).to_vec(),
        goal: maze.sample_free(rng).to_vec(),
    }
}

/// The point maze's dimensions, reward, goal bounds and tasks; `max_episode_steps`
/// overrides the maze's horizon.
pub fn describe(maze: &Maze, max_episode_steps: Option<u32>) -> EnvDescription {
    let b = maze.center_bounds();
    EnvDescription {
        spec: EnvSpec {
            obs_dim: 2,
            goal_dim: 2,
            act_dim: 2,
            max_episode_steps: max_episode_steps.unwrap_or(maze.max_episode_steps) as usize,
        },
        goal_reward: GoalReward::xy(2, SUCCESS_RADIUS),
        goal_bounds: vec![(b.x[0], b.x[1]), (b.y[0], b.y[1])],
        tasks: TaskSampler::PointMaze(maze.clone()),
    }
}

impl GoalEnv for PointMaze {
    fn description(&self) -> &EnvDescription {
        &self.description
    }

    fn sample_hard_task(&self, rng: &mut EnvRng) -> Task {
        Task {
            start: self.maze.hard_test.start.sample(rng).to_vec(),
            goal: self.maze.hard_test.goal.sample(rng).to_vec(),
        }
    }

    fn goal_set_len(&self) -> usize {
        self.maze.goal_set.as_ref().map_or(0, |s| s.centers.len())
    }

    fn sample_goal_set_task(&self, index: usize, rng: &mut EnvRng) -> Option<Task> {
        let goal = self.maze.goal_set.as_ref()?.goal_box(index)?;
        Some(Task {
            start: self.maze.hard_test.start.sample(rng).to_vec(),
            goal: goal.sample(rng).to_vec(),
        })
    }

    fn reset(&mut self, task: &Task) -> Result<(), EnvError> {
        let start = point(&task.start, "start")?;
        let goal = point(&task.goal, "goal")?;
        if !self.maze.is_free(start) {
            return Err(EnvError::NotFree("start"));
        }
        self.pos = start;
        self.goal = goal;
        Ok(())
    }

    fn step(&mut self, action: &[f32]) {
        let delta = [
            action_entry(action, 0) * self.step_size,
            action_entry(action, 1) * self.step_size,
        ];
        self.pos = self.maze.slide(self.pos, delta);
    }

    fn observation(&self) -> &[f32] {
        &self.pos
    }

    fn achieved_goal(&self) -> &[f32] {
        &self.pos
    }

    fn desired_goal(&self) -> &[f32] {
        &self.goal
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn env() -> PointMaze {
        PointMaze::new(Maze::resolve("U").unwrap(), 0.5, None)
    }

    #[test]
    fn actions_are_clipped_and_scaled() {
        let mut e = env();
        e.reset(&Task {
            start: vec![-2.25, 0.0],
            goal: vec![0.0, -7.5],
        })
        .unwrap();
        e.step(&[5.0, -0.5]);
        assert_eq!(e.observation(), &[-1.75, -0.25]);
        e.step(&[f32::NAN, 0.0]);
        assert_eq!(e.observation(), &[-1.75, -0.25]);
    }

    #[test]
    fn success_and_rewards_follow_the_xy_distance() {
        let r = env().goal_reward();
        let achieved = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0];
        let desired = [0.49, 0.0, 0.5, 0.0, 1.0, 1.3];
        let mut out = [0.0; 3];
        r.is_success(&achieved, &desired, &mut out);
        assert_eq!(out, [1.0, 0.0, 1.0]);
        r.compute_reward(&achieved, &desired, &mut out);
        assert_eq!(out, [-1.0; 3]);
    }

    #[test]
    fn tasks_lie_in_their_boxes_and_reset_rejects_walls() {
        let mut e = env();
        let mut rng = EnvRng::seed_from_u64(3);
        for _ in 0..100 {
            let t = e.sample_hard_task(&mut rng);
            assert!(e.maze().hard_test.start.contains([t.start[0], t.start[1]]));
            assert!(e.maze().hard_test.goal.contains([t.goal[0], t.goal[1]]));
        }
        let bad = Task {
            start: vec![0.0, 0.0],
            goal: vec![0.0, 0.0],
        };
        assert!(matches!(e.reset(&bad), Err(EnvError::NotFree("start"))));
        let short = Task {
            start: vec![0.0],
            goal: vec![0.0, 0.0],
        };
        assert!(matches!(e.reset(&short), Err(EnvError::Shape { .. })));
    }

    #[test]
    fn goal_set_tasks_follow_the_mazes_goal_list() {
        let mut rng = EnvRng::seed_from_u64(4);
        let u = env();
        assert_eq!(u.goal_set_len(), 0);
        assert!(u.sample_goal_set_task(0, &mut rng).is_none());
        let s = PointMaze::new(Maze::resolve("S").unwrap(), 0.5, None);
        assert_eq!(s.goal_set_len(), 8);
        let t = s.sample_goal_set_task(3, &mut rng).unwrap();
        // Goal 3 of the S-maze set is (0, 0) +- 0.25.
        assert!(t.goal[0].abs() <= 0.25 && t.goal[1].abs() <= 0.25, "{t:?}");
        assert!(s.maze().hard_test.start.contains([t.start[0], t.start[1]]));
        assert!(s.sample_goal_set_task(8, &mut rng).is_none());
    }

    #[test]
    fn a_scripted_path_reaches_the_hard_goal() {
        let mut e = env();
        let t = Task {
            start: vec![-2.25, 7.5],
            goal: vec![2.25, 7.5],
        };
        e.reset(&t).unwrap();
        // Down the left corridor, across the passage, up the right corridor.
        for a in [[0.0, -1.0]; 32]
            .iter()
            .chain(&[[1.0, 0.0]; 9])
            .chain(&[[0.0, 1.0]; 32])
        {
            e.step(a);
        }
        assert!(e.is_success(), "ended at {:?}", e.position());
    }
}

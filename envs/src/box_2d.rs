//! Box 2D, the ODAC chapter's navigation task (thesis §2.3.5, appendix B.4.1): a point in
//! a square world that must go around a box between its start and its goal.
//!
//! Variant implemented: the appendix calls the state "a 4x4 with a 2x2 box", which its own
//! start (-3.5, -2) and goal (3.5, 2) contradict; both sizes are read as half-widths, as in
//! the authors' environment (multiworld's `Point2D-Box-Wall-ActionScale0p2-FixedInitAndGoal`):
//! the world is [-4, 4]^2, the box [-2, 2]^2, and the agent a disc of radius 0.5, so its
//! centre stays out of [-2.5, 2.5]^2. Every episode starts at (-3.5, -2) and pursues
//! (3.5, 2) (the chapter commands one fixed far goal). The action a in [-1, 1]^2 gets
//! Gaussian noise of 10% of its largest magnitude (std 0.1), is clipped back to [-1, 1]^2
//! and moves the agent by 0.2 a; a move is clipped to the world and resolved against the box
//! one axis at a time, so the agent slides along the box's faces. Observation = achieved
//! goal = xy. Success within 0.6 of the goal (multiworld's target radius; the thesis states
//! none). Episodes do not end at success (the chapter's tasks give no termination): the
//! final distance is the one after the whole horizon.

use crate::{
    action_entry, EnvDescription, EnvError, EnvRng, EnvSpec, GoalEnv, GoalReward, Task, TaskSampler,
};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Half-width of the world.
pub const WORLD: f32 = 4.0;
/// Half-width of the box at the centre.
pub const BOX: f32 = 2.0;
/// The agent's radius: its centre keeps this far from the box.
pub const AGENT_RADIUS: f32 = 0.5;
/// Half-width of the square the agent's centre cannot enter.
pub const BLOCKED: f32 = BOX + AGENT_RADIUS;
pub const START: [f32; 2] = [-3.5, -2.0];
pub const GOAL: [f32; 2] = [3.5, 2.0];
/// Largest speed per axis and step.
pub const MAX_SPEED: f32 = 0.2;
/// Standard deviation of the noise on each action entry: 10% of its largest magnitude, 1.
pub const ACTION_NOISE: f32 = 0.1;
pub const SUCCESS_RADIUS: f32 = 0.6;
/// The thesis' horizon for Box 2D (Table B.2).
pub const MAX_EPISODE_STEPS: usize = 100;

pub struct Box2d {
    description: EnvDescription,
    pos: [f32; 2],
    goal: [f32; 2],
    noise: EnvRng,
}

/// The one task: the fixed start and goal.
pub(crate) fn task() -> Task {
    Task {
        start: START.to_vec(),
        goal: GOAL.to_vec(),
    }
}

/// Dimensions, reward, bounds and the task without an instance.
pub fn describe(max_episode_steps: Option<u32>) -> EnvDescription {
    EnvDescription {
        spec: EnvSpec {
            obs_dim: 2,
            goal_dim: 2,
            act_dim: 2,
            max_episode_steps: max_episode_steps.map_or(MAX_EPISODE_STEPS, |n| n as usize),
        },
        goal_reward: GoalReward::xy(2, SUCCESS_RADIUS),
        goal_bounds: vec![(-WORLD, WORLD), (-WORLD, WORLD)],
        tasks: TaskSampler::Box2d,
    }
}

/// Whether the agent's centre at `p` would overlap the box.
pub fn in_box(p: [f32; 2]) -> bool {
    p[0].abs() < BLOCKED && p[1].abs() < BLOCKED
}

/// Where the agent's centre at `from` (clear of the box) ends after moving by `delta`:
/// clipped to the world, then each axis in turn stopped where it would touch the box.
pub fn resolve_move(from: [f32; 2], delta: [f32; 2]) -> [f32; 2] {
    let mut p = from;
    for axis in 0..2 {
        let mut q = p;
        q[axis] = (p[axis] + delta[axis]).clamp(-WORLD, WORLD);
        if in_box(q) {
            // Stop at the face on the side the point came from.
            q[axis] = if p[axis] <= -BLOCKED {
                -BLOCKED
            } else {
                BLOCKED
            };
        }
        p = q;
    }
    p
}

impl Box2d {
    pub fn new(max_episode_steps: Option<u32>) -> Self {
        Self {
            description: describe(max_episode_steps),
            pos: START,
            goal: GOAL,
            noise: EnvRng::seed_from_u64(0),
        }
    }

    pub fn position(&self) -> [f32; 2] {
        self.pos
    }
}

fn point(values: &[f32], what: &'static str) -> Result<[f32; 2], EnvError> {
    match values {
        [x, y] if x.is_finite() && y.is_finite() => Ok([*x, *y]),
        [_, _] => Err(EnvError::NotFree(what)),
        _ => Err(EnvError::Shape {
            what,
            got: values.len(),
            expected: 2,
        }),
    }
}

/// Whether `p` is a position the point can occupy.
fn is_free(p: [f32; 2]) -> bool {
    p[0].abs() <= WORLD && p[1].abs() <= WORLD && !in_box(p)
}

impl GoalEnv for Box2d {
    fn description(&self) -> &EnvDescription {
        &self.description
    }

    fn sample_hard_task(&self, _rng: &mut EnvRng) -> Task {
        task()
    }

    fn reseed(&mut self, seed: u64) {
        self.noise = EnvRng::seed_from_u64(seed);
    }

    fn reset(&mut self, task: &Task) -> Result<(), EnvError> {
        let start = point(&task.start, "start")?;
        let goal = point(&task.goal, "goal")?;
        if !is_free(start) {
            return Err(EnvError::NotFree("start"));
        }
        if !is_free(goal) {
            return Err(EnvError::NotFree("goal"));
        }
        (self.pos, self.goal) = (start, goal);
        Ok(())
    }

    fn step(&mut self, action: &[f32]) {
        let noise = Normal::new(0.0, ACTION_NOISE).expect("valid noise");
        let delta = [0, 1].map(|i| {
            let noisy = action_entry(action, i) + noise.sample(&mut self.noise);
            MAX_SPEED * noisy.clamp(-1.0, 1.0)
        });
        self.pos = resolve_move(self.pos, delta);
    }

    fn ends_at_success(&self) -> bool {
        false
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

    fn quiet(actions: &[[f32; 2]]) -> [f32; 2] {
        // Moves without noise, through the same resolution as `step`.
        actions.iter().fold(START, |p, a| {
            resolve_move(p, [MAX_SPEED * a[0], MAX_SPEED * a[1]])
        })
    }

    #[test]
    fn the_box_blocks_the_straight_line_and_the_point_slides_along_its_faces() {
        // Heading straight for the goal, the agent stops at the box's left face and slides
        // up it: it never overlaps the box.
        let dir = [GOAL[0] - START[0], GOAL[1] - START[1]];
        let n = dir[0].abs().max(dir[1].abs());
        let straight = [dir[0] / n, dir[1] / n];
        let mut p = START;
        for _ in 0..30 {
            p = resolve_move(p, [MAX_SPEED * straight[0], MAX_SPEED * straight[1]]);
            assert!(!in_box(p), "{p:?} is inside the box");
        }
        assert_eq!(p[0], -BLOCKED);
        assert!(p[1] > 1.0, "{p:?}");
        // Around the bottom: down 1 to clear the box, right 7, up 5.
        let mut route = vec![[0.0, -1.0]; 5];
        route.extend(vec![[1.0, 0.0]; 35]);
        route.extend(vec![[0.0, 1.0]; 25]);
        let end = quiet(&route);
        assert!(
            (end[0] - 3.5).abs() < 1e-4 && (end[1] - 2.0).abs() < 1e-4,
            "{end:?}"
        );
        // Moving right from the left side at the box's height stops at its face.
        assert_eq!(resolve_move([-3.0, 0.0], [1.0, 0.0]), [-BLOCKED, 0.0]);
        // The world's walls clip.
        assert_eq!(quiet(&vec![[-1.0, -1.0]; 30]), [-WORLD, -WORLD]);
    }

    #[test]
    fn steps_are_noisy_with_the_stated_spread_and_reseeding_repeats_them() {
        let mut env = Box2d::new(None);
        let task = env.sample_task(&mut EnvRng::seed_from_u64(0));
        env.reseed(7);
        env.reset(&task).unwrap();
        let mut deltas = Vec::new();
        for _ in 0..2000 {
            let before = env.position();
            env.step(&[0.5, 0.0]);
            let after = env.position();
            deltas.push(after[1] - before[1]);
            env.reset(&task).unwrap();
        }
        let mean = deltas.iter().sum::<f32>() / deltas.len() as f32;
        let var = deltas.iter().map(|d| (d - mean).powi(2)).sum::<f32>() / deltas.len() as f32;
        // The y component is pure noise: mean 0, std 0.2 * 0.1 (clipping at |a| = 1 is
        // 10 standard deviations away).
        assert!(mean.abs() < 0.002, "mean {mean}");
        let std = var.sqrt();
        assert!((std - MAX_SPEED * ACTION_NOISE).abs() < 0.002, "std {std}");
        let mut again = Box2d::new(None);
        again.reseed(7);
        again.reset(&task).unwrap();
        again.step(&[0.5, 0.0]);
        assert!((again.position()[1] - (START[1] + deltas[0])).abs() < 1e-6);
        assert!(!env.ends_at_success());
    }

    #[test]
    fn the_task_is_fixed_success_is_within_the_radius_and_bad_tasks_are_refused() {
        let mut env = Box2d::new(Some(50));
        assert_eq!(env.spec().max_episode_steps, 50);
        let mut rng = EnvRng::seed_from_u64(1);
        assert_eq!(env.sample_task(&mut rng), env.sample_hard_task(&mut rng));
        env.reset(&Task {
            start: vec![3.0, 2.3],
            goal: GOAL.to_vec(),
        })
        .unwrap();
        assert!(env.is_success());
        for (start, goal) in [
            (vec![0.0, 0.0], GOAL.to_vec()),
            (START.to_vec(), vec![5.0, 0.0]),
            (vec![f32::NAN, 0.0], GOAL.to_vec()),
        ] {
            assert!(env.reset(&Task { start, goal }).is_err());
        }
        assert!(env
            .reset(&Task {
                start: vec![1.0],
                goal: GOAL.to_vec()
            })
            .is_err());
    }
}

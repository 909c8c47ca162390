//! Flat World, DisCo RL's two-dimensional pick-and-place world (thesis §5.1.4 and appendix
//! E.1.2): an agent and 4 objects in an enclosed 8 x 8 square. The action moves the agent
//! by at most 1 unit per axis and its third entry grabs: when positive, the agent picks up
//! the closest object within 1 unit (ties to the lowest index) unless it holds one already;
//! when not positive, it drops what it holds. A held object moves rigidly with the agent.
//!
//! Variant implemented: the square is [-4, 4]^2; the state lists the 4 objects' xy first
//! and the agent's last (so the objects are the goal's first 4 xy pairs, which
//! [`GoalReward`]'s success checks); a move is clipped so that the agent and what it holds
//! stay inside. Starts and final goals put everything uniformly at random (Table E.1:
//! "objects in random positions"); success is every object within 1 unit of its place in
//! the final goal, and [`objects_placed`] counts them (the thesis' Flat World metric).
//! The episode runs its whole horizon (100, Table E.3).
//!
//! `env.flat_world_objects` makes a world of fewer objects (1 to 4; the state is then
//! 2 x objects + 2 long): the DisCo authors' single-object launch scripts (rlkit's `sets`
//! experiments) use one, so that every grab is the task's.
//!
//! The single-object tasks ([`FlatWorldTask::OracleGoal`], [`FlatWorldTask::FirstObject`])
//! want object 0 at [`TARGET`] from a uniform start; their score is 1 when it is within 1.

use crate::{
    action_entry, EnvDescription, EnvError, EnvRng, EnvSpec, GoalEnv, GoalReward, Task, TaskSampler,
};
use config::FlatWorldTask;
use rand::Rng;

/// Objects of the thesis' world (DisCo's goal distributions are over it).
pub const OBJECTS: usize = 4;
/// Objects' xy, then the agent's.
pub const STATE_DIM: usize = state_dim(OBJECTS);
pub const ACT_DIM: usize = 3;
/// Half-width of the world.
pub const HALF: f32 = 4.0;
/// Largest move per axis and step, and the reach of a grab.
pub const MAX_STEP: f32 = 1.0;
pub const GRAB_RADIUS: f32 = 1.0;
/// An object counts as placed within this distance of its goal.
pub const SUCCESS_RADIUS: f32 = 1.0;
pub const MAX_EPISODE_STEPS: usize = 100;
/// Where the single-object tasks (and DisCo's `single`) want object 0.
pub const TARGET: [f32; 2] = [2.0, 2.0];

/// The length of a state of a world of `objects` objects.
pub const fn state_dim(objects: usize) -> usize {
    2 * objects + 2
}

pub struct FlatWorld {
    description: EnvDescription,
    kind: FlatWorldTask,
    objects: usize,
    state: Vec<f32>,
    goal: Vec<f32>,
    held: Option<usize>,
}

/// Everything uniformly in the square of a world of `objects` objects.
pub(crate) fn random_state_of(objects: usize, rng: &mut EnvRng) -> Vec<f32> {
    (0..state_dim(objects))
        .map(|_| rng.random_range(-HALF..HALF))
        .collect()
}

pub(crate) fn task(kind: FlatWorldTask, objects: usize, rng: &mut EnvRng) -> Task {
    let start = random_state_of(objects, rng);
    let goal = match kind {
        FlatWorldTask::AllObjects => random_state_of(objects, rng),
        FlatWorldTask::OracleGoal | FlatWorldTask::FirstObject => {
            let mut g = start.clone();
            g[..2].copy_from_slice(&TARGET);
            g
        }
    };
    Task { start, goal }
}

/// Whether object 0 lies within 1 of [`TARGET`].
pub fn first_object_placed(state: &[f32]) -> bool {
    (state[0] - TARGET[0]).hypot(state[1] - TARGET[1]) < SUCCESS_RADIUS
}

pub fn describe(
    max_episode_steps: Option<u32>,
    kind: FlatWorldTask,
    objects: usize,
) -> EnvDescription {
    let dim = state_dim(objects);
    EnvDescription {
        spec: EnvSpec {
            obs_dim: dim,
            goal_dim: dim,
            act_dim: ACT_DIM,
            max_episode_steps: max_episode_steps.map_or(MAX_EPISODE_STEPS, |n| n as usize),
        },
        goal_reward: GoalReward {
            points: match kind {
                FlatWorldTask::AllObjects | FlatWorldTask::OracleGoal => objects,
                FlatWorldTask::FirstObject => 1,
            },
            ..GoalReward::xy(dim, SUCCESS_RADIUS)
        },
        goal_bounds: vec![(-HALF, HALF); dim],
        tasks: TaskSampler::FlatWorld { kind, objects },
    }
}

/// How many of the objects in `state` lie within 1 unit of their place in `goal` (both
/// Flat World states: the objects' xy, then the agent's).
pub fn objects_placed(state: &[f32], goal: &[f32]) -> usize {
    (0..(goal.len() - 2) / 2)
        .filter(|&k| object_placed(state, goal, k))
        .count()
}

/// Whether object `k` of `state` lies within 1 unit of its place in `goal`.
pub fn object_placed(state: &[f32], goal: &[f32], k: usize) -> bool {
    let (dx, dy) = (
        state[2 * k] - goal[2 * k],
        state[2 * k + 1] - goal[2 * k + 1],
    );
    (dx * dx + dy * dy).sqrt() < SUCCESS_RADIUS
}

impl FlatWorld {
    /// A world of `objects` objects (1 to 4: the config checks it).
    pub fn new(max_episode_steps: Option<u32>, kind: FlatWorldTask, objects: usize) -> Self {
        Self {
            description: describe(max_episode_steps, kind, objects),
            kind,
            objects,
            state: vec![0.0; state_dim(objects)],
            goal: vec![0.0; state_dim(objects)],
            held: None,
        }
    }

    /// The object the agent holds.
    pub fn held(&self) -> Option<usize> {
        self.held
    }

    fn agent(&self) -> [f32; 2] {
        [
            self.state[2 * self.objects],
            self.state[2 * self.objects + 1],
        ]
    }

    /// The closest object within reach, ties to the lowest index.
    fn reachable(&self) -> Option<usize> {
        let a = self.agent();
        (0..self.objects)
            .map(|k| {
                let (dx, dy) = (self.state[2 * k] - a[0], self.state[2 * k + 1] - a[1]);
                (k, (dx * dx + dy * dy).sqrt())
            })
            .filter(|&(_, d)| d <= GRAB_RADIUS)
            .fold(None, |best: Option<(usize, f32)>, (k, d)| match best {
                Some((_, bd)) if bd <= d => best,
                _ => Some((k, d)),
            })
            .map(|(k, _)| k)
    }
}

fn state_of(values: &[f32], objects: usize, what: &'static str) -> Result<Vec<f32>, EnvError> {
    if values.len() != state_dim(objects) {
        return Err(EnvError::Shape {
            what,
            got: values.len(),
            expected: state_dim(objects),
        });
    }
    if values.iter().any(|v| !(v.is_finite() && v.abs() <= HALF)) {
        return Err(EnvError::NotFree(what));
    }
    Ok(values.to_vec())
}

impl GoalEnv for FlatWorld {
    fn description(&self) -> &EnvDescription {
        &self.description
    }

    fn sample_hard_task(&self, rng: &mut EnvRng) -> Task {
        task(self.kind, self.objects, rng)
    }

    fn reset(&mut self, task: &Task) -> Result<(), EnvError> {
        self.state = state_of(&task.start, self.objects, "start")?;
        self.goal = state_of(&task.goal, self.objects, "goal")?;
        self.held = None;
        Ok(())
    }

    fn step(&mut self, action: &[f32]) {
        self.held = if action_entry(action, 2) > 0.0 {
            self.held.or_else(|| self.reachable())
        } else {
            None
        };
        let a = self.agent();
        // Clip the move so that the agent, and what it holds, stay inside.
        let mut delta = [0, 1].map(|i| MAX_STEP * action_entry(action, i));
        for (i, d) in delta.iter_mut().enumerate() {
            let mut lo = -HALF - a[i];
            let mut hi = HALF - a[i];
            if let Some(k) = self.held {
                lo = lo.max(-HALF - self.state[2 * k + i]);
                hi = hi.min(HALF - self.state[2 * k + i]);
            }
            *d = d.clamp(lo, hi);
        }
        for (i, d) in delta.into_iter().enumerate() {
            self.state[2 * self.objects + i] += d;
            if let Some(k) = self.held {
                self.state[2 * k + i] += d;
            }
        }
    }

    fn ends_at_success(&self) -> bool {
        false
    }

    fn observation(&self) -> &[f32] {
        &self.state
    }

    fn achieved_goal(&self) -> &[f32] {
        &self.state
    }

    fn desired_goal(&self) -> &[f32] {
        &self.goal
    }

    fn score(&self) -> Option<f32> {
        Some(match self.kind {
            FlatWorldTask::AllObjects => objects_placed(&self.state, &self.goal) as f32,
            _ => first_object_placed(&self.state) as u8 as f32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Objects at (-3, -3), (0, 0), (0.5, 0), (3, 3); the agent at `agent`.
    fn world(agent: [f32; 2]) -> FlatWorld {
        let mut w = FlatWorld::new(None, FlatWorldTask::AllObjects, OBJECTS);
        let mut start = vec![-3.0, -3.0, 0.0, 0.0, 0.5, 0.0, 3.0, 3.0];
        start.extend(agent);
        w.reset(&Task {
            goal: start.clone(),
            start,
        })
        .unwrap();
        w
    }

    #[test]
    fn grabbing_takes_the_closest_object_in_reach_and_carries_it_rigidly() {
        let mut w = world([0.4, 0.0]);
        // Object 2 at (0.5, 0) is closer than object 1 at (0, 0).
        w.step(&[0.0, 0.0, 1.0]);
        assert_eq!(w.held(), Some(2));
        w.step(&[0.5, 1.0, 1.0]);
        let s = w.observation();
        assert_eq!((s[8], s[9]), (0.9, 1.0));
        assert_eq!((s[4], s[5]), (1.0, 1.0), "held object keeps its offset");
        assert_eq!((s[2], s[3]), (0.0, 0.0), "others stay");
        // Dropping leaves it; a grab out of reach takes nothing.
        w.step(&[0.0, 0.0, -0.5]);
        assert_eq!(w.held(), None);
        w.step(&[1.0, 1.0, 0.0]);
        w.step(&[1.0, 1.0, 1.0]);
        assert_eq!(
            w.held(),
            None,
            "nothing within 1 of {:?}",
            &w.observation()[8..]
        );
        assert_eq!(&w.observation()[4..6], &[1.0, 1.0]);
        // Equal distances: the lowest index wins; holding one, a grab keeps it.
        let mut w = world([0.25, 0.0]);
        w.step(&[0.0, 0.0, 1.0]);
        assert_eq!(w.held(), Some(1));
        w.step(&[0.25, 0.0, 1.0]);
        assert_eq!(w.held(), Some(1));
    }

    #[test]
    fn walls_stop_the_agent_and_what_it_holds() {
        let mut w = world([3.5, 3.0]);
        w.step(&[0.0, 0.0, 1.0]);
        assert_eq!(w.held(), Some(3));
        // The held object at (3, 3) can move 1 in y; the agent only 1 in y as well, 0.5 in x.
        w.step(&[1.0, 1.0, 1.0]);
        let s = w.observation();
        assert_eq!((s[8], s[9]), (4.0, 4.0));
        assert_eq!((s[6], s[7]), (3.5, 4.0));
        for _ in 0..5 {
            w.step(&[1.0, 1.0, 1.0]);
        }
        assert!(w.observation().iter().all(|v| v.abs() <= HALF));
    }

    #[test]
    fn placed_objects_are_counted_and_success_needs_all_four() {
        let goal = [0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, -4.0, -4.0];
        let mut state = goal;
        state[8] = 4.0; // the agent is not part of the goal's success
        assert_eq!(objects_placed(&state, &goal), 4);
        state[0] = 1.1;
        state[3] = 2.5;
        assert_eq!(objects_placed(&state, &goal), 2);
        let mut w = FlatWorld::new(None, FlatWorldTask::AllObjects, OBJECTS);
        w.reset(&Task {
            start: goal.to_vec(),
            goal: goal.to_vec(),
        })
        .unwrap();
        assert!(w.is_success());
        w.reset(&Task {
            start: state.to_vec(),
            goal: goal.to_vec(),
        })
        .unwrap();
        assert!(!w.is_success());
        assert!(!w.ends_at_success());
    }

    #[test]
    fn tasks_lie_in_the_square_and_bad_ones_are_refused() {
        let mut w = FlatWorld::new(None, FlatWorldTask::AllObjects, OBJECTS);
        let mut rng = EnvRng::seed_from_u64(2);
        for _ in 0..50 {
            let t = w.sample_task(&mut rng);
            assert!(t.start.iter().chain(&t.goal).all(|v| v.abs() <= HALF));
            w.reset(&t).unwrap();
        }
        let ok = w.sample_task(&mut rng);
        for bad in [vec![0.0; 9], {
            let mut s = ok.start.clone();
            s[0] = 5.0;
            s
        }] {
            assert!(w
                .reset(&Task {
                    start: bad,
                    goal: ok.goal.clone()
                })
                .is_err());
        }
    }

    #[test]
    fn single_object_tasks_move_object_0_to_the_target_and_compare_what_they_say() {
        let mut rng = EnvRng::seed_from_u64(4);
        for (kind, points) in [
            (FlatWorldTask::OracleGoal, 4),
            (FlatWorldTask::FirstObject, 1),
        ] {
            let mut w = FlatWorld::new(None, kind, OBJECTS);
            assert_eq!(w.goal_reward().points, points);
            let t = w.sample_task(&mut rng);
            assert_eq!(&t.goal[..2], &TARGET);
            assert_eq!(&t.goal[2..], &t.start[2..]);
            // Object 0 at the target, object 1 moved away: placed for the score; a success
            // only where the other objects do not count.
            let mut start = t.start.clone();
            start[..2].copy_from_slice(&[TARGET[0], TARGET[1] - 0.5]);
            let mut goal = start.clone();
            goal[..2].copy_from_slice(&TARGET);
            goal[2] = if start[2] > 0.0 {
                start[2] - 3.0
            } else {
                start[2] + 3.0
            };
            w.reset(&Task { start, goal }).unwrap();
            assert_eq!(w.score(), Some(1.0));
            assert_eq!(
                w.is_success(),
                kind == FlatWorldTask::FirstObject,
                "{kind:?}"
            );
        }
    }

    /// Move towards `to` at full speed (clipped to the per-axis limit).
    fn towards(from: [f32; 2], to: [f32; 2], grab: f32) -> [f32; 3] {
        [
            (to[0] - from[0]).clamp(-1.0, 1.0),
            (to[1] - from[1]).clamp(-1.0, 1.0),
            grab,
        ]
    }

    /// Goes to object `k`, grabs it (on top of it, it is the closest one) and carries it to
    /// within 0.1 of `place`; returns the steps taken.
    fn carry(w: &mut FlatWorld, k: usize, place: [f32; 2]) -> usize {
        let object = |w: &FlatWorld| [w.state[2 * k], w.state[2 * k + 1]];
        let mut steps = 0;
        while w.held != Some(k) {
            let a = w.agent();
            let on = (object(w)[0] - a[0]).hypot(object(w)[1] - a[1]) < 1e-4;
            w.step(&towards(a, object(w), if on { 1.0 } else { -1.0 }));
            steps += 1;
            assert!(steps < 1000, "object {k} never grabbed");
        }
        while (object(w)[0] - place[0]).hypot(object(w)[1] - place[1]) > 0.1 {
            w.step(&towards(object(w), place, 1.0));
            steps += 1;
            assert!(steps < 1000, "object {k} never placed");
        }
        steps
    }

    #[test]
    fn a_one_object_world_has_four_state_values_and_its_task_is_solvable() {
        let mut rng = EnvRng::seed_from_u64(5);
        let mut w = FlatWorld::new(None, FlatWorldTask::FirstObject, 1);
        assert_eq!((w.spec().obs_dim, w.spec().goal_dim), (4, 4));
        assert_eq!(w.goal_reward().points, 1);
        assert_eq!(w.goal_bounds().len(), 4);
        for _ in 0..10 {
            let t = w.sample_task(&mut rng);
            assert_eq!(t.start.len(), 4);
            assert_eq!(&t.goal[..2], &TARGET);
            assert_eq!(&t.goal[2..], &t.start[2..]);
            w.reset(&t).unwrap();
            assert!(carry(&mut w, 0, TARGET) <= 100);
            assert_eq!(w.score(), Some(1.0));
            assert!(w.is_success());
        }
        // A state of the 4-object world does not fit it.
        let four = Task {
            start: vec![0.0; STATE_DIM],
            goal: vec![0.0; STATE_DIM],
        };
        assert!(matches!(
            w.reset(&four),
            Err(EnvError::Shape { expected: 4, .. })
        ));
    }

    #[test]
    fn a_scripted_policy_places_every_object_within_the_horizon() {
        // Go to each object in turn, grab it, carry it to its place, drop it: the task is
        // solvable in 100 steps from any start (a check on the dynamics, not a benchmark).
        let mut rng = EnvRng::seed_from_u64(11);
        for _ in 0..20 {
            let mut w = FlatWorld::new(None, FlatWorldTask::AllObjects, OBJECTS);
            let t = w.sample_task(&mut rng);
            w.reset(&t).unwrap();
            let mut steps = 0;
            for k in 0..OBJECTS {
                steps += carry(&mut w, k, [t.goal[2 * k], t.goal[2 * k + 1]]);
                w.step(&[0.0, 0.0, -1.0]);
                steps += 1;
            }
            assert!(w.is_success(), "{:?}", w.state);
            assert!(steps <= 100, "{steps} steps");
        }
    }
}

//! Goal-conditioned environments behind one interface (gymnasium-robotics convention: an
//! observation, an achieved goal and a desired goal), with vectorised reward and success
//! functions that the replay server uses to relabel goals without an environment instance.

pub mod ant;
pub mod box_2d;
pub mod disco;
pub mod distribution;
pub mod flat_world;
pub mod four_rooms;
pub mod maze;
pub mod point_maze;
pub mod push;
pub mod raster;

pub use ant::AntMaze;
pub use box_2d::Box2d;
pub use disco::DiscoFlatWorld;
pub use flat_world::FlatWorld;
pub use maze::{Maze, MazeError, Rect, TaskBoxes};
pub use point_maze::PointMaze;
pub use push::PushAndReach;

use config::{EnvConfig, EnvKind, GymnasiumGoal, RewardKind};

/// The random number generator every environment uses (seedable, reproducible).
pub type EnvRng = rand_chacha::ChaCha8Rng;

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Maze(#[from] MazeError),
    #[error("`{what}` has {got} values, expected {expected}")]
    Shape {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("{0} is not in free space")]
    NotFree(&'static str),
    #[error("invalid {0}")]
    Invalid(&'static str),
    #[error("the environment failed: {0}")]
    External(String),
    #[error("fitting the goal distributions: {0}")]
    Distribution(distribution::DistributionError),
}

/// Dimensions of an environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EnvSpec {
    pub obs_dim: usize,
    pub goal_dim: usize,
    pub act_dim: usize,
    pub max_episode_steps: usize,
}

impl EnvSpec {
    /// The payload layout of an episode of `len` transitions (0: the dimensions alone).
    pub fn episode_layout(&self, len: u32) -> wire::layout::EpisodeLayout {
        wire::layout::EpisodeLayout {
            len,
            obs_dim: self.obs_dim as u32,
            goal_dim: self.goal_dim as u32,
            act_dim: self.act_dim as u32,
        }
    }

    /// The layout of the run's training batches: `learner.batch_size` transitions, plus
    /// what the method's [`config::algorithms::BatchSpec`] asks for.
    pub fn batch_layout(&self, config: &config::ExperimentConfig) -> wire::layout::BatchLayout {
        wire::layout::BatchLayout {
            batch: config.learner.batch_size,
            obs_dim: self.obs_dim as u32,
            goal_dim: self.goal_dim as u32,
            act_dim: self.act_dim as u32,
            subgoals: config.subgoal_candidates(),
            max_horizon: config.batch_spec().max_horizon,
            achieved: config.batch_spec().achieved_goals,
        }
    }
}

/// Reward and success of goal reaching, evaluated on batches of (achieved, desired) rows.
///
/// Variant implemented (RIS paper §3.1 and appendix C): success when each of the first `points` xy
/// pairs of the goal (coordinates 2k, 2k + 1) is within `success_radius` of its target
/// (mazes: one point, the agent's xy; push-and-reach: two, hand and puck); reward -1 on every
/// transition, including the one that reaches the goal (`RewardKind::Sparse`), or minus
/// [`GoalReward::distance`] (`RewardKind::Distance`, the ODAC chapter's hand-crafted
/// baseline). The episode's done flag is the success.
///
/// DisCo's goals ([`GoalKind::Distribution`]) are distributions instead: the distance is
/// the Mahalanobis one, sqrt((s - mu)^T Sigma^-1 (s - mu)), the reward is the
/// log-likelihood without constants, -1/2 of its square (thesis §5.1.2.2), whatever `kind`
/// says, and success is a distance below the radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalReward {
    pub goal_dim: usize,
    pub points: usize,
    pub success_radius: f32,
    pub kind: RewardKind,
    pub goals: GoalKind,
}

/// What a goal vector holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalKind {
    /// Target positions, compared as the first `points` xy pairs.
    Positions,
    /// The Euclidean distance between the first `dims` coordinates (gymnasium
    /// environments: the whole goal, or the goal part of a goal state).
    Euclidean { dims: usize },
    /// omega = (mu, Sigma^-1) over `state_dim`-dimensional states: mu, then the precision's
    /// upper triangle row by row ([`distribution::GoalDistribution::to_goal`]); an achieved
    /// goal starts with the state.
    Distribution { state_dim: usize },
}

impl GoalReward {
    /// Success on the first two goal coordinates (the mazes).
    pub const fn xy(goal_dim: usize, success_radius: f32) -> Self {
        Self {
            goal_dim,
            points: 1,
            success_radius,
            kind: RewardKind::Sparse,
            goals: GoalKind::Positions,
        }
    }

    /// Positions: the largest of the `points` xy distances. Distributions: the Mahalanobis
    /// distance (0 where a thresholded precision makes the quadratic form negative).
    /// Success iff it is below the radius. A non-finite goal gives NaN (never a success):
    /// `f32::max` alone would drop a NaN and call the pair a match.
    pub fn distance(&self, achieved: &[f32], desired: &[f32]) -> f32 {
        let nan_max = |m: f32, d: f32| {
            if m.is_nan() || d.is_nan() {
                f32::NAN
            } else {
                m.max(d)
            }
        };
        match self.goals {
            GoalKind::Positions => (0..self.points)
                .map(|k| {
                    let dx = achieved[2 * k] - desired[2 * k];
                    let dy = achieved[2 * k + 1] - desired[2 * k + 1];
                    (dx * dx + dy * dy).sqrt()
                })
                .fold(0.0, nan_max),
            GoalKind::Euclidean { dims } => achieved[..dims]
                .iter()
                .zip(&desired[..dims])
                .map(|(a, d)| (a - d) * (a - d))
                .sum::<f32>()
                .sqrt(),
            GoalKind::Distribution { state_dim } => {
                nan_max(0.0, mahalanobis_squared(state_dim, achieved, desired)).sqrt()
            }
        }
    }

    /// `out[i]` = 1.0 when row i of `achieved` is within the radius of row i of `desired`.
    pub fn is_success(&self, achieved: &[f32], desired: &[f32], out: &mut [f32]) {
        let g = self.goal_dim;
        debug_assert_eq!(achieved.len(), out.len() * g);
        debug_assert_eq!(desired.len(), out.len() * g);
        for ((o, a), d) in out
            .iter_mut()
            .zip(achieved.chunks_exact(g))
            .zip(desired.chunks_exact(g))
        {
            *o = (self.distance(a, d) < self.success_radius) as u8 as f32;
        }
    }

    /// `out[i]` = the reward of row i: -1 everywhere for the RIS convention, minus the
    /// distance for the dense one, the log-likelihood for distributions.
    pub fn compute_reward(&self, achieved: &[f32], desired: &[f32], out: &mut [f32]) {
        let g = self.goal_dim;
        debug_assert_eq!(achieved.len(), out.len() * g);
        debug_assert_eq!(desired.len(), out.len() * g);
        let rows = out
            .iter_mut()
            .zip(achieved.chunks_exact(g))
            .zip(desired.chunks_exact(g));
        match (self.goals, self.kind) {
            (GoalKind::Distribution { state_dim }, _) => {
                for ((o, a), d) in rows {
                    *o = -0.5 * mahalanobis_squared(state_dim, a, d);
                }
            }
            (GoalKind::Positions | GoalKind::Euclidean { .. }, RewardKind::Sparse) => {
                out.fill(-1.0)
            }
            (GoalKind::Positions | GoalKind::Euclidean { .. }, RewardKind::Distance) => {
                for ((o, a), d) in rows {
                    *o = -self.distance(a, d);
                }
            }
        }
    }
}

/// (s - mu)^T P (s - mu) for the state that starts `achieved` and the omega = (mu, packed
/// upper triangle of P) that `desired` holds: sum_i P_ii d_i^2 + 2 sum_{i<j} P_ij d_i d_j.
fn mahalanobis_squared(n: usize, achieved: &[f32], desired: &[f32]) -> f32 {
    let d = |i: usize| achieved[i] - desired[i];
    let mut packed = desired[n..].iter();
    let mut q = 0.0;
    for i in 0..n {
        for j in i..n {
            let p = packed.next().copied().unwrap_or(0.0);
            q += if i == j {
                p * d(i) * d(i)
            } else {
                2.0 * p * d(i) * d(j)
            };
        }
    }
    q
}

/// Action entry `i` clipped to [-1, 1]; missing or non-finite entries act as 0.
pub fn action_entry(action: &[f32], i: usize) -> f32 {
    match action.get(i) {
        Some(v) if v.is_finite() => v.clamp(-1.0, 1.0),
        _ => 0.0,
    }
}

/// A task: where an episode starts and which goal it pursues.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    pub start: Vec<f32>,
    pub goal: Vec<f32>,
}

/// A goal-conditioned environment. Environments are `Send` and cheap to reset.
pub trait GoalEnv: Send {
    /// Its dimensions, goal reward, goal bounds and training tasks: the same description
    /// [`describe`] gives from the environment's config without building it (each kind's
    /// module makes both from one function).
    fn description(&self) -> &EnvDescription;
    fn spec(&self) -> EnvSpec {
        self.description().spec
    }
    fn goal_reward(&self) -> GoalReward {
        self.description().goal_reward
    }
    /// Per-coordinate bounds of achievable goals (Skew-Fit normalises its density model's
    /// inputs with them; it learns which states inside them are valid).
    fn goal_bounds(&self) -> &[(f32, f32)] {
        &self.description().goal_bounds
    }
    /// Draws a task from the training distribution.
    fn sample_task(&self, rng: &mut EnvRng) -> Task {
        self.description().tasks.sample(rng)
    }
    /// Draws a task of the hard test configuration.
    fn sample_hard_task(&self, rng: &mut EnvRng) -> Task;
    /// Goals of increasing horizon from the hard test's start (RIS Figure 7); 0 if none.
    fn goal_set_len(&self) -> usize {
        0
    }
    /// Draws a task for goal `index` of the increasing-horizon set.
    fn sample_goal_set_task(&self, index: usize, rng: &mut EnvRng) -> Option<Task> {
        let _ = (index, rng);
        None
    }
    /// Starts an episode of `task`.
    fn reset(&mut self, task: &Task) -> Result<(), EnvError>;
    /// Applies one action (clipped to [-1, 1]; non-finite entries act as 0).
    fn step(&mut self, action: &[f32]);
    fn observation(&self) -> &[f32];
    fn achieved_goal(&self) -> &[f32];
    fn desired_goal(&self) -> &[f32];
    /// Whether an episode ends when it reaches its goal (the RIS tasks) or always runs for
    /// the whole horizon (the ODAC chapter's, which give no termination).
    fn ends_at_success(&self) -> bool {
        true
    }
    /// Seeds the environment's own randomness, if it has any (Box 2D's action noise).
    fn reseed(&mut self, seed: u64) {
        let _ = seed;
    }
    /// The task's own score where it has one beyond success (Flat World: objects placed).
    fn score(&self) -> Option<f32> {
        None
    }
    /// Whether each of the task's subtasks is done now, where the task has subtasks
    /// (conditional DisCo: object i at its place in s_f); empty otherwise.
    fn subtask_success(&self) -> Vec<bool> {
        Vec::new()
    }
    /// Whether each subtask was done when the segment that pursued it ended, where the
    /// task runs its subtasks in segments and each has ended (conditional DisCo's multi-step
    /// test: object i at its place after subtask i's steps, before later subtasks could
    /// move it); empty otherwise.
    fn segment_success(&self) -> Vec<bool> {
        Vec::new()
    }
    /// Whether the environment ended the episode itself (a gymnasium environment's
    /// `terminated or truncated`); episodes also end at the horizon.
    fn terminated(&self) -> bool {
        false
    }
    /// An error the environment met while stepping (a Python exception), which ends the
    /// actor with it.
    fn failure(&self) -> Option<String> {
        None
    }
    fn is_success(&self) -> bool {
        let r = self.goal_reward();
        r.distance(self.achieved_goal(), self.desired_goal()) < r.success_radius
    }
}

/// Entropy (nats) of the histogram of `points` on a grid of `cell`-sized squares over the
/// first two `bounds` (points outside count in the nearest border cell).
pub fn grid_entropy(
    points: impl Iterator<Item = (f32, f32)>,
    bounds: &[(f32, f32)],
    cell: f32,
) -> f64 {
    let (Some(&(x0, x1)), Some(&(y0, y1))) = (bounds.first(), bounds.get(1)) else {
        return 0.0;
    };
    let nx = (((x1 - x0) / cell).ceil() as usize).max(1);
    let ny = (((y1 - y0) / cell).ceil() as usize).max(1);
    let mut counts = vec![0u64; nx * ny];
    let mut n = 0u64;
    for (x, y) in points {
        let cx = (((x - x0) / cell).max(0.0) as usize).min(nx - 1);
        let cy = (((y - y0) / cell).max(0.0) as usize).min(ny - 1);
        counts[cy * nx + cx] += 1;
        n += 1;
    }
    counts
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = c as f64 / n as f64;
            -p * p.ln()
        })
        .sum()
}

/// What the roles that never step an environment (replay server, learner, bridge) need to
/// know of it: dimensions, the goal reward they recompute for relabelled goals, and the
/// goal bounds Skew-Fit normalises with.
#[derive(Debug, Clone)]
pub struct EnvDescription {
    pub spec: EnvSpec,
    pub goal_reward: GoalReward,
    pub goal_bounds: Vec<(f32, f32)>,
    /// The training tasks' distribution (what [`GoalEnv::sample_task`] draws).
    pub tasks: TaskSampler,
}

/// Draws an environment's training tasks without building it: the same draws, from the
/// same generator, as its [`GoalEnv::sample_task`].
#[derive(Debug, Clone)]
pub enum TaskSampler {
    PointMaze(Maze),
    AntMaze(Maze),
    PushAndReach,
    Box2d,
    FlatWorld {
        kind: config::FlatWorldTask,
        objects: usize,
    },
    Disco {
        objects: usize,
    },
    /// Gymnasium resets choose their own tasks: empty ones.
    Gymnasium,
}

impl TaskSampler {
    pub fn sample(&self, rng: &mut EnvRng) -> Task {
        match self {
            TaskSampler::PointMaze(maze) => point_maze::task(maze, rng),
            TaskSampler::AntMaze(maze) => ant::task(maze, rng),
            TaskSampler::PushAndReach => push::task(rng),
            TaskSampler::Box2d => box_2d::task(),
            TaskSampler::FlatWorld { kind, objects } => flat_world::task(*kind, *objects, rng),
            TaskSampler::Disco { objects } => disco::task(*objects, rng),
            TaskSampler::Gymnasium => Task {
                start: Vec::new(),
                goal: Vec::new(),
            },
        }
    }
}

/// The configured environment's [`EnvDescription`], from its config alone: no physics world
/// is built (only the maze file is read). Its goal reward is of the configured kind.
pub fn describe(config: &EnvConfig) -> Result<EnvDescription, EnvError> {
    let mut description = match config.kind {
        EnvKind::PointMaze => {
            point_maze::describe(&Maze::resolve(&config.maze)?, config.max_episode_steps)
        }
        EnvKind::AntMaze => ant::describe(&Maze::resolve(&config.maze)?, config.max_episode_steps),
        EnvKind::PushAndReach => push::describe(config.max_episode_steps),
        EnvKind::Box2d => box_2d::describe(config.max_episode_steps),
        EnvKind::Gymnasium => gymnasium_description(config)?,
        EnvKind::FlatWorld if config.disco.is_some() => {
            disco::describe(config.max_episode_steps, config.flat_world_objects as usize)
        }
        EnvKind::FlatWorld => flat_world::describe(
            config.max_episode_steps,
            config.flat_world,
            config.flat_world_objects as usize,
        ),
    };
    description.goal_reward.kind = config.reward;
    Ok(description)
}

/// A gymnasium environment's description from `[env.gymnasium]`: its dimensions, success
/// within `success_threshold` of the desired goal (Euclidean, as gymnasium-robotics'
/// PointMaze and AntMaze test it). With `goal = "state"` observation, achieved and desired
/// goal are all goal states, `[achieved_goal; observation]` (see `python/gcrl/actor.py`),
/// compared on their goal part. Its goal bounds only feed the replay server's coverage
/// statistic: [-10, 10] per coordinate.
fn gymnasium_description(config: &EnvConfig) -> Result<EnvDescription, EnvError> {
    let g = config.gymnasium.as_ref().ok_or(EnvError::Invalid(
        "kind = \"gymnasium\" without [env.gymnasium]",
    ))?;
    let env_goal_dim = g.goal_dim as usize;
    let (obs_dim, goal_dim) = match g.goal {
        GymnasiumGoal::Achieved => (g.obs_dim as usize, env_goal_dim),
        GymnasiumGoal::State => {
            let state_dim = (g.goal_dim + g.obs_dim) as usize;
            (state_dim, state_dim)
        }
    };
    Ok(EnvDescription {
        spec: EnvSpec {
            obs_dim,
            goal_dim,
            act_dim: g.act_dim as usize,
            max_episode_steps: config.max_episode_steps.ok_or(EnvError::Invalid(
                "a gymnasium episode length (env.max_episode_steps)",
            ))? as usize,
        },
        goal_reward: GoalReward {
            goals: GoalKind::Euclidean { dims: env_goal_dim },
            ..GoalReward::xy(goal_dim, g.success_threshold)
        },
        goal_bounds: vec![(-10.0, 10.0); goal_dim],
        tasks: TaskSampler::Gymnasium,
    })
}

/// The configured environment's dimensions (see [`describe`]).
pub fn spec(config: &EnvConfig) -> Result<EnvSpec, EnvError> {
    Ok(describe(config)?.spec)
}

/// Builds the environment a config describes.
pub fn make(config: &EnvConfig) -> Result<Box<dyn GoalEnv>, EnvError> {
    match config.kind {
        EnvKind::PointMaze => {
            let maze = Maze::resolve(&config.maze)?;
            Ok(Box::new(PointMaze::new(
                maze,
                config.step_size,
                config.max_episode_steps,
            )))
        }
        EnvKind::AntMaze => {
            let defaults = ant::AntParams::default();
            let params = ant::AntParams {
                physics_dt: config.physics_dt.unwrap_or(defaults.physics_dt),
                frame_skip: config.frame_skip.unwrap_or(defaults.frame_skip),
                ..defaults
            };
            let maze = Maze::resolve(&config.maze)?;
            Ok(Box::new(AntMaze::new(
                maze,
                params,
                config.max_episode_steps,
            )))
        }
        EnvKind::PushAndReach => {
            let defaults = push::PushParams::default();
            let params = push::PushParams {
                physics_dt: config.physics_dt.unwrap_or(defaults.physics_dt),
                frame_skip: config.frame_skip.unwrap_or(defaults.frame_skip),
                ..defaults
            };
            Ok(Box::new(PushAndReach::new(
                params,
                config.max_episode_steps,
            )))
        }
        EnvKind::Box2d => Ok(Box::new(Box2d::new(config.max_episode_steps))),
        EnvKind::Gymnasium => Err(EnvError::Invalid(
            "kind = \"gymnasium\": its environments step in Python actors \
             (`python -m gcrl.actor`), not in the Rust actor",
        )),
        EnvKind::FlatWorld => Ok(match &config.disco {
            Some(disco) => Box::new(DiscoFlatWorld::new(
                config.max_episode_steps,
                disco,
                config.flat_world_objects as usize,
            )?),
            None => Box::new(FlatWorld::new(
                config.max_episode_steps,
                config.flat_world,
                config.flat_world_objects as usize,
            )),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn make_builds_every_kind_from_its_config() {
        let config = |text: &str| config::ExperimentConfig::from_toml(text).unwrap().env;
        let point = make(&config("[env]\nmaze = \"S\"\n")).unwrap();
        assert_eq!((point.spec().obs_dim, point.spec().act_dim), (2, 2));
        let ant = make(&config(
            "[env]\nkind = \"ant_maze\"\nmaze = \"U\"\nframe_skip = 2\nmax_episode_steps = 50\n",
        ))
        .unwrap();
        assert_eq!(ant.spec().obs_dim, 31);
        assert_eq!(ant.spec().max_episode_steps, 50);
        let push = make(&config("[env]\nkind = \"push_and_reach\"\n")).unwrap();
        let box_2d = make(&config("[env]\nkind = \"box_2d\"\n")).unwrap();
        let flat = make(&config("[env]\nkind = \"flat_world\"\n")).unwrap();
        assert_eq!((flat.spec().obs_dim, flat.spec().act_dim), (10, 3));
        assert_eq!(box_2d.spec().max_episode_steps, 100);
        // Every kind's description, made without physics, matches the built environment.
        for (text, env) in [
            ("[env]\nmaze = \"S\"\n", &point),
            ("[env]\nkind = \"ant_maze\"\nmaze = \"U\"\nframe_skip = 2\nmax_episode_steps = 50\n", &ant),
            ("[env]\nkind = \"push_and_reach\"\n", &push),
            ("[env]\nkind = \"box_2d\"\n", &box_2d),
            ("[env]\nkind = \"flat_world\"\n", &flat),
        ] {
            let d = describe(&config(text)).unwrap();
            assert_eq!(d.spec, env.spec(), "{text}");
            assert_eq!(d.goal_reward, env.goal_reward(), "{text}");
            assert_eq!(d.goal_bounds, env.goal_bounds(), "{text}");
            let (mut r1, mut r2) = (EnvRng::seed_from_u64(3), EnvRng::seed_from_u64(3));
            for _ in 0..5 {
                assert_eq!(d.tasks.sample(&mut r1), env.sample_task(&mut r2), "{text}");
            }
        }
        assert_eq!(
            (push.spec().obs_dim, push.spec().max_episode_steps),
            (4, 100)
        );
        assert_eq!(push.goal_reward().points, 2);
        assert!(make(&config(
            "[env]\nkind = \"ant_maze\"\nmaze = \"nowhere.toml\"\n"
        ))
        .is_err());
    }

    #[test]
    fn the_configured_reward_is_sparse_or_minus_the_distance() {
        let config = |text: &str| config::ExperimentConfig::from_toml(text).unwrap().env;
        let sparse = describe(&config("[env]\nmaze = \"U\"\n"))
            .unwrap()
            .goal_reward;
        let dense = describe(&config("[env]\nmaze = \"U\"\nreward = \"distance\"\n"))
            .unwrap()
            .goal_reward;
        let (achieved, desired) = ([0.0, 0.0, 1.0, 1.0], [3.0, 4.0, 1.0, 1.2]);
        let mut out = [0.0; 2];
        sparse.compute_reward(&achieved, &desired, &mut out);
        assert_eq!(out, [-1.0, -1.0]);
        dense.compute_reward(&achieved, &desired, &mut out);
        assert!(
            (out[0] + 5.0).abs() < 1e-6 && (out[1] + 0.2).abs() < 1e-6,
            "{out:?}"
        );
        // Success (the done flag) is the same for both.
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        sparse.is_success(&achieved, &desired, &mut a);
        dense.is_success(&achieved, &desired, &mut b);
        assert_eq!((a, b), ([0.0, 1.0], [0.0, 1.0]));
        // A non-finite goal is never a success (f32::max alone drops the NaN).
        for bad in [f32::NAN, f32::INFINITY] {
            let (achieved, desired) = ([bad, bad], [0.0, 0.0]);
            let mut s = [1.0];
            sparse.is_success(&achieved, &desired, &mut s);
            assert_eq!(s, [0.0], "{bad}");
            let mut r = [0.0];
            dense.compute_reward(&achieved, &desired, &mut r);
            assert!(r[0].is_nan() || r[0] == f32::NEG_INFINITY, "{bad}: {r:?}");
        }
    }

    #[test]
    fn gymnasium_goal_states_are_whole_states_compared_on_their_goal_part() {
        let config = |goal: &str| {
            config::ExperimentConfig::from_toml(&format!(
                "[env]\nkind = \"gymnasium\"\nmax_episode_steps = 700\n[env.gymnasium]\n\
                 id = \"AntMaze_UMaze-v5\"\nobs_dim = 27\ngoal_dim = 2\nact_dim = 8\n\
                 success_threshold = 0.45\ngoal = \"{goal}\"\n"
            ))
            .unwrap()
            .env
        };
        let own = describe(&config("achieved")).unwrap();
        assert_eq!((own.spec.obs_dim, own.spec.goal_dim), (27, 2));
        let states = describe(&config("state")).unwrap();
        assert_eq!(
            (
                states.spec.obs_dim,
                states.spec.goal_dim,
                states.spec.act_dim
            ),
            (29, 29, 8)
        );
        // Two goal states 0.4 apart in xy (inside 0.45) and far apart in posture: a success.
        let mut achieved = vec![0.0f32; 29];
        let mut desired = vec![5.0f32; 29];
        (achieved[0], achieved[1], desired[0], desired[1]) = (1.0, 2.0, 1.24, 2.32);
        let r = states.goal_reward;
        assert!((r.distance(&achieved, &desired) - 0.4).abs() < 1e-5);
        let mut out = [0.0];
        r.is_success(&achieved, &desired, &mut out);
        assert_eq!(out, [1.0]);
        desired[1] = 2.5;
        r.is_success(&achieved, &desired, &mut out);
        assert_eq!(out, [0.0]);
    }

    #[test]
    fn grid_entropy_counts_cells() {
        let b = [(0.0, 4.0), (0.0, 2.0)];
        // Two cells, equally often: ln 2; one cell: 0; out-of-bounds points go to the border.
        let two = [(0.5, 0.5), (3.5, 1.5), (0.2, 0.9), (3.9, 1.1)];
        assert!((grid_entropy(two.into_iter(), &b, 1.0) - 2f64.ln()).abs() < 1e-12);
        assert_eq!(
            grid_entropy([(-5.0, -5.0), (0.5, 0.5)].into_iter(), &b, 1.0),
            0.0
        );
    }
}

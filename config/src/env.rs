//! `[env]`: which environment, and its size and physics step.

use crate::{invalid, ConfigError};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Environment family: `point_maze`, `ant_maze` (rapier3d quadruped),
    /// `push_and_reach` (rapier3d hand and puck; ignores `maze`), `box_2d` (ODAC's point
    /// around a box) or `flat_world` (DisCo RL's agent and 4 objects); the last two ignore
    /// `maze` and `step_size`.
    pub kind: EnvKind,
    /// A built-in maze (`U`, `S`, `Pi`, `omega`) or a path to a maze TOML file.
    pub maze: String,
    /// Episode length; `None` uses the environment's own (point mazes: the maze file's
    /// value; ant mazes 600; push-and-reach 100).
    pub max_episode_steps: Option<u32>,
    /// Displacement per step at |a| = 1 (point mass).
    pub step_size: f32,
    /// Physics step in seconds (physics environments; ant 0.05, push-and-reach 0.01).
    pub physics_dt: Option<f32>,
    /// Physics steps per environment step (physics environments; ant 3, push-and-reach 5).
    pub frame_skip: Option<u32>,
    /// The reward the replay server computes for (relabelled) goals: `sparse`, -1 on every
    /// step (RIS and HER), or `distance`, minus the goal distance (the ODAC chapter's "SAC
    /// with a hand-crafted reward" baseline). Either way, done is the success.
    pub reward: RewardKind,
    /// Flat World's task without `[env.disco]`: `all_objects` (every object to its place in
    /// a random final state), `oracle_goal` (object 0 to a fixed target, the goal the start
    /// state with object 0 moved there, compared on all objects: thesis appendix E.1.3's
    /// oracle goal for HER) or `first_object` (object 0 to the target, compared on it
    /// alone: with `reward = "distance"` and no relabelling, SAC with the oracle reward).
    pub flat_world: FlatWorldTask,
    /// How many objects Flat World holds, 1 to 4 (the thesis' world: 4; the DisCo authors'
    /// single-object launch scripts: 1). With `[env.disco]` its distributions are over
    /// this world's states, and `subtasks` has one subtask per object.
    pub flat_world_objects: u32,
    /// `[env.disco]`: Flat World's goals become DisCo RL's goal distributions (absent: the
    /// goal is a state).
    pub disco: Option<DiscoConfig>,
    /// `[env.gymnasium]`: the environment of `kind = "gymnasium"`.
    pub gymnasium: Option<GymnasiumConfig>,
}

/// A gymnasium goal environment (dict observations `observation`, `achieved_goal`,
/// `desired_goal`), stepped in Python actors (`python -m gcrl.actor`). The roles that never
/// step it (replay server, learner) take its dimensions from here; the actors check them
/// against the environment's spaces.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GymnasiumConfig {
    /// The registered id, e.g. `PointMaze_UMaze-v3` (gymnasium-robotics).
    pub id: String,
    /// Keyword arguments of `gymnasium.make`.
    #[serde(default)]
    pub kwargs: toml::Table,
    /// Modules imported before `gymnasium.make` (they register their ids).
    #[serde(default = "GymnasiumConfig::default_modules")]
    pub modules: Vec<String>,
    pub obs_dim: u32,
    pub goal_dim: u32,
    pub act_dim: u32,
    /// Success: the Euclidean distance between `achieved_goal` and `desired_goal` below
    /// this (PointMaze: 0.45). The replay server recomputes rewards and dones with it.
    pub success_threshold: f32,
    /// The interpreter the launcher starts the actors with.
    #[serde(default = "GymnasiumConfig::default_python")]
    pub python: String,
    /// What the agent's goals are: the environment's own (`achieved`) or goal states
    /// (`state`, what RIS needs).
    #[serde(default)]
    pub goal: GymnasiumGoal,
}

/// The goal space of a gymnasium run. `obs_dim` and `goal_dim` stay the environment's own
/// either way.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum GymnasiumGoal {
    /// Goals are `desired_goal`; the policy sees `observation`.
    #[default]
    Achieved,
    /// Goals are states: the agent's state is `[achieved_goal; observation]` (so a state is
    /// something to reach), its desired goal `[desired_goal; the rest of the state at
    /// reset]` (the goal's position with the start's posture: on gymnasium-robotics' ant,
    /// upright and at rest, as the RIS reference code builds its ant goals), and success
    /// compares the `goal_dim` leading values. An environment qualifies when such a goal
    /// state is one the agent can be in: goals are the agent's own position, as in
    /// gymnasium-robotics' AntMaze (whose `observation` leaves the torso's xy out) and
    /// PointMaze (whose `observation` repeats it). Goals that are an object's position
    /// (Fetch push, pick and place) do not: the start's posture holds the object elsewhere.
    State,
}

impl GymnasiumConfig {
    fn default_modules() -> Vec<String> {
        vec!["gymnasium_robotics".into()]
    }

    fn default_python() -> String {
        ".venv/bin/python".into()
    }

    fn validate(&self) -> Result<(), ConfigError> {
        if self.id.trim().is_empty() {
            return Err(invalid(
                "env.gymnasium.id",
                "must name a registered environment",
            ));
        }
        for (field, v) in [
            ("env.gymnasium.obs_dim", self.obs_dim),
            ("env.gymnasium.goal_dim", self.goal_dim),
            ("env.gymnasium.act_dim", self.act_dim),
        ] {
            if !(1..=4096).contains(&v) {
                return Err(invalid(field, "must lie in 1..=4096"));
            }
        }
        if !(self.success_threshold.is_finite() && self.success_threshold > 0.0) {
            return Err(invalid(
                "env.gymnasium.success_threshold",
                "must be positive",
            ));
        }
        if self.python.trim().is_empty() {
            return Err(invalid("env.gymnasium.python", "must name an interpreter"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum FlatWorldTask {
    #[default]
    AllObjects,
    OracleGoal,
    FirstObject,
}

/// Which DisCo task: the conditional subtasks of Figure 5.5, or Figure 5.4's single
/// distribution "object 0 at a fixed target, the rest anywhere".
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum DiscoTask {
    #[default]
    Subtasks,
    Single,
}

/// DisCo RL on Flat World (thesis §5.1 and appendix E.1): the goal is omega = (mu, Sigma^-1)
/// of subtask i, conditioned on the final state s_f (eq 5.6); the subtasks' joint
/// Gaussians are fitted from example pairs that every process draws from the same seed.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DiscoConfig {
    /// `subtasks` (one per object, conditioned on the final state) or `single`.
    pub task: DiscoTask,
    /// Examples per distribution: (state, final state) pairs per subtask, or states for
    /// `single` (Table E.2: 30).
    pub examples: u32,
    /// Std of the Gaussian noise added to the examples (Table E.2: 0.01).
    pub noise_std: f64,
    /// Largest condition number a fitted covariance keeps (appendix E.1.4.2: 100).
    pub max_condition: f64,
    /// Precision entries below this (after scaling to a largest entry of 1) become 0
    /// (appendix E.1.4.2: 0.25).
    pub threshold: f64,
    /// Seed of the example sets.
    pub examples_seed: u64,
    /// Relabelled goals take a new final state s_f (a future state, or a fresh one from the
    /// environment), which moves the mean (thesis §5.1.3.2). The "mean" ablation's switch.
    pub relabel_mean: bool,
    /// Relabelled goals take a uniformly drawn subtask, which changes the covariance. The
    /// "covariance" ablation's switch.
    pub relabel_covariance: bool,
    /// Probability that a training episode runs all subtasks in a random order, H/M steps
    /// each, rather than one drawn subtask for the whole horizon (appendix E.1: 50%).
    pub switch_prob: f32,
}

impl Default for DiscoConfig {
    fn default() -> Self {
        Self {
            task: DiscoTask::Subtasks,
            examples: 30,
            noise_std: 0.01,
            max_condition: 100.0,
            threshold: 0.25,
            examples_seed: 0,
            relabel_mean: true,
            relabel_covariance: true,
            switch_prob: 0.5,
        }
    }
}

impl DiscoConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        // The thesis fits each distribution to 30; the bound keeps a typo from allocating
        // the examples of every goal distribution beyond the machine.
        if !(2..=100_000).contains(&self.examples) {
            return Err(invalid("env.disco.examples", "must lie in 2..=100000"));
        }
        if !(self.noise_std.is_finite() && self.noise_std >= 0.0) {
            return Err(invalid("env.disco.noise_std", "must be a number >= 0"));
        }
        if !(self.max_condition.is_finite() && self.max_condition >= 1.0) {
            return Err(invalid("env.disco.max_condition", "must be a number >= 1"));
        }
        if !(0.0..1.0).contains(&self.threshold) {
            return Err(invalid("env.disco.threshold", "must lie in [0, 1)"));
        }
        if !(0.0..=1.0).contains(&self.switch_prob) {
            return Err(invalid("env.disco.switch_prob", "must lie in [0, 1]"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    #[default]
    Sparse,
    Distance,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            kind: EnvKind::PointMaze,
            maze: "U".into(),
            max_episode_steps: None,
            step_size: 0.5,
            physics_dt: None,
            frame_skip: None,
            reward: RewardKind::Sparse,
            flat_world: FlatWorldTask::AllObjects,
            flat_world_objects: 4,
            disco: None,
            gymnasium: None,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum EnvKind {
    PointMaze,
    AntMaze,
    PushAndReach,
    #[serde(rename = "box_2d")]
    Box2d,
    FlatWorld,
    Gymnasium,
}

/// The longest episode any environment may have (`env.max_episode_steps`, a maze file's
/// `max_episode_steps`): an actor holds a whole episode before it ships it.
pub const MAX_EPISODE_STEPS: u32 = 1_000_000;

impl EnvConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.maze.trim().is_empty() {
            return Err(invalid("env.maze", "must name a maze"));
        }
        if let Some(n) = self.max_episode_steps {
            if !(1..=MAX_EPISODE_STEPS).contains(&n) {
                return Err(invalid(
                    "env.max_episode_steps",
                    format!("must be from 1 to {MAX_EPISODE_STEPS}, got {n}"),
                ));
            }
        }
        if !(self.step_size.is_finite() && (1e-4..=100.0).contains(&self.step_size)) {
            return Err(invalid(
                "env.step_size",
                "must lie in [1e-4, 100] (the built-in mazes are 16 across)",
            ));
        }
        let physics = matches!(self.kind, EnvKind::AntMaze | EnvKind::PushAndReach);
        if let Some(dt) = self.physics_dt {
            if !physics {
                return Err(invalid(
                    "env.physics_dt",
                    "applies to physics environments only",
                ));
            }
            // Below 1e-4 s a step moves the bodies by less than f32 resolves near their size.
            if !(dt.is_finite() && (1e-4..=0.1).contains(&dt)) {
                return Err(invalid("env.physics_dt", "must lie in [1e-4, 0.1] seconds"));
            }
        }
        if let Some(n) = self.frame_skip {
            if !physics {
                return Err(invalid(
                    "env.frame_skip",
                    "applies to physics environments only",
                ));
            }
            if !(1..=100).contains(&n) {
                return Err(invalid("env.frame_skip", "must lie in 1..=100"));
            }
        }
        match (&self.gymnasium, self.kind == EnvKind::Gymnasium) {
            (Some(g), true) => {
                g.validate()?;
                if self.max_episode_steps.is_none() {
                    return Err(invalid(
                        "env.max_episode_steps",
                        "a gymnasium environment's episode length must be given",
                    ));
                }
            }
            (None, true) => {
                return Err(invalid(
                    "env.gymnasium",
                    "kind = \"gymnasium\" needs the [env.gymnasium] table (id, dimensions, \
                     success_threshold)",
                ))
            }
            (Some(_), false) => {
                return Err(invalid(
                    "env.gymnasium",
                    "applies to kind = \"gymnasium\" only",
                ))
            }
            (None, false) => {}
        }
        if self.flat_world_objects != 4 {
            if self.kind != EnvKind::FlatWorld {
                return Err(invalid(
                    "env.flat_world_objects",
                    "applies to kind = \"flat_world\" only",
                ));
            }
            if !(1..=4).contains(&self.flat_world_objects) {
                return Err(invalid("env.flat_world_objects", "must lie in 1..=4"));
            }
        }
        if self.flat_world != FlatWorldTask::AllObjects {
            if self.kind != EnvKind::FlatWorld {
                return Err(invalid(
                    "env.flat_world",
                    "applies to kind = \"flat_world\" only",
                ));
            }
            if self.disco.is_some() {
                return Err(invalid(
                    "env.flat_world",
                    "chooses the state-goal task; [env.disco] sets DisCo's with `task`",
                ));
            }
        }
        if let Some(disco) = &self.disco {
            if self.kind != EnvKind::FlatWorld {
                return Err(invalid(
                    "env.disco",
                    "applies to kind = \"flat_world\" only",
                ));
            }
            if self.reward != RewardKind::Sparse {
                return Err(invalid(
                    "env.reward",
                    "DisCo's reward is the goal distribution's log-likelihood: leave it unset",
                ));
            }
            disco.validate()?;
        }
        Ok(())
    }
}

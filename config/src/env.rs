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
}

impl EnvConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.maze.trim().is_empty() {
            return Err(invalid("env.maze", "must name a maze"));
        }
        if self.max_episode_steps == Some(0) {
            return Err(invalid("env.max_episode_steps", "must be positive"));
        }
        if !(self.step_size.is_finite() && self.step_size > 0.0) {
            return Err(invalid("env.step_size", "must be a positive number"));
        }
        let physics = matches!(self.kind, EnvKind::AntMaze | EnvKind::PushAndReach);
        if let Some(dt) = self.physics_dt {
            if !physics {
                return Err(invalid(
                    "env.physics_dt",
                    "applies to physics environments only",
                ));
            }
            if !(dt.is_finite() && dt > 0.0 && dt <= 0.1) {
                return Err(invalid("env.physics_dt", "must lie in (0, 0.1] seconds"));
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
        Ok(())
    }
}

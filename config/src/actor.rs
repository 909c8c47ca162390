//! `[actor]` and `[eval]`: how training actors act and how evaluation actors measure.

use crate::{invalid, ConfigError};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ActorConfig {
    /// Uniform random actions for the first this many environment steps of the run.
    pub random_steps: u64,
    /// Act with tanh(mean) instead of sampling (training actors sample by default).
    pub deterministic: bool,
    /// Where training episodes start: the environment's training distribution, or the
    /// hard test configuration's start region (exploration from one place, as Skew-Fit's
    /// experiments do).
    pub start: ActorStart,
    /// Episodes an actor keeps until the replay server acknowledges them as durable (it
    /// sends them again to a restarted server); with that many waiting it blocks.
    pub unacked_episodes: u32,
    /// After `random_steps`, each step's action is uniform in [-1, 1] with this
    /// probability instead of the policy's (the ODAC chapter's 2-D exploration: 0.3).
    pub random_action_prob: f32,
    /// After `random_steps`, each step repeats the previous step's action instead with
    /// this probability (the ODAC code's 2-D exploration: 0.5).
    pub repeat_action_prob: f32,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ActorStart {
    Training,
    HardTest,
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self {
            random_steps: 10_000,
            deterministic: false,
            start: ActorStart::Training,
            unacked_episodes: 16,
            random_action_prob: 0.0,
            repeat_action_prob: 0.0,
        }
    }
}

impl ActorConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=1024).contains(&self.unacked_episodes) {
            return Err(invalid("actor.unacked_episodes", "must lie in 1..=1024"));
        }
        if !(0.0..=1.0).contains(&self.random_action_prob) {
            return Err(invalid("actor.random_action_prob", "must lie in [0, 1]"));
        }
        if !(0.0..1.0).contains(&self.repeat_action_prob) {
            return Err(invalid("actor.repeat_action_prob", "must lie in [0, 1)"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Evaluate every this many stored environment steps.
    pub interval_env_steps: u64,
    /// Episodes on the maze's hard test configuration per evaluation.
    pub hard_episodes: u32,
    /// Episodes on random training goals per evaluation.
    pub train_goal_episodes: u32,
    /// Episodes per goal of the maze's increasing-horizon goal set (if it has one).
    pub goal_set_episodes: u32,
    /// When a launched run reaches its step budget, its training actors stop and the
    /// launcher waits up to this long for the evaluation at the budget (the last multiple of
    /// `interval_env_steps`) before it stops the rest; 0: stop at once.
    pub final_timeout_s: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            interval_env_steps: 5_000,
            hard_episodes: 20,
            train_goal_episodes: 20,
            goal_set_episodes: 5,
            final_timeout_s: 900.0,
        }
    }
}

impl EvalConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.interval_env_steps == 0 {
            return Err(invalid("eval.interval_env_steps", "must be positive"));
        }
        if self.hard_episodes == 0 && self.train_goal_episodes == 0 && self.goal_set_episodes == 0 {
            return Err(invalid(
                "eval.hard_episodes",
                "eval.train_goal_episodes and eval.goal_set_episodes are all 0: every \
                 evaluation would measure nothing",
            ));
        }
        if !(self.final_timeout_s.is_finite() && (0.0..=1e6).contains(&self.final_timeout_s)) {
            return Err(invalid(
                "eval.final_timeout_s",
                "must be a number of seconds from 0 to 1000000",
            ));
        }
        Ok(())
    }
}

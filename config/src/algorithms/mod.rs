//! `[algorithm]` and the methods' own sections, one file per method. Adding a method: a
//! section file here, a variant of [`AlgorithmName`] (its config name), a field of
//! [`crate::ExperimentConfig`], and its learner folder.

pub mod leap;
pub mod odac;
pub mod ris;
pub mod sac;
pub mod td3;
pub mod tdm;

use crate::ConfigError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AlgorithmConfig {
    pub name: AlgorithmName,
    /// Hidden layer sizes of every network (policy and critics).
    pub hidden: Vec<usize>,
}

impl Default for AlgorithmConfig {
    fn default() -> Self {
        Self {
            name: AlgorithmName::Sac,
            hidden: vec![256, 256],
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum AlgorithmName {
    /// Soft actor-critic with automatic entropy tuning (+ HER relabelling in replay).
    Sac,
    /// Reinforcement learning with Imagined Subgoals (Chane-Sane et al. 2021).
    Ris,
    /// Twin delayed DDPG (Fujimoto et al. 2018), the base of TDM and LEAP.
    Td3,
    /// Temporal difference models (Pong et al. 2018; thesis §4.1) on TD3.
    Tdm,
    /// Latent embeddings for abstracted planning (Nasiriany et al. 2019; thesis §4.2):
    /// TDM plus a state VAE, planning subgoals in the evaluation actor.
    Leap,
    /// Outcome-driven actor-critic (Rudner, Pong et al. 2021; thesis §2.3): SAC with
    /// rewards and discounts from a learned model of the next achieved goal.
    Odac,
}

impl AlgorithmName {
    /// Every method, for registries and tests that must cover all of them.
    pub const ALL: &'static [AlgorithmName] = &[
        AlgorithmName::Sac,
        AlgorithmName::Ris,
        AlgorithmName::Td3,
        AlgorithmName::Tdm,
        AlgorithmName::Leap,
        AlgorithmName::Odac,
    ];
}

/// What actors run with the weights the learner publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActorPolicy {
    pub head: ActionHead,
    /// TDM's horizon input: the policy is pi(s, g, tau), tau counting down from
    /// `max_horizon` by one per step and wrapping back to it after 0 (0: no horizon input).
    pub max_horizon: u32,
    /// LEAP: the weights also carry the planner's networks (`[leap]` gives their shapes),
    /// and the evaluation actor plans subgoals with them.
    pub plans: bool,
}

/// How the policy network's outputs become an action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionHead {
    /// A tanh-squashed Gaussian (`2 A` network outputs); training actors sample it.
    TanhGaussian,
    /// tanh of the network's `A` outputs; training actors add N(0, exploration_noise^2).
    Deterministic { exploration_noise: f32 },
}

/// What a method's training batches carry beyond (s, a, r, s', done, g); the replay server
/// fills what is asked for and the learner checks it on receipt.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BatchSpec {
    /// B stored states per batch as subgoal candidates (RIS's high-level policy).
    pub subgoal_candidates: bool,
    /// TDM: a horizon tau ~ U{0..=max_horizon} per transition (0: none).
    pub max_horizon: u32,
    /// The achieved goals of s' and of s per transition (TDM's targets, ODAC's model).
    pub achieved_goals: bool,
}

impl AlgorithmConfig {
    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        crate::hidden_layers("algorithm.hidden", &self.hidden)?;
        Ok(())
    }
}

//! The learner role: update rules as plain functions of (networks, batch), and the loop that
//! feeds them from the replay server and publishes policy weights.

pub mod probe;
pub mod ris;
pub mod sac;
pub mod twin;

pub use ris::Ris;
pub use sac::Sac;

use nets::checkpoint::Tensors;
use protocol::config::{AlgorithmName, ExperimentConfig};
use protocol::layout::BatchView;

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Ris(#[from] ris::RisError),
    #[error("loading the maze for oracle subgoals: {0}")]
    Maze(#[from] envs::MazeError),
}

/// The configured algorithm behind one interface for the learner loop.
pub enum Agent {
    Sac(Box<Sac>),
    Ris(Box<Ris>),
}

impl Agent {
    pub fn from_config(
        config: &ExperimentConfig,
        obs_dim: usize,
        goal_dim: usize,
        act_dim: usize,
    ) -> Result<Self, AgentError> {
        let hidden = &config.algorithm.hidden;
        let seed = config.run.seed ^ 0x4c45_4152;
        Ok(match config.algorithm.name {
            AlgorithmName::Sac => {
                let sac = Sac::new(config.sac.clone(), obs_dim, goal_dim, act_dim, hidden, seed);
                Agent::Sac(Box::new(sac))
            }
            AlgorithmName::Ris => {
                let ris = if config.ris.prior == protocol::config::RisPrior::Oracle {
                    let maze = envs::Maze::resolve(&config.env.maze)?;
                    let oracle = envs::raster::OracleMidpoints::new(&maze);
                    Ris::with_oracle(config.ris.clone(), obs_dim, act_dim, hidden, seed, oracle)?
                } else {
                    Ris::new(config.ris.clone(), obs_dim, goal_dim, act_dim, hidden, seed)?
                };
                Agent::Ris(Box::new(ris))
            }
        })
    }

    pub fn update(&mut self, batch: &BatchView) -> Metrics {
        match self {
            Agent::Sac(a) => a.update(batch),
            Agent::Ris(a) => a.update(batch),
        }
    }

    /// The parameters actors run (the policy, flat).
    pub fn policy_params(&self) -> &[f32] {
        match self {
            Agent::Sac(a) => &a.policy.params,
            Agent::Ris(a) => &a.policy.params,
        }
    }

    pub fn export(&self, out: &mut Tensors) {
        match self {
            Agent::Sac(a) => a.export(out),
            Agent::Ris(a) => a.export(out),
        }
    }

    pub fn as_ris(&self) -> Option<&Ris> {
        match self {
            Agent::Ris(a) => Some(a),
            Agent::Sac(_) => None,
        }
    }
}

/// Scalars of one update, for logging (NaN where an algorithm has no such quantity).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics {
    pub critic_loss: f32,
    pub actor_loss: f32,
    /// SAC's tuned temperature, or RIS's fixed KL weight.
    pub alpha: f32,
    /// One-sample estimate of the policy's entropy (pre-tanh for RIS).
    pub entropy: f32,
    pub q_mean: f32,
    /// RIS: the high-level policy's weighted negative log-likelihood.
    pub high_loss: f32,
    /// RIS: the one-sample KL estimate to the subgoal prior.
    pub kl: f32,
}

impl Default for Metrics {
    fn default() -> Self {
        Self {
            critic_loss: f32::NAN,
            actor_loss: f32::NAN,
            alpha: f32::NAN,
            entropy: f32::NAN,
            q_mean: f32::NAN,
            high_loss: f32::NAN,
            kl: f32::NAN,
        }
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    fn config(ris: &str, maze: &str) -> ExperimentConfig {
        let text = format!(
            "[env]\nmaze = \"{maze}\"\n[algorithm]\nname = \"ris\"\nhidden = [8]\n[ris]\n{ris}\n"
        );
        ExperimentConfig::from_toml(&text).unwrap()
    }

    #[test]
    fn the_oracle_prior_is_built_from_the_configured_maze() {
        let agent = Agent::from_config(&config("prior = \"oracle\"", "U"), 2, 2, 2).unwrap();
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let l = protocol::layout::BatchLayout {
            batch: 4,
            obs_dim: 2,
            goal_dim: 2,
            act_dim: 2,
            subgoals: 4,
        };
        let mut data: Vec<f32> = (0..l.payload_len())
            .map(|_| rand::Rng::random_range(&mut rng, -2.0..2.0))
            .collect();
        l.split_mut(&mut data).unwrap().reward.fill(-1.0);
        let Agent::Ris(mut ris) = agent else {
            panic!("RIS expected")
        };
        assert!(ris.update(&l.split(&data).unwrap()).actor_loss.is_finite());
        // A missing maze file is an error naming it, not a panic.
        match Agent::from_config(&config("prior = \"oracle\"", "nowhere.toml"), 2, 2, 2) {
            Err(AgentError::Maze(e)) => assert!(e.to_string().contains("nowhere.toml"), "{e}"),
            other => panic!("expected a maze error, got {:?}", other.err()),
        }
        // Oracle subgoals are xy positions.
        assert!(matches!(
            Agent::from_config(&config("prior = \"oracle\"", "U"), 4, 4, 2),
            Err(AgentError::Ris(ris::RisError::Oracle(4)))
        ));
    }
}

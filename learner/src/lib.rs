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

    /// Restores what [`Self::export`] wrote (the same algorithm and shapes).
    pub fn import(&mut self, tensors: &Tensors) -> Result<(), nets::CheckpointError> {
        match self {
            Agent::Sac(a) => a.import(tensors),
            Agent::Ris(a) => a.import(tensors),
        }
    }

    pub fn as_ris(&self) -> Option<&Ris> {
        match self {
            Agent::Ris(a) => Some(a),
            Agent::Sac(_) => None,
        }
    }
}

/// Writes a ChaCha generator's exact position as metadata `<prefix>.seed/.stream/.word_pos`.
pub(crate) fn export_rng(rng: &rand_chacha::ChaCha8Rng, prefix: &str, out: &mut Tensors) {
    let seed: String = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    out.metadata.insert(format!("{prefix}.seed"), seed);
    out.metadata
        .insert(format!("{prefix}.stream"), rng.get_stream().to_string());
    out.metadata
        .insert(format!("{prefix}.word_pos"), rng.get_word_pos().to_string());
}

/// The generator [`export_rng`] wrote, at the same position.
pub(crate) fn import_rng(
    prefix: &str,
    t: &Tensors,
) -> Result<rand_chacha::ChaCha8Rng, nets::CheckpointError> {
    use rand::SeedableRng;
    let field = |name: &str| {
        let key = format!("{prefix}.{name}");
        t.metadata
            .get(&key)
            .cloned()
            .ok_or(nets::CheckpointError::Missing(key))
    };
    let bad = |what: &str| nets::CheckpointError::Invalid(format!("`{prefix}.{what}`"));
    let hex = field("seed")?;
    if hex.len() != 64 || !hex.is_ascii() {
        return Err(bad("seed"));
    }
    let mut seed = [0u8; 32];
    for (i, b) in seed.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad("seed"))?;
    }
    let mut rng = rand_chacha::ChaCha8Rng::from_seed(seed);
    rng.set_stream(field("stream")?.parse().map_err(|_| bad("stream"))?);
    rng.set_word_pos(field("word_pos")?.parse().map_err(|_| bad("word_pos"))?);
    Ok(rng)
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

    /// Random batches (the same for a given seed).
    fn batches(n: usize, seed: u64) -> (protocol::layout::BatchLayout, Vec<Vec<f32>>) {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
        let l = protocol::layout::BatchLayout {
            batch: 8,
            obs_dim: 2,
            goal_dim: 2,
            act_dim: 2,
            subgoals: 8,
        };
        let data = (0..n)
            .map(|_| {
                let mut d: Vec<f32> = (0..l.payload_len())
                    .map(|_| rand::Rng::random_range(&mut rng, -2.0..2.0))
                    .collect();
                let v = l.split_mut(&mut d).unwrap();
                v.reward.fill(-1.0);
                v.done.iter_mut().for_each(|x| *x = (*x > 1.5) as u8 as f32);
                d
            })
            .collect();
        (l, data)
    }

    #[test]
    fn a_resumed_agent_trains_bit_for_bit_like_an_uninterrupted_one() {
        for name in ["sac", "ris"] {
            let text = format!("[algorithm]\nname = \"{name}\"\nhidden = [8]\n");
            let config = ExperimentConfig::from_toml(&text).unwrap();
            let (l, data) = batches(6, 3);
            let mut whole = Agent::from_config(&config, 2, 2, 2).unwrap();
            for d in &data {
                whole.update(&l.split(d).unwrap());
            }
            // Interrupted after 3 updates; resumed into an agent built with another seed.
            let mut first = Agent::from_config(&config, 2, 2, 2).unwrap();
            for d in &data[..3] {
                first.update(&l.split(d).unwrap());
            }
            let mut saved = Tensors::default();
            first.export(&mut saved);
            let bytes = saved.to_bytes();
            drop(first);
            let mut other = config.clone();
            other.run.seed = 99;
            let mut resumed = Agent::from_config(&other, 2, 2, 2).unwrap();
            resumed
                .import(&Tensors::from_bytes(&bytes, "mem").unwrap())
                .unwrap();
            for d in &data[3..] {
                resumed.update(&l.split(d).unwrap());
            }
            let (mut a, mut b) = (Tensors::default(), Tensors::default());
            whole.export(&mut a);
            resumed.export(&mut b);
            assert_eq!(a, b, "{name}: resumed training diverged");
            // The other seed alone would have given different weights.
            let mut fresh = Agent::from_config(&other, 2, 2, 2).unwrap();
            for d in &data {
                fresh.update(&l.split(d).unwrap());
            }
            let mut c = Tensors::default();
            fresh.export(&mut c);
            assert_ne!(a, c, "{name}: the seed should matter");
        }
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

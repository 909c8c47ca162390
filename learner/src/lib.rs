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

/// The mean of [`Metrics`] over a reporting window: one update's losses are too noisy to
/// read (RIS's advantage weights put most of a batch's weight on a few candidates).
#[derive(Debug, Default)]
pub struct MetricsWindow {
    sums: [f64; 7],
    count: u64,
}

impl MetricsWindow {
    pub fn add(&mut self, m: &Metrics) {
        for (sum, x) in self.sums.iter_mut().zip(Self::fields(m)) {
            *sum += f64::from(x);
        }
        self.count += 1;
    }

    /// The mean since the last `take`, and a fresh window; `None` when nothing was added.
    pub fn take(&mut self) -> Option<Metrics> {
        let n = std::mem::take(&mut self.count);
        let sums = std::mem::take(&mut self.sums);
        let mean = |i: usize| (sums[i] / n as f64) as f32;
        (n > 0).then(|| Metrics {
            critic_loss: mean(0),
            actor_loss: mean(1),
            alpha: mean(2),
            entropy: mean(3),
            q_mean: mean(4),
            high_loss: mean(5),
            kl: mean(6),
        })
    }

    fn fields(m: &Metrics) -> [f32; 7] {
        [
            m.critic_loss,
            m.actor_loss,
            m.alpha,
            m.entropy,
            m.q_mean,
            m.high_loss,
            m.kl,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_metrics_window_reports_the_mean_and_starts_afresh() {
        let mut w = MetricsWindow::default();
        assert_eq!(w.take(), None);
        let at = |x: f32| Metrics {
            critic_loss: x,
            actor_loss: -x,
            alpha: 0.1,
            entropy: 2.0 * x,
            q_mean: x + 1.0,
            high_loss: f32::NAN,
            kl: 3.0 * x,
        };
        w.add(&at(1.0));
        w.add(&at(3.0));
        let m = w.take().unwrap();
        assert_eq!(
            (m.critic_loss, m.actor_loss, m.entropy, m.q_mean, m.kl),
            (2.0, -2.0, 4.0, 3.0, 6.0)
        );
        assert!((m.alpha - 0.1).abs() < 1e-7);
        assert!(
            m.high_loss.is_nan(),
            "an algorithm's missing quantity stays NaN"
        );
        assert_eq!(w.take(), None);
        w.add(&at(5.0));
        assert_eq!(w.take().unwrap().critic_loss, 5.0);
    }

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

//! The learner's methods behind one interface, and the registry that builds the configured
//! one. Each method lives in its own folder: its update reads top to bottom in the order of
//! its paper's equations (CleanRL's single-file style), its config section lives in the
//! `config` crate (`config::algorithms`), and registering it is one line in [`REGISTRY`].

pub mod leap;
pub mod odac;
pub mod reward_scale;
pub mod ris;
pub mod sac;
pub mod td3;
pub mod tdm;
#[cfg(test)]
mod test_batches;

use config::algorithms::{AlgorithmName, BatchSpec};
use config::ExperimentConfig;
use nets::checkpoint::{CheckpointError, Tensors};
use wire::layout::BatchView;

/// Sizes of an environment's observation, goal and action vectors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EnvDims {
    pub obs: usize,
    pub goal: usize,
    pub act: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum AlgorithmError {
    #[error(transparent)]
    Ris(#[from] ris::RisError),
    #[error("loading the maze for oracle subgoals: {0}")]
    Maze(envs::MazeError),
    #[error("making the environment whose training goals LEAP's VAE learns: {0}")]
    Env(envs::EnvError),
}

/// What actors run, as flat parameter vectors: the policy always; a method that plans in
/// the actor adds its networks after it (LEAP: its critic, then its VAE's decoder). The
/// weights message carries them in this order, one after the other.
#[derive(Debug, Clone)]
pub struct ActorParams<'a> {
    pub policy: &'a [f32],
    pub planner: Vec<&'a [f32]>,
}

impl<'a> ActorParams<'a> {
    /// The policy alone.
    pub fn policy(policy: &'a [f32]) -> Self {
        Self {
            policy,
            planner: Vec::new(),
        }
    }

    /// Every part, in the weights message's order.
    pub fn parts(&self) -> Vec<&'a [f32]> {
        let mut parts = vec![self.policy];
        parts.extend(self.planner.iter().copied());
        parts
    }

    /// [`Diverged`] when any parameter is a NaN or an infinity: what a learner checks before
    /// its weights go to the actors (which would refuse them) or into a checkpoint.
    pub fn check_finite(&self, updates: u64) -> Result<(), Diverged> {
        let finite = self.parts().iter().all(|p| p.iter().all(|v| v.is_finite()));
        finite.then_some(()).ok_or(Diverged { updates })
    }

    /// Parameters in all (the weights message's length).
    pub fn count(&self) -> usize {
        self.parts().iter().map(|p| p.len()).sum()
    }
}

/// An update left a NaN or an infinity in the parameters actors run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "training diverged: the policy's parameters are no longer finite after update {updates}; \
     lower the learning rates, or look for rewards or states out of scale"
)]
pub struct Diverged {
    pub updates: u64,
}

/// A learner-side method: an update on one batch, the parameters actors run, and the whole
/// training state for checkpoints.
pub trait Algorithm: Send {
    /// What every batch must carry beyond (s, a, r, s', done, g).
    fn batch_spec(&self) -> BatchSpec;
    /// The names of the scalars [`Algorithm::update`] reports, in order: the learner's CSV
    /// columns and status fields.
    fn scalar_names(&self) -> &'static [&'static str];
    /// One training iteration on a batch; returns the scalars named by `scalar_names`.
    fn update(&mut self, batch: &BatchView) -> Scalars;
    fn actor_params(&self) -> ActorParams<'_>;
    /// Every network, optimiser moment and generator position a resumed run needs, as
    /// named tensors (PyTorch layouts).
    fn export(&self, out: &mut Tensors);
    /// Restores what [`Algorithm::export`] wrote (the same method and shapes).
    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError>;
    /// A high-level policy's subgoal prediction, for methods that have one (the subgoal
    /// probe of RIS Figure 4 measures it).
    fn subgoals(&self) -> Option<&dyn PredictSubgoals> {
        None
    }
    /// FLOPs of the matrix products of one update at `batch` columns, where counted.
    fn update_flops(&self, _batch: usize) -> Option<f64> {
        None
    }
}

/// pi_H's deterministic subgoal (its location) for each column of (s, g), row-major.
pub trait PredictSubgoals {
    fn predict_subgoals(&self, obs: &[f32], goal: &[f32]) -> Vec<f32>;
}

type Constructor =
    fn(&ExperimentConfig, EnvDims, u64) -> Result<Box<dyn Algorithm>, AlgorithmError>;

/// One line per method: its config name and its constructor.
const REGISTRY: &[(AlgorithmName, Constructor)] = &[
    (AlgorithmName::Sac, sac::build),
    (AlgorithmName::Ris, ris::build),
    (AlgorithmName::Td3, td3::build),
    (AlgorithmName::Tdm, tdm::build),
    (AlgorithmName::Leap, leap::build),
    (AlgorithmName::Odac, odac::build),
];

/// What a checkpoint says of its policy network `policy.*`, for readers outside this
/// project (`python/gcrl`): the input layout [s; g(; tau)], the sizes and the head.
pub fn policy_metadata(config: &ExperimentConfig, dims: EnvDims) -> Vec<(String, String)> {
    let p = config.actor_policy();
    let head = match p.head {
        config::ActionHead::TanhGaussian => "tanh_gaussian",
        config::ActionHead::Deterministic { .. } => "deterministic",
    };
    [
        (
            "algorithm",
            format!("{:?}", config.algorithm.name).to_lowercase(),
        ),
        ("policy.head", head.to_string()),
        ("policy.max_horizon", p.max_horizon.to_string()),
        ("policy.obs_dim", dims.obs.to_string()),
        ("policy.goal_dim", dims.goal.to_string()),
        ("policy.act_dim", dims.act.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// The configured method with fresh networks (seeded from `run.seed`).
pub fn build(
    config: &ExperimentConfig,
    dims: EnvDims,
) -> Result<Box<dyn Algorithm>, AlgorithmError> {
    let seed = config.run.seed ^ 0x4c45_4152;
    let (_, constructor) = REGISTRY
        .iter()
        .find(|(name, _)| *name == config.algorithm.name)
        .expect("every AlgorithmName has a registry entry (tested)");
    constructor(config, dims, seed)
}

/// Named scalars of one update, in the method's [`Algorithm::scalar_names`] order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scalars(Vec<(&'static str, f32)>);

impl Scalars {
    pub fn new(values: &[(&'static str, f32)]) -> Self {
        Self(values.to_vec())
    }

    pub fn get(&self, name: &str) -> Option<f32> {
        self.0.iter().find(|(n, _)| *n == name).map(|&(_, v)| v)
    }

    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f32)> + '_ {
        self.0.iter().copied()
    }
}

/// The mean of each scalar over a reporting window: one update's losses are too noisy to
/// read (RIS's advantage weights put most of a batch's weight on a few candidates). A NaN
/// means "not measured by this update" (TD3's actor loss before its first delayed step)
/// and is left out of its scalar's mean.
#[derive(Debug, Default)]
pub struct ScalarsWindow {
    names: Vec<&'static str>,
    sums: Vec<f64>,
    /// Finite values added per scalar.
    counts: Vec<u64>,
    count: u64,
}

impl ScalarsWindow {
    pub fn add(&mut self, s: &Scalars) {
        if self.count == 0 {
            self.names = s.0.iter().map(|&(n, _)| n).collect();
            self.sums = vec![0.0; s.0.len()];
            self.counts = vec![0; s.0.len()];
        }
        debug_assert!(s.0.iter().map(|&(n, _)| n).eq(self.names.iter().copied()));
        for ((sum, count), &(_, x)) in self.sums.iter_mut().zip(&mut self.counts).zip(&s.0) {
            if !x.is_nan() {
                *sum += f64::from(x);
                *count += 1;
            }
        }
        self.count += 1;
    }

    /// The mean since the last `take`, and a fresh window; `None` when nothing was added.
    pub fn take(&mut self) -> Option<Scalars> {
        let n = std::mem::take(&mut self.count);
        let sums = std::mem::take(&mut self.sums);
        let counts = std::mem::take(&mut self.counts);
        let names = std::mem::take(&mut self.names);
        (n > 0).then(|| {
            Scalars(
                names
                    .into_iter()
                    .zip(sums.into_iter().zip(counts))
                    .map(|(name, (sum, k))| {
                        let mean = if k > 0 { sum / k as f64 } else { f64::NAN };
                        (name, mean as f32)
                    })
                    .collect(),
            )
        })
    }
}

#[cfg(test)]
mod tests;

//! The learner role: the methods (`algorithms/`, one folder each, behind the
//! [`Algorithm`] trait), the twin critics they share, the subgoal probe, and the binary's
//! loop that feeds batches from the replay server and publishes policy weights.

pub mod algorithms;
pub mod probe;
pub mod synthetic;
pub mod twin;

pub use algorithms::ris::Ris;
pub use algorithms::sac::Sac;
pub use algorithms::td3::Td3;
pub use algorithms::{
    build, policy_metadata, ActorParams, Algorithm, AlgorithmError, Diverged, EnvDims,
    PredictSubgoals, Scalars, ScalarsWindow,
};

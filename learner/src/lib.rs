//! The learner role: update rules as plain functions of (networks, batch), and the loop that
//! feeds them from the replay server and publishes policy weights.

pub mod sac;

pub use sac::{Sac, SacMetrics};

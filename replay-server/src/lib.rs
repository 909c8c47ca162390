//! The replay server's logic, independent of any transport: whole-episode storage, HER
//! relabelling at sample time, a Reverb-style rate limiter, and Skew-Fit's density model
//! and skewed sampling.

pub mod buffer;
pub mod credit;
pub mod density;
pub mod rate_limiter;
pub mod skew_fit;
pub mod sum_tree;
pub mod wal;

pub use buffer::{EpisodeBuffer, InsertError, Inserted};
pub use credit::SendCredit;
pub use rate_limiter::RateLimiter;
pub use skew_fit::SkewFit;
pub use sum_tree::SumTree;

//! The replay server's logic, independent of any transport: whole-episode storage, HER
//! relabelling at sample time, and a Reverb-style rate limiter.

pub mod buffer;
pub mod rate_limiter;

pub use buffer::{EpisodeBuffer, InsertError};
pub use rate_limiter::RateLimiter;

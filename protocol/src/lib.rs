//! The contract between the roles of a run: the experiment config every role reads, the
//! `#[repr(C)]` header that precedes every shared-memory payload, run-scoped service names,
//! the validation applied to every received message, and the iceoryx2 services themselves
//! (opened with identical quality-of-service settings by every role).

pub mod config;
pub mod layout;
pub mod message;
pub mod role;
pub mod run;
pub mod transport;
pub mod wire;

pub use config::{ConfigError, ExperimentConfig};
pub use layout::{BatchLayout, EpisodeLayout, LayoutError};
pub use message::{
    decode_control, encode_control, ControlMessage, EvalReport, LearnerStatus, MessageHeader,
    MessageKind, ReplayStatus, ValidationError, PROTOCOL_VERSION,
};
pub use run::{RunName, RunNameError};
pub use transport::{Transport, TransportError};

/// Wall-clock time in nanoseconds since the Unix epoch (used to time hand-offs between
/// processes on one host).
pub fn unix_nanos() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

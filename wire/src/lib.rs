//! The wire format between the roles of a run: the `#[repr(C)]` header that precedes every
//! shared-memory payload, the payload layouts, the validation applied to every received
//! message, and the byte encoding used across network links. No transport here: the
//! `transport` crate sends and receives these over iceoryx2 (feature `iceoryx2` makes the
//! header a zero-copy type).

pub mod delivery;
pub mod layout;
pub mod link;
pub mod message;

pub use layout::{BatchLayout, EpisodeLayout, LayoutError};
pub use message::{
    decode_control, encode_control, ControlMessage, EvalReport, LearnerStatus, MessageHeader,
    MessageKind, ReplayStatus, ValidationError, PROTOCOL_VERSION,
};

/// Wall-clock time in nanoseconds since the Unix epoch (used to time hand-offs between
/// processes on one host).
pub fn unix_nanos() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

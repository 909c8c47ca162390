//! The header that precedes every payload, the small serde-encoded control messages
//! (status, evaluation), and the checks every receiver applies before trusting a message.

use crate::layout::LayoutError;
#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Bumped whenever a header, a layout or a control message changes incompatibly.
pub const PROTOCOL_VERSION: u32 = 3;
/// "GCRL" in ASCII: a cheap guard against reading something that is not ours at all.
pub const MAGIC: u32 = 0x4743_524c;
/// Upper bound on a control message (status, eval report); larger ones are rejected.
pub const MAX_CONTROL_BYTES: usize = 64 * 1024;

/// What a payload holds; every service carries exactly one kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum MessageKind {
    Episode = 1,
    Batch = 2,
    Weights = 3,
    Control = 4,
    Goals = 5,
}

/// [`MessageHeader::flags`] bit of an episode whose goal came from the Skew-Fit goal service.
pub const FLAG_SKEW_FIT_GOAL: u32 = 1;

/// The `#[repr(C)]` user header of every iceoryx2 sample of this project.
///
/// `dims` holds the shapes of the payload; their meaning depends on `kind` (see
/// [`crate::layout`]). The payload length itself is checked against them on receipt.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("gcrl::MessageHeader")
)]
#[repr(C)]
pub struct MessageHeader {
    pub magic: u32,
    pub version: u32,
    pub kind: u32,
    /// Kind-specific flags (episodes: [`FLAG_SKEW_FIT_GOAL`]).
    pub flags: u32,
    /// `RunName::id` (the `config` crate) of the sender's run.
    pub run_id: u64,
    /// Actor id, or 0 for single-instance roles.
    pub sender_id: u64,
    /// Changes every time a sender process starts (tells a restarted actor from its old self).
    pub incarnation: u64,
    /// Per-sender sequence number.
    pub sequence: u64,
    /// Weight version: produced (weights) or used (episodes) or trained on (batches: 0).
    pub model_version: u64,
    /// When the sender handed the sample over, [`crate::unix_nanos`].
    pub sent_unix_ns: u64,
    pub dims: [u32; 8],
}

impl MessageHeader {
    pub fn new(kind: MessageKind, run_id: u64, sender_id: u64, incarnation: u64) -> Self {
        Self {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            kind: kind as u32,
            run_id,
            sender_id,
            incarnation,
            ..Self::default()
        }
    }

    /// Checks the fields every message must get right, whatever its kind.
    pub fn check(&self, kind: MessageKind, run_id: u64) -> Result<(), ValidationError> {
        if self.magic != MAGIC {
            return Err(ValidationError::BadMagic(self.magic));
        }
        if self.version != PROTOCOL_VERSION {
            return Err(ValidationError::Version {
                got: self.version,
                expected: PROTOCOL_VERSION,
            });
        }
        if self.kind != kind as u32 {
            return Err(ValidationError::Kind {
                got: self.kind,
                expected: kind as u32,
            });
        }
        if self.run_id != run_id {
            return Err(ValidationError::RunId {
                got: self.run_id,
                expected: run_id,
            });
        }
        Ok(())
    }
}

/// Why a received message was rejected. Receivers count these by [`Self::reason`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ValidationError {
    #[error("bad magic number {0:#x}")]
    BadMagic(u32),
    #[error("protocol version {got}, expected {expected}")]
    Version { got: u32, expected: u32 },
    #[error("message kind {got}, expected {expected}")]
    Kind { got: u32, expected: u32 },
    #[error("message from run id {got:#x}, this run is {expected:#x}")]
    RunId { got: u64, expected: u64 },
    #[error(transparent)]
    Layout(#[from] LayoutError),
    #[error("non-finite value in `{field}` at index {index}")]
    NonFinite { field: &'static str, index: usize },
    #[error("control message of {0} bytes exceeds {MAX_CONTROL_BYTES}")]
    ControlTooLarge(usize),
    #[error("control message does not decode: {0}")]
    Decode(String),
    #[error("weights carry {got} parameters, the policy has {expected}")]
    WeightCount { got: usize, expected: usize },
    #[error("batch horizon {got} at index {index} is not a whole number in 0..={max}")]
    Horizon { got: f32, index: usize, max: u32 },
    #[error("evaluation report: {0}")]
    EvalReport(String),
    #[error(transparent)]
    Wire(#[from] crate::link::WireError),
}

impl ValidationError {
    /// A short stable label for metrics.
    pub fn reason(&self) -> &'static str {
        match self {
            Self::BadMagic(_) => "magic",
            Self::Version { .. } => "version",
            Self::Kind { .. } => "kind",
            Self::RunId { .. } => "run_id",
            Self::Layout(_) => "layout",
            Self::NonFinite { .. } => "non_finite",
            Self::ControlTooLarge(_) => "too_large",
            Self::Decode(_) => "decode",
            Self::WeightCount { .. } => "weight_count",
            Self::Horizon { .. } => "horizon",
            Self::EvalReport(_) => "eval_report",
            Self::Wire(_) => "wire",
        }
    }
}

/// Returns the first non-finite value of `values` as an error naming `field`.
pub fn check_finite(field: &'static str, values: &[f32]) -> Result<(), ValidationError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(ValidationError::NonFinite { field, index }),
        None => Ok(()),
    }
}

/// What every receiver of policy weights checks before loading them: header fields and
/// finite values (the parameter count is the loading policy's to check).
pub fn check_weights(
    header: &MessageHeader,
    payload: &[f32],
    run_id: u64,
) -> Result<(), ValidationError> {
    header.check(MessageKind::Weights, run_id)?;
    check_finite("weights", payload)
}

/// What every receiver of a control message checks: header fields, then the payload decodes.
pub fn check_control(
    header: &MessageHeader,
    payload: &[u8],
    run_id: u64,
) -> Result<ControlMessage, ValidationError> {
    header.check(MessageKind::Control, run_id)?;
    decode_control(payload)
}

/// Progress of the replay server, published about once a second.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplayStatus {
    /// Transitions ever inserted (= environment steps of the run that reached replay).
    pub inserted_transitions: u64,
    pub inserted_episodes: u64,
    pub stored_transitions: u64,
    pub stored_episodes: u64,
    pub sampled_batches: u64,
    /// Messages rejected by validation since start.
    pub rejected_messages: u64,
    /// Success rate of the last (up to) 100 stored episodes w.r.t. their own goal.
    pub recent_success: f32,
    /// Distinct actor incarnations that delivered at least one episode.
    pub actor_incarnations: u32,
    /// Newest policy weight version any stored episode was collected with.
    pub newest_policy_version: u64,
    /// Episodes stored per actor id, ascending by id.
    pub episodes_by_actor: Vec<(u64, u64)>,
    /// Skew-Fit: version of the published density model (0: none yet, or Skew-Fit off).
    pub density_version: u64,
    /// Skew-Fit: stored episodes per actor id whose goal came from the goal service.
    pub skew_goal_episodes_by_actor: Vec<(u64, u64)>,
}

/// Progress of the learner, published about once a second.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerStatus {
    pub updates: u64,
    /// Batches consumed so far; the replay server's prefetch credit is derived from it.
    pub consumed_batches: u64,
    pub weight_version: u64,
    pub updates_per_s: f32,
    /// The method's named scalars (window means: losses, entropy, ...), in its order, then
    /// the subgoal probe's (`subgoal_error`, `subgoal_in_bounds`) for methods with subgoals.
    pub scalars: Vec<(String, f32)>,
}

impl LearnerStatus {
    /// The scalar called `name`, if the method reports one.
    pub fn scalar(&self, name: &str) -> Option<f32> {
        self.scalars
            .iter()
            .find(|(n, _)| n == name)
            .map(|&(_, v)| v)
    }
}

/// One evaluation round of an eval actor.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub weight_version: u64,
    /// Stored environment steps of the run when this evaluation started.
    pub env_steps: u64,
    pub hard_success: f32,
    pub hard_final_distance: f32,
    pub train_goal_success: f32,
    pub train_goal_final_distance: f32,
    /// Success per goal of the maze's increasing-horizon set (empty if it has none).
    pub goal_set_success: Vec<f32>,
    pub episodes: u32,
    /// Mean of the environment's own task score (Flat World: objects placed) on the hard
    /// test and on training tasks; NaN for environments without one.
    pub hard_score: f32,
    pub train_goal_score: f32,
    /// Per subtask of the hard test, the share of its episodes that ended with the subtask
    /// done (conditional DisCo: object i at its place); empty for tasks without subtasks.
    pub hard_subtask_success: Vec<f32>,
    /// The same at the end of each subtask's own segment of the multi-step test, before
    /// later subtasks could undo it; empty for tasks without segments.
    pub hard_segment_success: Vec<f32>,
}

impl EvalReport {
    /// Rates lie in [0, 1] (a scalar may be NaN: no episodes of its kind), and the
    /// per-segment list is empty or as long as the per-subtask one.
    pub fn check(&self) -> Result<(), ValidationError> {
        let bad = |what: &str, v: f32| {
            ValidationError::EvalReport(format!("{what} {v} is not a rate in [0, 1]"))
        };
        for (what, v) in [
            ("hard_success", self.hard_success),
            ("train_goal_success", self.train_goal_success),
        ] {
            if !(v.is_nan() || (0.0..=1.0).contains(&v)) {
                return Err(bad(what, v));
            }
        }
        for (what, list) in [
            ("goal_set_success", &self.goal_set_success),
            ("hard_subtask_success", &self.hard_subtask_success),
            ("hard_segment_success", &self.hard_segment_success),
        ] {
            if let Some(&v) = list.iter().find(|v| !(0.0..=1.0).contains(*v)) {
                return Err(bad(what, v));
            }
        }
        let (subtasks, segments) = (
            self.hard_subtask_success.len(),
            self.hard_segment_success.len(),
        );
        if segments != 0 && segments != subtasks {
            return Err(ValidationError::EvalReport(format!(
                "{segments} segment rates for {subtasks} subtasks"
            )));
        }
        Ok(())
    }
}

/// Everything that travels as a serde-encoded control payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ControlMessage {
    Replay(ReplayStatus),
    Learner(LearnerStatus),
    Eval(EvalReport),
    /// Batches the learner (identified by its incarnation) has taken from its queue.
    Consumed {
        incarnation: u64,
        batches: u64,
    },
    /// Hub bridge -> remote bridges: per (actor id, incarnation), the highest episode
    /// sequence number the replay server has taken (the remote side's send window).
    Delivered {
        episodes: Vec<(u64, u64, u64)>,
    },
    /// Replay server (identified by its incarnation) -> actors: per (actor id, incarnation),
    /// the highest episode sequence number it holds durably; actors resend what is above it
    /// to a new server incarnation.
    Durable {
        server: u64,
        episodes: Vec<(u64, u64, u64)>,
    },
}

impl ControlMessage {
    /// A short name of the variant (logs, metric keys).
    pub fn kind_name(&self) -> &'static str {
        match self {
            Self::Replay(_) => "replay",
            Self::Learner(_) => "learner",
            Self::Eval(_) => "eval",
            Self::Consumed { .. } => "consumed",
            Self::Delivered { .. } => "delivered",
            Self::Durable { .. } => "durable",
        }
    }
}

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_CONTROL_BYTES>()
}

pub fn encode_control(message: &ControlMessage) -> Vec<u8> {
    bincode::serde::encode_to_vec(message, bincode_config())
        .expect("control messages are always encodable")
}

/// Decodes a control payload; trailing bytes, oversize and garbage are errors.
pub fn decode_control(bytes: &[u8]) -> Result<ControlMessage, ValidationError> {
    if bytes.len() > MAX_CONTROL_BYTES {
        return Err(ValidationError::ControlTooLarge(bytes.len()));
    }
    let (message, used): (ControlMessage, usize) =
        bincode::serde::decode_from_slice(bytes, bincode_config())
            .map_err(|e| ValidationError::Decode(e.to_string()))?;
    if used != bytes.len() {
        return Err(ValidationError::Decode(format!(
            "{} trailing bytes",
            bytes.len() - used
        )));
    }
    if let ControlMessage::Eval(report) = &message {
        report.check()?;
    }
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_check_rejects_each_wrong_field() {
        let good = MessageHeader::new(MessageKind::Episode, 7, 1, 2);
        assert_eq!(good.check(MessageKind::Episode, 7), Ok(()));
        let mut h = good;
        h.magic = 0;
        assert_eq!(
            h.check(MessageKind::Episode, 7).unwrap_err().reason(),
            "magic"
        );
        let mut h = good;
        h.version += 1;
        assert_eq!(
            h.check(MessageKind::Episode, 7).unwrap_err().reason(),
            "version"
        );
        assert_eq!(
            good.check(MessageKind::Batch, 7).unwrap_err().reason(),
            "kind"
        );
        assert_eq!(
            good.check(MessageKind::Episode, 8).unwrap_err().reason(),
            "run_id"
        );
    }

    #[test]
    fn control_messages_round_trip_and_garbage_is_rejected() {
        let m = ControlMessage::Eval(EvalReport {
            weight_version: 3,
            env_steps: 5000,
            hard_success: 0.5,
            ..Default::default()
        });
        let bytes = encode_control(&m);
        assert_eq!(decode_control(&bytes).unwrap(), m);
        assert!(decode_control(&bytes[..bytes.len() - 1]).is_err());
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(decode_control(&longer).is_err());
        assert!(decode_control(&[0xff; 16]).is_err());
        assert_eq!(
            decode_control(&vec![0; MAX_CONTROL_BYTES + 1])
                .unwrap_err()
                .reason(),
            "too_large"
        );
    }

    #[test]
    fn evaluation_reports_with_impossible_rates_are_rejected() {
        let good = EvalReport {
            hard_success: f32::NAN,
            train_goal_success: 1.0,
            goal_set_success: vec![0.0, 1.0],
            hard_subtask_success: vec![0.25, 0.5],
            hard_segment_success: vec![0.5, 0.5],
            ..Default::default()
        };
        let decode =
            |r: &EvalReport| decode_control(&encode_control(&ControlMessage::Eval(r.clone())));
        assert!(decode(&good).is_ok());
        assert!(decode(&EvalReport {
            hard_segment_success: vec![],
            ..good.clone()
        })
        .is_ok());
        let bad = [
            EvalReport {
                hard_success: 1.5,
                ..good.clone()
            },
            EvalReport {
                train_goal_success: -0.1,
                ..good.clone()
            },
            EvalReport {
                goal_set_success: vec![0.5, f32::NAN],
                ..good.clone()
            },
            EvalReport {
                hard_subtask_success: vec![2.0, 0.5],
                ..good.clone()
            },
            EvalReport {
                hard_segment_success: vec![0.5, f32::INFINITY],
                ..good.clone()
            },
            EvalReport {
                hard_segment_success: vec![0.5],
                ..good.clone()
            },
        ];
        for r in &bad {
            assert_eq!(decode(r).unwrap_err().reason(), "eval_report", "{r:?}");
        }
    }

    #[test]
    fn finite_check_names_the_index() {
        assert_eq!(check_finite("x", &[0.0, 1.0]), Ok(()));
        assert_eq!(
            check_finite("x", &[0.0, f32::NAN]),
            Err(ValidationError::NonFinite {
                field: "x",
                index: 1
            })
        );
    }
}

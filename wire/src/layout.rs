//! Shapes of the `[f32]` payloads. Episodes and batches are structures of arrays, row-major
//! per item, so a field of a batch is directly a (features x B) column-major matrix.

use crate::message::{check_finite, MessageHeader, MessageKind, ValidationError};

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum LayoutError {
    #[error("`{field}` is {got}, expected {expected}")]
    Dimension {
        field: &'static str,
        got: u32,
        expected: u32,
    },
    #[error("`{field}` is {got}, allowed range {min}..={max}")]
    Range {
        field: &'static str,
        got: u32,
        min: u32,
        max: u32,
    },
    #[error("payload holds {got} values, its header describes {expected}")]
    PayloadLength { got: usize, expected: usize },
}

/// Shapes of one whole episode of `len` transitions.
///
/// Payload: observations `(len+1) x obs`, achieved goals `(len+1) x goal`, actions
/// `len x act`, the desired goal `goal`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeLayout {
    pub len: u32,
    pub obs_dim: u32,
    pub goal_dim: u32,
    pub act_dim: u32,
}

pub struct EpisodeView<'a> {
    pub observations: &'a [f32],
    pub achieved_goals: &'a [f32],
    pub actions: &'a [f32],
    pub desired_goal: &'a [f32],
}

pub struct EpisodeViewMut<'a> {
    pub observations: &'a mut [f32],
    pub achieved_goals: &'a mut [f32],
    pub actions: &'a mut [f32],
    pub desired_goal: &'a mut [f32],
}

impl EpisodeLayout {
    pub fn payload_len(&self) -> usize {
        let (t, o, g, a) = (
            self.len as usize,
            self.obs_dim as usize,
            self.goal_dim as usize,
            self.act_dim as usize,
        );
        (t + 1) * (o + g) + t * a + g
    }

    pub fn to_dims(self) -> [u32; 8] {
        [
            self.len,
            self.obs_dim,
            self.goal_dim,
            self.act_dim,
            0,
            0,
            0,
            0,
        ]
    }

    /// Reads the layout from header dims and checks it against what the receiver expects:
    /// same dimensions as `expected` and a length in `1..=max_len`.
    pub fn from_dims(
        dims: &[u32; 8],
        expected: EpisodeLayout,
        max_len: u32,
    ) -> Result<Self, LayoutError> {
        let got = Self {
            len: dims[0],
            obs_dim: dims[1],
            goal_dim: dims[2],
            act_dim: dims[3],
        };
        for (field, g, e) in [
            ("obs_dim", got.obs_dim, expected.obs_dim),
            ("goal_dim", got.goal_dim, expected.goal_dim),
            ("act_dim", got.act_dim, expected.act_dim),
        ] {
            if g != e {
                return Err(LayoutError::Dimension {
                    field,
                    got: g,
                    expected: e,
                });
            }
        }
        if got.len == 0 || got.len > max_len {
            return Err(LayoutError::Range {
                field: "episode length",
                got: got.len,
                min: 1,
                max: max_len,
            });
        }
        Ok(got)
    }

    pub fn split<'a>(&self, payload: &'a [f32]) -> Result<EpisodeView<'a>, LayoutError> {
        self.check_len(payload.len())?;
        let (o, rest) = payload.split_at(self.obs_len());
        let (ag, rest) = rest.split_at(self.goal_len());
        let (a, dg) = rest.split_at(self.action_len());
        Ok(EpisodeView {
            observations: o,
            achieved_goals: ag,
            actions: a,
            desired_goal: dg,
        })
    }

    pub fn split_mut<'a>(&self, payload: &'a mut [f32]) -> Result<EpisodeViewMut<'a>, LayoutError> {
        self.check_len(payload.len())?;
        let (o, rest) = payload.split_at_mut(self.obs_len());
        let (ag, rest) = rest.split_at_mut(self.goal_len());
        let (a, dg) = rest.split_at_mut(self.action_len());
        Ok(EpisodeViewMut {
            observations: o,
            achieved_goals: ag,
            actions: a,
            desired_goal: dg,
        })
    }

    /// Everything a receiver (replay server, bridge) checks before trusting an episode
    /// message: header fields, dimensions against `expected`, length in `1..=max_len`,
    /// payload length and finiteness. Returns the episode's layout.
    pub fn check_message(
        header: &MessageHeader,
        payload: &[f32],
        run_id: u64,
        expected: EpisodeLayout,
        max_len: u32,
    ) -> Result<Self, ValidationError> {
        header.check(MessageKind::Episode, run_id)?;
        let layout = Self::from_dims(&header.dims, expected, max_len)?;
        layout.validate(payload)?;
        Ok(layout)
    }

    /// Full validation of a received episode payload: length and finiteness.
    pub fn validate<'a>(&self, payload: &'a [f32]) -> Result<EpisodeView<'a>, ValidationError> {
        let view = self.split(payload)?;
        check_finite("observations", view.observations)?;
        check_finite("achieved_goals", view.achieved_goals)?;
        check_finite("actions", view.actions)?;
        check_finite("desired_goal", view.desired_goal)?;
        Ok(view)
    }

    fn obs_len(&self) -> usize {
        (self.len as usize + 1) * self.obs_dim as usize
    }
    fn goal_len(&self) -> usize {
        (self.len as usize + 1) * self.goal_dim as usize
    }
    fn action_len(&self) -> usize {
        self.len as usize * self.act_dim as usize
    }
    fn check_len(&self, got: usize) -> Result<(), LayoutError> {
        let expected = self.payload_len();
        if got != expected {
            return Err(LayoutError::PayloadLength { got, expected });
        }
        Ok(())
    }
}

/// Shapes of one training batch of `batch` transitions with recomputed rewards and dones.
///
/// Payload: obs `B x obs`, action `B x act`, reward `B`, next_obs `B x obs`, goal `B x goal`,
/// done `B`, then `subgoals x obs` subgoal candidates (RIS; 0 for SAC), then, when
/// `max_horizon > 0` (TDM), the horizons `B` (integers in `0..=max_horizon`), then, when
/// `achieved` (TDM, ODAC), the next states' achieved goals `B x goal` and the states' own
/// `B x goal`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchLayout {
    pub batch: u32,
    pub obs_dim: u32,
    pub goal_dim: u32,
    pub act_dim: u32,
    pub subgoals: u32,
    /// The largest horizon tau a batch carries; 0 when it carries none.
    pub max_horizon: u32,
    /// Whether a batch carries the achieved goals of s' and of s.
    pub achieved: bool,
}

pub struct BatchView<'a> {
    pub obs: &'a [f32],
    pub action: &'a [f32],
    pub reward: &'a [f32],
    pub next_obs: &'a [f32],
    pub goal: &'a [f32],
    pub done: &'a [f32],
    pub subgoals: &'a [f32],
    /// tau per transition (empty without horizons).
    pub horizon: &'a [f32],
    /// The achieved goal of each next state, `B x goal` (empty without `achieved`).
    pub next_achieved: &'a [f32],
    /// The achieved goal of each state, `B x goal` (empty without `achieved`).
    pub achieved: &'a [f32],
}

pub struct BatchViewMut<'a> {
    pub obs: &'a mut [f32],
    pub action: &'a mut [f32],
    pub reward: &'a mut [f32],
    pub next_obs: &'a mut [f32],
    pub goal: &'a mut [f32],
    pub done: &'a mut [f32],
    pub subgoals: &'a mut [f32],
    pub horizon: &'a mut [f32],
    pub next_achieved: &'a mut [f32],
    pub achieved: &'a mut [f32],
}

impl BatchLayout {
    fn sizes(&self) -> [usize; 10] {
        let (b, o, g, a) = (
            self.batch as usize,
            self.obs_dim as usize,
            self.goal_dim as usize,
            self.act_dim as usize,
        );
        let h = usize::from(self.max_horizon > 0);
        let s = self.subgoals as usize * o;
        let ag = usize::from(self.achieved) * b * g;
        [b * o, b * a, b, b * o, b * g, b, s, h * b, ag, ag]
    }

    pub fn payload_len(&self) -> usize {
        self.sizes().iter().sum()
    }

    pub fn to_dims(self) -> [u32; 8] {
        [
            self.batch,
            self.obs_dim,
            self.goal_dim,
            self.act_dim,
            self.subgoals,
            self.max_horizon,
            u32::from(self.achieved),
            0,
        ]
    }

    /// Reads the layout from header dims; it must equal `expected` exactly.
    pub fn from_dims(dims: &[u32; 8], expected: BatchLayout) -> Result<Self, LayoutError> {
        let got = Self {
            batch: dims[0],
            obs_dim: dims[1],
            goal_dim: dims[2],
            act_dim: dims[3],
            subgoals: dims[4],
            max_horizon: dims[5],
            achieved: dims[6] != 0,
        };
        for (field, g, e) in [
            ("batch", got.batch, expected.batch),
            ("obs_dim", got.obs_dim, expected.obs_dim),
            ("goal_dim", got.goal_dim, expected.goal_dim),
            ("act_dim", got.act_dim, expected.act_dim),
            ("subgoals", got.subgoals, expected.subgoals),
            ("max_horizon", got.max_horizon, expected.max_horizon),
            ("achieved", dims[6], expected.achieved.into()),
        ] {
            if g != e {
                return Err(LayoutError::Dimension {
                    field,
                    got: g,
                    expected: e,
                });
            }
        }
        Ok(got)
    }

    pub fn split<'a>(&self, payload: &'a [f32]) -> Result<BatchView<'a>, LayoutError> {
        self.check_len(payload.len())?;
        let [s0, s1, s2, s3, s4, s5, s6, s7, s8, _] = self.sizes();
        let (obs, rest) = payload.split_at(s0);
        let (action, rest) = rest.split_at(s1);
        let (reward, rest) = rest.split_at(s2);
        let (next_obs, rest) = rest.split_at(s3);
        let (goal, rest) = rest.split_at(s4);
        let (done, rest) = rest.split_at(s5);
        let (subgoals, rest) = rest.split_at(s6);
        let (horizon, rest) = rest.split_at(s7);
        let (next_achieved, achieved) = rest.split_at(s8);
        Ok(BatchView {
            obs,
            action,
            reward,
            next_obs,
            goal,
            done,
            subgoals,
            horizon,
            next_achieved,
            achieved,
        })
    }

    pub fn split_mut<'a>(&self, payload: &'a mut [f32]) -> Result<BatchViewMut<'a>, LayoutError> {
        self.check_len(payload.len())?;
        let [s0, s1, s2, s3, s4, s5, s6, s7, s8, _] = self.sizes();
        let (obs, rest) = payload.split_at_mut(s0);
        let (action, rest) = rest.split_at_mut(s1);
        let (reward, rest) = rest.split_at_mut(s2);
        let (next_obs, rest) = rest.split_at_mut(s3);
        let (goal, rest) = rest.split_at_mut(s4);
        let (done, rest) = rest.split_at_mut(s5);
        let (subgoals, rest) = rest.split_at_mut(s6);
        let (horizon, rest) = rest.split_at_mut(s7);
        let (next_achieved, achieved) = rest.split_at_mut(s8);
        Ok(BatchViewMut {
            obs,
            action,
            reward,
            next_obs,
            goal,
            done,
            subgoals,
            horizon,
            next_achieved,
            achieved,
        })
    }

    /// Full validation of a received batch: length, finiteness of every value, and the
    /// horizons whole numbers in `0..=max_horizon`.
    pub fn validate<'a>(&self, payload: &'a [f32]) -> Result<BatchView<'a>, ValidationError> {
        self.check_len(payload.len())?;
        check_finite("batch", payload)?;
        let view = self.split(payload)?;
        let max = self.max_horizon;
        let bad = |t: &f32| !(0.0..=max as f32).contains(t) || t.fract() != 0.0;
        if let Some(index) = view.horizon.iter().position(bad) {
            let got = view.horizon[index];
            return Err(ValidationError::Horizon { got, index, max });
        }
        Ok(view)
    }

    fn check_len(&self, got: usize) -> Result<(), LayoutError> {
        let expected = self.payload_len();
        if got != expected {
            return Err(LayoutError::PayloadLength { got, expected });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EP: EpisodeLayout = EpisodeLayout {
        len: 3,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
    };

    #[test]
    fn episode_split_covers_payload_exactly() {
        let payload: Vec<f32> = (0..EP.payload_len()).map(|i| i as f32).collect();
        let v = EP.split(&payload).unwrap();
        assert_eq!(v.observations.len(), 8);
        assert_eq!(v.achieved_goals.len(), 8);
        assert_eq!(v.actions.len(), 6);
        assert_eq!(v.desired_goal, &[22.0, 23.0]);
    }

    #[test]
    fn episode_validation_rejects_bad_shapes_and_values() {
        let mut dims = EP.to_dims();
        assert_eq!(EpisodeLayout::from_dims(&dims, EP, 10), Ok(EP));
        dims[1] = 5;
        assert!(EpisodeLayout::from_dims(&dims, EP, 10).is_err());
        let mut dims = EP.to_dims();
        dims[0] = 11;
        assert!(EpisodeLayout::from_dims(&dims, EP, 10).is_err());
        dims[0] = 0;
        assert!(EpisodeLayout::from_dims(&dims, EP, 10).is_err());
        let short = vec![0.0; EP.payload_len() - 1];
        assert!(EP.validate(&short).is_err());
        let mut nan = vec![0.0; EP.payload_len()];
        nan[7] = f32::INFINITY;
        assert_eq!(EP.validate(&nan).err().unwrap().reason(), "non_finite");
    }

    #[test]
    fn batch_layout_round_trips_through_dims() {
        let l = BatchLayout {
            batch: 4,
            obs_dim: 2,
            goal_dim: 2,
            act_dim: 2,
            subgoals: 4,
            max_horizon: 0,
            achieved: false,
        };
        assert_eq!(BatchLayout::from_dims(&l.to_dims(), l), Ok(l));
        let mut payload = vec![0.0; l.payload_len()];
        let v = l.split_mut(&mut payload).unwrap();
        assert!(v.horizon.is_empty() && v.next_achieved.is_empty() && v.achieved.is_empty());
        v.done[3] = 1.0;
        assert_eq!(payload[4 * 2 + 4 * 2 + 4 + 4 * 2 + 4 * 2 + 3], 1.0);
    }

    #[test]
    fn horizons_follow_the_subgoals_and_must_be_whole_numbers_up_to_the_maximum() {
        let l = BatchLayout {
            batch: 3,
            obs_dim: 2,
            goal_dim: 2,
            act_dim: 1,
            subgoals: 0,
            max_horizon: 5,
            achieved: true,
        };
        assert_eq!(l.payload_len(), 3 * (2 + 1 + 1 + 2 + 2 + 1) + 3 + 2 * 3 * 2);
        assert_eq!(BatchLayout::from_dims(&l.to_dims(), l), Ok(l));
        let other = BatchLayout {
            max_horizon: 6,
            ..l
        };
        assert!(BatchLayout::from_dims(&other.to_dims(), l).is_err());
        let mut payload = vec![0.0; l.payload_len()];
        let v = l.split_mut(&mut payload).unwrap();
        v.horizon.copy_from_slice(&[0.0, 5.0, 2.0]);
        v.next_achieved[5] = 7.0;
        v.achieved[5] = 8.0;
        assert_eq!(payload[3 * 9..3 * 9 + 3], [0.0, 5.0, 2.0]);
        assert_eq!(payload[3 * 9 + 3 + 5], 7.0);
        assert_eq!(*payload.last().unwrap(), 8.0);
        let without = BatchLayout {
            achieved: false,
            ..l
        };
        assert!(BatchLayout::from_dims(&without.to_dims(), l).is_err());
        assert_eq!(without.payload_len(), l.payload_len() - 2 * 3 * 2);
        assert!(l.validate(&payload).is_ok());
        for bad in [6.0, -1.0, 2.5] {
            payload[3 * 9 + 1] = bad;
            let err = l.validate(&payload).err().unwrap();
            assert_eq!(err.reason(), "horizon", "{bad}");
            assert!(err.to_string().contains("index 1"), "{err}");
        }
    }
}

/// Shapes of a pool of Skew-Fit exploration goals: `count` rows of `goal_dim`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GoalPoolLayout {
    pub count: u32,
    pub goal_dim: u32,
}

/// Most goals one pool message may carry.
pub const MAX_GOAL_POOL: u32 = 4096;

impl GoalPoolLayout {
    pub fn payload_len(&self) -> usize {
        self.count as usize * self.goal_dim as usize
    }

    pub fn to_dims(self) -> [u32; 8] {
        [self.count, self.goal_dim, 0, 0, 0, 0, 0, 0]
    }

    /// Reads and checks a received header's shapes against the receiver's goal dimension.
    pub fn from_dims(dims: &[u32; 8], goal_dim: u32) -> Result<Self, LayoutError> {
        if dims[1] != goal_dim {
            return Err(LayoutError::Dimension {
                field: "goal_dim",
                got: dims[1],
                expected: goal_dim,
            });
        }
        if !(1..=MAX_GOAL_POOL).contains(&dims[0]) {
            return Err(LayoutError::Range {
                field: "count",
                got: dims[0],
                min: 1,
                max: MAX_GOAL_POOL,
            });
        }
        Ok(Self {
            count: dims[0],
            goal_dim,
        })
    }

    /// Everything a receiver (actor, bridge) checks before trusting a goal-pool message.
    pub fn check_message<'a>(
        header: &MessageHeader,
        payload: &'a [f32],
        run_id: u64,
        goal_dim: u32,
    ) -> Result<&'a [f32], ValidationError> {
        header.check(MessageKind::Goals, run_id)?;
        Self::from_dims(&header.dims, goal_dim)?.validate(payload)
    }

    /// Checks the payload's length and values: every goal finite.
    pub fn validate<'a>(&self, payload: &'a [f32]) -> Result<&'a [f32], ValidationError> {
        let expected = self.payload_len();
        if payload.len() != expected {
            return Err(LayoutError::PayloadLength {
                got: payload.len(),
                expected,
            }
            .into());
        }
        check_finite("goals", payload)?;
        Ok(payload)
    }
}

#[cfg(test)]
mod goal_pool_tests {
    use super::*;

    #[test]
    fn goal_pools_are_checked_for_shape_length_and_values() {
        let l = GoalPoolLayout::from_dims(&[3, 2, 0, 0, 0, 0, 0, 0], 2).unwrap();
        assert_eq!(l.payload_len(), 6);
        assert!(l.validate(&[0.0; 6]).is_ok());
        assert!(l.validate(&[0.0; 5]).is_err());
        assert!(matches!(
            l.validate(&[0.0, 1.0, f32::INFINITY, 0.0, 0.0, 0.0]),
            Err(ValidationError::NonFinite { index: 2, .. })
        ));
        assert!(GoalPoolLayout::from_dims(&[3, 3, 0, 0, 0, 0, 0, 0], 2).is_err());
        assert!(GoalPoolLayout::from_dims(&[0, 2, 0, 0, 0, 0, 0, 0], 2).is_err());
        assert!(GoalPoolLayout::from_dims(&[MAX_GOAL_POOL + 1, 2, 0, 0, 0, 0, 0, 0], 2).is_err());
    }
}

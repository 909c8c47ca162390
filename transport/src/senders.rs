//! Typed senders of the `[f32]` channels: each builds its message's header in one place
//! (kind, run, sender, shape, sequence, version, send time), the mirror of the receive-side
//! checks in `wire` (`MessageHeader::check`, the layouts' `check_message`).

use crate::{ipc_err, Channel, F32Publisher, F32SampleMut, Transport, TransportError};
use wire::layout::{BatchLayout, BatchViewMut, EpisodeLayout, EpisodeView, GoalPoolLayout};
use wire::message::{MessageHeader, MessageKind};

/// The learner's policy weights (latest value: a joining actor gets them at once).
pub struct WeightsPublisher {
    publisher: F32Publisher,
    run_id: u64,
}

/// What an episode's header carries beyond its sender and shape.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeMeta {
    /// Per-actor-incarnation sequence number.
    pub sequence: u64,
    /// The weight version that collected it (0: random actions).
    pub model_version: u64,
    /// `wire::message::FLAG_*`.
    pub flags: u32,
}

/// One actor's whole episodes.
pub struct EpisodePublisher {
    publisher: F32Publisher,
    run_id: u64,
    actor_id: u64,
    incarnation: u64,
}

/// The replay server's training batches, written in place in shared memory.
pub struct BatchPublisher {
    publisher: F32Publisher,
    run_id: u64,
    layout: BatchLayout,
}

/// Skew-Fit's pools of exploration goals (latest value).
pub struct GoalPoolPublisher {
    publisher: F32Publisher,
    run_id: u64,
    layout: GoalPoolLayout,
    sequence: u64,
}

impl Transport {
    pub fn weights_publisher(&self, params: usize) -> Result<WeightsPublisher, TransportError> {
        Ok(WeightsPublisher {
            publisher: self.f32_publisher(Channel::Weights, params, 2)?,
            run_id: self.run().id(),
        })
    }

    /// Episodes of up to `max_len` transitions of the shapes in `dims`.
    pub fn episode_publisher(
        &self,
        dims: EpisodeLayout,
        max_len: u32,
        actor_id: u64,
        incarnation: u64,
    ) -> Result<EpisodePublisher, TransportError> {
        let largest = EpisodeLayout {
            len: max_len,
            ..dims
        };
        Ok(EpisodePublisher {
            publisher: self.f32_publisher(Channel::Episodes, largest.payload_len(), 2)?,
            run_id: self.run().id(),
            actor_id,
            incarnation,
        })
    }

    /// Batches of `layout`, up to `max_loans` of them written ahead at once.
    pub fn batch_publisher(
        &self,
        layout: BatchLayout,
        max_loans: usize,
    ) -> Result<BatchPublisher, TransportError> {
        Ok(BatchPublisher {
            publisher: self.f32_publisher(Channel::Batches, layout.payload_len(), max_loans)?,
            run_id: self.run().id(),
            layout,
        })
    }

    pub fn goal_pool_publisher(
        &self,
        layout: GoalPoolLayout,
    ) -> Result<GoalPoolPublisher, TransportError> {
        Ok(GoalPoolPublisher {
            publisher: self.f32_publisher(Channel::Goals, layout.payload_len(), 2)?,
            run_id: self.run().id(),
            layout,
            sequence: 0,
        })
    }
}

impl WeightsPublisher {
    /// Publishes the concatenation of `parts` (a method's actor networks, in order) as
    /// weight version `version`.
    pub fn publish(&self, parts: &[&[f32]], version: u64) -> Result<(), TransportError> {
        let channel = Channel::Weights.name();
        let len: usize = parts.iter().map(|p| p.len()).sum();
        let mut sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| ipc_err("loan", channel, e))?
            .write_from_fn(|_| 0.0);
        let header = sample.user_header_mut();
        *header = MessageHeader::new(MessageKind::Weights, self.run_id, 0, 0);
        header.model_version = version;
        header.sequence = version;
        header.dims[0] = len as u32;
        header.sent_unix_ns = wire::unix_nanos();
        let mut at = 0;
        for part in parts {
            sample.payload_mut()[at..at + part.len()].copy_from_slice(part);
            at += part.len();
        }
        sample.send().map_err(|e| ipc_err("send", channel, e))?;
        Ok(())
    }
}

impl EpisodePublisher {
    /// Sends one episode of `layout`; returns how many subscribers took it (0: the replay
    /// server did not, and the caller resends).
    pub fn send(
        &self,
        layout: EpisodeLayout,
        episode: &EpisodeView,
        meta: EpisodeMeta,
    ) -> Result<usize, TransportError> {
        let channel = Channel::Episodes.name();
        let mut sample = self
            .publisher
            .loan_slice_uninit(layout.payload_len())
            .map_err(|e| ipc_err("loan", channel, e))?
            .write_from_fn(|_| 0.0);
        let v = layout
            .split_mut(sample.payload_mut())
            .map_err(|e| ipc_err("layout", channel, e))?;
        v.observations.copy_from_slice(episode.observations);
        v.achieved_goals.copy_from_slice(episode.achieved_goals);
        v.actions.copy_from_slice(episode.actions);
        v.desired_goal.copy_from_slice(episode.desired_goal);
        let header = sample.user_header_mut();
        *header = MessageHeader::new(
            MessageKind::Episode,
            self.run_id,
            self.actor_id,
            self.incarnation,
        );
        header.dims = layout.to_dims();
        header.sequence = meta.sequence;
        header.model_version = meta.model_version;
        header.flags = meta.flags;
        header.sent_unix_ns = wire::unix_nanos();
        sample.send().map_err(|e| ipc_err("send", channel, e))
    }
}

impl BatchPublisher {
    /// A zeroed batch in shared memory, written by `fill`, its header stamped with the
    /// layout and `sequence`; it goes out with [`Self::send`].
    pub fn prepare(
        &self,
        sequence: u64,
        fill: impl FnOnce(BatchViewMut),
    ) -> Result<F32SampleMut, TransportError> {
        let channel = Channel::Batches.name();
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.layout.payload_len())
            .map_err(|e| ipc_err("loan", channel, e))?
            .write_from_fn(|_| 0.0);
        let view = self
            .layout
            .split_mut(sample.payload_mut())
            .map_err(|e| ipc_err("layout", channel, e))?;
        fill(view);
        let header = sample.user_header_mut();
        *header = MessageHeader::new(MessageKind::Batch, self.run_id, 0, 0);
        header.dims = self.layout.to_dims();
        header.sequence = sequence;
        Ok(sample)
    }

    /// Sends a prepared batch, stamped with the hand-off time.
    pub fn send(mut sample: F32SampleMut) -> Result<(), TransportError> {
        sample.user_header_mut().sent_unix_ns = wire::unix_nanos();
        sample
            .send()
            .map(|_| ())
            .map_err(|e| ipc_err("send", Channel::Batches.name(), e))
    }
}

impl GoalPoolPublisher {
    /// Publishes a pool of goals drawn with density model `version`.
    pub fn publish(&mut self, goals: &[f32], version: u64) -> Result<(), TransportError> {
        let channel = Channel::Goals.name();
        let sample = self
            .publisher
            .loan_slice_uninit(self.layout.payload_len())
            .map_err(|e| ipc_err("loan", channel, e))?;
        let mut sample = sample.write_from_slice(goals);
        let header = sample.user_header_mut();
        *header = MessageHeader::new(MessageKind::Goals, self.run_id, 0, 0);
        header.dims = self.layout.to_dims();
        header.model_version = version;
        header.sequence = self.sequence;
        header.sent_unix_ns = wire::unix_nanos();
        sample.send().map_err(|e| ipc_err("send", channel, e))?;
        self.sequence += 1;
        Ok(())
    }
}

//! The run's iceoryx2 services, opened with one set of quality-of-service settings so that
//! every role (and every test) agrees on them.
//!
//! Settings that matter (each channel's semantics: `docs/DESIGN.md`, "Roles and channels"):
//! services that must not lose data disable safe overflow and publishers retry until
//! delivered; latest-value services (weights, status) keep a history of one so that a late
//! joiner gets the current value at once; dynamic slices use power-of-two reallocation.

pub mod claim;
pub mod endpoint;
pub mod report;
pub mod senders;
pub mod tensorboard;

pub use senders::{
    BatchPublisher, EpisodeMeta, EpisodePublisher, GoalPoolPublisher, WeightsPublisher,
};
pub mod role;

use config::RunName;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use wire::message::{check_control, encode_control, ControlMessage, MessageHeader};
use wire::message::{MessageKind, ValidationError};

pub type F32Publisher = Publisher<ipc::Service, [f32], MessageHeader>;
pub type F32Subscriber = Subscriber<ipc::Service, [f32], MessageHeader>;
pub type BytePublisher = Publisher<ipc::Service, [u8], MessageHeader>;
pub type ByteSubscriber = Subscriber<ipc::Service, [u8], MessageHeader>;
pub type F32Sample = Sample<ipc::Service, [f32], MessageHeader>;
/// A loaned, written sample not yet sent.
pub type F32SampleMut = SampleMut<ipc::Service, [f32], MessageHeader>;

/// Most processes (actors, tools, tests) one run supports per service.
pub const MAX_PARTICIPANTS: usize = 128;

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("iceoryx2 {operation} failed for `{service}`: {message}")]
    Ipc {
        operation: &'static str,
        service: String,
        message: String,
    },
    #[error(
        "{path} belongs to user {owner}, not to this process' user {me}: another user runs \
         a run of this name (choose another --run name)"
    )]
    ForeignFile {
        path: std::path::PathBuf,
        owner: u32,
        me: u32,
    },
    #[error("cannot restrict the permissions of {path}: {cause}")]
    Permissions {
        path: std::path::PathBuf,
        cause: std::io::Error,
    },
}

pub(crate) fn ipc_err(
    operation: &'static str,
    service: &str,
    e: impl std::fmt::Debug,
) -> TransportError {
    TransportError::Ipc {
        operation,
        service: service.to_string(),
        message: format!("{e:?}"),
    }
}

/// The channels of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// actor -> replay: whole episodes, lossless.
    Episodes,
    /// replay -> learner: training batches, lossless, credit-based flow control.
    Batches,
    /// learner -> actors: flat policy parameters, latest value only.
    Weights,
    /// replay -> anyone: [`wire::message::ReplayStatus`], latest value.
    ReplayStatus,
    /// learner -> anyone: [`wire::message::LearnerStatus`], latest value.
    LearnerStatus,
    /// eval actors -> learner and launcher: [`wire::message::EvalReport`], lossless.
    Eval,
    /// learner -> replay: batches consumed so far (latest value; the replay's send credit).
    BatchAcks,
    /// replay -> actors: a pool of Skew-Fit exploration goals, latest value (an actor that
    /// joins or restarts gets the current pool at once).
    Goals,
    /// replay -> actors: the episodes the replay server holds durably (logged), per actor
    /// incarnation the highest sequence, latest value ([`wire::message::ControlMessage::Durable`]).
    EpisodeAcks,
}

struct Qos {
    lossless: bool,
    history: usize,
    buffer: usize,
    /// Samples a subscriber may hold at once per publisher.
    borrowed: usize,
}

impl Channel {
    pub fn name(self) -> &'static str {
        match self {
            Self::Episodes => "episodes",
            Self::Batches => "batches",
            Self::Weights => "weights",
            Self::ReplayStatus => "replay-status",
            Self::LearnerStatus => "learner-status",
            Self::Eval => "eval",
            Self::BatchAcks => "batch-acks",
            Self::Goals => "goals",
            Self::EpisodeAcks => "episode-acks",
        }
    }

    fn qos(self) -> Qos {
        match self {
            // Per actor: a few finished episodes may wait while the rate limiter holds inserts
            // back; then the actor blocks (Reverb's insert backpressure), which bounds policy
            // lag. The replay server may hold as many in place as the queue has, so that it
            // can take every actor's queue in turn (iceoryx2 always serves the first
            // publisher with data first, which would starve the others).
            Self::Episodes => Qos {
                lossless: true,
                history: 0,
                buffer: 2,
                borrowed: 2,
            },
            // The learner holds at most this many batches; the replay server keeps the rest
            // of its prefetch queue in loaned samples and sends on credit.
            Self::Batches => Qos {
                lossless: true,
                history: 0,
                buffer: 4,
                borrowed: 2,
            },
            Self::Weights
            | Self::ReplayStatus
            | Self::LearnerStatus
            | Self::BatchAcks
            | Self::Goals
            | Self::EpisodeAcks => Qos {
                lossless: false,
                history: 1,
                buffer: 1,
                borrowed: 2,
            },
            Self::Eval => Qos {
                lossless: true,
                history: 0,
                buffer: 32,
                borrowed: 2,
            },
        }
    }
}

/// One iceoryx2 node of a run, scoped by the run's service prefix and file prefix.
pub struct Transport {
    node: Node<ipc::Service>,
    run: RunName,
}

impl Transport {
    /// Creates this process' node for `run`. Signal handling is left to the role itself.
    pub fn open(run: &RunName, role: &str) -> Result<Self, TransportError> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(run.file_prefix().as_bytes())
            .map_err(|e| ipc_err("file prefix", run.as_str(), e))?;
        let node_name = NodeName::new(&format!("{}-{}", run.as_str(), role))
            .map_err(|e| ipc_err("node name", role, e))?;
        let node = NodeBuilder::new()
            .config(&config)
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| ipc_err("node creation", role, e))?;
        make_run_files_private(run)?;
        Ok(Self {
            node,
            run: run.clone(),
        })
    }

    pub fn run(&self) -> &RunName {
        &self.run
    }

    /// Removes the resources of processes of this run that died without cleaning up, so
    /// that lossless publishers stop waiting for them. Returns the number cleaned.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    fn service<T: std::fmt::Debug + ZeroCopySend>(
        &self,
        channel: Channel,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<
            ipc::Service,
            [T],
            MessageHeader,
        >,
        TransportError,
    > {
        let name = self.run.service(channel.name());
        let service_name =
            ServiceName::new(&name).map_err(|e| ipc_err("service name", &name, e))?;
        let qos = channel.qos();
        self.node
            .service_builder(&service_name)
            .publish_subscribe::<[T]>()
            .user_header::<MessageHeader>()
            .enable_safe_overflow(!qos.lossless)
            .history_size(qos.history)
            .subscriber_max_buffer_size(qos.buffer)
            .subscriber_max_borrowed_samples(qos.borrowed)
            .max_publishers(MAX_PARTICIPANTS)
            .max_subscribers(MAX_PARTICIPANTS)
            .max_nodes(MAX_PARTICIPANTS)
            .open_or_create()
            .map_err(|e| ipc_err("service open", &name, e))
    }

    fn publisher<T: std::fmt::Debug + ZeroCopySend>(
        &self,
        channel: Channel,
        max_len: usize,
        max_loans: usize,
    ) -> Result<Publisher<ipc::Service, [T], MessageHeader>, TransportError> {
        let qos = channel.qos();
        let strategy = if qos.lossless {
            BackpressureStrategy::RetryUntilDelivered
        } else {
            BackpressureStrategy::DiscardData
        };
        let service = self.service::<T>(channel)?;
        let mut builder = service
            .publisher_builder()
            .initial_max_slice_len(max_len.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(strategy)
            .max_loaned_samples(max_loans.max(1));
        if qos.lossless {
            // A lossless send waits while the receiver's buffer is full (a replay server
            // holding back inserts); a stop request ends the wait with an error instead, so
            // a role blocked there still stops. A signal alone ends it only by chance, when
            // it interrupts one of the wait's sleeps rather than its spinning.
            builder = builder.set_backpressure_handler(|_: &BackpressureInfo| {
                if role::stop_requested() {
                    BackpressureAction::DiscardDataAndFail
                } else {
                    BackpressureAction::Retry
                }
            });
        }
        builder
            .create()
            .map_err(|e| ipc_err("publisher creation", channel.name(), e))
    }

    fn subscriber<T: std::fmt::Debug + ZeroCopySend>(
        &self,
        channel: Channel,
    ) -> Result<Subscriber<ipc::Service, [T], MessageHeader>, TransportError> {
        let qos = channel.qos();
        let service = self.service::<T>(channel)?;
        let mut builder = service.subscriber_builder().buffer_size(qos.buffer);
        if qos.history > 0 {
            builder = builder.history_request(qos.history);
        }
        builder
            .create()
            .map_err(|e| ipc_err("subscriber creation", channel.name(), e))
    }

    /// Publisher of an `[f32]` channel whose payloads start at `max_len` values (they may
    /// grow; memory is reallocated in powers of two). `max_loans` samples may be held at once.
    pub fn f32_publisher(
        &self,
        channel: Channel,
        max_len: usize,
        max_loans: usize,
    ) -> Result<F32Publisher, TransportError> {
        self.publisher::<f32>(channel, max_len, max_loans)
    }

    pub fn f32_subscriber(&self, channel: Channel) -> Result<F32Subscriber, TransportError> {
        self.subscriber::<f32>(channel)
    }

    /// Subscribers the `[f32]` channel has now, in this run's iceoryx2 domain.
    pub fn subscriber_count(&self, channel: Channel) -> Result<usize, TransportError> {
        use iceoryx2::service::port_factory::PortFactory;
        Ok(self
            .service::<f32>(channel)?
            .dynamic_config()
            .number_of_subscribers())
    }

    /// Publisher of raw bytes on a `[u8]` channel (the control channels), for processes that
    /// forward samples as they are (the zenoh bridge); roles use [`Self::control_publisher`].
    pub fn byte_publisher(
        &self,
        channel: Channel,
        max_len: usize,
        max_loans: usize,
    ) -> Result<BytePublisher, TransportError> {
        self.publisher::<u8>(channel, max_len, max_loans)
    }

    pub fn byte_subscriber(&self, channel: Channel) -> Result<ByteSubscriber, TransportError> {
        self.subscriber::<u8>(channel)
    }

    pub fn control_publisher(&self, channel: Channel) -> Result<ControlPublisher, TransportError> {
        Ok(ControlPublisher {
            publisher: self.byte_publisher(channel, 256, 2)?,
            run_id: self.run.id(),
            sequence: 0,
            channel,
        })
    }

    pub fn control_subscriber(
        &self,
        channel: Channel,
    ) -> Result<ControlSubscriber, TransportError> {
        Ok(ControlSubscriber {
            subscriber: self.byte_subscriber(channel)?,
            run_id: self.run.id(),
            channel,
        })
    }
}

/// Where iceoryx2 keeps a run's files: shared memory and its root directory.
const IPC_DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];

/// `error` with `path` in front of its message (the kind kept): what std's file functions
/// leave out, and what a user needs to find the file.
pub fn io_error_at(path: &std::path::Path, error: std::io::Error) -> std::io::Error {
    std::io::Error::new(error.kind(), format!("{}: {error}", path.display()))
}

/// Files of this run's iceoryx2 domain that exist now.
///
/// A clean stop of every role leaves exactly one: the domain's persistent node counter
/// (`*.global_mgmt`, which iceoryx2 never removes by design). Processes killed by a signal
/// leave more until someone runs the dead-node cleanup (the replay server does, every second).
pub fn run_files(run: &RunName) -> Vec<std::path::PathBuf> {
    let prefix = run.file_prefix();
    let mut found = Vec::new();
    let mut stack: Vec<std::path::PathBuf> = IPC_DIRS.iter().map(Into::into).collect();
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if entry.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(path);
            }
        }
    }
    found
}

/// Checks that every file of the run's domain belongs to this process' user and makes it
/// private to that user. iceoryx2 creates its data segments and service files owner-only
/// (0600 / 0400) but the domain's node counter (`*.global_mgmt`) world-writable (0666),
/// measured here; nothing of a run needs other users, so that file is set to 0600 too.
fn make_run_files_private(run: &RunName) -> Result<(), TransportError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let me = std::fs::metadata("/proc/self").map_or(u32::MAX, |m| m.uid());
    for path in run_files(run) {
        // Files may vanish meanwhile (another role cleaning up): only existing ones count.
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        if meta.uid() != me {
            return Err(TransportError::ForeignFile {
                path,
                owner: meta.uid(),
                me,
            });
        }
        if meta.mode() & 0o077 != 0 {
            let private = std::fs::Permissions::from_mode(meta.mode() & 0o700);
            std::fs::set_permissions(&path, private).map_err(|source| {
                TransportError::Permissions {
                    path,
                    cause: source,
                }
            })?;
        }
    }
    Ok(())
}

/// Removes every file of the run's iceoryx2 domain. Only call it once every process of the
/// run has stopped (the launcher does, last). Returns how many files were removed.
pub fn remove_run_files(run: &RunName) -> usize {
    run_files(run)
        .into_iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count()
}

/// Sends serde-encoded control messages.
pub struct ControlPublisher {
    publisher: BytePublisher,
    run_id: u64,
    sequence: u64,
    channel: Channel,
}

impl ControlPublisher {
    pub fn send(&mut self, message: &ControlMessage) -> Result<(), TransportError> {
        let bytes = encode_control(message);
        let mut sample = self
            .publisher
            .loan_slice_uninit(bytes.len())
            .map_err(|e| ipc_err("loan", self.channel.name(), e))?;
        let header = sample.user_header_mut();
        *header = MessageHeader::new(MessageKind::Control, self.run_id, 0, 0);
        header.sequence = self.sequence;
        header.sent_unix_ns = wire::unix_nanos();
        header.dims[0] = bytes.len() as u32;
        self.sequence += 1;
        sample
            .write_from_slice(&bytes)
            .send()
            .map_err(|e| ipc_err("send", self.channel.name(), e))?;
        Ok(())
    }
}

/// Receives and validates control messages.
pub struct ControlSubscriber {
    subscriber: ByteSubscriber,
    run_id: u64,
    channel: Channel,
}

impl ControlSubscriber {
    /// The next message, if any: `Some(Err)` is a received message that failed validation.
    pub fn receive(
        &self,
    ) -> Result<Option<Result<ControlMessage, ValidationError>>, TransportError> {
        let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| ipc_err("receive", self.channel.name(), e))?
        else {
            return Ok(None);
        };
        let checked = check_control(sample.user_header(), sample.payload(), self.run_id);
        Ok(Some(checked))
    }

    /// Drains the queue and returns the newest valid message (latest-value channels).
    pub fn latest(&self) -> Result<Option<ControlMessage>, TransportError> {
        let mut newest = None;
        while let Some(message) = self.receive()? {
            if let Ok(m) = message {
                newest = Some(m);
            }
        }
        Ok(newest)
    }
}

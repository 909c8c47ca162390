//! The forwarding loops: one thread per channel and direction, each with its own iceoryx2
//! node (iceoryx2 ports stay on the thread that made them) and the shared zenoh session.
//!
//! | channel | direction | over the link |
//! |---|---|---|
//! | episodes | remote -> hub | lossless: a window of unacknowledged episodes ([`outbound_episodes`], [`wire::delivery::SendWindow`]), resent after a broken session, repeats dropped by the hub |
//! | eval | remote -> hub | lossless: zenoh `Block` congestion control; nothing is taken from the actors while no hub subscribes |
//! | weights | hub -> remote | latest-only, throttled ([`crate::flow::WeightThrottle`]) |
//! | goals, replay-status, learner-status | hub -> remote | latest value (`Drop` when the link is congested: the next value replaces it) |
//!
//! Every message is validated on both sides exactly as a local receiver would (header, run
//! id, shapes, lengths, finite values, decodable control payloads of the channel's type);
//! rejected ones are counted and never republished. Batches and batch acks never cross.

use crate::flow::WeightThrottle;
use crate::stats::Stats;
use anyhow::{anyhow, Context as _, Result};
use config::{BridgeConfig, RunName};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, ZeroCopySend};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use tracing::{info, warn};
use transport::role::stopping;
use transport::{Channel, Transport, TransportError};
use wire::delivery::{Admission, Deliveries, EpisodeSequences, SendWindow};
use wire::layout::{EpisodeLayout, GoalPoolLayout};
use wire::link::{self, WireError};
use wire::message::{check_control, check_weights, ControlMessage, MessageHeader};
use wire::message::{MessageKind, ValidationError};
use zenoh::handlers::{FifoChannel, RingChannel};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// What every forwarding thread shares.
pub struct Context {
    pub run: RunName,
    pub session: zenoh::Session,
    pub stop: std::sync::Arc<AtomicBool>,
    pub stats: Stats,
    pub bridge: BridgeConfig,
    /// What a valid message of this run looks like.
    pub expected: Expected,
    /// Name of this bridge (iceoryx2 node names, logs).
    pub name: String,
}

/// A payload as the validators see it.
pub enum Payload<'a> {
    F32(&'a [f32]),
    Bytes(&'a [u8]),
}

/// The element type of a channel's payload: `f32` (episodes, weights, goals) or `u8`
/// (serde-encoded control messages).
pub trait Element: Copy + Default + std::fmt::Debug + ZeroCopySend + 'static {
    fn subscriber(
        t: &Transport,
        channel: Channel,
    ) -> Result<Subscriber<ipc::Service, [Self], MessageHeader>, TransportError>;
    fn publisher(
        t: &Transport,
        channel: Channel,
    ) -> Result<Publisher<ipc::Service, [Self], MessageHeader>, TransportError>;
    fn payload(values: &[Self]) -> Payload<'_>;
    fn encode(header: &MessageHeader, values: &[Self]) -> Vec<u8>;
    /// Decodes a message from the link into its header and `out`.
    fn decode(bytes: &[u8], out: &mut Vec<Self>) -> Result<MessageHeader, WireError>;
}

impl Element for f32 {
    fn subscriber(
        t: &Transport,
        channel: Channel,
    ) -> Result<Subscriber<ipc::Service, [f32], MessageHeader>, TransportError> {
        t.f32_subscriber(channel)
    }
    fn publisher(
        t: &Transport,
        channel: Channel,
    ) -> Result<Publisher<ipc::Service, [f32], MessageHeader>, TransportError> {
        t.f32_publisher(channel, 4096, 2)
    }
    fn payload(values: &[f32]) -> Payload<'_> {
        Payload::F32(values)
    }
    fn encode(header: &MessageHeader, values: &[f32]) -> Vec<u8> {
        link::encode_f32(header, values)
    }
    fn decode(bytes: &[u8], out: &mut Vec<f32>) -> Result<MessageHeader, WireError> {
        let (header, payload) = link::decode(bytes)?;
        out.resize(link::f32_len(payload)?, 0.0);
        link::read_f32(payload, out);
        Ok(header)
    }
}

impl Element for u8 {
    fn subscriber(
        t: &Transport,
        channel: Channel,
    ) -> Result<Subscriber<ipc::Service, [u8], MessageHeader>, TransportError> {
        t.byte_subscriber(channel)
    }
    fn publisher(
        t: &Transport,
        channel: Channel,
    ) -> Result<Publisher<ipc::Service, [u8], MessageHeader>, TransportError> {
        t.byte_publisher(channel, 256, 2)
    }
    fn payload(values: &[u8]) -> Payload<'_> {
        Payload::Bytes(values)
    }
    fn encode(header: &MessageHeader, values: &[u8]) -> Vec<u8> {
        link::encode(header, values)
    }
    fn decode(bytes: &[u8], out: &mut Vec<u8>) -> Result<MessageHeader, WireError> {
        let (header, payload) = link::decode(bytes)?;
        out.clear();
        out.extend_from_slice(payload);
        Ok(header)
    }
}

impl Context {
    /// The zenoh key of a channel: the same `gcrl/<run>/<channel>` as its iceoryx2 service.
    pub fn key(&self, channel: Channel) -> String {
        self.run.service(channel.name())
    }

    /// Where the hub acknowledges episodes ([`ControlMessage::Delivered`]).
    fn acks_key(&self) -> String {
        self.run.service("episode-acks")
    }

    fn node(&self, channel: Channel, direction: &str) -> Result<Transport> {
        let role = format!("{}-{}-{direction}", self.name, channel.name());
        Transport::open(&self.run, &role).with_context(|| format!("opening iceoryx2 for {role}"))
    }

    fn stopping(&self) -> bool {
        stopping(&self.stop)
    }
}

/// What a valid message of the run looks like: its run id and episode shapes.
pub struct Expected {
    pub run_id: u64,
    /// Episode dimensions (`len` unused) and the longest episode.
    pub episode: EpisodeLayout,
    pub max_episode_len: u32,
}

impl Expected {
    /// The validation a local receiver of `channel` applies; control messages also have to
    /// be of the channel's own type. Returns the decoded control message, if any.
    pub fn check(
        &self,
        channel: Channel,
        header: &MessageHeader,
        payload: Payload,
    ) -> Result<Option<ControlMessage>, ValidationError> {
        let run_id = self.run_id;
        match (channel, payload) {
            (Channel::Episodes, Payload::F32(p)) => {
                EpisodeLayout::check_message(header, p, run_id, self.episode, self.max_episode_len)
                    .map(|_| None)
            }
            (Channel::Weights, Payload::F32(p)) => check_weights(header, p, run_id).map(|()| None),
            (Channel::Goals, Payload::F32(p)) => {
                GoalPoolLayout::check_message(header, p, run_id, self.episode.goal_dim)
                    .map(|_| None)
            }
            (channel, Payload::Bytes(b)) => {
                let message = check_control(header, b, run_id)?;
                let fits = matches!(
                    (channel, &message),
                    (Channel::ReplayStatus, ControlMessage::Replay(_))
                        | (Channel::EpisodeAcks, ControlMessage::Durable { .. })
                        | (Channel::LearnerStatus, ControlMessage::Learner(_))
                        | (Channel::Eval, ControlMessage::Eval(_))
                );
                if !fits {
                    return Err(ValidationError::Decode(format!(
                        "a `{}` message on `{}`",
                        message.kind_name(),
                        channel.name()
                    )));
                }
                Ok(Some(message))
            }
            _ => Err(ValidationError::Kind {
                got: header.kind,
                expected: MessageKind::Control as u32,
            }),
        }
    }
}

/// How an outbound channel crosses the link.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Every message, blocking when the link is congested; nothing is taken from the local
    /// publishers while no subscriber on the other side exists.
    Lossless,
    /// Only the newest message of each polling round (latest-value channels).
    Latest,
}

/// iceoryx2 -> zenoh for one channel. `metrics` also publishes each valid control message
/// as JSON under `gcrl/<run>/metrics/<kind>` (for watchers in any language); `forward`
/// false publishes only that.
pub fn outbound<T: Element>(
    ctx: &Context,
    channel: Channel,
    delivery: Delivery,
    forward: bool,
    metrics: bool,
) -> Result<()> {
    let transport = ctx.node(channel, "out")?;
    let subscriber = T::subscriber(&transport, channel)?;
    let (congestion, priority) = match delivery {
        Delivery::Lossless => (CongestionControl::Block, Priority::Data),
        Delivery::Latest => (CongestionControl::Drop, Priority::DataHigh),
    };
    let publisher = ctx
        .session
        .declare_publisher(ctx.key(channel))
        .congestion_control(congestion)
        .priority(priority)
        .wait()
        .map_err(|e| anyhow!("declaring the zenoh publisher of {}: {e}", channel.name()))?;
    let json = |kind: &str| -> Result<_> {
        let key = ctx.run.service(&format!("metrics/{kind}"));
        ctx.session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| anyhow!("declaring the metrics publisher: {e}"))
    };
    let metrics_pub = match (metrics, channel) {
        (true, Channel::ReplayStatus) => Some(json("replay")?),
        (true, Channel::LearnerStatus) => Some(json("learner")?),
        (true, Channel::Eval) => Some(json("eval")?),
        _ => None,
    };
    let mut throttle = (channel == Channel::Weights).then(|| {
        WeightThrottle::new(
            ctx.bridge.weights_every_updates,
            Duration::from_secs_f32(ctx.bridge.weights_every_s),
        )
    });
    let put = |bytes: Vec<u8>| {
        let n = bytes.len();
        match publisher.put(bytes).wait() {
            Ok(()) => ctx.stats.sent(channel, n),
            Err(e) => ctx.stats.send_error(channel, &e.to_string()),
        }
    };
    let mut linked = true;
    loop {
        // One last round after the stop signal: what the actors handed over is sent on.
        let last_round = ctx.stopping();
        // Lossless channels hold back while nobody on the other side listens: the actors'
        // own queues then fill and they wait (iceoryx2 backpressure) instead of losing data.
        if delivery == Delivery::Lossless {
            let matching = publisher
                .matching_status()
                .wait()
                .map(|s| s.matching())
                .unwrap_or(false);
            if matching != linked {
                linked = matching;
                info!(
                    channel = channel.name(),
                    "link {}",
                    if linked {
                        "up"
                    } else {
                        "down: holding data back"
                    }
                );
            }
            if !linked {
                if last_round {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
        }
        let mut newest = None;
        let mut worked = false;
        while let Some(sample) = subscriber
            .receive()
            .map_err(|e| anyhow!("receiving {}: {e:?}", channel.name()))?
        {
            worked = true;
            let header = *sample.user_header();
            match ctx
                .expected
                .check(channel, &header, T::payload(sample.payload()))
            {
                Err(e) => ctx.stats.reject(channel, &e),
                Ok(control) => {
                    if let (Some(m), Some(p)) = (control, metrics_pub.as_ref()) {
                        let text = match m {
                            ControlMessage::Replay(s) => serde_json::to_string(&s),
                            ControlMessage::Learner(s) => serde_json::to_string(&s),
                            ControlMessage::Eval(s) => serde_json::to_string(&s),
                            ControlMessage::Consumed { .. }
                            | ControlMessage::Delivered { .. }
                            | ControlMessage::Durable { .. } => continue,
                        }?;
                        let _ = p
                            .put(text)
                            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                            .wait();
                    }
                    if !forward {
                        continue;
                    }
                    let bytes = T::encode(&header, sample.payload());
                    match delivery {
                        Delivery::Lossless => put(bytes),
                        Delivery::Latest => newest = Some((header.model_version, bytes)),
                    }
                }
            }
        }
        if let Some((version, bytes)) = newest {
            match throttle.as_mut() {
                Some(t) => t.offer(version, bytes),
                None => put(bytes),
            }
        }
        if let Some(t) = throttle.as_mut() {
            if let Some((_, bytes)) = t.poll(Instant::now()) {
                put(bytes);
            }
            ctx.stats.set_superseded(t.superseded());
        }
        if last_round {
            break;
        }
        if !worked {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(())
}

/// zenoh -> iceoryx2 for one channel. Lossless channels queue (bounded: a full queue holds
/// the link back) and are republished until a local subscriber takes them; latest-value
/// channels keep only the newest. Episodes are also checked for repeats and gaps per
/// (actor, incarnation).
pub fn inbound<T: Element>(ctx: &Context, channel: Channel, delivery: Delivery) -> Result<()> {
    let transport = ctx.node(channel, "in")?;
    let publisher = T::publisher(&transport, channel)?;
    let key = ctx.key(channel);
    let declare = |e| anyhow!("declaring the zenoh subscriber of {}: {e}", channel.name());
    // Both handlers block the caller of recv_timeout only; they differ in what they keep.
    let fifo;
    let ring;
    let recv: Box<dyn Fn(Duration) -> zenoh::Result<Option<zenoh::sample::Sample>>> = match delivery
    {
        Delivery::Lossless => {
            fifo = ctx
                .session
                .declare_subscriber(&key)
                .with(FifoChannel::new(64))
                .wait()
                .map_err(declare)?;
            Box::new(|d| fifo.recv_timeout(d))
        }
        Delivery::Latest => {
            ring = ctx
                .session
                .declare_subscriber(&key)
                .with(RingChannel::new(1))
                .wait()
                .map_err(declare)?;
            Box::new(|d| ring.recv_timeout(d))
        }
    };
    let mut sequences = EpisodeSequences::default();
    let mut acks = (channel == Channel::Episodes)
        .then(|| Acknowledger::new(ctx))
        .transpose()?;
    let mut values: Vec<T> = Vec::new();
    while !ctx.stopping() {
        if let Some(a) = acks.as_mut() {
            a.publish_if_due(ctx)?;
        }
        let Some(sample) = recv(Duration::from_millis(10))
            .map_err(|e| anyhow!("receiving {} from zenoh: {e}", channel.name()))?
        else {
            continue;
        };
        let bytes = sample.payload().to_bytes();
        ctx.stats.received(channel, bytes.len());
        let header = match T::decode(&bytes, &mut values) {
            Ok(h) => h,
            Err(e) => {
                ctx.stats.reject(channel, &ValidationError::from(e));
                continue;
            }
        };
        if let Err(e) = ctx.expected.check(channel, &header, T::payload(&values)) {
            ctx.stats.reject(channel, &e);
            continue;
        }
        let id = (header.sender_id, header.incarnation, header.sequence);
        if let Some(a) = acks.as_mut() {
            match sequences.admit(id.0, id.1, id.2) {
                Admission::Duplicate => {
                    // Sent again after a broken session: acknowledge it again, store it once.
                    ctx.stats.duplicate();
                    a.delivered(id);
                    continue;
                }
                Admission::New { missing } => ctx.stats.missing(missing),
                // `admit` passes gaps on (counted above); the replay server orders them.
                Admission::OutOfOrder { .. } => {}
            }
        }
        let mut attempts = 0u64;
        loop {
            let mut out = publisher
                .loan_slice_uninit(values.len())
                .map_err(|e| anyhow!("loaning a {} sample: {e:?}", channel.name()))?
                .write_from_slice(&values);
            *out.user_header_mut() = header;
            let recipients = out
                .send()
                .map_err(|e| anyhow!("republishing {}: {e:?}", channel.name()))?;
            // A lossless message counts as delivered once a local subscriber took it (the
            // actor's rule too); latest values are kept by the service's history anyway.
            if recipients > 0 || delivery == Delivery::Latest || ctx.stopping() {
                break;
            }
            attempts += 1;
            if attempts.is_power_of_two() && attempts >= 64 {
                warn!(
                    channel = channel.name(),
                    attempts, "no local subscriber takes it yet; retrying"
                );
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        ctx.stats.forwarded(channel);
        if let Some(a) = acks.as_mut() {
            a.delivered(id);
        }
    }
    Ok(())
}

/// The hub's acknowledgements of episodes the replay server took: published soon after each
/// (at most every 2 ms) and once a second regardless, latest value (each is cumulative).
struct Acknowledger {
    publisher: zenoh::pubsub::Publisher<'static>,
    deliveries: Deliveries,
    dirty: bool,
    last: Instant,
    sequence: u64,
}

impl Acknowledger {
    fn new(ctx: &Context) -> Result<Self> {
        let publisher = ctx
            .session
            .declare_publisher(ctx.acks_key())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::DataHigh)
            .wait()
            .map_err(|e| anyhow!("declaring the episode-acks publisher: {e}"))?;
        Ok(Self {
            publisher,
            deliveries: Deliveries::new(Duration::from_secs(120)),
            dirty: false,
            last: Instant::now(),
            sequence: 0,
        })
    }

    fn delivered(&mut self, id: wire::delivery::EpisodeId) {
        self.deliveries.record(id, Instant::now());
        self.dirty = true;
    }

    fn publish_if_due(&mut self, ctx: &Context) -> Result<()> {
        let since = self.last.elapsed();
        if !(self.dirty && since >= Duration::from_millis(2) || since >= Duration::from_secs(1)) {
            return Ok(());
        }
        let message = ControlMessage::Delivered {
            episodes: self.deliveries.acks(Instant::now()),
        };
        let payload = wire::encode_control(&message);
        let mut header = MessageHeader::new(MessageKind::Control, ctx.run.id(), 0, 0);
        header.sequence = self.sequence;
        header.sent_unix_ns = wire::unix_nanos();
        header.dims[0] = payload.len() as u32;
        self.sequence += 1;
        if let Err(e) = self.publisher.put(link::encode(&header, &payload)).wait() {
            ctx.stats.send_error(Channel::Episodes, &e.to_string());
        }
        (self.dirty, self.last) = (false, Instant::now());
        Ok(())
    }
}

/// The remote side of the episodes channel: iceoryx2 -> zenoh through a [`SendWindow`].
/// Nothing is taken from the actors while the window is full or no hub listens; the
/// unacknowledged episodes are sent again when the hub's subscriber reappears (a new
/// session) or after [`RESEND_AFTER`] without any acknowledgement (the hub drops repeats).
pub fn outbound_episodes(ctx: &Context) -> Result<()> {
    let channel = Channel::Episodes;
    let transport = ctx.node(channel, "out")?;
    let subscriber = transport.f32_subscriber(channel)?;
    let publisher = ctx
        .session
        .declare_publisher(ctx.key(channel))
        .congestion_control(CongestionControl::Block)
        .priority(Priority::Data)
        .wait()
        .map_err(|e| anyhow!("declaring the zenoh publisher of episodes: {e}"))?;
    let acks = ctx
        .session
        .declare_subscriber(ctx.acks_key())
        .with(RingChannel::new(4))
        .wait()
        .map_err(|e| anyhow!("declaring the episode-acks subscriber: {e}"))?;
    let mut window: SendWindow =
        SendWindow::new(ctx.bridge.episodes_in_flight as usize, Instant::now());
    let put = |bytes: &[u8]| match publisher.put(bytes.to_vec()).wait() {
        Ok(()) => ctx.stats.sent(channel, bytes.len()),
        Err(e) => ctx.stats.send_error(channel, &e.to_string()),
    };
    let (mut linked, mut was_linked) = (false, false);
    let mut stop_deadline = None;
    loop {
        let now = Instant::now();
        if ctx.stopping() {
            // Wait a little for the acknowledgements of what is in flight, then go.
            let deadline = *stop_deadline.get_or_insert(now + Duration::from_secs(5));
            if window.is_empty() || now >= deadline {
                if !window.is_empty() {
                    warn!(
                        unacknowledged = window.len(),
                        "stopping with episodes not yet acknowledged by the hub"
                    );
                }
                break;
            }
        }
        while let Some(sample) = acks
            .try_recv()
            .map_err(|e| anyhow!("receiving episode acks: {e}"))?
        {
            let bytes = sample.payload().to_bytes();
            let checked = link::decode(&bytes)
                .map_err(ValidationError::from)
                .and_then(|(h, p)| check_control(&h, p, ctx.run.id()));
            match checked {
                Ok(ControlMessage::Delivered { episodes }) => {
                    window.acknowledge(&episodes, now);
                }
                Ok(_) => ctx.stats.reject(
                    channel,
                    &ValidationError::Decode("not an acknowledgement on episode-acks".into()),
                ),
                Err(e) => ctx.stats.reject(channel, &e),
            }
        }
        let matching = publisher
            .matching_status()
            .wait()
            .map(|s| s.matching())
            .unwrap_or(false);
        if matching != linked {
            linked = matching;
            info!(
                in_flight = window.len(),
                "link {}",
                if linked {
                    "up"
                } else {
                    "down: holding episodes back"
                }
            );
        }
        // The hub's subscriber came back (a new session, or a restarted hub bridge): what was
        // in flight may have died with the old one. Also after a long silence, in case.
        let reconnected = linked && !was_linked;
        if reconnected && !window.is_empty() || linked && window.stalled(now, RESEND_AFTER) {
            let n = window.len();
            window.resend(now).for_each(|bytes| put(bytes));
            ctx.stats.resent(n as u64);
            info!(
                episodes = n,
                reconnected, "sent the unacknowledged episodes again"
            );
        }
        was_linked = linked;
        let mut worked = false;
        while linked && window.has_room() && !ctx.stopping() {
            let Some(sample) = subscriber
                .receive()
                .map_err(|e| anyhow!("receiving episodes: {e:?}"))?
            else {
                break;
            };
            worked = true;
            let header = *sample.user_header();
            if let Err(e) = ctx
                .expected
                .check(channel, &header, Payload::F32(sample.payload()))
            {
                ctx.stats.reject(channel, &e);
                continue;
            }
            let id = (header.sender_id, header.incarnation, header.sequence);
            put(window.push(id, link::encode_f32(&header, sample.payload()), now));
        }
        if !worked {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(())
}

/// How long the remote side waits for any acknowledgement before sending its window again.
/// Far above the normal gap between acknowledgements (the replay server takes an episode
/// every second or two even when the rate limiter holds actors back hardest), so that a
/// slow hub is not mistaken for a lost session.
const RESEND_AFTER: Duration = Duration::from_secs(30);

#[cfg(test)]
mod tests;

//! The replay server's loop as state: one method per step of a round (ingest, insert,
//! prefetch, hand over, Skew-Fit work, report, checkpoint), each reporting whether it did
//! any work (an idle round sleeps briefly).

mod checkpoints;
mod durability;
mod report;

use anyhow::{Context, Result};
use checkpoints::{Checkpoints, BATCH_RNG, SKEW_RNG};
use config::ExperimentConfig;
use durability::{decode_sequences, encode_sequences, Durability};
use iceoryx2::port::ReceiveError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use replay::wal::EpisodeOrigin;
use replay::{EpisodeBuffer, RateLimiter, SendCredit, SkewFit};
use report::{LagSummary, ReplayRow};
use std::collections::{BTreeMap, HashSet, VecDeque};
use std::time::{Duration, Instant};
use tracing::{info, warn};
use transport::report::{percentile, Rejections};
use transport::role::{CsvWriter, RoleContext};
use transport::tensorboard::EventFile;
use transport::{BatchPublisher, Channel, ControlPublisher, ControlSubscriber, F32Sample};
use transport::{F32SampleMut, GoalPoolPublisher};
use transport::{F32Subscriber, Transport};
use wire::delivery::{Admission, EpisodeSequences};
use wire::layout::{EpisodeLayout, GoalPoolLayout};
use wire::message::FLAG_SKEW_FIT_GOAL;
use wire::message::{ControlMessage, MessageKind, ReplayStatus};

/// Batches the learner may hold (sent but not yet consumed); the rest wait here, prefetched.
const LEARNER_QUEUE: u64 = 2;

/// Checkpoint metadata: the first log segment a checkpoint does not hold, and the highest
/// episode sequence stored per actor incarnation (`actor:incarnation:sequence;...`).
const WAL_SEGMENT: &str = "wal_segment";
const SEQUENCES: &str = "episode_sequences";

/// The run's stored episodes and the generators that sample them.
struct Store {
    buffer: EpisodeBuffer,
    limiter: RateLimiter,
    /// Batches.
    rng: ChaCha8Rng,
    /// Skew-Fit draws from its own generator, so that batches do not depend on its schedule.
    skew_rng: ChaCha8Rng,
    skew: Option<SkewFit>,
    /// Per actor incarnation, the highest episode sequence stored: repeats (an actor's
    /// resends to a restarted server) are dropped.
    sequences: EpisodeSequences,
}

/// The iceoryx2 ports of the replay server.
struct Ports {
    transport: Transport,
    episodes: F32Subscriber,
    batches: BatchPublisher,
    acks: ControlSubscriber,
    /// Only the headers of the learner's weights are read: the newest version, against
    /// which each inserted episode's policy lag is measured.
    weights: F32Subscriber,
    status: ControlPublisher,
    goals: Option<GoalPoolPublisher>,
    /// This process's acknowledgements of durable episodes ([`Channel::EpisodeAcks`]).
    durable: ControlPublisher,
    incarnation: u64,
}

/// Counts since start, and what one status window collects.
#[derive(Default)]
struct Counters {
    incarnations: HashSet<(u64, u64)>,
    episodes_by_actor: BTreeMap<u64, u64>,
    skew_goal_episodes: BTreeMap<u64, u64>,
    /// Batches written (each one's sequence number).
    sampled_batches: u64,
    newest_policy_version: u64,
    learner_version: u64,
    /// This window's batch fill times and inserted episodes' policy lags.
    fill_us: Vec<f32>,
    policy_lags: Vec<f32>,
}

pub struct ReplayServer {
    config: ExperimentConfig,
    /// Written into every checkpoint: the run's environment, taken when it was loaded
    /// ([`ExperimentConfig::env_metadata`]).
    env_metadata: Vec<(String, String)>,
    run_id: u64,
    episode_dims: EpisodeLayout,
    goal_pool: GoalPoolLayout,
    goal_bounds: Vec<(f32, f32)>,
    /// The coverage a uniform spread over the training goals would reach (the ceiling of
    /// the coverage_entropy metric).
    coverage_uniform: f64,
    max_len: u32,
    store: Store,
    ports: Ports,
    /// Episodes taken from the actors' queues (held in place, validated), not yet inserted.
    pending: VecDeque<(EpisodeLayout, F32Sample)>,
    /// Batches written ahead, in shared memory, waiting for the learner's credit.
    prefetched: VecDeque<F32SampleMut>,
    credit: SendCredit,
    durability: Durability,
    rejections: Rejections,
    counters: Counters,
    csv: CsvWriter,
    checkpoints: Checkpoints,
    last_status: Instant,
    last_checkpoint: Instant,
}

impl ReplayServer {
    /// Opens the run's services and restores the newest intact checkpoint when `resume`.
    pub fn new(ctx: &RoleContext, resume: bool) -> Result<Self> {
        let config = ctx.config.clone();
        let (rc, sf) = (&config.replay, &config.skew_fit);
        let env = envs::describe(&config.env).context("the environment's description")?;
        let env_metadata = config.env_metadata();
        let spec = env.spec;
        let episode_dims = spec.episode_layout(0);
        let max_len = spec.max_episode_steps as u32;
        let batch_layout = spec.batch_layout(&config);
        let checkpoints = Checkpoints::new(&ctx.run_path);
        let (restored, mut store) = if resume {
            Store::resume(&config, &env, &checkpoints)?
        } else {
            (None, Store::new(&config, &env, None)?)
        };
        let mut counters = Counters::default();
        let durability = Durability::open(
            &config,
            &ctx.run_path,
            resume,
            restored.as_ref(),
            &mut store,
            &mut counters,
            (episode_dims, max_len),
        )?;
        let coverage_uniform = {
            let mut r = ChaCha8Rng::seed_from_u64(0);
            // Environments whose tasks carry no goal (gymnasium resets choose theirs) give
            // no points, and an entropy of 0.
            let points: Vec<(f32, f32)> = (0..20_000)
                .map(|_| env.tasks.sample(&mut r).goal)
                .filter_map(|g| Some((*g.first()?, *g.get(1)?)))
                .collect();
            envs::grid_entropy(points.into_iter(), &env.goal_bounds, 1.0)
        };
        let goal_pool = GoalPoolLayout {
            count: sf.goal_pool,
            goal_dim: episode_dims.goal_dim,
        };
        let transport = Transport::open(&ctx.run, "replay-server")?;
        let ports = Ports {
            episodes: transport.f32_subscriber(Channel::Episodes)?,
            batches: transport.batch_publisher(batch_layout, rc.prefetch as usize + 1)?,
            acks: transport.control_subscriber(Channel::BatchAcks)?,
            weights: transport.f32_subscriber(Channel::Weights)?,
            status: transport.control_publisher(Channel::ReplayStatus)?,
            goals: store
                .skew
                .as_ref()
                .map(|_| transport.goal_pool_publisher(goal_pool))
                .transpose()?,
            durable: transport.control_publisher(Channel::EpisodeAcks)?,
            incarnation: wire::unix_nanos() ^ ((std::process::id() as u64) << 40),
            transport,
        };
        let csv = CsvWriter::create_for(&ctx.run_path.join("replay.csv"), &ReplayRow::default())?
            .mirror_to_tensorboard(
            EventFile::create(&ctx.run_path.join("tb"), "replay")?,
            "inserted_transitions",
            |column| Some(format!("replay/{column}")),
        )?;
        Ok(Self {
            run_id: ctx.run.id(),
            max_len,
            episode_dims,
            goal_pool,
            goal_bounds: env.goal_bounds,
            coverage_uniform,
            store,
            ports,
            pending: VecDeque::new(),
            prefetched: VecDeque::new(),
            credit: SendCredit::new(LEARNER_QUEUE),
            durability,
            rejections: Rejections::new("message"),
            counters,
            csv,
            checkpoints,
            last_status: Instant::now(),
            last_checkpoint: Instant::now(),
            env_metadata,
            config,
        })
    }

    /// One round of the loop; `Ok(false)` when nothing was to be done.
    pub fn round(&mut self) -> Result<bool> {
        let mut busy = self.ingest()?;
        self.track_learner_version()?;
        busy |= self.insert_pending()?;
        self.commit_if_due()?;
        busy |= self.prefetch()?;
        busy |= self.hand_over()?;
        busy |= self.skew_fit_work();
        if self.last_status.elapsed() >= Duration::from_secs(1) {
            self.last_status = Instant::now();
            self.report()?;
        }
        self.checkpoint_if_due()?;
        Ok(busy)
    }

    /// Once everything taken is stored, takes every actor's queued episodes (held in place,
    /// validated on receipt). Taking whole queues in turn keeps actors fair: iceoryx2 serves
    /// the first publisher with data first.
    fn ingest(&mut self) -> Result<bool> {
        if !self.pending.is_empty() {
            return Ok(false);
        }
        let mut busy = false;
        loop {
            let sample = match self.ports.episodes.receive() {
                Ok(Some(sample)) => sample,
                // Every queue with data is already held whole: this round is complete.
                Ok(None) | Err(ReceiveError::ExceedsMaxBorrows) => break,
                Err(e) => return Err(anyhow::anyhow!("receiving episodes: {e:?}")),
            };
            busy = true;
            let checked = EpisodeLayout::check_message(
                sample.user_header(),
                sample.payload(),
                self.run_id,
                self.episode_dims,
                self.max_len,
            );
            match checked {
                Ok(layout) => self.pending.push_back((layout, sample)),
                Err(e) => self.rejections.count(e.reason(), &e),
            }
        }
        Ok(busy)
    }

    fn track_learner_version(&mut self) -> Result<()> {
        while let Some(sample) = self
            .ports
            .weights
            .receive()
            .context("receiving weight headers")?
        {
            let header = sample.user_header();
            if header.check(MessageKind::Weights, self.run_id).is_ok() {
                let c = &mut self.counters;
                c.learner_version = c.learner_version.max(header.model_version);
            }
        }
        Ok(())
    }

    /// Stores taken episodes in arrival order as the rate limiter lets inserts through.
    fn insert_pending(&mut self) -> Result<bool> {
        let mut busy = false;
        while !self.pending.is_empty() && self.store.limiter.can_insert() {
            let (layout, sample) = self.pending.pop_front().expect("not empty");
            let h = sample.user_header();
            let origin = EpisodeOrigin {
                sender_id: h.sender_id,
                incarnation: h.incarnation,
                sequence: h.sequence,
                model_version: h.model_version,
                flags: h.flags,
            };
            busy = true;
            match self.store.admit(origin) {
                Admission::New { .. } => {}
                // An actor's resend of what this server (or its predecessor) already holds.
                Admission::Duplicate => {
                    self.durability.repeats += 1;
                    continue;
                }
                // An earlier episode of its incarnation died with a crashed server: the
                // actor sends its window again, in order, once it sees this server's acks.
                Admission::OutOfOrder { .. } => {
                    self.durability.out_of_order += 1;
                    continue;
                }
            }
            let view = layout.split(sample.payload())?;
            match self.store.insert(origin, layout, &view, &mut self.counters) {
                Ok(()) => self.durability.log(origin, layout, sample.payload())?,
                Err(e) => self.rejections.count("insert", &e),
            }
        }
        Ok(busy)
    }

    /// Group commit: once the oldest unacknowledged episode waited `replay.wal_commit_ms`,
    /// the log is written through and the episodes acknowledged as durable.
    fn commit_if_due(&mut self) -> Result<()> {
        self.commit(false)
    }

    /// Commits the log (`force`: whatever the waiting episodes' age) and acknowledges.
    fn commit(&mut self, force: bool) -> Result<()> {
        if self.durability.commit(force)? {
            self.publish_durable()?;
        }
        Ok(())
    }

    fn publish_durable(&mut self) -> Result<()> {
        let episodes = self.durability.deliveries.acks(Instant::now());
        self.ports.durable.send(&ControlMessage::Durable {
            server: self.ports.incarnation,
            episodes,
        })?;
        Ok(())
    }

    /// Keeps the prefetch queue full of ready batches, written in place in shared memory.
    fn prefetch(&mut self) -> Result<bool> {
        let (rc, batch) = (&self.config.replay, self.config.learner.batch_size as u64);
        let s = &mut self.store;
        let mut busy = false;
        while self.prefetched.len() < rc.prefetch as usize && s.limiter.can_sample(batch) {
            let started = Instant::now();
            let sampler = s.skew.as_ref().and_then(SkewFit::sampler);
            let max_horizon = self.config.batch_spec().max_horizon;
            let sample = self
                .ports
                .batches
                .prepare(self.counters.sampled_batches, |view| {
                    s.buffer
                        .sample(&rc.her, max_horizon, &mut s.rng, view, sampler);
                })
                .context("writing a batch")?;
            self.counters.sampled_batches += 1;
            s.limiter.record_sample(batch);
            self.prefetched.push_back(sample);
            self.counters
                .fill_us
                .push(started.elapsed().as_secs_f32() * 1e6);
            busy = true;
        }
        Ok(busy)
    }

    /// Hands batches over as the learner frees room (credit from its acks).
    fn hand_over(&mut self) -> Result<bool> {
        if let Some(ControlMessage::Consumed {
            incarnation,
            batches,
        }) = self.ports.acks.latest()?
        {
            self.credit.on_ack(incarnation, batches);
        }
        let mut busy = false;
        while self.credit.may_send() {
            let Some(sample) = self.prefetched.pop_front() else {
                break;
            };
            BatchPublisher::send(sample).context("sending a batch")?;
            self.credit.record_send();
            busy = true;
        }
        Ok(busy)
    }

    /// One unit of Skew-Fit's density-model work (a VAE batch or a refresh chunk).
    fn skew_fit_work(&mut self) -> bool {
        let s = &mut self.store;
        let Some(skew) = s.skew.as_mut() else {
            return false;
        };
        let (worked, round) = skew.work(&s.buffer, &mut s.skew_rng);
        if let Some(r) = round {
            info!(
                version = r.version,
                vae_loss = r.loss,
                batches = r.batches,
                alpha = r.alpha,
                stored = r.stored,
                effective_states = r.effective_states as u64,
                train_s = r.train_seconds,
                refresh_s = r.refresh_seconds,
                "density model refreshed"
            );
        }
        worked
    }

    /// Exploration goals, status, metrics, dead-node cleanup (once a second).
    fn report(&mut self) -> Result<()> {
        self.publish_durable()?;
        let goal_entropy = self.publish_goals()?;
        let (s, c) = (&self.store, &mut self.counters);
        let status = ReplayStatus {
            inserted_transitions: s.buffer.inserted_transitions(),
            inserted_episodes: s.buffer.inserted_episodes(),
            stored_transitions: s.buffer.len() as u64,
            stored_episodes: s.buffer.stored_episodes() as u64,
            sampled_batches: c.sampled_batches,
            rejected_messages: self.rejections.total(),
            recent_success: s.buffer.recent_success(100),
            actor_incarnations: c.incarnations.len() as u32,
            newest_policy_version: c.newest_policy_version,
            episodes_by_actor: c.episodes_by_actor.iter().map(|(&a, &n)| (a, n)).collect(),
            density_version: s.skew.as_ref().map_or(0, SkewFit::version),
            skew_goal_episodes_by_actor: c
                .skew_goal_episodes
                .iter()
                .map(|(&a, &n)| (a, n))
                .collect(),
        };
        self.ports
            .status
            .send(&ControlMessage::Replay(status.clone()))?;
        let round = s.skew.as_ref().and_then(SkewFit::last_round);
        let row = ReplayRow {
            inserted_transitions: status.inserted_transitions,
            inserted_episodes: status.inserted_episodes,
            stored_transitions: status.stored_transitions,
            sampled_batches: status.sampled_batches,
            rejected: status.rejected_messages,
            recent_success: status.recent_success,
            sample_ratio: s.limiter.observed_ratio(),
            fill_us_median: percentile(&mut c.fill_us, 0.5),
            coverage_entropy: s.buffer.coverage_entropy(&self.goal_bounds, 1.0),
            coverage_uniform: self.coverage_uniform,
            density_version: status.density_version,
            vae_loss: round.map(|r| r.loss),
            skew_goal_episodes: c.skew_goal_episodes.values().sum(),
            goal_entropy,
            effective_states: round.map(|r| r.effective_states),
            pending_episodes: self.pending.len(),
            prefetched_batches: self.prefetched.len(),
            batches_in_flight: self.credit.in_flight(),
            policy_lag: LagSummary::of(&mut c.policy_lags),
        };
        self.csv.write(&row)?;
        c.fill_us.clear();
        c.policy_lags.clear();
        let cleaned = self.ports.transport.cleanup_dead_nodes();
        if cleaned > 0 {
            info!(cleaned, "removed resources of dead processes");
        }
        Ok(())
    }

    /// Publishes a pool of Skew-Fit exploration goals (latest value: a joining actor gets it
    /// at once). Returns the pool's coverage entropy when one went out.
    fn publish_goals(&mut self) -> Result<Option<f64>> {
        let s = &mut self.store;
        let (Some(skew), Some(publisher)) = (s.skew.as_ref(), self.ports.goals.as_mut()) else {
            return Ok(None);
        };
        let layout = self.goal_pool;
        let Some(goals) = skew.goals(layout.count as usize, &s.buffer, &mut s.skew_rng) else {
            return Ok(None);
        };
        publisher
            .publish(&goals, skew.version())
            .context("sending exploration goals")?;
        let points = goals
            .chunks_exact(layout.goal_dim as usize)
            .map(|r| (r[0], r[1]));
        Ok(Some(envs::grid_entropy(points, &self.goal_bounds, 1.0)))
    }

    fn checkpoint_if_due(&mut self) -> Result<()> {
        let every = self.config.replay.checkpoint_every_s;
        if every > 0.0
            && self.last_checkpoint.elapsed().as_secs_f32() >= every
            && self.checkpoints.idle()?
        {
            self.durability.checkpoint_written()?;
            self.checkpoint()?;
            self.last_checkpoint = Instant::now();
        }
        Ok(())
    }

    /// Starts a checkpoint of the state now: the log moves to a new segment first, which
    /// the checkpoint names as where a restart replays from.
    fn checkpoint(&mut self) -> Result<()> {
        self.commit(true)?;
        let segment = self.durability.rotate()?;
        let env = self
            .env_metadata
            .iter()
            .map(|(k, v)| (k.as_str(), v.clone()));
        let metadata: Vec<_> = [
            (WAL_SEGMENT, segment.to_string()),
            (SEQUENCES, encode_sequences(&self.store.sequences)),
        ]
        .into_iter()
        .chain(env)
        .collect();
        self.store.checkpoint(&mut self.checkpoints, &metadata)
    }

    /// A last checkpoint, written whole before returning, and the run's leftovers removed.
    pub fn finish(mut self) -> Result<()> {
        self.checkpoints.finish()?;
        self.durability.checkpoint_written()?;
        self.checkpoint()?;
        self.checkpoints.finish()?;
        self.durability.checkpoint_written()?;
        // Resources of processes that died since the last round would outlive the run.
        let cleaned = self.ports.transport.cleanup_dead_nodes();
        info!(
            inserted = self.store.buffer.inserted_transitions(),
            batches = self.counters.sampled_batches,
            rejected = self.rejections.total(),
            repeats = self.durability.repeats,
            out_of_order = self.durability.out_of_order,
            cleaned,
            "replay server stopping"
        );
        Ok(())
    }
}

/// An error that is the restored checkpoint's own (unreadable, corrupt, of another
/// environment, inconsistent): under `--resume` the checkpoint before it is tried.
#[derive(Debug, thiserror::Error)]
#[error("{0:#}")]
struct CheckpointFault(anyhow::Error);

fn fault(e: anyhow::Error) -> anyhow::Error {
    CheckpointFault(e).into()
}

impl Store {
    /// Continued from the newest checkpoint that loads and restores (one that cannot is
    /// reported and the one before it tried), with that checkpoint; fresh when there is none
    /// yet. Checkpoints that are there but all fail stop the start: starting empty would
    /// overwrite them at the next checkpoint, and the log before them is gone. An error that
    /// is not a checkpoint's (a buffer that does not fit the machine) stops it at once.
    fn resume(
        config: &ExperimentConfig,
        env: &envs::EnvDescription,
        checkpoints: &Checkpoints,
    ) -> Result<(Option<nets::Tensors>, Self)> {
        let mut failures = Vec::new();
        for path in checkpoints.present() {
            let resumed = match nets::Tensors::load(path) {
                Ok(t) => Self::new(config, env, Some(&t)).map(|store| (store, t)),
                Err(e) => Err(CheckpointFault(e.into()).into()),
            };
            match resumed {
                Ok((store, t)) => {
                    if let Some(aside) = checkpoints.set_aside_newer_than(path)? {
                        warn!(to = %aside.display(), "moved the replay checkpoint passed over aside");
                    }
                    return Ok((Some(t), store));
                }
                Err(e) if e.is::<CheckpointFault>() => {
                    warn!("ignoring a replay checkpoint that cannot be used: {e:#}");
                    failures.push(format!("{}: {e:#}", path.display()));
                }
                Err(e) => return Err(e),
            }
        }
        if !failures.is_empty() {
            anyhow::bail!(
                "no replay checkpoint can be resumed ({}); move them out of the run \
                 directory to start the replay empty",
                failures.join("; ")
            );
        }
        info!("no replay checkpoint yet: starting empty");
        Ok((None, Self::new(config, env, None)?))
    }

    /// Fresh, or continued from `restored` (a checkpoint without generators, from an older
    /// version, leaves them seeded from run.seed).
    fn new(
        config: &ExperimentConfig,
        env: &envs::EnvDescription,
        restored: Option<&nets::Tensors>,
    ) -> Result<Self> {
        let (rc, sf) = (&config.replay, &config.skew_fit);
        let mut buffer = EpisodeBuffer::for_run(config, &env.spec, env.goal_reward)
            .context("building the replay buffer")?;
        let mut limiter = RateLimiter::new(
            rc.samples_per_insert,
            rc.min_size_to_sample,
            rc.error_buffer,
        );
        if let Some(t) = restored {
            config.check_resumed_env(&t.metadata).map_err(|e| {
                fault(anyhow::anyhow!(
                    "resuming the replay server's checkpoint: {e}"
                ))
            })?;
            buffer
                .import(t)
                .context("restoring the replay buffer from its checkpoint")
                .map_err(fault)?;
            // Absent from checkpoints of older versions; present, they must be counts.
            let count = |key: &str| {
                t.metadata
                    .get(key)
                    .map(|v| {
                        v.parse::<u64>().map_err(|_| {
                            fault(anyhow::anyhow!(
                                "replay checkpoint: {key} = {v:?} is not a count"
                            ))
                        })
                    })
                    .transpose()
            };
            if let (Some(i), Some(s)) = (count("limiter_inserts")?, count("limiter_samples")?) {
                limiter.restore(i, s);
            }
            info!(
                stored = buffer.len(),
                episodes = buffer.stored_episodes(),
                inserted = buffer.inserted_transitions(),
                "resumed from the replay checkpoint"
            );
        }
        let mut rng = ChaCha8Rng::seed_from_u64(config.run.seed ^ 0x5245_504c);
        let mut skew_rng = ChaCha8Rng::seed_from_u64(config.run.seed ^ 0x534b_4557);
        if let Some(t) = restored {
            for (key, generator) in [(BATCH_RNG, &mut rng), (SKEW_RNG, &mut skew_rng)] {
                match t.rng(key) {
                    Ok(restored) => *generator = restored,
                    Err(e) => warn!("replay checkpoint: {e}; the generator starts from run.seed"),
                }
            }
        }
        let mut skew = sf
            .enabled
            .then(|| SkewFit::new(sf, &env.goal_bounds, rc.capacity, &mut skew_rng));
        // Skew-Fit continues with its checkpointed model and re-estimates the restored
        // states' weights; without one (or with an unusable one) they count as freshly
        // inserted.
        if let Some(skew) = skew.as_mut() {
            let model = restored.filter(|t| t.metadata.contains_key("skew_fit.version"));
            let resumed = match model {
                Some(t) => match skew.import(t, &buffer, &mut skew_rng) {
                    Ok(()) => {
                        info!(
                            density_version = skew.version(),
                            "resumed the Skew-Fit model"
                        );
                        true
                    }
                    Err(e) => {
                        warn!("not resuming the Skew-Fit model from the checkpoint: {e}");
                        false
                    }
                },
                None => false,
            };
            if !resumed {
                let all = replay::Inserted {
                    start: 0,
                    len: buffer.len(),
                    evicted: Vec::new(),
                };
                skew.on_insert(&buffer, &all, &mut skew_rng);
            }
        }
        let sequences = match restored.and_then(|t| t.metadata.get(SEQUENCES)) {
            Some(text) => decode_sequences(text)
                .context("the replay checkpoint's episode sequences")
                .map_err(fault)?,
            None => EpisodeSequences::default(),
        };
        Ok(Self {
            buffer,
            limiter,
            rng,
            skew_rng,
            skew,
            sequences,
        })
    }

    /// In order per actor incarnation (the acknowledgements name the highest sequence held,
    /// so everything below it must be held too).
    fn admit(&mut self, o: EpisodeOrigin) -> Admission {
        self.sequences
            .admit_next(o.sender_id, o.incarnation, o.sequence)
    }

    /// Stores an admitted episode and counts it.
    fn insert(
        &mut self,
        o: EpisodeOrigin,
        layout: EpisodeLayout,
        view: &wire::layout::EpisodeView,
        c: &mut Counters,
    ) -> Result<(), replay::InsertError> {
        let inserted = self
            .buffer
            .insert(layout, view, o.sender_id, o.incarnation)?;
        if let Some(skew) = self.skew.as_mut() {
            skew.on_insert(&self.buffer, &inserted, &mut self.skew_rng);
        }
        if o.flags & FLAG_SKEW_FIT_GOAL != 0 {
            *c.skew_goal_episodes.entry(o.sender_id).or_insert(0) += 1;
        }
        self.limiter.record_insert(layout.len as u64);
        c.incarnations.insert((o.sender_id, o.incarnation));
        *c.episodes_by_actor.entry(o.sender_id).or_insert(0) += 1;
        c.newest_policy_version = c.newest_policy_version.max(o.model_version);
        // Policy lag (Sample Factory's metric): learner updates between the weights that
        // collected the episode and the learner's newest.
        let lag = c.learner_version.saturating_sub(o.model_version);
        c.policy_lags.push(lag as f32);
        Ok(())
    }

    fn checkpoint(&self, checkpoints: &mut Checkpoints, metadata: &[(&str, String)]) -> Result<()> {
        let generators = [(BATCH_RNG, &self.rng), (SKEW_RNG, &self.skew_rng)];
        checkpoints.start(
            &self.buffer,
            &self.limiter,
            self.skew.as_ref(),
            generators,
            metadata,
        )
    }
}

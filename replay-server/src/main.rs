//! replay-server: receives whole episodes from actors, stores them, and serves HER-relabelled,
//! rate-limited batches to the learner from a prefetch queue of loaned shared-memory samples.

use anyhow::{Context, Result};
use clap::Parser;
use config::ExperimentConfig;
use iceoryx2::port::ReceiveError;
use rand::SeedableRng;
use replay::{EpisodeBuffer, RateLimiter, SkewFit};
use std::collections::{HashMap, HashSet, VecDeque};
use std::time::{Duration, Instant};
use tracing::{info, warn};
use transport::role::{init_logging, shutdown_flag, stopping, CsvWriter, RoleArgs};
use transport::{Channel, F32Publisher, Transport};
use wire::layout::{EpisodeLayout, GoalPoolLayout};
use wire::message::FLAG_SKEW_FIT_GOAL;
use wire::message::{ControlMessage, MessageHeader, MessageKind, ReplayStatus};

/// Batches the learner may hold (sent but not yet consumed); the rest wait here, prefetched.
const LEARNER_QUEUE: u64 = 2;

#[derive(Parser)]
#[command(about = "Replay server of a goal-conditioned RL run")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// Start from the run's newest complete and intact replay checkpoint (a corrupt one is
    /// reported and the previous one tried; with none, start empty).
    #[arg(long)]
    resume: bool,
}

fn main() {
    init_logging();
    if let Err(e) = run(Args::parse()) {
        tracing::error!("replay-server failed: {e:#}");
        std::process::exit(1);
    }
}

struct Rejections {
    by_reason: HashMap<&'static str, u64>,
    total: u64,
}

impl Rejections {
    fn count(&mut self, reason: &'static str, detail: &dyn std::fmt::Display) {
        self.total += 1;
        let n = self.by_reason.entry(reason).or_default();
        *n += 1;
        if n.is_power_of_two() {
            warn!(reason, count = *n, "rejected message: {detail}");
        }
    }
}

fn run(args: Args) -> Result<()> {
    let ctx = args.role.resolve()?;
    let ExperimentConfig {
        replay: rc,
        learner: lc,
        ..
    } = &ctx.config;
    let env = envs::make(&ctx.config.env).context("building the environment")?;
    let spec = env.spec();
    let dims = spec.episode_layout(0);
    let batch_layout = spec.batch_layout(&ctx.config);
    let mut buffer = EpisodeBuffer::new(rc.capacity, dims, env.goal_reward());
    let mut limiter = RateLimiter::new(
        rc.samples_per_insert,
        rc.min_size_to_sample,
        rc.error_buffer,
    );
    let mut checkpoints = Checkpoints::new(&ctx.run_path);
    let restored = if args.resume {
        checkpoints.newest_intact()
    } else {
        None
    };
    if let Some(t) = restored.as_ref() {
        buffer
            .import(t)
            .context("restoring the replay buffer from its checkpoint")?;
        let count = |key: &str| t.metadata.get(key).and_then(|v| v.parse().ok());
        if let (Some(i), Some(s)) = (count("limiter_inserts"), count("limiter_samples")) {
            limiter.restore(i, s);
        }
        info!(
            stored = buffer.len(),
            episodes = buffer.stored_episodes(),
            inserted = buffer.inserted_transitions(),
            "resumed from the replay checkpoint"
        );
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(ctx.config.run.seed ^ 0x5245_504c);
    // Skew-Fit draws from its own generator, so that batches do not depend on its schedule.
    let mut skew_rng = rand_chacha::ChaCha8Rng::seed_from_u64(ctx.config.run.seed ^ 0x534b_4557);
    // A resumed server continues both generators where its checkpoint left them (a checkpoint
    // without them, from an older version, leaves them seeded from run.seed).
    if let Some(t) = restored.as_ref() {
        for (key, generator) in [(BATCH_RNG, &mut rng), (SKEW_RNG, &mut skew_rng)] {
            match t.rng(key) {
                Ok(restored) => *generator = restored,
                Err(e) => warn!("replay checkpoint: {e}; the generator starts from run.seed"),
            }
        }
    }
    let sf = &ctx.config.skew_fit;
    let goal_bounds = env.goal_bounds();
    let mut skew = sf
        .enabled
        .then(|| SkewFit::new(sf, &goal_bounds, rc.capacity, &mut skew_rng));
    // Skew-Fit continues with its checkpointed model and re-estimates the restored states'
    // weights; without one (or with an unusable one) they count as freshly inserted.
    if let Some(skew) = skew.as_mut() {
        let model = restored
            .as_ref()
            .filter(|t| t.metadata.contains_key("skew_fit.version"));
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
    // The coverage a uniform spread over the training goals would reach (the ceiling of the
    // coverage_entropy metric).
    let coverage_uniform = {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let points: Vec<(f32, f32)> = (0..20_000)
            .map(|_| env.sample_task(&mut r).goal)
            .map(|g| (g[0], g[1]))
            .collect();
        envs::grid_entropy(points.into_iter(), &goal_bounds, 1.0)
    };
    let goal_pool = GoalPoolLayout {
        count: sf.goal_pool,
        goal_dim: dims.goal_dim,
    };

    let stop = shutdown_flag()?;
    let transport = Transport::open(&ctx.run, "replay-server")?;
    let episodes = transport.f32_subscriber(Channel::Episodes)?;
    let batches = transport.f32_publisher(
        Channel::Batches,
        batch_layout.payload_len(),
        rc.prefetch as usize + 1,
    )?;
    let acks = transport.control_subscriber(Channel::BatchAcks)?;
    // Only the headers of the learner's weights are read: the newest version, against which
    // each inserted episode's policy lag is measured.
    let weights = transport.f32_subscriber(Channel::Weights)?;
    let mut learner_version = 0u64;
    let mut policy_lags: Vec<f32> = Vec::new();
    let mut status_pub = transport.control_publisher(Channel::ReplayStatus)?;
    let goals_pub = skew
        .as_ref()
        .map(|_| transport.f32_publisher(Channel::Goals, goal_pool.payload_len(), 2))
        .transpose()?;
    let mut csv = CsvWriter::create(&ctx.run_path.join("replay.csv"), "unix_s,inserted_transitions,inserted_episodes,stored_transitions,sampled_batches,rejected,recent_success,sample_ratio,fill_us_median,coverage_entropy,coverage_uniform,density_version,vae_loss,skew_goal_episodes,goal_entropy,effective_states,pending_episodes,prefetched_batches,batches_in_flight,policy_lag_mean,policy_lag_p50,policy_lag_p95,policy_lag_max")?;
    let run_id = ctx.run.id();
    let max_len = spec.max_episode_steps as u32;
    info!(run = %ctx.run, capacity = rc.capacity, batch = lc.batch_size, "replay server ready");

    let mut prefetched: VecDeque<_> = VecDeque::new();
    let mut pending: VecDeque<_> = VecDeque::new();
    let mut rejections = Rejections {
        by_reason: HashMap::new(),
        total: 0,
    };
    let mut incarnations = HashSet::new();
    let mut episodes_by_actor = std::collections::BTreeMap::new();
    let mut skew_goal_episodes = std::collections::BTreeMap::new();
    let mut goal_sequence = 0u64;
    let (mut sent, mut sent_base, mut consumed, mut learner_incarnation) = (0u64, 0u64, 0u64, 0u64);
    // The learner's count of consumed batches when this server first heard of it: a learner
    // that outlived a replay-server restart has consumed batches this process never sent.
    let mut consumed_base = 0u64;
    let mut last_checkpoint = Instant::now();
    let mut sequence = 0u64;
    let mut newest_policy_version = 0u64;
    let mut fill_us: Vec<f32> = Vec::new();
    let mut last_status = Instant::now();
    while !stopping(&stop) {
        let mut busy = false;
        // 1. Ingest episodes. Once everything taken is stored, take every actor's queued
        //    episodes (held in place, validated on receipt); then store them in arrival order
        //    as the rate limiter lets inserts through. Taking whole queues in turn keeps
        //    actors fair: iceoryx2 serves the first publisher with data first.
        if pending.is_empty() {
            loop {
                let sample = match episodes.receive() {
                    Ok(Some(sample)) => sample,
                    // Every queue with data is already held whole: this round is complete.
                    Ok(None) | Err(ReceiveError::ExceedsMaxBorrows) => break,
                    Err(e) => return Err(anyhow::anyhow!("receiving episodes: {e:?}")),
                };
                busy = true;
                let checked = EpisodeLayout::check_message(
                    sample.user_header(),
                    sample.payload(),
                    run_id,
                    dims,
                    max_len,
                );
                match checked {
                    Ok(layout) => pending.push_back((layout, sample)),
                    Err(e) => rejections.count(e.reason(), &e),
                }
            }
        }
        while let Some(sample) = weights.receive().context("receiving weight headers")? {
            if sample
                .user_header()
                .check(MessageKind::Weights, run_id)
                .is_ok()
            {
                learner_version = learner_version.max(sample.user_header().model_version);
            }
        }
        while !pending.is_empty() && limiter.can_insert() {
            let (layout, sample) = pending.pop_front().expect("not empty");
            let header = sample.user_header();
            let view = layout.split(sample.payload())?;
            match buffer.insert(layout, &view, header.sender_id, header.incarnation) {
                Ok(inserted) => {
                    if let Some(skew) = skew.as_mut() {
                        skew.on_insert(&buffer, &inserted, &mut skew_rng);
                    }
                    if header.flags & FLAG_SKEW_FIT_GOAL != 0 {
                        *skew_goal_episodes.entry(header.sender_id).or_insert(0u64) += 1;
                    }
                    limiter.record_insert(layout.len as u64);
                    incarnations.insert((header.sender_id, header.incarnation));
                    *episodes_by_actor.entry(header.sender_id).or_insert(0u64) += 1;
                    newest_policy_version = newest_policy_version.max(header.model_version);
                    // Policy lag (Sample Factory's metric): learner updates between the
                    // weights that collected the episode and the learner's newest.
                    policy_lags.push(learner_version.saturating_sub(header.model_version) as f32);
                }
                Err(e) => rejections.count("insert", &e),
            }
            busy = true;
        }
        // 2. Keep the prefetch queue full of ready batches, written in place in shared memory.
        while prefetched.len() < rc.prefetch as usize && limiter.can_sample(lc.batch_size as u64) {
            let started = Instant::now();
            let mut sample = batches
                .loan_slice_uninit(batch_layout.payload_len())
                .context("loaning a batch sample")?
                .write_from_fn(|_| 0.0);
            buffer.sample(
                &rc.her,
                &mut rng,
                batch_layout.split_mut(sample.payload_mut())?,
                skew.as_ref().and_then(SkewFit::sampler),
            );
            let header = sample.user_header_mut();
            *header = MessageHeader::new(MessageKind::Batch, run_id, 0, 0);
            header.dims = batch_layout.to_dims();
            header.sequence = sequence;
            sequence += 1;
            limiter.record_sample(lc.batch_size as u64);
            prefetched.push_back(sample);
            fill_us.push(started.elapsed().as_secs_f32() * 1e6);
            busy = true;
        }
        // 3. Hand batches over as the learner frees room (credit from its acks).
        if let Some(ControlMessage::Consumed {
            incarnation,
            batches: n,
        }) = acks.latest()?
        {
            if incarnation != learner_incarnation {
                // A new learner (or one this process has not served yet): whatever was in
                // flight to the old one is gone; credit starts from here.
                learner_incarnation = incarnation;
                sent_base = sent;
                consumed_base = n;
            }
            consumed = n.saturating_sub(consumed_base);
        }
        while sent - sent_base < consumed + LEARNER_QUEUE {
            let Some(mut sample) = prefetched.pop_front() else {
                break;
            };
            sample.user_header_mut().sent_unix_ns = wire::unix_nanos();
            sample.send().context("sending a batch")?;
            sent += 1;
            busy = true;
        }
        // 4. Skew-Fit: one unit of density-model work (a VAE batch or a refresh chunk).
        if let Some(skew) = skew.as_mut() {
            let (worked, round) = skew.work(&buffer, &mut skew_rng);
            busy |= worked;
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
        }
        // 5. Once a second: exploration goals, status, metrics, dead-node cleanup.
        if last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            let mut goal_entropy = None;
            if let (Some(skew), Some(publisher)) = (skew.as_ref(), goals_pub.as_ref()) {
                if let Some(goals) = skew.goals(goal_pool.count as usize, &buffer, &mut skew_rng) {
                    let version = skew.version();
                    publish_goals(publisher, &goals, goal_pool, run_id, version, goal_sequence)?;
                    goal_sequence += 1;
                    let g = goal_pool.goal_dim as usize;
                    let points = goals.chunks_exact(g).map(|r| (r[0], r[1]));
                    goal_entropy = Some(envs::grid_entropy(points, &goal_bounds, 1.0));
                }
            }
            let status = ReplayStatus {
                inserted_transitions: buffer.inserted_transitions(),
                inserted_episodes: buffer.inserted_episodes(),
                stored_transitions: buffer.len() as u64,
                stored_episodes: buffer.stored_episodes() as u64,
                sampled_batches: sequence,
                rejected_messages: rejections.total,
                recent_success: buffer.recent_success(100),
                actor_incarnations: incarnations.len() as u32,
                newest_policy_version,
                episodes_by_actor: episodes_by_actor.iter().map(|(&a, &n)| (a, n)).collect(),
                density_version: skew.as_ref().map_or(0, SkewFit::version),
                skew_goal_episodes_by_actor: skew_goal_episodes
                    .iter()
                    .map(|(&a, &n)| (a, n))
                    .collect(),
            };
            status_pub.send(&ControlMessage::Replay(status.clone()))?;
            let fill_median = median(&mut fill_us);
            let lag = LagSummary::of(&mut policy_lags);
            csv.row(&[
                format!("{:.3}", wire::unix_nanos() as f64 * 1e-9),
                status.inserted_transitions.to_string(),
                status.inserted_episodes.to_string(),
                status.stored_transitions.to_string(),
                status.sampled_batches.to_string(),
                status.rejected_messages.to_string(),
                format!("{:.4}", status.recent_success),
                format!("{:.3}", limiter.observed_ratio()),
                format!("{fill_median:.1}"),
                format!("{:.4}", buffer.coverage_entropy(&goal_bounds, 1.0)),
                format!("{coverage_uniform:.4}"),
                status.density_version.to_string(),
                skew.as_ref()
                    .and_then(SkewFit::last_round)
                    .map_or(String::new(), |r| format!("{:.4}", r.loss)),
                skew_goal_episodes.values().sum::<u64>().to_string(),
                goal_entropy.map_or(String::new(), |h| format!("{h:.4}")),
                skew.as_ref()
                    .and_then(SkewFit::last_round)
                    .map_or(String::new(), |r| format!("{:.0}", r.effective_states)),
                // Queue depths, each bounded by design: episodes held in place waiting for
                // the rate limiter, batches written ahead, batches handed to the learner.
                pending.len().to_string(),
                prefetched.len().to_string(),
                (sent - sent_base).saturating_sub(consumed).to_string(),
                lag.mean,
                lag.p50,
                lag.p95,
                lag.max,
            ])?;
            fill_us.clear();
            policy_lags.clear();
            let cleaned = transport.cleanup_dead_nodes();
            if cleaned > 0 {
                info!(cleaned, "removed resources of dead processes");
            }
        }
        let every = rc.checkpoint_every_s;
        if every > 0.0 && last_checkpoint.elapsed().as_secs_f32() >= every && checkpoints.idle()? {
            let generators = [(BATCH_RNG, &rng), (SKEW_RNG, &skew_rng)];
            checkpoints.start(&buffer, &limiter, skew.as_ref(), generators)?;
            last_checkpoint = Instant::now();
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(100));
        }
    }
    checkpoints.finish()?;
    let generators = [(BATCH_RNG, &rng), (SKEW_RNG, &skew_rng)];
    checkpoints.start(&buffer, &limiter, skew.as_ref(), generators)?;
    checkpoints.finish()?;
    // Resources of processes that died since the last round would outlive the run otherwise.
    let cleaned = transport.cleanup_dead_nodes();
    info!(
        inserted = buffer.inserted_transitions(),
        batches = sequence,
        rejected = rejections.total,
        cleaned,
        "replay server stopping"
    );
    Ok(())
}

/// Mean, median, 95th percentile and maximum of one status window's policy lags, as CSV
/// fields (empty when no episode arrived).
struct LagSummary {
    mean: String,
    p50: String,
    p95: String,
    max: String,
}

impl LagSummary {
    fn of(lags: &mut [f32]) -> Self {
        if lags.is_empty() {
            let none = String::new;
            return Self {
                mean: none(),
                p50: none(),
                p95: none(),
                max: none(),
            };
        }
        lags.sort_unstable_by(f32::total_cmp);
        let at = |q: f32| lags[((lags.len() - 1) as f32 * q).round() as usize];
        Self {
            mean: format!("{:.1}", lags.iter().sum::<f32>() / lags.len() as f32),
            p50: format!("{:.0}", at(0.5)),
            p95: format!("{:.0}", at(0.95)),
            max: format!("{:.0}", at(1.0)),
        }
    }
}

/// Checkpoint keys of the batch sampler's and Skew-Fit's generators.
const BATCH_RNG: &str = "rng.batches";
const SKEW_RNG: &str = "rng.skew_fit";

/// The replay server's checkpoints: `replay.safetensors` and the generation before it,
/// `replay.prev.safetensors`, each written whole (temporary file, fsync, rename) with a
/// content checksum (`nets::Tensors`). The loop waits only while the state is copied;
/// serialising, writing, fsync and the renames run on a writer thread, one write at a time.
struct Checkpoints {
    current: std::path::PathBuf,
    previous: std::path::PathBuf,
    /// The write in progress, if any.
    writing: Option<std::thread::JoinHandle<Result<()>>>,
}

impl Checkpoints {
    fn new(run_path: &std::path::Path) -> Self {
        Self {
            current: run_path.join("replay.safetensors"),
            previous: run_path.join("replay.prev.safetensors"),
            writing: None,
        }
    }

    /// Whether no write is in progress; a finished write's error is returned here.
    fn idle(&mut self) -> Result<bool> {
        if self.writing.as_ref().is_some_and(|w| !w.is_finished()) {
            return Ok(false);
        }
        self.finish()?;
        Ok(true)
    }

    /// Waits for the write in progress, if any, and returns its outcome.
    fn finish(&mut self) -> Result<()> {
        match self.writing.take() {
            Some(w) => w
                .join()
                .map_err(|_| anyhow::anyhow!("the replay checkpoint writer panicked"))?,
            None => Ok(()),
        }
    }

    /// Copies the state (the loop waits for this, logged as `copy_ms`) and hands the copy to
    /// a writer thread (`write_ms`). Call only when [`Self::idle`].
    fn start(
        &mut self,
        buffer: &EpisodeBuffer,
        limiter: &RateLimiter,
        skew: Option<&SkewFit>,
        generators: [(&str, &rand_chacha::ChaCha8Rng); 2],
    ) -> Result<()> {
        debug_assert!(self.writing.is_none(), "one checkpoint write at a time");
        let started = Instant::now();
        let mut t = nets::Tensors::default();
        buffer.export(&mut t);
        if let Some(skew) = skew {
            skew.export(&mut t);
        }
        let (inserts, samples) = limiter.counts();
        t.metadata
            .insert("limiter_inserts".into(), inserts.to_string());
        t.metadata
            .insert("limiter_samples".into(), samples.to_string());
        for (key, generator) in generators {
            t.insert_rng(key, generator);
        }
        let copy_ms = started.elapsed().as_secs_f32() * 1e3;
        let (current, previous, stored) =
            (self.current.clone(), self.previous.clone(), buffer.len());
        let write = move || -> Result<()> {
            let started = Instant::now();
            if current.exists() {
                std::fs::rename(&current, &previous)
                    .context("keeping the previous replay checkpoint")?;
            }
            t.save(&current).context("writing the replay checkpoint")?;
            let write_ms = started.elapsed().as_secs_f32() * 1e3;
            info!(stored, copy_ms, write_ms, "replay checkpoint written");
            Ok(())
        };
        let writer = std::thread::Builder::new()
            .name("replay-checkpoint".into())
            .spawn(write)
            .context("starting the checkpoint writer thread")?;
        self.writing = Some(writer);
        Ok(())
    }

    /// The newest checkpoint that loads and passes its checksum; bad ones are reported.
    fn newest_intact(&self) -> Option<nets::Tensors> {
        for path in [&self.current, &self.previous] {
            if !path.exists() {
                continue;
            }
            match nets::Tensors::load(path) {
                Ok(t) => return Some(t),
                Err(e) => warn!("ignoring a replay checkpoint that cannot be used: {e}"),
            }
        }
        warn!("no intact replay checkpoint: starting empty");
        None
    }
}

/// Publishes a pool of exploration goals (latest value: a joining actor gets it at once).
fn publish_goals(
    publisher: &F32Publisher,
    goals: &[f32],
    layout: GoalPoolLayout,
    run_id: u64,
    version: u64,
    sequence: u64,
) -> Result<()> {
    let sample = publisher
        .loan_slice_uninit(layout.payload_len())
        .context("loaning a goal-pool sample")?;
    let mut sample = sample.write_from_slice(goals);
    let header = sample.user_header_mut();
    *header = MessageHeader::new(MessageKind::Goals, run_id, 0, 0);
    header.dims = layout.to_dims();
    header.model_version = version;
    header.sequence = sequence;
    header.sent_unix_ns = wire::unix_nanos();
    sample.send().context("sending exploration goals")?;
    Ok(())
}

fn median(values: &mut [f32]) -> f32 {
    if values.is_empty() {
        return f32::NAN;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    values[values.len() / 2]
}

//! learner: consumes batches from the replay server, runs the configured method's updates
//! (any registered in `learner::algorithms`: SAC + HER, RIS and its ablations), publishes
//! policy weights every K updates (latest value: late-joining actors get them at once), logs
//! the method's scalars (losses, entropy, ...), updates per second and weight version, and
//! records the evaluation reports of eval actors.

use anyhow::{Context, Result};
use clap::Parser;
use config::{EnvKind, ExperimentConfig};
use learner::probe::SubgoalProbe;
use learner::{Algorithm, EnvDims, Scalars, ScalarsWindow};
use nets::checkpoint::Tensors;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tracing::{info, warn};
use transport::report::{percentile, Rejections};
use transport::role::{
    init_logging, shutdown_flag, stopping, CsvWriter, IdleBackoff, RoleArgs, RoleContext,
};
use transport::tensorboard::EventFile;
use transport::{Channel, ControlPublisher, F32Subscriber, Transport, WeightsPublisher};
use wire::layout::BatchLayout;
use wire::message::{ControlMessage, LearnerStatus, MessageKind};

#[derive(Parser)]
#[command(about = "Learner of a goal-conditioned RL run")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// Consume and acknowledge batches without training (measures the hand-off alone).
    #[arg(long)]
    no_train: bool,
    /// Continue from the run's learner checkpoint (networks, targets, EMA prior, optimiser
    /// moments, noise generator, update and weight-version counters) if there is one; one
    /// that cannot be used (corrupt, or of another environment or method) is reported and
    /// the generation before it tried; when none can, the learner stops with an error
    /// naming each.
    #[arg(long)]
    resume: bool,
}

fn main() {
    init_logging();
    if let Err(e) = run(Args::parse()) {
        transport::role::exit_failed("learner", &format!("{e:#}"));
    }
}

fn run(args: Args) -> Result<()> {
    let ctx = args.role.resolve()?;
    let stop = shutdown_flag()?;
    let mut learner = Learner::new(&ctx, !args.no_train)?;
    // Subscribed before the first weights go out: evaluations follow them.
    let evals = learner.transport.control_subscriber(Channel::Eval)?;
    let mut eval_csv = CsvWriter::create(
        &ctx.run_path.join("eval.csv"),
        "unix_s,env_steps,weight_version,hard_success,hard_final_distance,train_goal_success,train_goal_final_distance,episodes,goal_set_success,hard_score,train_goal_score,hard_subtask_success,hard_segment_success",
    )?
    .mirror_to_tensorboard(
        EventFile::create(&ctx.run_path.join("tb"), "eval")?,
        "env_steps",
        |column| {
            let tag = match column {
                "hard_success" => "eval/success_rate",
                "hard_final_distance" => "eval/final_distance",
                "train_goal_success" => "eval/train_goal_success_rate",
                "train_goal_final_distance" => "eval/train_goal_final_distance",
                "hard_score" => "eval/score",
                "train_goal_score" => "eval/train_goal_score",
                _ => return None,
            };
            Some(tag.to_string())
        },
    )?;
    if args.resume {
        learner.resume()?;
    }
    learner.announce()?;
    info!(run = %ctx.run, params = learner.agent.actor_params().count(), batch = learner.layout.batch, train = learner.train, "learner ready");
    while !stopping(&stop) {
        poll_evals(&evals, &mut eval_csv)?;
        learner.step()?;
    }
    poll_evals(&evals, &mut eval_csv)?;
    learner.save()?;
    let c = learner.counters;
    info!(
        updates = c.updates,
        consumed = c.consumed,
        rejected = learner.rejected.total(),
        weight_version = c.weight_version,
        "learner stopping; checkpoint written"
    );
    Ok(())
}

/// The learner's loop state: the method, its ports, its counters and its reporter.
struct Learner {
    /// The run's config: a resume checks its `[env]` against the checkpoint's.
    config: ExperimentConfig,
    /// Written into every checkpoint: the run's environment, taken at start
    /// ([`ExperimentConfig::env_metadata`]).
    env_metadata: Vec<(String, String)>,
    agent: Box<dyn Algorithm>,
    dims: EnvDims,
    /// Written into every checkpoint: how to read its policy (`learner::policy_metadata`).
    policy_metadata: Vec<(String, String)>,
    probe: Option<SubgoalProbe>,
    layout: BatchLayout,
    run_id: u64,
    /// Tells this process's acks from an earlier learner's (the replay server's credit).
    incarnation: u64,
    train: bool,
    publish_every: u64,
    checkpoint_every: u64,
    /// `learner.safetensors` and the generation before it.
    checkpoints: nets::Generations,
    transport: Transport,
    batches: F32Subscriber,
    weights: WeightsPublisher,
    acks: ControlPublisher,
    counters: Counters,
    rejected: Rejections,
    reporter: Reporter,
    last_ack_resend: Instant,
    /// The wait for a batch: polls that back off while none comes (before training starts,
    /// or while the replay server is behind). A fixed 50 us poll woke an idle learner about
    /// 7,000 times a second, at 0.21 of a core taken from the actors and the replay server.
    idle: IdleBackoff,
}

impl Learner {
    fn new(ctx: &RoleContext, train: bool) -> Result<Self> {
        let config = &ctx.config;
        let spec = envs::spec(&config.env).context("the environment's dimensions")?;
        // Workspaces read the thread count when they are made, in the first update.
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = config.learner_threads(cores);
        info!(threads, cores, setting = ?config.learner.threads, "learner threads");
        nets::parallel::set_threads(threads);
        if let Some(path) = nets::linalg::use_mkl_from_env().context("GCRL_MKL_LIB")? {
            info!(path = %path.display(), "matrix products on Intel MKL");
        }
        let dims = EnvDims {
            obs: spec.obs_dim,
            goal: spec.goal_dim,
            act: spec.act_dim,
        };
        let agent = learner::build(config, dims).context("building the learner's networks")?;
        // Figure 4's subgoal metric, for methods with subgoals in the mazes (point or ant).
        let state_of_xy: Option<fn([f32; 2]) -> Vec<f32>> = match config.env.kind {
            EnvKind::PointMaze => Some(|xy| xy.to_vec()),
            EnvKind::AntMaze => Some(|xy| envs::ant::goal_state(xy).to_vec()),
            EnvKind::PushAndReach | EnvKind::Box2d | EnvKind::FlatWorld | EnvKind::Gymnasium => {
                None
            }
        };
        let probe = match (agent.subgoals(), state_of_xy) {
            (Some(_), Some(state)) => {
                let maze = envs::Maze::resolve(&config.env.maze)
                    .context("loading the maze for the subgoal probe")?;
                Some(SubgoalProbe::new(&maze, 64, config.run.seed, state))
            }
            _ => None,
        };
        let transport = Transport::open(&ctx.run, "learner")?;
        // The method's own scalars under losses/, the learner's measurements under charts/.
        let losses = agent.scalar_names();
        let csv = CsvWriter::create(
            &ctx.run_path.join("learner.csv"),
            &LearnerRow::header(losses, probe.is_some()),
        )?
        .mirror_to_tensorboard(
            EventFile::create(&ctx.run_path.join("tb"), "learner")?,
            "updates",
            |column| match column {
                "unix_s" | "weight_version" => None,
                name if losses.contains(&name) => Some(format!("losses/{name}")),
                name => Some(format!("charts/{name}")),
            },
        )?;
        Ok(Self {
            layout: spec.batch_layout(config),
            run_id: ctx.run.id(),
            incarnation: wire::unix_nanos() ^ ((std::process::id() as u64) << 32),
            train,
            publish_every: config.learner.publish_every as u64,
            checkpoint_every: config.learner.checkpoint_every,
            checkpoints: nets::Generations::new(&ctx.run_path, "learner"),
            batches: transport.f32_subscriber(Channel::Batches)?,
            weights: transport.weights_publisher(agent.actor_params().count())?,
            acks: transport.control_publisher(Channel::BatchAcks)?,
            counters: Counters::default(),
            rejected: Rejections::new("batch"),
            reporter: Reporter {
                status_pub: transport.control_publisher(Channel::LearnerStatus)?,
                csv,
                every: Duration::from_secs_f32(config.learner.log_every_s),
                window_start: Instant::now(),
                window_updates: 0,
                window_scalars: ScalarsWindow::default(),
                last_scalars: None,
                handoff_us: Vec::new(),
                waited: Duration::ZERO,
            },
            last_ack_resend: Instant::now(),
            idle: IdleBackoff::new(Duration::from_micros(50), Duration::from_micros(500)),
            transport,
            policy_metadata: learner::policy_metadata(config, dims),
            env_metadata: config.env_metadata(),
            agent,
            dims,
            probe,
            config: config.clone(),
        })
    }

    /// Continues from the run's newest checkpoint that can be used (networks, optimiser
    /// moments, generators, update and weight-version counters), if there is one. One that
    /// cannot is reported and the one before it tried; when every one present fails, the
    /// start stops (starting afresh would overwrite them at the next checkpoint).
    fn resume(&mut self) -> Result<()> {
        let present: Vec<PathBuf> = self.checkpoints.present().map(Into::into).collect();
        if present.is_empty() {
            let path = self.checkpoints.current.display();
            info!(path = %path, "no checkpoint to resume from: starting afresh");
            return Ok(());
        }
        let mut failures = Vec::new();
        for path in &present {
            match self.resume_from(path) {
                Ok(()) => {
                    let aside = self.checkpoints.set_aside_newer_than(path)?;
                    if let Some(aside) = aside {
                        warn!(to = %aside.display(), "moved the learner checkpoint passed over aside");
                    }
                    return Ok(());
                }
                Err(e) => {
                    warn!("ignoring a learner checkpoint that cannot be used: {e:#}");
                    failures.push(format!("{e:#}"));
                }
            }
        }
        anyhow::bail!(
            "no learner checkpoint can be resumed ({}); move them out of the run directory to \
             start the learner afresh",
            failures.join("; ")
        )
    }

    /// Restores everything from one checkpoint file, into a freshly built method that
    /// replaces the learner's only once all of it is restored.
    fn resume_from(&mut self, path: &std::path::Path) -> Result<()> {
        let t = Tensors::load(path).context("resuming")?;
        let ours = self.policy_metadata.iter().find(|(k, _)| k == "algorithm");
        if let (Some((_, ours)), Some(theirs)) = (ours, t.metadata.get("algorithm")) {
            anyhow::ensure!(
                ours == theirs,
                "resuming from {}: it holds a {theirs} learner, this config trains {ours}",
                path.display()
            );
        }
        self.config
            .check_resumed_env(&t.metadata)
            .map_err(|e| anyhow::anyhow!("resuming from {}: {e}", path.display()))?;
        // Counters count updates: far below 2^53 in any run (a larger one is forged or
        // corrupt, and would wrap).
        let counter = |key: &str| -> Result<u64> {
            t.metadata
                .get(key)
                .and_then(|v| v.parse().ok())
                .filter(|&n: &u64| n < 1 << 53)
                .with_context(|| format!("resuming: {} lacks a valid `{key}`", path.display()))
        };
        let (updates, weight_version) = (counter("updates")?, counter("weight_version")?);
        let mut agent =
            learner::build(&self.config, self.dims).context("building the learner's networks")?;
        agent
            .import(&t)
            .with_context(|| format!("resuming from {}", path.display()))?;
        self.agent = agent;
        let c = &mut self.counters;
        (c.updates, c.weight_version) = (updates, weight_version);
        info!(updates = c.updates, weight_version = c.weight_version, path = %path.display(), "resumed from the checkpoint");
        Ok(())
    }

    /// The current weights, and a first ack that starts the replay server's credit.
    fn announce(&mut self) -> Result<()> {
        let version = self.counters.weight_version;
        self.weights
            .publish(&self.agent.actor_params().parts(), version)?;
        self.send_ack()
    }

    fn send_ack(&mut self) -> Result<()> {
        self.acks.send(&ControlMessage::Consumed {
            incarnation: self.incarnation,
            batches: self.counters.consumed,
        })?;
        Ok(())
    }

    /// Takes one batch (or waits briefly for one), then reports when a window is over.
    fn step(&mut self) -> Result<()> {
        let wait_started = Instant::now();
        match self.batches.receive().context("receiving batches")? {
            None => {
                // Re-announce the count now and then: the lossy ack may have been missed.
                if self.last_ack_resend.elapsed() > Duration::from_millis(200) {
                    self.send_ack()?;
                    self.last_ack_resend = Instant::now();
                }
                self.idle.after_round(false);
                self.reporter.waited += wait_started.elapsed();
            }
            Some(sample) => {
                self.idle.after_round(true);
                let header = *sample.user_header();
                let handoff_us =
                    wire::unix_nanos().saturating_sub(header.sent_unix_ns) as f32 * 1e-3;
                let checked = header
                    .check(MessageKind::Batch, self.run_id)
                    .and_then(|()| Ok(BatchLayout::from_dims(&header.dims, self.layout)?))
                    .and_then(|l| l.validate(sample.payload()));
                let trained = match checked {
                    Ok(batch) => {
                        // Only valid batches count toward the replay server's credit: a
                        // flood of malformed ones from another publisher must not make it
                        // send more than this learner's queue holds (its send would block).
                        self.counters.consumed += 1;
                        self.reporter.handoff_us.push(handoff_us);
                        if self.train {
                            let scalars = self.agent.update(&batch);
                            self.reporter.window_scalars.add(&scalars);
                        }
                        self.train
                    }
                    Err(e) => {
                        self.rejected.count(e.reason(), &e);
                        false
                    }
                };
                drop(sample);
                self.send_ack()?;
                if trained {
                    self.after_update()?;
                }
            }
        }
        self.counters.rejected = self.rejected.total();
        self.reporter
            .tick(self.agent.as_ref(), self.probe.as_ref(), &self.counters)
    }

    /// Publishes every `publish_every` updates and checkpoints every `checkpoint_every`.
    fn after_update(&mut self) -> Result<()> {
        let c = &mut self.counters;
        c.updates += 1;
        self.reporter.window_updates += 1;
        if c.updates.is_multiple_of(self.publish_every) {
            let params = self.agent.actor_params();
            // A diverged update stops the learner here, before its weights reach the actors
            // or a checkpoint; a restart resumes from the last good checkpoint.
            params.check_finite(c.updates).with_context(|| {
                format!(
                    "the learner stops before it publishes or writes non-finite weights ({} \
                     holds the last checkpoint before, if any)",
                    self.checkpoints.current.display()
                )
            })?;
            c.weight_version = c.updates;
            self.weights.publish(&params.parts(), c.weight_version)?;
        }
        if self.checkpoint_every > 0 && self.counters.updates.is_multiple_of(self.checkpoint_every)
        {
            let started = Instant::now();
            self.save()?;
            let write_ms = started.elapsed().as_millis() as u64;
            info!(
                updates = self.counters.updates,
                write_ms, "learner checkpoint written"
            );
        }
        Ok(())
    }

    fn save(&self) -> Result<()> {
        let mut t = Tensors::default();
        self.agent.export(&mut t);
        t.metadata.extend(self.policy_metadata.iter().cloned());
        t.metadata.extend(self.env_metadata.iter().cloned());
        let c = &self.counters;
        t.metadata.insert("updates".into(), c.updates.to_string());
        t.metadata
            .insert("weight_version".into(), c.weight_version.to_string());
        self.checkpoints
            .save(&t)
            .context("writing the learner checkpoint")
    }
}

/// The learner's running counts, as reported.
#[derive(Clone, Copy, Default)]
struct Counters {
    updates: u64,
    consumed: u64,
    weight_version: u64,
    rejected: u64,
}

/// One row of `learner.csv`: the counters, the method's scalars under their own names,
/// the subgoal probe's numbers (methods with subgoals) and the window's rates.
struct LearnerRow<'a> {
    updates: u64,
    weight_version: u64,
    scalars: &'a [(String, f32)],
    updates_per_s: f32,
    handoff_us_p50: f32,
    handoff_us_p90: f32,
    wait_fraction: f32,
    rejected: u64,
}

impl LearnerRow<'_> {
    fn header(scalar_names: &[&str], probe: bool) -> String {
        let mut columns = vec!["unix_s", "updates", "weight_version"];
        columns.extend_from_slice(scalar_names);
        if probe {
            columns.extend_from_slice(&["subgoal_error", "subgoal_in_bounds"]);
        }
        columns.extend_from_slice(&[
            "updates_per_s",
            "handoff_us_p50",
            "handoff_us_p90",
            "wait_fraction",
            "rejected",
        ]);
        columns.join(",")
    }

    fn fields(&self) -> Vec<String> {
        let mut f = vec![
            format!("{:.3}", wire::unix_nanos() as f64 * 1e-9),
            self.updates.to_string(),
            self.weight_version.to_string(),
        ];
        f.extend(self.scalars.iter().map(|(_, v)| format!("{v:.5}")));
        f.extend([
            format!("{:.1}", self.updates_per_s),
            format!("{:.1}", self.handoff_us_p50),
            format!("{:.1}", self.handoff_us_p90),
            format!("{:.3}", self.wait_fraction),
            self.rejected.to_string(),
        ]);
        f
    }
}

/// Periodic metrics: a CSV row, a status message and a log line per window; the method's
/// scalars are means over the window's updates.
struct Reporter {
    status_pub: transport::ControlPublisher,
    csv: CsvWriter,
    every: Duration,
    window_start: Instant,
    window_updates: u64,
    window_scalars: ScalarsWindow,
    /// The last window's means, standing in for an idle window; `None` before any update.
    last_scalars: Option<Scalars>,
    handoff_us: Vec<f32>,
    waited: Duration,
}

impl Reporter {
    fn tick(
        &mut self,
        agent: &dyn Algorithm,
        probe: Option<&SubgoalProbe>,
        c: &Counters,
    ) -> Result<()> {
        let elapsed = self.window_start.elapsed();
        if elapsed < self.every {
            return Ok(());
        }
        if let Some(mean) = self.window_scalars.take() {
            self.last_scalars = Some(mean);
        }
        // Before the first update every scalar is NaN (its column still exists).
        let mut scalars: Vec<(String, f32)> = agent
            .scalar_names()
            .iter()
            .map(|&n| {
                let v = self.last_scalars.as_ref().and_then(|s| s.get(n));
                (n.to_string(), v.unwrap_or(f32::NAN))
            })
            .collect();
        if let (Some(p), Some(high_level)) = (probe, agent.subgoals()) {
            let q = p.measure(high_level);
            scalars.push(("subgoal_error".into(), q.mean_error));
            scalars.push(("subgoal_in_bounds".into(), q.in_bounds));
        }
        let secs = elapsed.as_secs_f32();
        let updates_per_s = self.window_updates as f32 / secs;
        let wait_fraction = self.waited.as_secs_f32() / secs;
        let p50 = percentile(&mut self.handoff_us, 0.5);
        let p90 = percentile(&mut self.handoff_us, 0.9);
        let row = LearnerRow {
            updates: c.updates,
            weight_version: c.weight_version,
            scalars: &scalars,
            updates_per_s,
            handoff_us_p50: p50,
            handoff_us_p90: p90,
            wait_fraction,
            rejected: c.rejected,
        };
        self.csv.row(&row.fields())?;
        let scalar = |name: &str| row.scalars.iter().find(|(n, _)| n == name).map(|&(_, v)| v);
        info!(
            updates = c.updates,
            weight_version = c.weight_version,
            consumed = c.consumed,
            critic_loss = scalar("critic_loss"),
            actor_loss = scalar("actor_loss"),
            high_loss = scalar("high_loss"),
            subgoal_error = scalar("subgoal_error"),
            updates_per_s,
            handoff_us_p50 = p50,
            wait_fraction,
            "learner progress"
        );
        self.status_pub
            .send(&ControlMessage::Learner(LearnerStatus {
                updates: c.updates,
                consumed_batches: c.consumed,
                weight_version: c.weight_version,
                updates_per_s,
                scalars,
            }))?;
        self.window_start = Instant::now();
        self.window_updates = 0;
        self.handoff_us.clear();
        self.waited = Duration::ZERO;
        Ok(())
    }
}

/// A list of rates (per goal of a goal set, per subtask), in order, ';'-separated.
fn rate_list(rates: &[f32]) -> String {
    rates
        .iter()
        .map(|v| format!("{v:.2}"))
        .collect::<Vec<_>>()
        .join(";")
}

fn poll_evals(evals: &transport::ControlSubscriber, csv: &mut CsvWriter) -> Result<()> {
    while let Some(message) = evals.receive()? {
        match message {
            Ok(ControlMessage::Eval(r)) => {
                info!(
                    env_steps = r.env_steps,
                    weight_version = r.weight_version,
                    hard_success = r.hard_success,
                    hard_final_distance = r.hard_final_distance,
                    train_goal_success = r.train_goal_success,
                    "evaluation"
                );
                csv.row(&[
                    format!("{:.3}", wire::unix_nanos() as f64 * 1e-9),
                    r.env_steps.to_string(),
                    r.weight_version.to_string(),
                    format!("{:.4}", r.hard_success),
                    format!("{:.4}", r.hard_final_distance),
                    format!("{:.4}", r.train_goal_success),
                    format!("{:.4}", r.train_goal_final_distance),
                    r.episodes.to_string(),
                    // Per goal of the increasing-horizon set, in order.
                    rate_list(&r.goal_set_success),
                    format!("{:.4}", r.hard_score),
                    format!("{:.4}", r.train_goal_score),
                    // Per subtask, in order, ';'-separated: at the end, at its segment's end.
                    rate_list(&r.hard_subtask_success),
                    rate_list(&r.hard_segment_success),
                ])?;
            }
            Ok(other) => warn!("unexpected message on the eval channel: {other:?}"),
            Err(e) => warn!(reason = e.reason(), "rejected eval report: {e}"),
        }
    }
    Ok(())
}

//! The actor role: runs episodes of the configured environment with its own copy of the policy
//! (uniform random actions for the run's first `actor.random_steps` environment steps), and
//! ships each finished episode whole to the replay server. With `--eval` it instead runs the
//! maze's hard test configuration and random training goals with the deterministic policy
//! (tanh of the mean) every `eval.interval_env_steps` stored steps and reports success rate
//! and final distance. Actors may join or leave a running cluster at any time.

use crate::leap::{LeapAgent, PlanningStats};
use crate::{run_episode, run_training_episode, training_task, Behaviour};
use anyhow::{Context, Result};
use clap::Parser;
use envs::{EnvRng, GoalEnv};
use nets::Policy;
use rand::{Rng, SeedableRng};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use tracing::{info, warn};
use transport::report::warn_rejected;
use transport::role::{shutdown_flag, stopping, RoleArgs, RoleContext};
use transport::{Channel, EpisodeMeta, EpisodePublisher, F32Subscriber, Transport};
use wire::delivery::SendWindow;
use wire::layout::GoalPoolLayout;
use wire::message::{ControlMessage, EvalReport, FLAG_SKEW_FIT_GOAL};

#[derive(Parser)]
#[command(about = "Actor of a goal-conditioned RL run")]
pub struct Args {
    #[command(flatten)]
    pub role: RoleArgs,
    /// Actor id (distinct per actor of a run; defaults to the process id).
    #[arg(long)]
    pub id: Option<u64>,
    /// Evaluate instead of collecting training episodes.
    #[arg(long)]
    pub eval: bool,
    /// Stop after this many episodes (default: run until stopped).
    #[arg(long)]
    pub max_episodes: Option<u64>,
    /// Append `incarnation,sequence,transitions,obs_crc32` to this CSV for every episode the
    /// replay server acknowledged as durable (accounting checks: what actors report must be
    /// stored, exactly once).
    #[arg(long)]
    pub report: Option<std::path::PathBuf>,
}

/// The policy copy plus the weight version it holds.
struct LocalPolicy {
    policy: Policy,
    /// Parameters the weights carry after the policy's (a planning method's networks).
    planner_params: usize,
    /// LEAP's planner, in the evaluation actor of a LEAP run, and the subgoals it plans
    /// for each goal of the maze's goal set.
    leap: Option<(LeapAgent, Vec<usize>)>,
    version: Option<u64>,
    run_id: u64,
    rejected: u64,
}

impl LocalPolicy {
    /// Takes the newest valid weights, if any arrived.
    fn refresh(&mut self, weights: &F32Subscriber) -> Result<()> {
        while let Some(sample) = weights.receive().context("receiving weights")? {
            let header = sample.user_header();
            let payload = sample.payload();
            let n = self.policy.param_count();
            let checked = wire::message::check_weights(header, payload, self.run_id)
                .map_err(|e| e.to_string())
                .and_then(|()| {
                    let expected = n + self.planner_params;
                    if payload.len() == expected {
                        Ok(())
                    } else {
                        Err(format!(
                            "weights carry {} parameters, this actor's networks have {expected}",
                            payload.len()
                        ))
                    }
                })
                .and_then(|()| match self.leap.as_mut() {
                    Some((leap, _)) => leap.nets.load(payload).map_err(|e| e.to_string()),
                    None => Ok(()),
                })
                .and_then(|()| {
                    self.policy
                        .load_flat(&payload[..n])
                        .map_err(|e| e.to_string())
                });
            match checked {
                Ok(()) => self.version = Some(header.model_version),
                Err(e) => {
                    self.rejected += 1;
                    warn_rejected("weights", self.rejected, "invalid", &e);
                }
            }
        }
        Ok(())
    }
}

/// The newest pool of Skew-Fit exploration goals the replay server published.
struct GoalPool {
    goals: Vec<f32>,
    goal_dim: usize,
    version: u64,
    run_id: u64,
    rejected: u64,
}

impl GoalPool {
    /// Takes the newest valid pool, if any arrived.
    fn refresh(&mut self, subscriber: &F32Subscriber) -> Result<()> {
        while let Some(sample) = subscriber
            .receive()
            .context("receiving exploration goals")?
        {
            let header = sample.user_header();
            let checked = GoalPoolLayout::check_message(
                header,
                sample.payload(),
                self.run_id,
                self.goal_dim as u32,
            );
            match checked {
                Ok(goals) => {
                    if self.goals.is_empty() {
                        info!(
                            density_version = header.model_version,
                            "exploration goals from Skew-Fit from now on"
                        );
                    }
                    self.goals.clear();
                    self.goals.extend_from_slice(goals);
                    self.version = header.model_version;
                }
                Err(e) => {
                    self.rejected += 1;
                    warn_rejected("exploration goals", self.rejected, e.reason(), &e);
                }
            }
        }
        Ok(())
    }

    /// A goal drawn uniformly from the pool, if there is one.
    fn draw(&self, rng: &mut EnvRng) -> Option<Vec<f32>> {
        let n = self.goals.len() / self.goal_dim;
        (n > 0).then(|| {
            let i = rng.random_range(0..n);
            self.goals[i * self.goal_dim..(i + 1) * self.goal_dim].to_vec()
        })
    }
}

/// What evaluation and training actors share: the environment, the policy copy and the
/// run's view of its progress.
struct Actor {
    ctx: RoleContext,
    env: Box<dyn GoalEnv>,
    spec: envs::EnvSpec,
    id: u64,
    /// A new incarnation every start, so the replay server tells a restarted actor apart.
    incarnation: u64,
    rng: EnvRng,
    local: LocalPolicy,
    transport: Transport,
    weights: F32Subscriber,
    replay_status: transport::ControlSubscriber,
    /// Transitions the replay server reports inserted (the run's step count).
    run_steps: u64,
    stop: std::sync::Arc<AtomicBool>,
}

/// The configured environment, as the Rust actor builds it.
pub fn configured_env(args: &Args) -> Result<Box<dyn GoalEnv>> {
    let ctx = args.role.resolve()?;
    envs::make(&ctx.config.env).context("building the environment")
}

/// Runs the role with `env` (built from the same config: the Rust environments, or a
/// Python one through the `gcrl` extension) until stopped or `--max-episodes`.
pub fn run(args: Args, mut env: Box<dyn GoalEnv>) -> Result<()> {
    let ctx = args.role.resolve()?;
    let spec = env.spec();
    let expected = envs::spec(&ctx.config.env).context("describing the environment")?;
    if spec != expected {
        anyhow::bail!(
            "the environment's dimensions {spec:?} differ from what the config describes \
             {expected:?}"
        );
    }
    let id = args.id.unwrap_or(std::process::id() as u64);
    let incarnation = wire::unix_nanos() ^ ((std::process::id() as u64) << 40);
    let mut rng = EnvRng::seed_from_u64(
        ctx.config.run.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ id ^ incarnation,
    );
    env.reseed(rng.random());
    let plans = ctx.config.actor_policy().plans;
    let local = LocalPolicy {
        policy: crate::new_policy(&ctx.config, &spec, &mut rng),
        planner_params: if plans {
            LeapAgent::networks(&ctx.config, &spec, &mut rng).planner_params()
        } else {
            0
        },
        // Training actors act with the TDM policy alone; the evaluation actor plans.
        leap: if plans && args.eval {
            Some((
                LeapAgent::new(&ctx.config, &spec, &mut rng),
                crate::leap::goal_set_subgoals(&ctx.config)
                    .context("LEAP's subgoals for the goal set")?,
            ))
        } else {
            None
        },
        version: None,
        run_id: ctx.run.id(),
        rejected: 0,
    };
    let stop = shutdown_flag()?;
    let role = if args.eval {
        format!("eval-{id}")
    } else {
        format!("actor-{id}")
    };
    let transport = Transport::open(&ctx.run, &role)?;
    let mut actor = Actor {
        weights: transport.f32_subscriber(Channel::Weights)?,
        replay_status: transport.control_subscriber(Channel::ReplayStatus)?,
        transport,
        env,
        spec,
        id,
        incarnation,
        rng,
        local,
        run_steps: 0,
        stop,
        ctx,
    };
    info!(run = %actor.ctx.run, actor_id = id, eval = args.eval, "actor ready");
    if args.eval {
        evaluation_loop(&mut actor, args.max_episodes)
    } else {
        training_loop(&mut actor, args.max_episodes, args.report.as_deref())
    }
}

impl Actor {
    /// The newest weights and the run's step count.
    fn refresh(&mut self) -> Result<()> {
        if let Some(ControlMessage::Replay(s)) = self.replay_status.latest()? {
            self.run_steps = self.run_steps.max(s.inserted_transitions);
        }
        self.local.refresh(&self.weights)
    }

    fn stopping(&self) -> bool {
        stopping(&self.stop)
    }
}

/// Every `eval.interval_env_steps` stored steps (once weights arrived): one evaluation round,
/// reported on the eval channel.
fn evaluation_loop(a: &mut Actor, max_rounds: Option<u64>) -> Result<()> {
    let mut reports = a.transport.control_publisher(Channel::Eval)?;
    let interval = a.ctx.config.eval.interval_env_steps;
    let mut next_eval = interval;
    let mut rounds = 0u64;
    while !a.stopping() && max_rounds.is_none_or(|m| rounds < m) {
        a.refresh()?;
        if a.run_steps < next_eval || a.local.version.is_none() {
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        let started = Instant::now();
        let report = evaluate(
            a.env.as_mut(),
            &mut a.local,
            &a.ctx.config,
            a.run_steps,
            &mut a.rng,
        )?;
        info!(
            env_steps = a.run_steps,
            weight_version = report.weight_version,
            hard_success = report.hard_success,
            hard_final_distance = report.hard_final_distance,
            train_goal_success = report.train_goal_success,
            seconds = started.elapsed().as_secs_f32(),
            "evaluation"
        );
        reports.send(&ControlMessage::Eval(report))?;
        rounds += 1;
        next_eval = (a.run_steps / interval + 1) * interval;
    }
    Ok(())
}

/// Training episodes, each shipped whole to the replay server (resent until it takes it).
fn training_loop(
    a: &mut Actor,
    max_episodes: Option<u64>,
    report_path: Option<&std::path::Path>,
) -> Result<()> {
    let config = a.ctx.config.clone();
    let spec = a.spec;
    let episodes = a.transport.episode_publisher(
        spec.episode_layout(0),
        spec.max_episode_steps as u32,
        a.id,
        a.incarnation,
    )?;
    // Skew-Fit's goals, when it runs; the environment's goal sampler until the first pool.
    let goal_service = config
        .skew_fit
        .enabled
        .then(|| a.transport.f32_subscriber(Channel::Goals))
        .transpose()?;
    let mut pool = GoalPool {
        goals: Vec::new(),
        goal_dim: spec.goal_dim,
        version: 0,
        run_id: a.ctx.run.id(),
        rejected: 0,
    };
    let mut report = report_path
        .map(|p| {
            transport::role::CsvWriter::create(p, "incarnation,sequence,transitions,obs_crc32")
        })
        .transpose()
        .context("opening the episode report (--report)")?;
    let mut delivery = Delivery {
        acks: a.transport.control_subscriber(Channel::EpisodeAcks)?,
        window: SendWindow::new(config.actor.unacked_episodes as usize, Instant::now()),
        server: None,
    };
    let (mut own_steps, mut sent, mut sequence) = (0u64, 0u64, 0u64);
    let (mut window_start, mut window_steps) = (Instant::now(), 0u64);
    let mut at_budget = false;
    while !a.stopping() && max_episodes.is_none_or(|m| sent < m) {
        a.refresh()?;
        // The run's budget: once the replay server's count (or this actor's own) reaches
        // `run.env_steps`, no episode starts; the actor keeps taking acknowledgements until
        // it is stopped. The count is the replay server's last report, never ahead of what
        // it stores, so a run short of its budget never waits on idle actors.
        if a.run_steps.max(own_steps) >= config.run.env_steps {
            if !at_budget {
                info!(
                    run_steps = a.run_steps,
                    budget = config.run.env_steps,
                    "step budget reached: no new episodes"
                );
                at_budget = true;
            }
            delivery.absorb(a, &episodes, report.as_mut())?;
            std::thread::sleep(Duration::from_millis(10));
            continue;
        }
        let mut task = training_task(a.env.as_ref(), config.actor.start, &mut a.rng);
        let mut flags = 0;
        if let Some(subscriber) = goal_service.as_ref() {
            pool.refresh(subscriber)?;
            if let Some(goal) = pool.draw(&mut a.rng) {
                task.goal = goal;
                flags |= FLAG_SKEW_FIT_GOAL;
            }
        }
        // The run's step count: what replay holds, or this actor's own if it is further along.
        let random_phase = a.run_steps.max(own_steps) < config.actor.random_steps;
        let behaviour = if random_phase || a.local.version.is_none() {
            Behaviour::Random
        } else {
            Behaviour::configured(&mut a.local.policy, &config.actor)
        };
        let random = matches!(behaviour, Behaviour::Random);
        let ep = run_training_episode(a.env.as_mut(), &task, behaviour, &mut a.rng)?;
        let layout = ep.layout(&spec);
        let len = layout.len as usize;
        let meta = EpisodeMeta {
            sequence,
            model_version: a.local.version.unwrap_or(0),
            flags,
        };
        if !send_episode(a, &episodes, &ep, layout, meta)? {
            break;
        }
        let id = (a.id, a.incarnation, sequence);
        delivery.window.push(id, (ep, layout, meta), Instant::now());
        // Room for the next one: what the replay server holds durably leaves the window.
        while !delivery.absorb(a, &episodes, report.as_mut())? {
            if a.stopping() {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        sequence += 1;
        sent += 1;
        own_steps += len as u64;
        window_steps += len as u64;
        if window_start.elapsed() >= Duration::from_secs(5) {
            let steps_per_s = window_steps as f32 / window_start.elapsed().as_secs_f32();
            info!(episodes = sent, env_steps = own_steps, steps_per_s, weight_version = ?a.local.version, random, density_version = pool.version, "actor progress");
            window_start = Instant::now();
            window_steps = 0;
        }
    }
    // A clean stop waits a little for the acknowledgement of what is in flight (reported
    // then); what is still unacknowledged after it may or may not be stored.
    let deadline = Instant::now() + Duration::from_secs(3);
    while !delivery.window.is_empty() && Instant::now() < deadline {
        delivery.absorb(a, &episodes, report.as_mut())?;
        std::thread::sleep(Duration::from_millis(5));
    }
    info!(
        episodes = sent,
        env_steps = own_steps,
        unacknowledged = delivery.window.len(),
        rejected_weights = a.local.rejected,
        rejected_goals = pool.rejected,
        "actor stopping"
    );
    Ok(())
}

/// An actor's episodes that the replay server has not yet acknowledged as durable, kept to
/// be sent again to a restarted server (which drops what it already holds).
struct Delivery {
    acks: transport::ControlSubscriber,
    window: SendWindow<(crate::Episode, wire::layout::EpisodeLayout, EpisodeMeta)>,
    /// The replay server incarnation whose acknowledgements arrive.
    server: Option<u64>,
}

/// Without any acknowledgement for this long, the window is sent again (the acks of a new
/// replay server may have been missed).
const RESEND_AFTER: Duration = Duration::from_secs(10);

/// CRC-32 of the states s_0 .. s_{T-1} of an episode as little-endian bytes (what the
/// replay server stores as its transitions' `obs`): a content check for accounting tests.
fn observations_crc(ep: &crate::Episode, layout: &wire::layout::EpisodeLayout) -> u32 {
    let n = layout.len as usize * layout.obs_dim as usize;
    let mut h = crc32fast::Hasher::new();
    for v in &ep.observations[..n] {
        h.update(&v.to_le_bytes());
    }
    h.finalize()
}

impl Delivery {
    /// Takes the newest acknowledgement: acknowledged episodes leave the window (and are
    /// reported), and a new replay server incarnation gets the rest again. Returns whether
    /// the window has room.
    fn absorb(
        &mut self,
        a: &Actor,
        episodes: &EpisodePublisher,
        mut report: Option<&mut transport::role::CsvWriter>,
    ) -> Result<bool> {
        let now = Instant::now();
        if let Some(ControlMessage::Durable {
            server,
            episodes: acked,
        }) = self.acks.latest()?
        {
            let mut written = Ok(());
            self.window.acknowledge_with(
                &acked,
                now,
                |(_, incarnation, sequence), (ep, layout, _)| {
                    if let (Some(r), Ok(())) = (report.as_mut(), &written) {
                        written = r.row(&[
                            incarnation.to_string(),
                            sequence.to_string(),
                            layout.len.to_string(),
                            observations_crc(&ep, &layout).to_string(),
                        ]);
                    }
                },
            );
            written.context("writing the episode report")?;
            let restarted = self.server.is_some_and(|s| s != server);
            self.server = Some(server);
            if restarted && !self.window.is_empty() {
                info!(
                    episodes = self.window.len(),
                    "a new replay server: sending the unacknowledged episodes again"
                );
                self.resend(a, episodes, now)?;
            }
        }
        if self.window.stalled(now, RESEND_AFTER) && !self.window.has_room() {
            info!(
                episodes = self.window.len(),
                "no acknowledgement for a while: sending the window again"
            );
            self.resend(a, episodes, now)?;
        }
        Ok(self.window.has_room())
    }

    fn resend(&mut self, a: &Actor, episodes: &EpisodePublisher, now: Instant) -> Result<()> {
        for (ep, layout, meta) in self.window.resend(now) {
            if !send_episode(a, episodes, ep, *layout, *meta)? {
                break;
            }
        }
        Ok(())
    }
}

/// Ships one episode, resending until the replay server takes it. iceoryx2 reports how
/// many subscribers took the sample: 0 means the replay server did not (not connected yet,
/// gone, or its used-chunk list full: iceoryx2 issue #1511, measured here with a fast
/// publisher). An episode is never dropped on the way, and a missing replay server holds
/// the actor back. `Ok(false)`: not delivered because the actor is stopping.
fn send_episode(
    a: &Actor,
    episodes: &EpisodePublisher,
    ep: &crate::Episode,
    layout: wire::layout::EpisodeLayout,
    meta: EpisodeMeta,
) -> Result<bool> {
    let mut undelivered = 0u64;
    loop {
        if a.stopping() {
            return Ok(false); // never ship an episode while being told to stop mid-way
        }
        match episodes.send(layout, &ep.view(), meta) {
            Ok(recipients) if recipients > 0 => return Ok(true),
            Ok(_) => {
                undelivered += 1;
                if undelivered.is_power_of_two() && undelivered >= 64 {
                    warn!(
                        attempts = undelivered,
                        "no replay server takes episodes yet; retrying"
                    );
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) if a.stopping() => {
                info!("stopping with one undelivered episode (the replay server left first): {e}");
                return Ok(false);
            }
            Err(e) => return Err(e).context("sending an episode"),
        }
    }
}

/// Deterministic-policy episodes on the hard test configuration and on training tasks
/// (uniform goals; starts as `actor.start` says).
fn evaluate(
    env: &mut dyn GoalEnv,
    local: &mut LocalPolicy,
    config: &config::ExperimentConfig,
    env_steps: u64,
    rng: &mut EnvRng,
) -> Result<EvalReport> {
    let goals = env.goal_set_len();
    let mut planning = PlanningStats::default();
    /// Which task distribution an evaluation draws from.
    #[derive(Clone, Copy)]
    enum Tasks {
        Hard,
        Training,
        GoalSet(usize),
    }
    let mut measure = |tasks: Tasks, n: u32| -> Result<Measured> {
        let mut tally = Tally::default();
        for _ in 0..n {
            let task = match tasks {
                Tasks::Hard => env.sample_hard_task(rng),
                Tasks::Training => training_task(&*env, config.actor.start, rng),
                Tasks::GoalSet(i) => env.sample_goal_set_task(i, rng).context("goal-set task")?,
            };
            let ep = match local.leap.as_mut() {
                Some((leap, goal_set_subgoals)) => {
                    let subgoals = match tasks {
                        Tasks::GoalSet(i) => goal_set_subgoals.get(i).copied(),
                        Tasks::Hard | Tasks::Training => None,
                    }
                    .unwrap_or(leap.subgoals());
                    let (ep, stats) = leap.episode(&mut *env, &task, subgoals, rng)?;
                    planning.replans += stats.replans;
                    planning.planning += stats.planning;
                    ep
                }
                None => {
                    let policy = &mut local.policy;
                    // The deterministic policy draws no noise; the generator is a formality.
                    let mut unused = EnvRng::seed_from_u64(0);
                    run_episode(&mut *env, &task, |t, o, g, a| {
                        policy.act(o, g, t, true, &mut unused, a)
                    })?
                }
            };
            tally.add(&ep);
        }
        Ok(tally.means())
    };
    let e = &config.eval;
    let hard = measure(Tasks::Hard, e.hard_episodes)?;
    let train = measure(Tasks::Training, e.train_goal_episodes)?;
    let goal_set_success = (0..goals)
        .map(|i| measure(Tasks::GoalSet(i), e.goal_set_episodes).map(|r| r.success))
        .collect::<Result<Vec<_>>>()?;
    if planning.replans > 0 {
        info!(
            replans = planning.replans,
            planning_s = planning.planning.as_secs_f32(),
            ms_per_replan = planning.planning.as_secs_f32() * 1e3 / planning.replans as f32,
            "LEAP planning in this evaluation"
        );
    }
    Ok(EvalReport {
        weight_version: local.version.unwrap_or(0),
        env_steps,
        hard_success: hard.success,
        hard_final_distance: hard.final_distance,
        train_goal_success: train.success,
        train_goal_final_distance: train.final_distance,
        goal_set_success,
        episodes: e.hard_episodes + e.train_goal_episodes + goals as u32 * e.goal_set_episodes,
        hard_score: hard.score,
        train_goal_score: train.score,
        hard_subtask_success: hard.subtask_success,
        hard_segment_success: hard.segment_success,
    })
}

/// Means over one evaluation's episodes of a task distribution.
struct Measured {
    success: f32,
    final_distance: f32,
    score: f32,
    /// Per subtask, the share of episodes that ended with it done (empty where none).
    subtask_success: Vec<f32>,
    /// Per subtask, the share done when its segment ended (empty where none).
    segment_success: Vec<f32>,
}

/// Sums over one evaluation's episodes of a task distribution.
#[derive(Default)]
struct Tally {
    episodes: u32,
    successes: u32,
    distance: f32,
    score: f32,
    subtask_successes: PerSubtask,
    segment_successes: PerSubtask,
}

/// Per subtask, how many episodes reported it and how many of those had it done. Episodes
/// may report fewer subtasks than others (a training episode that pursues one subtask
/// reports no segments), so each subtask's rate is over the episodes that reported it.
#[derive(Default)]
struct PerSubtask {
    done: Vec<u32>,
    reported: Vec<u32>,
}

impl PerSubtask {
    fn add(&mut self, done: &[bool]) {
        if done.len() > self.done.len() {
            self.done.resize(done.len(), 0);
            self.reported.resize(done.len(), 0);
        }
        for (i, &d) in done.iter().enumerate() {
            self.done[i] += d as u32;
            self.reported[i] += 1;
        }
    }

    fn rates(&self) -> Vec<f32> {
        self.done
            .iter()
            .zip(&self.reported)
            .map(|(&d, &n)| d as f32 / n as f32)
            .collect()
    }
}

impl Tally {
    fn add(&mut self, ep: &crate::Episode) {
        self.episodes += 1;
        self.successes += ep.success as u32;
        self.distance += ep.final_distance;
        self.score += ep.score;
        self.subtask_successes.add(&ep.subtask_success);
        self.segment_successes.add(&ep.segment_success);
    }

    /// The means over the episodes added (NaN and no subtasks where there were none).
    fn means(&self) -> Measured {
        let n = self.episodes as f32;
        Measured {
            success: self.successes as f32 / n,
            final_distance: self.distance / n,
            score: self.score / n,
            subtask_success: self.subtask_successes.rates(),
            segment_success: self.segment_successes.rates(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(
        success: bool,
        distance: f32,
        score: f32,
        subtasks: &[bool],
        segments: &[bool],
    ) -> crate::Episode {
        crate::Episode {
            observations: Vec::new(),
            achieved: Vec::new(),
            actions: Vec::new(),
            goal: Vec::new(),
            success,
            final_distance: distance,
            score,
            subtask_success: subtasks.to_vec(),
            segment_success: segments.to_vec(),
        }
    }

    #[test]
    fn an_evaluation_reports_means_over_its_episodes_per_subtask_too() {
        let (t, f) = (true, false);
        let mut tally = Tally::default();
        tally.add(&episode(f, 3.0, 1.0, &[t, f, f], &[t, t, f]));
        tally.add(&episode(t, 1.0, 3.0, &[t, t, t], &[t, t, t]));
        tally.add(&episode(f, 2.0, 2.0, &[f, t, t], &[t, t, t]));
        tally.add(&episode(f, 2.0, 1.0, &[t, f, f], &[t, f, f]));
        let m = tally.means();
        assert_eq!(m.success, 0.25);
        assert_eq!(m.final_distance, 2.0);
        assert_eq!(m.score, 1.75);
        assert_eq!(m.subtask_success, vec![0.75, 0.5, 0.5]);
        assert_eq!(m.segment_success, vec![1.0, 0.75, 0.5]);
        // Tasks without subtasks report none; no episodes, NaN.
        let mut plain = Tally::default();
        plain.add(&episode(true, 0.5, f32::NAN, &[], &[]));
        assert!(plain.means().subtask_success.is_empty());
        assert!(plain.means().segment_success.is_empty());
        assert!(Tally::default().means().success.is_nan());
        // Episodes reporting fewer subtasks (or none) count only where they report.
        let mut mixed = Tally::default();
        mixed.add(&episode(f, 1.0, 1.0, &[t, f], &[t, t]));
        mixed.add(&episode(f, 1.0, 1.0, &[f], &[]));
        mixed.add(&episode(t, 1.0, 1.0, &[t, t], &[f, t]));
        let m = mixed.means();
        assert_eq!(m.subtask_success, vec![2.0 / 3.0, 0.5]);
        assert_eq!(m.segment_success, vec![0.5, 1.0]);
    }
}

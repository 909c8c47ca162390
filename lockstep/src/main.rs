//! lockstep: the single-actor synchronous mode. One process runs, in a fixed order, what
//! the cluster's roles run concurrently, with the same library code: the actor's training
//! episode (`actor::run_training_episode`), the replay server's whole-episode insert, HER
//! relabelling and rate limiter (`replay::EpisodeBuffer`, `replay::RateLimiter`), and the
//! learner's updates (`learner::Algorithm`). After each episode it draws every batch the rate
//! limiter allows and trains on it at once; the actor's copy of the policy takes the
//! learner's weights every `learner.publish_every` updates, as a published version.
//!
//! Why a separate mode: the cluster is asynchronous (how many updates happen during an
//! episode depends on the machine's speed), so no two of its runs are alike. Here the run
//! is a function of the config alone, and its checkpoint holds all of its state (networks,
//! optimiser moments, replay contents, rate-limiter counts, the actor's weights and every
//! random generator's position). `--resume` after a kill at any moment therefore ends with
//! the same weights, bit for bit, as a run that was never interrupted
//! (`tests/tests/lockstep_resume.rs`). Skew-Fit and evaluation actors are not part of it.

use actor::{run_training_episode, training_task, Behaviour};
use anyhow::{anyhow, bail, ensure, Context, Result};
use clap::Parser;
use config::ExperimentConfig;
use envs::{EnvRng, EnvSpec, GoalEnv};
use learner::{Algorithm, EnvDims, ScalarsWindow};
use nets::checkpoint::Tensors;
use nets::Policy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use replay::{EpisodeBuffer, RateLimiter};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tracing::{debug, info};
use transport::role::{init_logging, shutdown_flag, stopping, RoleArgs};
use wire::layout::BatchLayout;

#[derive(Parser)]
#[command(about = "Single-actor synchronous training run, resumable bit for bit")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// Write the run's checkpoint every this many episodes (and always at the end and on
    /// SIGINT / SIGTERM).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..))]
    checkpoint_every: u64,
    /// Continue the run from its checkpoint, if it has one.
    #[arg(long)]
    resume: bool,
}

/// The run's checkpoint, in the run directory.
const CHECKPOINT: &str = "lockstep.safetensors";

fn main() {
    init_logging();
    if let Err(e) = run(Args::parse()) {
        transport::role::exit_failed("lockstep", &format!("{e:#}"));
    }
}

fn run(args: Args) -> Result<()> {
    let ctx = args.role.resolve()?;
    let config = &ctx.config;
    if config.skew_fit.enabled {
        bail!("skew_fit.enabled: the synchronous mode does not run Skew-Fit (use the cluster)");
    }
    // The run must be a function of its config alone, and the products' sums depend on
    // the thread count: "auto" means one thread here, whatever the machine.
    let threads = match config.learner.threads {
        config::Threads::Count(n) => n as usize,
        config::Threads::Auto => 1,
    };
    nets::parallel::set_threads(threads);
    if let Some(path) = nets::linalg::use_mkl_from_env().context("GCRL_MKL_LIB")? {
        info!(path = %path.display(), "matrix products on Intel MKL");
    }
    let path = ctx.run_path.join(CHECKPOINT);
    let mut state = State::new(config)?;
    let resumed_from = if args.resume && path.exists() {
        let t = Tensors::load(&path).context("resuming")?;
        state
            .import(&t, config)
            .with_context(|| format!("resuming from {}", path.display()))?;
        info!(episodes = state.episodes, env_steps = state.env_steps(), updates = state.updates, path = %path.display(), "resumed from the checkpoint");
        state.episodes
    } else if path.exists() {
        bail!(
            "{} exists: pass --resume to continue that run, or choose another run name",
            path.display()
        );
    } else {
        if args.resume {
            info!(path = %path.display(), "no checkpoint to resume from: starting afresh");
        }
        0
    };

    let stop = shutdown_flag()?;
    let started = Instant::now();
    let mut window = ScalarsWindow::default();
    let mut last_log = Instant::now();
    info!(run = %ctx.run, algorithm = ?config.algorithm.name, env_steps = config.run.env_steps, "lockstep run ready");
    while state.env_steps() < config.run.env_steps && !stopping(&stop) {
        state.episode(config, &mut window)?;
        if state.episodes.is_multiple_of(args.checkpoint_every) {
            state.save(&path, config)?;
            debug!(
                episodes = state.episodes,
                updates = state.updates,
                "checkpoint written"
            );
        }
        if last_log.elapsed() >= Duration::from_secs(5) {
            let m = window.take();
            info!(
                episodes = state.episodes,
                env_steps = state.env_steps(),
                updates = state.updates,
                recent_success = state.buffer.recent_success(100),
                critic_loss = m.and_then(|m| m.get("critic_loss")),
                "lockstep progress"
            );
            last_log = Instant::now();
        }
    }
    state.save(&path, config)?;
    let finished = state.env_steps() >= config.run.env_steps;
    let summary = serde_json::json!({
        "finished": finished,
        "episodes": state.episodes,
        "env_steps": state.env_steps(),
        "updates": state.updates,
        "weight_version": state.weight_version,
        "recent_success": state.buffer.recent_success(100),
        "resumed_from_episode": resumed_from,
        "seconds_this_process": started.elapsed().as_secs_f64(),
        "checkpoint": path.display().to_string(),
    });
    let summary_path = ctx.run_path.join("lockstep.json");
    write_json(&summary_path, &summary)?;
    info!(
        finished,
        episodes = state.episodes,
        env_steps = state.env_steps(),
        updates = state.updates,
        "lockstep stopping; checkpoint written"
    );
    Ok(())
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("a JSON value always serialises");
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

/// Everything the run's next episode depends on.
struct State {
    env: Box<dyn GoalEnv>,
    spec: EnvSpec,
    agent: Box<dyn Algorithm>,
    /// The actor's copy of the policy: the newest published weights.
    actor_policy: Policy,
    weight_version: u64,
    buffer: EpisodeBuffer,
    limiter: RateLimiter,
    actor_rng: EnvRng,
    replay_rng: ChaCha8Rng,
    episodes: u64,
    updates: u64,
    batch_layout: BatchLayout,
    batch: Vec<f32>,
    /// Written into every checkpoint: the run's environment, taken when it was built
    /// ([`ExperimentConfig::env_metadata`]).
    env_metadata: Vec<(String, String)>,
}

impl State {
    /// A fresh run; the generators are seeded from `run.seed` as the roles seed theirs.
    fn new(config: &ExperimentConfig) -> Result<Self> {
        let env = envs::make(&config.env).context("building the environment")?;
        let env_metadata = config.env_metadata();
        // The configured reward (the environment's own is always the sparse one).
        let goal_reward = envs::describe(&config.env)?.goal_reward;
        let spec = env.spec();
        let dims = EnvDims {
            obs: spec.obs_dim,
            goal: spec.goal_dim,
            act: spec.act_dim,
        };
        let agent = learner::build(config, dims).context("building the learner's networks")?;
        // Initial values are overwritten by the learner's weights (version 0) below.
        let mut init = EnvRng::seed_from_u64(0);
        let mut actor_policy = actor::new_policy(config, &spec, &mut init);
        actor_policy.load_flat(agent.actor_params().policy)?;
        let batch_layout = spec.batch_layout(config);
        let rc = &config.replay;
        let seed = config.run.seed;
        Ok(Self {
            buffer: EpisodeBuffer::for_run(config, &spec, goal_reward)
                .context("building the replay buffer")?,
            limiter: RateLimiter::new(
                rc.samples_per_insert,
                rc.min_size_to_sample,
                rc.error_buffer,
            ),
            actor_rng: EnvRng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)),
            replay_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5245_504c),
            env,
            spec,
            agent,
            actor_policy,
            weight_version: 0,
            episodes: 0,
            updates: 0,
            batch: vec![0.0; batch_layout.payload_len()],
            batch_layout,
            env_metadata,
        })
    }

    fn env_steps(&self) -> u64 {
        self.buffer.inserted_transitions()
    }

    /// One episode by the actor, stored by the replay server, then every update the rate
    /// limiter allows.
    fn episode(&mut self, config: &ExperimentConfig, window: &mut ScalarsWindow) -> Result<()> {
        // The environment's own randomness (Box 2D's action noise) is reseeded from the
        // checkpointed generator each episode, so a resumed run repeats it.
        self.env.reseed(self.actor_rng.random());
        let task = training_task(self.env.as_ref(), config.actor.start, &mut self.actor_rng);
        let behaviour = if self.env_steps() < config.actor.random_steps {
            Behaviour::Random
        } else {
            Behaviour::configured(&mut self.actor_policy, &config.actor)
        };
        let ep = run_training_episode(self.env.as_mut(), &task, behaviour, &mut self.actor_rng)?;
        let layout = ep.layout(&self.spec);
        // Sampling below always runs as far as the limiter allows, so an insert is allowed
        // here whenever the config's error buffer is valid.
        ensure!(
            self.limiter.can_insert(),
            "the rate limiter holds back an insert although nothing waits to sample"
        );
        self.buffer.insert(layout, &ep.view(), 0, 0)?;
        self.limiter.record_insert(u64::from(layout.len));
        let batch_size = u64::from(config.learner.batch_size);
        let publish_every = u64::from(config.learner.publish_every);
        while self.limiter.can_sample(batch_size) {
            let out = self.batch_layout.split_mut(&mut self.batch)?;
            self.buffer.sample(
                &config.replay.her,
                self.batch_layout.max_horizon,
                &mut self.replay_rng,
                out,
                None,
            );
            self.limiter.record_sample(batch_size);
            let batch = self.batch_layout.split(&self.batch)?;
            window.add(&self.agent.update(&batch));
            self.updates += 1;
            if self.updates.is_multiple_of(publish_every) {
                let params = self.agent.actor_params();
                params.check_finite(self.updates)?;
                self.actor_policy.load_flat(params.policy)?;
                self.weight_version = self.updates;
            }
        }
        self.episodes += 1;
        Ok(())
    }

    fn save(&self, path: &Path, config: &ExperimentConfig) -> Result<()> {
        let mut t = Tensors::default();
        let mut part = Tensors::default();
        self.agent.export(&mut part);
        t.insert_part("learner", part);
        let mut part = Tensors::default();
        self.buffer.export(&mut part);
        t.insert_part("replay", part);
        let weights = &self.actor_policy.net.params;
        t.insert("actor.policy".into(), vec![weights.len()], weights.clone());
        t.insert_rng("rng.actor", &self.actor_rng);
        t.insert_rng("rng.replay", &self.replay_rng);
        let (inserts, samples) = self.limiter.counts();
        let counters = [
            ("episodes", self.episodes),
            ("updates", self.updates),
            ("weight_version", self.weight_version),
            ("limiter.inserts", inserts),
            ("limiter.samples", samples),
        ];
        for (key, value) in counters {
            t.metadata.insert(key.into(), value.to_string());
        }
        t.metadata
            .insert("config".into(), comparable_config(config));
        t.metadata.extend(self.env_metadata.iter().cloned());
        t.save(path)
            .with_context(|| format!("writing the checkpoint {}", path.display()))
    }

    /// Restores what [`Self::save`] wrote; the run's config must be the one it ran with.
    fn import(&mut self, t: &Tensors, config: &ExperimentConfig) -> Result<()> {
        let written_with = t
            .metadata
            .get("config")
            .context("the checkpoint names no config")?;
        let ours = comparable_config(config);
        if *written_with != ours {
            let differences = ExperimentConfig::toml_differences(written_with, &ours)
                .map_err(|e| anyhow!("the checkpoint's config text is damaged ({e})"))?;
            bail!(
                "the checkpoint was written with another config ({}; only run.name and \
                 run.run_dir may differ); resume with the config the run started with",
                differences.join(", ")
            );
        }
        config
            .check_resumed_env(&t.metadata)
            .map_err(|e| anyhow!("resuming the checkpoint: {e}"))?;
        let counter = |key: &str| -> Result<u64> {
            (t.metadata.get(key).and_then(|v| v.parse().ok()))
                .with_context(|| format!("the checkpoint lacks a valid `{key}`"))
        };
        self.agent.import(&t.part("learner"))?;
        self.buffer.import(&t.part("replay"))?;
        let weights = t.get("actor.policy", &[self.actor_policy.param_count()])?;
        self.actor_policy.load_flat(weights)?;
        self.actor_rng = t.rng("rng.actor")?;
        self.replay_rng = t.rng("rng.replay")?;
        self.limiter
            .restore(counter("limiter.inserts")?, counter("limiter.samples")?);
        self.episodes = counter("episodes")?;
        self.updates = counter("updates")?;
        self.weight_version = counter("weight_version")?;
        Ok(())
    }
}

/// The config as the checkpoint records it: everything but where the run lives.
fn comparable_config(config: &ExperimentConfig) -> String {
    let mut c = config.clone();
    c.run.name = String::new();
    c.run.run_dir = PathBuf::new();
    c.to_toml()
}

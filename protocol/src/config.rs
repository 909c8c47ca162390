//! The experiment config: one TOML file read by every role of a run. Unknown keys are an
//! error; every numeric range is checked before any process starts, and errors name the
//! offending field. Defaults are the RIS paper's where it gives one (ALGORITHMS.md).

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("config {path} is not valid: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config field `{field}` is invalid: {reason}")]
    Invalid { field: &'static str, reason: String },
}

fn invalid(field: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field,
        reason: reason.into(),
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentConfig {
    pub run: RunConfig,
    pub env: EnvConfig,
    pub algorithm: AlgorithmConfig,
    pub sac: SacConfig,
    pub ris: RisConfig,
    pub learner: LearnerConfig,
    pub replay: ReplayConfig,
    pub actor: ActorConfig,
    pub eval: EvalConfig,
    pub skew_fit: SkewFitConfig,
    pub bridge: BridgeConfig,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Default run name (the launcher's `--run` overrides it).
    pub name: String,
    /// Master seed; each role derives its own stream from it.
    pub seed: u64,
    /// Stop the run once this many environment steps are stored in replay.
    pub env_steps: u64,
    /// Training actors the launcher starts (more can attach later).
    pub actors: u32,
    /// Directory under which `<run name>/` holds logs, metrics and checkpoints.
    pub run_dir: PathBuf,
    /// Times the launcher restarts a role that died, per role; past it a core role (replay
    /// server, learner) stops the run and an actor is given up. 0: no restarts.
    pub restart_limit: u32,
    /// Wait before the first restart of a role; doubled for each further one (up to 60 s).
    pub restart_backoff_s: f32,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            name: "point-u-sac".into(),
            seed: 1,
            env_steps: 100_000,
            actors: 1,
            run_dir: "runs".into(),
            restart_limit: 3,
            restart_backoff_s: 1.0,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Environment family: `point_maze`, `ant_maze` (rapier3d quadruped) or
    /// `push_and_reach` (rapier3d hand and puck; ignores `maze`).
    pub kind: EnvKind,
    /// A built-in maze (`U`, `S`, `Pi`, `omega`) or a path to a maze TOML file.
    pub maze: String,
    /// Episode length; `None` uses the environment's own (point mazes: the maze file's
    /// value; ant mazes 600; push-and-reach 100).
    pub max_episode_steps: Option<u32>,
    /// Displacement per step at |a| = 1 (point mass).
    pub step_size: f32,
    /// Physics step in seconds (physics environments; ant 0.05, push-and-reach 0.01).
    pub physics_dt: Option<f32>,
    /// Physics steps per environment step (physics environments; ant 3, push-and-reach 5).
    pub frame_skip: Option<u32>,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            kind: EnvKind::PointMaze,
            maze: "U".into(),
            max_episode_steps: None,
            step_size: 0.5,
            physics_dt: None,
            frame_skip: None,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum EnvKind {
    PointMaze,
    AntMaze,
    PushAndReach,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AlgorithmConfig {
    pub name: AlgorithmName,
    /// Hidden layer sizes of every network (policy and critics).
    pub hidden: Vec<usize>,
}

impl Default for AlgorithmConfig {
    fn default() -> Self {
        Self {
            name: AlgorithmName::Sac,
            hidden: vec![256, 256],
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum AlgorithmName {
    /// Soft actor-critic with automatic entropy tuning (+ HER relabelling in replay).
    Sac,
    /// Reinforcement learning with Imagined Subgoals (Chane-Sane et al. 2021).
    Ris,
}

/// The baseline of the high-level policy's advantage.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RisBaseline {
    /// C at the mean of pi_H(s, g): the reference code.
    Mean,
    /// E_{s_g ~ pi_H}[C(s_g)], estimated with `n_subgoals` samples: the paper.
    Expectation,
}

/// The action prior the actor's KL term pulls toward.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RisPrior {
    /// Mixture of the EMA policy at I subgoals drawn from pi_H (RIS).
    Subgoals,
    /// The EMA policy at (s, g) itself, no subgoals (ablation).
    EmaPolicy,
    /// Uniform over actions (ablation: SAC without entropy in the critic target).
    Uniform,
    /// The EMA policy at I subgoals drawn from a Laplace of scale `ris.oracle_scale` around
    /// the midpoint of the shortest free-space path from s to g on the maze raster (the
    /// paper's "oracle subgoals" ablation; point mazes, whose states are xy positions).
    Oracle,
}

/// How the high-level policy is trained.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RisHighLevel {
    /// Advantage-weighted regression onto stored states: the implicit regularisation that
    /// keeps subgoals in the data distribution (RIS).
    AdvantageWeighted,
    /// Minimise E_{s_g ~ pi_H}[C(s_g | s, g)] by reparameterised gradients through the
    /// value functions, with no pull toward valid states (the paper's "no implicit
    /// regularisation" ablation).
    MinimiseCost,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RisConfig {
    pub gamma: f32,
    /// Polyak coefficient of the target critics and of the EMA prior policy.
    pub tau: f32,
    /// Weight of the KL to the subgoal prior in the actor loss.
    pub alpha: f32,
    /// Temperature of the high-level policy's advantage weights.
    pub lambda: f32,
    /// Subgoals I drawn from pi_H per state for the prior mixture.
    pub n_subgoals: u32,
    pub critic_lr: f32,
    pub actor_lr: f32,
    pub high_lr: f32,
    /// Floor added inside the log of the prior mixture (1e-16 ant, 1e-4 manipulation).
    pub prior_eps: f32,
    pub baseline: RisBaseline,
    pub prior: RisPrior,
    pub high_level: RisHighLevel,
    /// Laplace scale of the oracle subgoals (`prior = "oracle"`), in state units.
    pub oracle_scale: f32,
}

impl Default for RisConfig {
    fn default() -> Self {
        // The RIS paper's values (ALGORITHMS.md §2).
        Self {
            gamma: 0.99,
            tau: 0.005,
            alpha: 0.1,
            lambda: 0.1,
            n_subgoals: 10,
            critic_lr: 1e-3,
            actor_lr: 1e-3,
            high_lr: 1e-4,
            prior_eps: 1e-16,
            baseline: RisBaseline::Mean,
            prior: RisPrior::Subgoals,
            high_level: RisHighLevel::AdvantageWeighted,
            oracle_scale: 0.5,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    pub gamma: f32,
    /// Polyak coefficient of the target critics.
    pub tau: f32,
    pub critic_lr: f32,
    pub actor_lr: f32,
    pub alpha_lr: f32,
    pub initial_alpha: f32,
    /// Entropy target; `None` means -dim(A).
    pub target_entropy: Option<f32>,
}

impl Default for SacConfig {
    fn default() -> Self {
        // gamma, tau and learning rates as in the RIS paper's SAC baseline (ALGORITHMS.md §2/3).
        Self {
            gamma: 0.99,
            tau: 0.005,
            critic_lr: 1e-3,
            actor_lr: 1e-3,
            alpha_lr: 1e-3,
            initial_alpha: 0.1,
            target_entropy: None,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    pub batch_size: u32,
    /// Publish policy weights every this many updates.
    pub publish_every: u32,
    /// Seconds between metric rows / log lines.
    pub log_every_s: f32,
    /// Write a checkpoint every this many updates (0 = only at the end).
    pub checkpoint_every: u64,
    /// Threads one update splits its batches over (`nets::parallel`). Keep 1 when the
    /// learner shares the cores with actors and the replay server: extra threads spin
    /// between the parallel parts of an update.
    pub threads: u32,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            batch_size: 256,
            publish_every: 10,
            log_every_s: 5.0,
            checkpoint_every: 0,
            threads: 1,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HerFractions {
    /// Keep the episode's own goal.
    pub original: f32,
    /// A state drawn uniformly from the whole buffer.
    pub buffer: f32,
    /// A future state of the same episode, index uniform over [t, T].
    pub future: f32,
    /// A stored state drawn from Skew-Fit's p_skewed (needs `skew_fit.enabled`).
    pub skewed: f32,
}

impl Default for HerFractions {
    fn default() -> Self {
        Self {
            original: 0.2,
            buffer: 0.4,
            future: 0.4,
            skewed: 0.0,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// Capacity in transitions; the oldest whole episodes are evicted first.
    pub capacity: usize,
    pub her: HerFractions,
    /// Reverb `SampleToInsertRatio`: sampled transitions per inserted transition
    /// (= batch size x updates per environment step).
    pub samples_per_insert: f64,
    /// No batch is sampled before this many transitions were inserted.
    pub min_size_to_sample: u64,
    /// Allowed deviation (in sampled transitions) from the exact ratio.
    pub error_buffer: f64,
    /// Ready batches kept in loaned shared-memory samples ahead of the learner.
    pub prefetch: u32,
    /// Seconds between checkpoints of the stored episodes (`replay.safetensors`, the
    /// previous one kept as `replay.prev.safetensors`); 0: only at a clean stop.
    pub checkpoint_every_s: f32,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            capacity: 1_000_000,
            her: HerFractions::default(),
            samples_per_insert: 256.0,
            min_size_to_sample: 10_000,
            error_buffer: 256.0 * 1000.0,
            prefetch: 4,
            checkpoint_every_s: 300.0,
        }
    }
}

/// How Skew-Fit estimates log q(x) from its N importance weights.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SkewFitEstimator {
    /// log mean_i w_i: the thesis' formula.
    LogSumExp,
    /// mean_i log w_i: the rlkit code's variant (an ELBO).
    MeanLogWeight,
}

/// Where Skew-Fit's exploration goals for actors come from.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SkewFitGoals {
    /// Stored states drawn from p_skewed (sampling importance resampling).
    Skewed,
    /// Decoder means of latents drawn from the VAE's prior.
    Vae,
}

/// Skew-Fit in the replay server (thesis §3.2, appendix C.2; ALGORITHMS.md §5). The schedule
/// is the thesis' first: plain MLE rounds (alpha = 0) every `warmup_every` inserted steps for
/// the first `warmup_steps`, then skewed rounds every `every` steps; each round trains
/// `warmup_batches` / `batches` VAE batches and then recomputes every stored state's log q.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SkewFitConfig {
    pub enabled: bool,
    /// Weights q(x)^alpha; alpha < 0 skews toward rare states, 0 is plain MLE (RIG).
    pub alpha: f32,
    /// Hidden layers of the encoder and of the decoder (thesis: [400, 300]).
    pub hidden: Vec<usize>,
    pub latent: usize,
    /// Weight of the KL term (beta-VAE).
    pub beta: f32,
    /// Fixed decoder standard deviation, in units of the normalised goal space (the
    /// environment's bounds mapped to [-1, 1]).
    pub decoder_std: f32,
    /// Floor of the encoder's variance: log var = ln(min_posterior_var) + |raw|.
    pub min_posterior_var: f32,
    pub batch_size: usize,
    pub lr: f32,
    /// Importance samples N per density estimate.
    pub likelihood_samples: usize,
    pub estimator: SkewFitEstimator,
    /// States per density-estimate pass of a refresh (one unit of work between batches).
    pub refresh_chunk: usize,
    pub warmup_steps: u64,
    pub warmup_every: u64,
    pub warmup_batches: u32,
    pub every: u64,
    pub batches: u32,
    pub goals: SkewFitGoals,
    /// Exploration goals per goal-service message (actors draw from the newest pool).
    pub goal_pool: u32,
}

impl Default for SkewFitConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            alpha: -1.0,
            hidden: vec![400, 300],
            latent: 8,
            beta: 1.0,
            decoder_std: 0.15,
            min_posterior_var: 1e-3,
            batch_size: 256,
            lr: 1e-3,
            likelihood_samples: 10,
            estimator: SkewFitEstimator::LogSumExp,
            refresh_chunk: 256,
            warmup_steps: 5000,
            warmup_every: 500,
            warmup_batches: 1000,
            every: 500,
            batches: 200,
            goals: SkewFitGoals::Skewed,
            goal_pool: 256,
        }
    }
}

impl SkewFitConfig {
    /// Checks every range; errors name the field under `skew_fit.`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.alpha.is_finite() && (-10.0..=0.0).contains(&self.alpha)) {
            return Err(invalid("skew_fit.alpha", "must lie in [-10, 0]"));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(invalid(
                "skew_fit.hidden",
                "needs at least one layer, all sizes positive",
            ));
        }
        if !(1..=256).contains(&self.latent) {
            return Err(invalid("skew_fit.latent", "must lie in 1..=256"));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(invalid("skew_fit.beta", "must be a non-negative number"));
        }
        for (field, v) in [
            ("skew_fit.decoder_std", self.decoder_std),
            ("skew_fit.lr", self.lr),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(field, "must be a positive number"));
            }
        }
        if !(self.min_posterior_var.is_finite()
            && self.min_posterior_var > 0.0
            && self.min_posterior_var <= 1.0)
        {
            return Err(invalid("skew_fit.min_posterior_var", "must lie in (0, 1]"));
        }
        for (field, v, max) in [
            ("skew_fit.batch_size", self.batch_size, 65_536),
            ("skew_fit.likelihood_samples", self.likelihood_samples, 4096),
            ("skew_fit.refresh_chunk", self.refresh_chunk, 65_536),
            ("skew_fit.goal_pool", self.goal_pool as usize, 4096),
        ] {
            if !(1..=max).contains(&v) {
                return Err(invalid(field, format!("must lie in 1..={max}")));
            }
        }
        for (field, v) in [
            ("skew_fit.warmup_every", self.warmup_every),
            ("skew_fit.every", self.every),
            ("skew_fit.warmup_batches", self.warmup_batches as u64),
            ("skew_fit.batches", self.batches as u64),
        ] {
            if v == 0 {
                return Err(invalid(field, "must be positive"));
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ActorConfig {
    /// Uniform random actions for the first this many environment steps of the run.
    pub random_steps: u64,
    /// Act with tanh(mean) instead of sampling (training actors sample by default).
    pub deterministic: bool,
    /// Where training episodes start: the environment's training distribution, or the
    /// hard test configuration's start region (exploration from one place, as Skew-Fit's
    /// experiments do).
    pub start: ActorStart,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ActorStart {
    Training,
    HardTest,
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self {
            random_steps: 10_000,
            deterministic: false,
            start: ActorStart::Training,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Evaluate every this many stored environment steps.
    pub interval_env_steps: u64,
    /// Episodes on the maze's hard test configuration per evaluation.
    pub hard_episodes: u32,
    /// Episodes on random training goals per evaluation.
    pub train_goal_episodes: u32,
    /// Episodes per goal of the maze's increasing-horizon goal set (if it has one).
    pub goal_set_episodes: u32,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            interval_env_steps: 5_000,
            hard_episodes: 20,
            train_goal_episodes: 20,
            goal_set_episodes: 5,
        }
    }
}

/// The zenoh bridge that carries a run's channels to actors on other hosts (`bridge`).
///
/// Policy weights cross the link latest-only and throttled: a version is forwarded once it
/// is at least `weights_every_updates` updates newer than the last one forwarded *and* at
/// least `weights_every_s` seconds have passed since then (0 drops that condition); a newer
/// version that arrives meanwhile replaces the waiting one.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    pub weights_every_updates: u64,
    pub weights_every_s: f32,
    /// Episodes a remote bridge may have sent but not yet seen taken by the replay server;
    /// more wait on the actor host (and its actors block), so the link never queues deeply.
    /// Measured (docs/results/zenoh_link.md): 4 still moves ~30k transitions/s; 16 doubled
    /// the policy lag of remote actors under the rate limiter's backpressure.
    pub episodes_in_flight: u32,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            weights_every_updates: 0,
            weights_every_s: 1.0,
            episodes_in_flight: 4,
        }
    }
}

impl ExperimentConfig {
    /// Reads, parses and validates a config file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse {
                path: path.to_path_buf(),
                message,
            },
            other => other,
        })
    }

    /// Parses and validates TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: PathBuf::from("<text>"),
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Subgoal candidates each training batch carries: B for RIS, none otherwise.
    pub fn subgoal_candidates(&self) -> u32 {
        match self.algorithm.name {
            AlgorithmName::Ris => self.learner.batch_size,
            AlgorithmName::Sac => 0,
        }
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config is always serialisable")
    }

    /// Checks every range; the first violation is returned with its field name.
    pub fn validate(&self) -> Result<(), ConfigError> {
        crate::RunName::new(&self.run.name).map_err(|e| invalid("run.name", e.to_string()))?;
        if self.run.env_steps == 0 {
            return Err(invalid("run.env_steps", "must be positive"));
        }
        if self.run.restart_limit > 100 {
            return Err(invalid("run.restart_limit", "must lie in 0..=100"));
        }
        if !(self.run.restart_backoff_s.is_finite()
            && (0.0..=60.0).contains(&self.run.restart_backoff_s))
        {
            return Err(invalid(
                "run.restart_backoff_s",
                "must lie in [0, 60] seconds",
            ));
        }
        if self.env.maze.trim().is_empty() {
            return Err(invalid("env.maze", "must name a maze"));
        }
        if self.env.max_episode_steps == Some(0) {
            return Err(invalid("env.max_episode_steps", "must be positive"));
        }
        if !(self.env.step_size.is_finite() && self.env.step_size > 0.0) {
            return Err(invalid("env.step_size", "must be a positive number"));
        }
        let physics = self.env.kind != EnvKind::PointMaze;
        if let Some(dt) = self.env.physics_dt {
            if !physics {
                return Err(invalid(
                    "env.physics_dt",
                    "applies to physics environments only",
                ));
            }
            if !(dt.is_finite() && dt > 0.0 && dt <= 0.1) {
                return Err(invalid("env.physics_dt", "must lie in (0, 0.1] seconds"));
            }
        }
        if let Some(n) = self.env.frame_skip {
            if !physics {
                return Err(invalid(
                    "env.frame_skip",
                    "applies to physics environments only",
                ));
            }
            if !(1..=100).contains(&n) {
                return Err(invalid("env.frame_skip", "must lie in 1..=100"));
            }
        }
        if self.algorithm.hidden.is_empty() || self.algorithm.hidden.contains(&0) {
            return Err(invalid(
                "algorithm.hidden",
                "needs at least one layer, all sizes positive",
            ));
        }
        let s = &self.sac;
        if !(0.0..=1.0).contains(&s.gamma) {
            return Err(invalid("sac.gamma", "must lie in [0, 1]"));
        }
        if !(s.tau > 0.0 && s.tau <= 1.0) {
            return Err(invalid("sac.tau", "must lie in (0, 1]"));
        }
        for (field, lr) in [
            ("sac.critic_lr", s.critic_lr),
            ("sac.actor_lr", s.actor_lr),
            ("sac.alpha_lr", s.alpha_lr),
            ("sac.initial_alpha", s.initial_alpha),
        ] {
            if !(lr.is_finite() && lr > 0.0) {
                return Err(invalid(field, "must be a positive number"));
            }
        }
        if let Some(t) = s.target_entropy {
            if !t.is_finite() {
                return Err(invalid("sac.target_entropy", "must be finite"));
            }
        }
        let r = &self.ris;
        if !(0.0..=1.0).contains(&r.gamma) {
            return Err(invalid("ris.gamma", "must lie in [0, 1]"));
        }
        if !(r.tau > 0.0 && r.tau <= 1.0) {
            return Err(invalid("ris.tau", "must lie in (0, 1]"));
        }
        for (field, v) in [
            ("ris.alpha", r.alpha),
            ("ris.lambda", r.lambda),
            ("ris.critic_lr", r.critic_lr),
            ("ris.actor_lr", r.actor_lr),
            ("ris.high_lr", r.high_lr),
            ("ris.prior_eps", r.prior_eps),
            ("ris.oracle_scale", r.oracle_scale),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(field, "must be a positive number"));
            }
        }
        if r.n_subgoals == 0 || r.n_subgoals > 256 {
            return Err(invalid("ris.n_subgoals", "must lie in 1..=256"));
        }
        if self.algorithm.name == AlgorithmName::Ris
            && r.prior == RisPrior::Oracle
            && self.env.kind != EnvKind::PointMaze
        {
            return Err(invalid(
                "ris.prior",
                "\"oracle\" needs env.kind = \"point_maze\" (oracle subgoals are xy positions)",
            ));
        }
        let l = &self.learner;
        if l.batch_size == 0 {
            return Err(invalid("learner.batch_size", "must be positive"));
        }
        if l.publish_every == 0 {
            return Err(invalid("learner.publish_every", "must be positive"));
        }
        if !(1..=256).contains(&self.learner.threads) {
            return Err(invalid("learner.threads", "must be between 1 and 256"));
        }
        if !(l.log_every_s.is_finite() && l.log_every_s > 0.0) {
            return Err(invalid("learner.log_every_s", "must be a positive number"));
        }
        let r = &self.replay;
        if r.capacity == 0 {
            return Err(invalid("replay.capacity", "must be positive"));
        }
        let h = &r.her;
        for (field, f) in [
            ("replay.her.original", h.original),
            ("replay.her.buffer", h.buffer),
            ("replay.her.future", h.future),
            ("replay.her.skewed", h.skewed),
        ] {
            if !(f.is_finite() && f >= 0.0) {
                return Err(invalid(field, "must be a non-negative fraction"));
            }
        }
        let total = h.original + h.buffer + h.future + h.skewed;
        if (total - 1.0).abs() > 1e-4 {
            return Err(invalid(
                "replay.her",
                format!("fractions must sum to 1, they sum to {total}"),
            ));
        }
        if !(r.samples_per_insert.is_finite() && r.samples_per_insert > 0.0) {
            return Err(invalid(
                "replay.samples_per_insert",
                "must be a positive number",
            ));
        }
        // Reverb rejects windows narrower than 2 max(1, spi). Batches here are sampled B
        // transitions at a time and episodes are inserted whole, so the window must also
        // hold one batch: otherwise sampling and inserting can block each other forever.
        let needed = (2.0 * r.samples_per_insert.max(1.0)).max(l.batch_size as f64);
        if !(r.error_buffer.is_finite() && r.error_buffer >= needed) {
            return Err(invalid(
                "replay.error_buffer",
                format!(
                    "{} would deadlock the rate limiter: it must be at least \
                     max(2 * max(1, samples_per_insert), batch_size) = {needed}",
                    r.error_buffer
                ),
            ));
        }
        if r.min_size_to_sample < l.batch_size as u64 {
            return Err(invalid(
                "replay.min_size_to_sample",
                "must be at least learner.batch_size",
            ));
        }
        if r.min_size_to_sample as u128 > r.capacity as u128 {
            return Err(invalid(
                "replay.min_size_to_sample",
                "exceeds replay.capacity: sampling would never start",
            ));
        }
        if !(r.checkpoint_every_s.is_finite() && r.checkpoint_every_s >= 0.0) {
            return Err(invalid(
                "replay.checkpoint_every_s",
                "must be a non-negative number of seconds",
            ));
        }
        if r.prefetch == 0 || r.prefetch > 64 {
            return Err(invalid("replay.prefetch", "must lie in 1..=64"));
        }
        let b = &self.bridge;
        if !(1..=4096).contains(&b.episodes_in_flight) {
            return Err(invalid("bridge.episodes_in_flight", "must lie in 1..=4096"));
        }
        if !(b.weights_every_s.is_finite() && (0.0..=3600.0).contains(&b.weights_every_s)) {
            return Err(invalid(
                "bridge.weights_every_s",
                "must lie in [0, 3600] seconds",
            ));
        }
        if self.eval.interval_env_steps == 0 {
            return Err(invalid("eval.interval_env_steps", "must be positive"));
        }
        self.skew_fit.validate()?;
        if h.skewed > 0.0 && !self.skew_fit.enabled {
            return Err(invalid(
                "replay.her.skewed",
                "relabels with Skew-Fit goals: set skew_fit.enabled = true",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_config_is_valid() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/configs");
        let mut seen = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                ExperimentConfig::from_toml(&text)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                seen += 1;
            }
        }
        assert!(seen >= 5, "found only {seen} configs in {dir}");
    }

    #[test]
    fn defaults_are_valid_and_round_trip() {
        let c = ExperimentConfig::default();
        c.validate().unwrap();
        let back = ExperimentConfig::from_toml(&c.to_toml()).unwrap();
        assert_eq!(c, back);
    }

    #[test]
    fn unknown_keys_are_rejected_with_their_name() {
        let err = ExperimentConfig::from_toml("[replay]\ncapacityy = 5\n").unwrap_err();
        assert!(err.to_string().contains("capacityy"), "{err}");
        let err = ExperimentConfig::from_toml("[nonsense]\n").unwrap_err();
        assert!(err.to_string().contains("nonsense"), "{err}");
    }

    #[test]
    fn bad_ranges_name_their_field() {
        let cases = [
            ("[replay.her]\noriginal = 0.5\n", "replay.her"),
            ("[replay]\nerror_buffer = 10.0\n", "replay.error_buffer"),
            (
                "[replay]\nmin_size_to_sample = 1\n",
                "replay.min_size_to_sample",
            ),
            ("[sac]\ngamma = 1.5\n", "sac.gamma"),
            ("[learner]\nbatch_size = 0\n", "learner.batch_size"),
            ("[learner]\nthreads = 0\n", "learner.threads"),
            ("[run]\nrestart_limit = 1000\n", "run.restart_limit"),
            ("[run]\nrestart_backoff_s = -1.0\n", "run.restart_backoff_s"),
            ("[run]\nname = \"a b\"\n", "run.name"),
            ("[env]\nstep_size = -1.0\n", "env.step_size"),
            (
                "[env]\nkind = \"ant_maze\"\nphysics_dt = 0.0\n",
                "env.physics_dt",
            ),
            (
                "[env]\nkind = \"ant_maze\"\nframe_skip = 0\n",
                "env.frame_skip",
            ),
            ("[env]\nphysics_dt = 0.01\n", "env.physics_dt"),
            ("[ris]\nlambda = 0.0\n", "ris.lambda"),
            ("[ris]\nn_subgoals = 0\n", "ris.n_subgoals"),
            ("[skew_fit]\nalpha = 0.5\n", "skew_fit.alpha"),
            ("[skew_fit]\nhidden = []\n", "skew_fit.hidden"),
            (
                "[skew_fit]\nmin_posterior_var = 0.0\n",
                "skew_fit.min_posterior_var",
            ),
            (
                "[skew_fit]\nlikelihood_samples = 0\n",
                "skew_fit.likelihood_samples",
            ),
            ("[skew_fit]\nevery = 0\n", "skew_fit.every"),
            (
                "[bridge]\nweights_every_s = -1.0\n",
                "bridge.weights_every_s",
            ),
            (
                "[bridge]\nepisodes_in_flight = 0\n",
                "bridge.episodes_in_flight",
            ),
            (
                "[replay.her]\nbuffer = 0.2\nskewed = 0.2\n",
                "replay.her.skewed",
            ),
        ];
        for (text, field) in cases {
            let err = ExperimentConfig::from_toml(text).unwrap_err();
            assert!(
                matches!(&err, ConfigError::Invalid { field: f, .. } if *f == field),
                "{text}: {err}"
            );
        }
    }

    #[test]
    fn wrong_types_are_parse_errors() {
        let err = ExperimentConfig::from_toml("[learner]\nbatch_size = \"big\"\n").unwrap_err();
        assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
    }
}

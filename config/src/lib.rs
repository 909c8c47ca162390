//! The experiment config: one TOML file read by every role of a run, one section per
//! concern, each in its own module and validating itself; what spans sections is checked
//! here. Unknown keys are an error; every numeric range is checked before any process
//! starts, and errors name the offending field. Defaults are the RIS paper's where it gives
//! one (its appendix D, Table 1).

pub mod actor;
pub mod algorithms;
pub mod bridge;
pub mod env;
pub mod learner;
pub mod replay;
pub mod run;
pub mod run_name;
pub mod skew_fit;

pub use actor::{ActorConfig, ActorStart, EvalConfig};
pub use algorithms::leap::{GoalSetSubgoals, LeapConfig, VaeData, MAX_VAE_UPDATES};
pub use algorithms::odac::{OdacConfig, OdacModel};
pub use algorithms::ris::{RisBaseline, RisConfig, RisHighLevel, RisPrior};
pub use algorithms::sac::SacConfig;
pub use algorithms::td3::{Td3Config, MAX_POLICY_DELAY};
pub use algorithms::tdm::TdmConfig;
pub use algorithms::{ActionHead, ActorPolicy, AlgorithmConfig, AlgorithmName, BatchSpec};
pub use bridge::BridgeConfig;
pub use env::{
    DiscoConfig, DiscoTask, EnvConfig, EnvKind, FlatWorldTask, GymnasiumConfig, GymnasiumGoal,
    RewardKind,
};
pub use learner::{LearnerConfig, Threads};
pub use replay::{HerFractions, ReplayConfig};
pub use run::RunConfig;
pub use run_name::{RunName, RunNameError};
pub use skew_fit::{SkewFitConfig, SkewFitEstimator, SkewFitGoals};

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {cause}")]
    Read {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("config {path} is not valid: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config field `{field}` is invalid: {reason}")]
    Invalid { field: &'static str, reason: String },
}

/// The checkpoint metadata key of a run's `[env]` section ([`ExperimentConfig::env_toml`]).
pub const ENV_METADATA_KEY: &str = "config.env";

/// The checkpoint metadata key of the CRC-32 of a maze file's bytes, when `env.maze` names
/// a file ([`ExperimentConfig::env_metadata`]).
pub const MAZE_DIGEST_METADATA_KEY: &str = "config.env.maze_crc32";

pub(crate) fn invalid(field: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field,
        reason: reason.into(),
    }
}

/// The widest hidden layer a config may ask for, the most layers, and the most weights
/// between consecutive hidden layers (summed over the list): far above the papers' networks
/// (at most 400 wide, 3 deep: 120,000 such weights), and low enough that a typo of a few
/// extra digits is an error here instead of a failed allocation in the learner. The weight
/// bound admits one [8192, 8192] pair: 256 MiB of f32 weights a network, about 1 GiB with
/// its gradient and Adam's two moments. The input and output layers depend on the
/// environment and are not counted.
pub const MAX_LAYER_WIDTH: usize = 8192;
pub const MAX_HIDDEN_LAYERS: usize = 16;
pub const MAX_HIDDEN_WEIGHTS: usize = MAX_LAYER_WIDTH * MAX_LAYER_WIDTH;

/// A hidden-layer list: 1 to [`MAX_HIDDEN_LAYERS`] layers of 1 to [`MAX_LAYER_WIDTH`] units,
/// with at most [`MAX_HIDDEN_WEIGHTS`] weights between them.
pub(crate) fn hidden_layers(field: &'static str, sizes: &[usize]) -> Result<(), ConfigError> {
    if sizes.is_empty()
        || sizes.len() > MAX_HIDDEN_LAYERS
        || sizes.iter().any(|&n| !(1..=MAX_LAYER_WIDTH).contains(&n))
    {
        return Err(invalid(
            field,
            format!(
                "needs 1 to {MAX_HIDDEN_LAYERS} layers of 1 to {MAX_LAYER_WIDTH} units, \
                 got {sizes:?}"
            ),
        ));
    }
    // Each width is at most 8192, so no product overflows.
    let weights: usize = sizes.windows(2).map(|w| w[0] * w[1]).sum();
    if weights > MAX_HIDDEN_WEIGHTS {
        return Err(invalid(
            field,
            format!(
                "{sizes:?} has {weights} weights between its hidden layers, more than the \
                 {MAX_HIDDEN_WEIGHTS} allowed (one [8192, 8192] pair)"
            ),
        ));
    }
    Ok(())
}

/// The most activations one pass of a batch may hold in a network's hidden layers: the
/// rows it carries times the sum of the hidden widths, 2^28 floats (1 GiB). The defaults
/// stay far below it (the largest, LEAP's planners: 78,000 segment columns through
/// [400, 300], 54.6M); a learner or planner holds a few such passes (forward caches,
/// gradients), so a mistyped batch size is an error here instead of a failed allocation
/// there.
pub const MAX_BATCH_ACTIVATIONS: u64 = 1 << 28;

/// `rows` rows (what they are: `rows_are`; set by `rows_field`) through the hidden layers
/// `hidden` (named by `hidden_field`, already checked by [`hidden_layers`]) within
/// [`MAX_BATCH_ACTIVATIONS`].
pub(crate) fn batch_activations(
    rows_field: &'static str,
    (rows, rows_are): (u64, &str),
    hidden_field: &str,
    hidden: &[usize],
) -> Result<(), ConfigError> {
    // Rows are at most 2^32 and widths sum to at most 16 * 8192 = 2^17: no overflow.
    let activations = rows * hidden.iter().sum::<usize>() as u64;
    if activations > MAX_BATCH_ACTIVATIONS {
        return Err(invalid(
            rows_field,
            format!(
                "{rows} {rows_are} through {hidden_field} = {hidden:?} hold {activations} \
                 activations a pass, more than the {MAX_BATCH_ACTIVATIONS} (2^28) allowed: \
                 use fewer rows or narrower layers"
            ),
        ));
    }
    Ok(())
}

/// The first of `fields` that is not a finite positive number, as an error naming it.
pub(crate) fn all_positive(fields: &[(&'static str, f32)]) -> Result<(), ConfigError> {
    match fields.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        Some(&(field, _)) => Err(invalid(field, "must be a positive number")),
        None => Ok(()),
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
    pub td3: Td3Config,
    pub tdm: TdmConfig,
    pub leap: LeapConfig,
    pub odac: OdacConfig,
    pub learner: LearnerConfig,
    pub replay: ReplayConfig,
    pub actor: ActorConfig,
    pub eval: EvalConfig,
    pub skew_fit: SkewFitConfig,
    pub bridge: BridgeConfig,
}

impl ExperimentConfig {
    /// Reads, parses and validates a config file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            cause: source,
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

    /// What the configured method's batches carry (its section says).
    pub fn batch_spec(&self) -> BatchSpec {
        match self.algorithm.name {
            AlgorithmName::Sac => self.sac.batch_spec(),
            AlgorithmName::Ris => self.ris.batch_spec(),
            AlgorithmName::Td3 => self.td3.batch_spec(),
            AlgorithmName::Tdm | AlgorithmName::Leap => self.tdm.batch_spec(),
            AlgorithmName::Odac => self.odac.batch_spec(),
        }
    }

    /// What the configured method's actors run.
    pub fn actor_policy(&self) -> ActorPolicy {
        match self.algorithm.name {
            AlgorithmName::Sac | AlgorithmName::Ris | AlgorithmName::Odac => ActorPolicy {
                head: ActionHead::TanhGaussian,
                max_horizon: 0,
                plans: false,
            },
            AlgorithmName::Td3 => self.td3.actor_policy(),
            AlgorithmName::Tdm => self.tdm.actor_policy(&self.td3),
            AlgorithmName::Leap => ActorPolicy {
                plans: true,
                ..self.tdm.actor_policy(&self.td3)
            },
        }
    }

    /// Subgoal candidates each training batch carries: B when the method asks for them.
    pub fn subgoal_candidates(&self) -> u32 {
        if self.batch_spec().subgoal_candidates {
            self.learner.batch_size
        } else {
            0
        }
    }

    /// The learner's threads on a machine of `cores` cores: the configured number, or for
    /// `"auto"` the cores less the whole cores the run's other roles on the same machine
    /// need (its training actors, one evaluation actor, the replay server), at least one.
    /// A share of a core left over is not held back: the learner's helper threads spin only
    /// between the parallel parts of an update, and the others run in between.
    pub fn learner_threads(&self, cores: usize) -> usize {
        match self.learner.threads {
            Threads::Count(n) => n as usize,
            Threads::Auto => {
                let need = self.run.actors as f32 * learner::actor_cores(self.env.kind)
                    + learner::EVAL_ACTOR_CORES
                    + learner::REPLAY_SERVER_CORES;
                cores.saturating_sub(need.floor() as usize).clamp(1, 256)
            }
        }
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config is always serialisable")
    }

    /// The `[env]` section as TOML, less where the Python interpreter is
    /// (`[env.gymnasium] python`, not part of the environment): checkpoints carry it under
    /// [`ENV_METADATA_KEY`], so that a run is never resumed on another environment of the
    /// same dimensions.
    pub fn env_toml(&self) -> String {
        let mut env = self.env.clone();
        if let Some(g) = env.gymnasium.as_mut() {
            g.python.clear();
        }
        toml::to_string(&env).expect("config is always serialisable")
    }

    /// The CRC-32 of the maze file's bytes when `env.maze` names a file (`*.toml`, as
    /// `envs::Maze::resolve` reads it); `None` for a built-in maze, or a file that cannot
    /// be read (loading the environment reports that).
    pub fn maze_file_digest(&self) -> Option<String> {
        let maze = &self.env.maze;
        let bytes = maze
            .ends_with(".toml")
            .then(|| std::fs::read(maze).ok())??;
        Some(format!("{:08x}", crc32fast::hash(&bytes)))
    }

    /// What a checkpoint carries about the run's environment: its `[env]` and, for a maze
    /// file, the file's digest, so that an edited maze file is not resumed as the same
    /// maze. A role takes this once, when it loads its environment, and writes the same
    /// pairs into every checkpoint.
    pub fn env_metadata(&self) -> Vec<(String, String)> {
        let digest = self.maze_file_digest();
        std::iter::once((ENV_METADATA_KEY.to_string(), self.env_toml()))
            .chain(digest.map(|d| (MAZE_DIGEST_METADATA_KEY.to_string(), d)))
            .collect()
    }

    /// Whether a checkpoint's metadata holds this config's `[env]` and maze file; else the
    /// message that says how they differ. A key the checkpoint lacks (one that predates
    /// it) is not checked.
    pub fn check_resumed_env(
        &self,
        metadata: &std::collections::BTreeMap<String, String>,
    ) -> Result<(), String> {
        if let Some(stored) = metadata.get(ENV_METADATA_KEY) {
            if *stored != self.env_toml() {
                return Err(format!(
                    "it was written for another environment: its [env] is `{}`, this \
                     config's is `{}`; resume with the run's own config \
                     (runs/<run>/config.toml) or start another --run",
                    stored.trim().replace('\n', "; "),
                    self.env_toml().trim().replace('\n', "; ")
                ));
            }
        }
        match (
            metadata.get(MAZE_DIGEST_METADATA_KEY),
            self.maze_file_digest(),
        ) {
            (Some(stored), Some(now)) if *stored != now => Err(format!(
                "the maze file {} has changed since the checkpoint was written (CRC-32 {stored}, \
                 now {now}); restore the file or start another --run",
                self.env.maze
            )),
            _ => Ok(()),
        }
    }

    /// The dotted keys whose values differ between two configs' TOML texts (a key present
    /// in one only counts), each as `key: stored -> ours`; an error if `stored` is not
    /// TOML. For telling a user what changed since a checkpoint recorded its config.
    pub fn toml_differences(stored: &str, ours: &str) -> Result<Vec<String>, String> {
        fn walk(
            path: &str,
            a: Option<&toml::Value>,
            b: Option<&toml::Value>,
            out: &mut Vec<String>,
        ) {
            match (a, b) {
                (Some(toml::Value::Table(a)), Some(toml::Value::Table(b))) => {
                    let keys: std::collections::BTreeSet<_> = a.keys().chain(b.keys()).collect();
                    for key in keys {
                        let sub = if path.is_empty() {
                            key.clone()
                        } else {
                            format!("{path}.{key}")
                        };
                        walk(&sub, a.get(key), b.get(key), out);
                    }
                }
                (a, b) if a != b => {
                    let show =
                        |v: Option<&toml::Value>| v.map_or("(none)".into(), |v| v.to_string());
                    out.push(format!("{path}: {} -> {}", show(a), show(b)));
                }
                _ => {}
            }
        }
        let parse = |text: &str| text.parse::<toml::Table>().map(toml::Value::Table);
        let stored = parse(stored).map_err(|e| e.message().to_string())?;
        let ours = parse(ours).map_err(|e| e.message().to_string())?;
        let mut out = Vec::new();
        walk("", Some(&stored), Some(&ours), &mut out);
        Ok(out)
    }

    /// Checks every section, then what spans sections; the first violation is returned
    /// with its field name.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.run.validate()?;
        self.env.validate()?;
        self.algorithm.validate()?;
        self.sac.validate()?;
        self.ris.validate()?;
        self.td3.validate()?;
        self.tdm.validate()?;
        self.leap.validate()?;
        self.odac.validate()?;
        self.learner.validate()?;
        self.replay.validate()?;
        self.actor.validate()?;
        self.bridge.validate()?;
        self.eval.validate()?;
        self.skew_fit.validate()?;
        if let Some(steps) = self.env.max_episode_steps {
            if steps as usize > self.replay.capacity {
                return Err(invalid(
                    "replay.capacity",
                    format!(
                        "{} transitions cannot hold one episode of env.max_episode_steps = \
                         {steps}",
                        self.replay.capacity
                    ),
                ));
            }
        }
        let r = &self.ris;
        if self.algorithm.name == AlgorithmName::Ris
            && r.prior == RisPrior::Oracle
            && self.env.kind != EnvKind::PointMaze
        {
            return Err(invalid(
                "ris.prior",
                "\"oracle\" needs env.kind = \"point_maze\" (oracle subgoals are xy positions)",
            ));
        }
        if self.sac.normalise_rewards && self.algorithm.name != AlgorithmName::Sac {
            return Err(invalid(
                "sac.normalise_rewards",
                "applies to algorithm \"sac\" only (ODAC normalises its own reward: \
                 odac.reward_scale_rate)",
            ));
        }
        let states_are_goals = matches!(
            self.env.kind,
            EnvKind::PointMaze | EnvKind::AntMaze | EnvKind::PushAndReach
        );
        if self.algorithm.name == AlgorithmName::Leap && !states_are_goals {
            return Err(invalid(
                "algorithm.name",
                "\"leap\" plans subgoals as states that are also goals: it needs an \
                 environment whose observation is laid out as its goal (env.kind = \
                 \"point_maze\": xy; \"ant_maze\": the 31-D state; \"push_and_reach\": \
                 hand and puck xy)",
            ));
        }
        if self.algorithm.name == AlgorithmName::Leap
            && self
                .leap
                .goal_horizon
                .is_some_and(|h| h > self.tdm.max_horizon)
        {
            return Err(invalid(
                "leap.goal_horizon",
                format!(
                    "must be at most tdm.max_horizon ({}): the policy knows no longer horizon",
                    self.tdm.max_horizon
                ),
            ));
        }
        if self.algorithm.name == AlgorithmName::Leap && !self.tdm.vector {
            return Err(invalid(
                "tdm.vector",
                "\"leap\" plans with the vector critic's distances: set tdm.vector = true",
            ));
        }
        if let Some(gym) = self.env.gymnasium.as_ref() {
            let states = gym.goal == GymnasiumGoal::State;
            match self.algorithm.name {
                AlgorithmName::Sac | AlgorithmName::Td3 => {}
                AlgorithmName::Ris if !states => {
                    return Err(invalid(
                        "algorithm.name",
                        "RIS takes states as subgoals, so its goals must be states: set \
                         [env.gymnasium] goal = \"state\" (environments whose goal is the \
                         agent's position, such as gymnasium-robotics' AntMaze and PointMaze)",
                    ))
                }
                AlgorithmName::Ris => {}
                _ => {
                    return Err(invalid(
                        "algorithm.name",
                        "a gymnasium environment runs with \"sac\", \"td3\" or (with \
                         [env.gymnasium] goal = \"state\") \"ris\"; TDM, LEAP and ODAC run on this \
                         project's own environments",
                    ))
                }
            }
            if self.skew_fit.enabled {
                return Err(invalid(
                    "skew_fit.enabled",
                    "Skew-Fit needs the environment's starts, which gymnasium resets choose",
                ));
            }
            if self.actor.start != ActorStart::Training {
                return Err(invalid(
                    "actor.start",
                    "gymnasium resets choose their own starts: leave it \"training\"",
                ));
            }
        }
        if self.env.disco.is_some() {
            if !matches!(self.algorithm.name, AlgorithmName::Sac | AlgorithmName::Td3) {
                return Err(invalid(
                    "algorithm.name",
                    "DisCo's goals are distributions, not states: it runs with \"sac\" (the \
                     thesis) or \"td3\"",
                ));
            }
            if self.skew_fit.enabled {
                return Err(invalid(
                    "skew_fit.enabled",
                    "Skew-Fit proposes states as goals; DisCo's goals are distributions",
                ));
            }
        }
        let (l, r) = (&self.learner, &self.replay);
        let batch = (l.batch_size as u64, "batch rows");
        batch_activations(
            "learner.batch_size",
            batch,
            "algorithm.hidden",
            &self.algorithm.hidden,
        )?;
        match self.algorithm.name {
            AlgorithmName::Odac => batch_activations(
                "learner.batch_size",
                batch,
                "odac.model_hidden",
                &self.odac.model_hidden,
            )?,
            AlgorithmName::Leap => {
                batch_activations(
                    "learner.batch_size",
                    batch,
                    "leap.vae_hidden",
                    &self.leap.vae_hidden,
                )?;
                // The planners score every segment through the TDM networks, and decode
                // every planned subgoal (cem_samples x k for k = 1..=K) through the VAE's.
                let (p, k) = (self.leap.cem_samples as u64, self.leap.subgoals as u64);
                let plans = [
                    (
                        self.leap.planner_columns(),
                        "planner segment columns",
                        "algorithm.hidden",
                        &self.algorithm.hidden,
                    ),
                    (
                        p * k * (k + 1) / 2,
                        "planned subgoals",
                        "leap.vae_hidden",
                        &self.leap.vae_hidden,
                    ),
                ];
                for (rows, rows_are, hidden_field, hidden) in plans {
                    batch_activations("leap.cem_samples", (rows, rows_are), hidden_field, hidden)?;
                }
            }
            _ => {}
        }
        if !r.success_is_terminal && !matches!(self.env.kind, EnvKind::FlatWorld | EnvKind::Box2d) {
            return Err(invalid(
                "replay.success_is_terminal",
                "false is for environments whose episodes run their whole horizon (flat_world, \
                 box_2d); this one ends its episodes at the goal",
            ));
        }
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
        let h = &r.her;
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
    fn a_checkpoint_of_another_environment_is_refused() {
        let u = ExperimentConfig::default();
        let mut s = u.clone();
        s.env.maze = "S".into();
        let written_by = |c: &ExperimentConfig| {
            std::collections::BTreeMap::from([(ENV_METADATA_KEY.to_string(), c.env_toml())])
        };
        assert_eq!(u.check_resumed_env(&written_by(&u)), Ok(()));
        let older = Default::default();
        assert_eq!(
            u.check_resumed_env(&older),
            Ok(()),
            "older checkpoints carry none"
        );
        let err = s.check_resumed_env(&written_by(&u)).unwrap_err();
        assert!(
            err.contains("another environment") && err.contains("\"S\""),
            "{err}"
        );
        // Other sections may change on a resume (a larger budget, another seed), and so
        // may the Python interpreter of a gymnasium run.
        let mut longer = u.clone();
        longer.run.env_steps *= 2;
        assert_eq!(longer.check_resumed_env(&written_by(&u)), Ok(()));
        let gym = |python: &str| {
            ExperimentConfig::from_toml(&format!(
                "[env]\nkind = \"gymnasium\"\nmax_episode_steps = 300\n[env.gymnasium]\n\
                 id = \"PointMaze_UMaze-v3\"\nobs_dim = 4\ngoal_dim = 2\nact_dim = 2\n\
                 success_threshold = 0.45\npython = \"{python}\"\n"
            ))
            .unwrap()
        };
        let (a, b) = (gym("/old/venv/bin/python"), gym("/new/venv/bin/python"));
        assert_eq!(b.check_resumed_env(&written_by(&a)), Ok(()));
        let mut other_id = gym("/old/venv/bin/python");
        other_id.env.gymnasium.as_mut().unwrap().id = "PointMaze_Medium-v3".into();
        assert!(other_id.check_resumed_env(&written_by(&a)).is_err());
    }

    #[test]
    fn a_checkpoint_of_an_edited_maze_file_is_refused() {
        let dir = std::env::temp_dir().join(format!("gcrl-maze-digest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("corridor.toml");
        std::fs::write(&file, "name = \"corridor\"\n").unwrap();
        let mut c = ExperimentConfig::default();
        assert_eq!(c.maze_file_digest(), None, "a built-in maze has no file");
        assert_eq!(c.env_metadata().len(), 1);
        c.env.maze = file.display().to_string();
        let written = c.env_metadata().into_iter().collect();
        assert_eq!(
            c.maze_file_digest().as_deref(),
            Some(format!("{:08x}", crc32fast::hash(b"name = \"corridor\"\n")).as_str())
        );
        assert_eq!(c.check_resumed_env(&written), Ok(()));
        std::fs::write(&file, "name = \"corridor\"\n# widened\n").unwrap();
        let err = c.check_resumed_env(&written).unwrap_err();
        assert!(
            err.contains("corridor.toml") && err.contains("has changed"),
            "{err}"
        );
        // A checkpoint from before the digest key is not checked for it.
        let mut older = written.clone();
        older.remove(MAZE_DIGEST_METADATA_KEY);
        assert_eq!(c.check_resumed_env(&older), Ok(()));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn toml_differences_name_each_changed_key() {
        let a = ExperimentConfig::default();
        let mut b = a.clone();
        b.run.seed = 8;
        b.env.maze = "S".into();
        b.algorithm.hidden = vec![64];
        let d = ExperimentConfig::toml_differences(&a.to_toml(), &b.to_toml()).unwrap();
        assert_eq!(
            d,
            [
                "algorithm.hidden: [256, 256] -> [64]",
                "env.maze: \"U\" -> \"S\"",
                "run.seed: 1 -> 8"
            ]
        );
        assert_eq!(
            ExperimentConfig::toml_differences(&a.to_toml(), &a.to_toml()),
            Ok(vec![])
        );
        let only_ours = ExperimentConfig::toml_differences("[run]\n", "[run]\nseed = 3\n").unwrap();
        assert_eq!(only_ours, ["run.seed: (none) -> 3"]);
        assert!(ExperimentConfig::toml_differences("[run\nseed = ", "").is_err());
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
        let err = ExperimentConfig::from_toml("[env]\nreward = \"dense\"\n").unwrap_err();
        assert!(err.to_string().contains("dense"), "{err}");
        let err = ExperimentConfig::from_toml("[odac]\nmodel = \"flow\"\n").unwrap_err();
        assert!(err.to_string().contains("flow"), "{err}");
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
            ("[sac]\nreward_scale_rate = 0.0\n", "sac.reward_scale_rate"),
            ("[eval]\nfinal_timeout_s = -1.0\n", "eval.final_timeout_s"),
            ("[eval]\nfinal_timeout_s = 1e300\n", "eval.final_timeout_s"),
            (
                "[eval]\nhard_episodes = 0\ntrain_goal_episodes = 0\ngoal_set_episodes = 0\n",
                "eval.hard_episodes",
            ),
            ("[learner]\nlog_every_s = 1e30\n", "learner.log_every_s"),
            (
                "[env]\nmax_episode_steps = 4294967295\n",
                "env.max_episode_steps",
            ),
            (
                "[env]\nmax_episode_steps = 8000\n[replay]\ncapacity = 5000\n",
                "replay.capacity",
            ),
            (
                "[algorithm]\nhidden = [18446744073709551615]\n",
                "algorithm.hidden",
            ),
            ("[algorithm]\nhidden = [256, 8193]\n", "algorithm.hidden"),
            (
                "[env]\nkind = \"flat_world\"\n[env.disco]\nexamples = 4294967295\n",
                "env.disco.examples",
            ),
            ("[env]\nstep_size = 1e-45\n", "env.step_size"),
            (
                "[env]\nkind = \"ant_maze\"\nphysics_dt = 1e-30\n",
                "env.physics_dt",
            ),
            (
                "[learner]\nbatch_size = 1000000\n[replay]\nmin_size_to_sample = 1000000\n\
                 error_buffer = 1e6\n",
                "learner.batch_size",
            ),
            (
                "[algorithm]\nname = \"odac\"\n[odac]\nmodel_hidden = [8192, 8192]\n\
                 [learner]\nbatch_size = 32768\n[replay]\nmin_size_to_sample = 32768\n\
                 error_buffer = 32768.0\n",
                "learner.batch_size",
            ),
            (
                "[algorithm]\nname = \"leap\"\nhidden = [4096, 4096]\n[tdm]\nvector = true\n",
                "leap.cem_samples",
            ),
            (
                "[skew_fit]\nhidden = [8192, 8192]\nbatch_size = 65536\n",
                "skew_fit.batch_size",
            ),
            (
                "[skew_fit]\nrefresh_chunk = 65536\nlikelihood_samples = 100\n",
                "skew_fit.refresh_chunk",
            ),
            (
                "[algorithm]\nhidden = [8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8]\n",
                "algorithm.hidden",
            ),
            (
                "[algorithm]\nhidden = [8192, 8192, 1]\n",
                "algorithm.hidden",
            ),
            ("[leap]\nvae_hidden = [1000000]\n", "leap.vae_hidden"),
            (
                "[odac]\nmodel_hidden = [4096, 4096, 4096, 4096, 4096, 2]\n",
                "odac.model_hidden",
            ),
            ("[odac]\nmodel_hidden = [1000000]\n", "odac.model_hidden"),
            ("[skew_fit]\nhidden = [1000000]\n", "skew_fit.hidden"),
            (
                "[env]\nkind = \"flat_world\"\nflat_world_objects = 5\n",
                "env.flat_world_objects",
            ),
            ("[env]\nflat_world_objects = 1\n", "env.flat_world_objects"),
            (
                "[algorithm]\nname = \"odac\"\n[sac]\nnormalise_rewards = true\n",
                "sac.normalise_rewards",
            ),
            ("[learner]\nbatch_size = 0\n", "learner.batch_size"),
            ("[learner]\nthreads = 0\n", "learner.threads"),
            ("[run]\nrestart_limit = 1000\n", "run.restart_limit"),
            ("[run]\nactors = 100000\n", "run.actors"),
            ("[run]\nrestart_backoff_s = -1.0\n", "run.restart_backoff_s"),
            ("[run]\nname = \"a b\"\n", "run.name"),
            ("[env]\nstep_size = -1.0\n", "env.step_size"),
            ("[env]\nstep_size = 1e30\n", "env.step_size"),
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
            ("[tdm]\nmax_horizon = 0\n", "tdm.max_horizon"),
            ("[tdm]\nreward_scale = 0.0\n", "tdm.reward_scale"),
            ("[leap]\nsubgoals = 0\n", "leap.subgoals"),
            (
                "[leap]\ncem_elite_fraction = 0.0\n",
                "leap.cem_elite_fraction",
            ),
            ("[leap]\nvae_hidden = []\n", "leap.vae_hidden"),
            (
                "[algorithm]\nname = \"leap\"\n[env]\nkind = \"flat_world\"\n",
                "algorithm.name",
            ),
            (
                "[algorithm]\nname = \"leap\"\n[tdm]\nvector = false\n",
                "tdm.vector",
            ),
            (
                "[algorithm]\nname = \"leap\"\n[tdm]\nvector = true\nmax_horizon = 24\n\
                 [leap]\ngoal_horizon = 25\n",
                "leap.goal_horizon",
            ),
            (
                "[leap]\ncem_samples = 100000\nsubgoals = 64\n",
                "leap.cem_samples",
            ),
            ("[leap]\nvae_updates = 100000000\n", "leap.vae_updates"),
            (
                "[leap]\nvae_steps_per_update = 0\n",
                "leap.vae_steps_per_update",
            ),
            ("[odac]\nprior_continue = 1.0\n", "odac.prior_continue"),
            ("[odac]\nmodel_hidden = [0]\n", "odac.model_hidden"),
            ("[odac]\nmodel_lr = 0.0\n", "odac.model_lr"),
            ("[odac]\nmax_log_std = 50.0\n", "odac.max_log_std"),
            ("[odac]\nlaplace_scale = -1.0\n", "odac.laplace_scale"),
            ("[odac]\nfixed_scale = inf\n", "odac.fixed_scale"),
            (
                "[odac]\nreward_scale_rate = 1.5\n",
                "odac.reward_scale_rate",
            ),
            (
                "[actor]\nrandom_action_prob = 1.5\n",
                "actor.random_action_prob",
            ),
            (
                "[actor]\nrepeat_action_prob = 1.0\n",
                "actor.repeat_action_prob",
            ),
            (
                "[env]\nkind = \"box_2d\"\nframe_skip = 2\n",
                "env.frame_skip",
            ),
            ("[env.disco]\n", "env.disco"),
            ("[env]\nkind = \"gymnasium\"\n", "env.gymnasium"),
            (
                "[env]\nkind = \"gymnasium\"\n[env.gymnasium]\nid = \"PointMaze_UMaze-v3\"\n\
                 obs_dim = 4\ngoal_dim = 2\nact_dim = 2\nsuccess_threshold = 0.45\n",
                "env.max_episode_steps",
            ),
            (
                "[env]\nkind = \"gymnasium\"\nmax_episode_steps = 300\n[env.gymnasium]\n\
                 id = \"PointMaze_UMaze-v3\"\nobs_dim = 0\ngoal_dim = 2\nact_dim = 2\n\
                 success_threshold = 0.45\n",
                "env.gymnasium.obs_dim",
            ),
            (
                "[env]\nkind = \"gymnasium\"\nmax_episode_steps = 300\n[env.gymnasium]\n\
                 id = \"PointMaze_UMaze-v3\"\nobs_dim = 4\ngoal_dim = 2\nact_dim = 2\n\
                 success_threshold = 0.45\n[algorithm]\nname = \"ris\"\n",
                "algorithm.name",
            ),
            (
                "[env]\nkind = \"gymnasium\"\nmax_episode_steps = 300\n[env.gymnasium]\n\
                 id = \"PointMaze_UMaze-v3\"\nobs_dim = 4\ngoal_dim = 2\nact_dim = 2\n\
                 success_threshold = 0.45\ngoal = \"state\"\n[algorithm]\nname = \"tdm\"\n",
                "algorithm.name",
            ),
            ("[env]\nflat_world = \"oracle_goal\"\n", "env.flat_world"),
            (
                "[env]\nkind = \"flat_world\"\nflat_world = \"first_object\"\n[env.disco]\n",
                "env.flat_world",
            ),
            (
                "[env]\nkind = \"flat_world\"\nreward = \"distance\"\n[env.disco]\n",
                "env.reward",
            ),
            (
                "[env]\nkind = \"flat_world\"\n[env.disco]\nexamples = 1\n",
                "env.disco.examples",
            ),
            (
                "[env]\nkind = \"flat_world\"\n[env.disco]\nthreshold = 1.0\n",
                "env.disco.threshold",
            ),
            (
                "[env]\nkind = \"flat_world\"\n[env.disco]\nswitch_prob = -0.1\n",
                "env.disco.switch_prob",
            ),
            (
                "[env]\nkind = \"flat_world\"\n[env.disco]\n[algorithm]\nname = \"ris\"\n",
                "algorithm.name",
            ),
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
            (
                "[replay]\nsuccess_is_terminal = false\n",
                "replay.success_is_terminal",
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
    fn hidden_layers_are_bounded_by_their_weights_too() {
        hidden_layers("algorithm.hidden", &[MAX_LAYER_WIDTH, MAX_LAYER_WIDTH]).unwrap();
        hidden_layers("algorithm.hidden", &[1; MAX_HIDDEN_LAYERS]).unwrap();
        // 4096 * 4096 * 4 = the bound exactly; one more unit anywhere exceeds it.
        hidden_layers("algorithm.hidden", &[4096; 5]).unwrap();
        let err =
            hidden_layers("algorithm.hidden", &[4096, 4096, 4096, 4096, 4096, 1]).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("algorithm.hidden") && text.contains("67112960"),
            "{text}"
        );
    }

    #[test]
    fn batch_activations_are_bounded_and_the_error_names_both_fields() {
        // 2^18 rows through 1024 units is the bound exactly; one more row exceeds it.
        batch_activations(
            "learner.batch_size",
            (1 << 18, "batch rows"),
            "odac.model_hidden",
            &[512, 512],
        )
        .unwrap();
        let err = batch_activations(
            "learner.batch_size",
            ((1 << 18) + 1, "batch rows"),
            "odac.model_hidden",
            &[512, 512],
        )
        .unwrap_err();
        assert!(
            matches!(&err, ConfigError::Invalid { field, .. } if *field == "learner.batch_size"),
            "{err}"
        );
        let text = err.to_string();
        assert!(
            text.contains("odac.model_hidden") && text.contains("268436480"),
            "{text}"
        );
        // The error names the network the rows go through.
        for (text, named) in [
            (
                "[algorithm]\nname = \"odac\"\n[odac]\nmodel_hidden = [8192, 8192]\n\
                 [learner]\nbatch_size = 32768\n[replay]\nmin_size_to_sample = 32768\n\
                 error_buffer = 32768.0\n",
                "batch rows through odac.model_hidden",
            ),
            (
                "[algorithm]\nname = \"leap\"\n[tdm]\nvector = true\n\
                 [leap]\nvae_hidden = [8192, 8192]\n",
                "66000 planned subgoals through leap.vae_hidden",
            ),
        ] {
            let err = ExperimentConfig::from_toml(text).unwrap_err().to_string();
            assert!(err.contains(named), "{err}");
        }
        // The defaults of every method that runs a second network on the batches pass.
        for name in ["odac", "leap"] {
            let vector = if name == "leap" {
                "[tdm]\nvector = true\n"
            } else {
                ""
            };
            ExperimentConfig::from_toml(&format!("[algorithm]\nname = \"{name}\"\n{vector}"))
                .unwrap();
        }
    }

    #[test]
    fn leap_pursues_the_goal_with_any_horizon_the_policy_knows() {
        let leap = |h: u32| {
            ExperimentConfig::from_toml(&format!(
                "[algorithm]\nname = \"leap\"\n[tdm]\nvector = true\nmax_horizon = 24\n\
                 [leap]\ngoal_horizon = {h}\n"
            ))
        };
        assert_eq!(leap(24).unwrap().leap.goal_horizon, Some(24));
        assert_eq!(leap(0).unwrap().leap.goal_horizon, Some(0));
        assert!(leap(25).is_err());
        assert_eq!(ExperimentConfig::default().leap.goal_horizon, None);
    }

    #[test]
    fn wrong_types_are_parse_errors() {
        let err = ExperimentConfig::from_toml("[learner]\nbatch_size = \"big\"\n").unwrap_err();
        assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
    }

    #[test]
    fn learner_threads_are_auto_by_default_and_leave_the_other_roles_whole_cores() {
        let parse = |t: &str| ExperimentConfig::from_toml(t).unwrap();
        let default = ExperimentConfig::default();
        assert_eq!(default.learner.threads, Threads::Auto);
        // 1 point-maze actor, the eval actor and the replay server need well under a core.
        assert_eq!(default.learner_threads(2), 2);
        assert_eq!(default.learner_threads(1), 1);
        // Ant actors are heavier: eight of them take whole cores from the learner.
        let ants = parse("[run]\nactors = 8\n[env]\nkind = \"ant_maze\"\nmaze = \"U\"\n");
        assert!(ants.learner_threads(16) < 16 && ants.learner_threads(16) >= 1);
        assert_eq!(ants.learner_threads(2), 1, "at least one thread");
        // An explicit number wins; "auto" round-trips as text.
        let two = parse("[learner]\nthreads = 3\n");
        assert_eq!(
            (two.learner.threads, two.learner_threads(64)),
            (Threads::Count(3), 3)
        );
        assert_eq!(
            parse("[learner]\nthreads = \"auto\"\n").learner.threads,
            Threads::Auto
        );
        assert!(default.to_toml().contains("threads = \"auto\""));
        for bad in ["\"many\"", "-1", "1.5", "true", "5000000000"] {
            let err = ExperimentConfig::from_toml(&format!("[learner]\nthreads = {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(err.contains("\"auto\" or a whole number"), "{bad}: {err}");
            assert!(
                !err.contains("Raw") && !err.contains("untagged"),
                "{bad}: {err}"
            );
        }
    }
}

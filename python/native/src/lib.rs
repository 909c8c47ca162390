//! `gcrl._native`: the project's goal-conditioned environments for Python, one class over
//! `envs::GoalEnv` (`gcrl.make` wraps it as a gymnasium environment), and the actor role
//! with a Python environment (`run_actor`, behind `python -m gcrl.actor`). Vectors cross as
//! lists of floats; the Python side turns them into NumPy arrays. Bad input (an unknown
//! kind, a bad `[env]` table, a wrong-sized or non-finite vector) raises `ValueError`
//! naming it. An `Env` may be used from any Python thread, one call at a time (the
//! environment sits behind a mutex that `&mut self` reaches without locking).

use envs::{EnvRng, GoalEnv, GoalReward, Task};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rand::SeedableRng;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// `values` (`what`, e.g. "the action") as an error naming its first non-finite entry.
fn finite(what: &str, values: &[f32]) -> PyResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(value_error(format!(
            "{what} holds {} at index {i}: every value must be finite",
            values[i]
        ))),
        None => Ok(()),
    }
}

/// One environment instance.
#[pyclass(module = "gcrl._native")]
struct Env {
    env: std::sync::Mutex<Box<dyn GoalEnv>>,
    reward: GoalReward,
    rng: EnvRng,
}

/// The environment behind an `Env`'s mutex, reached through `&mut` (never locked: the
/// mutex is there to make `Env` shareable between Python threads, and PyO3's borrow of
/// `&mut self` keeps the calls one at a time).
fn env_of(env: &mut std::sync::Mutex<Box<dyn GoalEnv>>) -> &mut dyn GoalEnv {
    env.get_mut()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .as_mut()
}

impl Env {
    fn env(&mut self) -> &mut dyn GoalEnv {
        env_of(&mut self.env)
    }
}

#[pymethods]
impl Env {
    /// Builds the environment an `[env]` TOML table describes (the run configs' section,
    /// e.g. `kind = "point_maze"`, `maze = "U"`).
    #[new]
    fn new(env_toml: &str) -> PyResult<Self> {
        let config = config::ExperimentConfig::from_toml(&format!("[env]\n{env_toml}"))
            .map_err(value_error)?;
        let description = envs::describe(&config.env).map_err(value_error)?;
        let env = envs::make(&config.env).map_err(value_error)?;
        Ok(Self {
            env: std::sync::Mutex::new(env),
            reward: description.goal_reward,
            rng: EnvRng::seed_from_u64(0),
        })
    }

    /// (observation, goal, action, max episode steps) sizes.
    fn spec(&mut self) -> (usize, usize, usize, usize) {
        let s = self.env().spec();
        (s.obs_dim, s.goal_dim, s.act_dim, s.max_episode_steps)
    }

    /// Per-coordinate bounds of achievable goals.
    fn goal_bounds(&mut self) -> Vec<(f32, f32)> {
        self.env().goal_bounds().to_vec()
    }

    fn ends_at_success(&mut self) -> bool {
        self.env().ends_at_success()
    }

    /// Seeds the task draws and the environment's own noise.
    fn seed(&mut self, seed: u64) {
        self.rng = EnvRng::seed_from_u64(seed);
        self.env().reseed(seed ^ 0x454e_5653);
    }

    /// A training task (start, goal); `hard`: from the hard test configuration.
    #[pyo3(signature = (hard = false))]
    fn sample_task(&mut self, hard: bool) -> (Vec<f32>, Vec<f32>) {
        let Self { env, rng, .. } = self;
        let env = env_of(env);
        let t = if hard {
            env.sample_hard_task(rng)
        } else {
            env.sample_task(rng)
        };
        (t.start, t.goal)
    }

    fn reset(&mut self, start: Vec<f32>, goal: Vec<f32>) -> PyResult<()> {
        finite("the start", &start)?;
        finite("the goal", &goal)?;
        self.env().reset(&Task { start, goal }).map_err(value_error)
    }

    fn step(&mut self, action: Vec<f32>) -> PyResult<()> {
        let n = self.env().spec().act_dim;
        if action.len() != n {
            return Err(value_error(format!(
                "the action has {} values, expected {n}",
                action.len()
            )));
        }
        finite("the action", &action)?;
        self.env().step(&action);
        Ok(())
    }

    fn observation(&mut self) -> Vec<f32> {
        self.env().observation().to_vec()
    }

    fn achieved_goal(&mut self) -> Vec<f32> {
        self.env().achieved_goal().to_vec()
    }

    fn desired_goal(&mut self) -> Vec<f32> {
        self.env().desired_goal().to_vec()
    }

    fn is_success(&mut self) -> bool {
        self.env().is_success()
    }

    /// The replay server's reward and success for rows of (achieved, desired) goals,
    /// flattened row-major: (rewards, successes).
    fn compute_reward(
        &self,
        achieved: Vec<f32>,
        desired: Vec<f32>,
    ) -> PyResult<(Vec<f32>, Vec<f32>)> {
        let g = self.reward.goal_dim;
        if achieved.len() != desired.len() || !achieved.len().is_multiple_of(g) {
            return Err(value_error(format!(
                "achieved ({}) and desired ({}) goals must be rows of {g} values",
                achieved.len(),
                desired.len()
            )));
        }
        finite("an achieved goal", &achieved)?;
        finite("a desired goal", &desired)?;
        let n = achieved.len() / g;
        let (mut reward, mut success) = (vec![0.0; n], vec![0.0; n]);
        self.reward.compute_reward(&achieved, &desired, &mut reward);
        self.reward.is_success(&achieved, &desired, &mut success);
        Ok((reward, success))
    }
}

/// Reads and validates a run config file as the Rust roles do (every section's types and
/// ranges); raises ValueError with the reason, naming the field.
#[pyfunction]
fn check_config(path: &str) -> PyResult<()> {
    config::ExperimentConfig::from_file(std::path::Path::new(path))
        .map(|_| ())
        .map_err(value_error)
}

mod actor;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_function(wrap_pyfunction!(check_config, m)?)?;
    m.add_function(wrap_pyfunction!(actor::run_actor, m)?)?;
    Ok(())
}

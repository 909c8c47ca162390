//! The actor role with a Python environment: `gcrl.actor` hands a gymnasium environment
//! (through its adapter) to [`run_actor`], which runs the Rust actor's loop unchanged - the
//! policy, the weights, the episode channels, their validation, resend and acknowledgement -
//! and calls back into Python for each reset and step. The GIL is released while the loop
//! runs and taken for each call.

use envs::{EnvDescription, EnvError, EnvRng, GoalEnv, Task};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use rand::{Rng, SeedableRng};

/// What the adapter's `reset(seed)` and `step(action)` return: observation, achieved goal,
/// desired goal and (step) whether gymnasium ended the episode.
type Reset = (Vec<f32>, Vec<f32>, Vec<f32>);
type Step = (Vec<f32>, Vec<f32>, Vec<f32>, bool);

struct PythonEnv {
    adapter: Py<PyAny>,
    description: EnvDescription,
    obs: Vec<f32>,
    achieved: Vec<f32>,
    desired: Vec<f32>,
    done: bool,
    failure: Option<String>,
    rng: EnvRng,
}

impl PythonEnv {
    /// Takes one reset's or step's vectors, checking their sizes against the config.
    fn take(&mut self, obs: Vec<f32>, achieved: Vec<f32>, desired: Vec<f32>) -> Result<(), String> {
        let s = self.description.spec;
        for (what, got, expected) in [
            ("observation", obs.len(), s.obs_dim),
            ("achieved_goal", achieved.len(), s.goal_dim),
            ("desired_goal", desired.len(), s.goal_dim),
        ] {
            if got != expected {
                return Err(format!(
                    "`{what}` has {got} values, the config's [env.gymnasium] says {expected}"
                ));
            }
        }
        if obs
            .iter()
            .chain(&achieved)
            .chain(&desired)
            .any(|v| !v.is_finite())
        {
            return Err("a non-finite observation or goal".into());
        }
        (self.obs, self.achieved, self.desired) = (obs, achieved, desired);
        Ok(())
    }
}

impl GoalEnv for PythonEnv {
    /// Its tasks are gymnasium's own: `sample_task` gives empty ones, and [`GoalEnv::reset`]
    /// lets gymnasium choose.
    fn description(&self) -> &EnvDescription {
        &self.description
    }

    fn sample_hard_task(&self, rng: &mut EnvRng) -> Task {
        self.sample_task(rng)
    }

    /// gymnasium's `reset(seed=...)` chooses the start and the goal; the seeds come from
    /// the actor's generator (through [`GoalEnv::reseed`]).
    fn reset(&mut self, _task: &Task) -> Result<(), EnvError> {
        let seed: u32 = self.rng.random();
        let reset: PyResult<Reset> =
            Python::attach(|py| self.adapter.call_method1(py, "reset", (seed,))?.extract(py));
        let (obs, achieved, desired) = reset.map_err(|e| EnvError::External(e.to_string()))?;
        self.done = false;
        self.take(obs, achieved, desired)
            .map_err(EnvError::External)
    }

    fn step(&mut self, action: &[f32]) {
        if self.failure.is_some() {
            return;
        }
        let step: PyResult<Step> = Python::attach(|py| {
            self.adapter
                .call_method1(py, "step", (action.to_vec(),))?
                .extract(py)
        });
        match step {
            Ok((obs, achieved, desired, done)) => {
                self.done = done;
                if let Err(e) = self.take(obs, achieved, desired) {
                    self.failure = Some(e);
                }
            }
            Err(e) => self.failure = Some(e.to_string()),
        }
    }

    fn terminated(&self) -> bool {
        self.done
    }

    fn failure(&self) -> Option<String> {
        self.failure.clone()
    }

    fn reseed(&mut self, seed: u64) {
        self.rng = EnvRng::seed_from_u64(seed);
    }

    fn observation(&self) -> &[f32] {
        &self.obs
    }

    fn achieved_goal(&self) -> &[f32] {
        &self.achieved
    }

    fn desired_goal(&self) -> &[f32] {
        &self.desired
    }
}

/// Runs the actor role (the `actor` binary's arguments, `argv` without the program name)
/// with the Python `adapter`'s environment, until stopped. Bad arguments or config raise
/// `ValueError`; the role's own failure raises `RuntimeError` with its cause.
#[pyfunction]
pub fn run_actor(py: Python<'_>, argv: Vec<String>, adapter: Py<PyAny>) -> PyResult<()> {
    use clap::Parser;
    let args =
        actor::service::Args::try_parse_from(std::iter::once("gcrl.actor".to_string()).chain(argv))
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let ctx = args
        .role
        .resolve()
        .map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
    let description =
        envs::describe(&ctx.config.env).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let spec = description.spec;
    let env = PythonEnv {
        adapter,
        description,
        obs: vec![0.0; spec.obs_dim],
        achieved: vec![0.0; spec.goal_dim],
        desired: vec![0.0; spec.goal_dim],
        done: false,
        failure: None,
        rng: EnvRng::seed_from_u64(0),
    };
    transport::role::init_logging();
    py.detach(|| actor::service::run(args, Box::new(env)))
        .map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))
}

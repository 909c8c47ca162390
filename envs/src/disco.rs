//! DisCo RL on Flat World (thesis §5.1.3.2 and §5.1.4.2, appendix E.1). Conditional: the
//! task "put every object where the final state s_f has it" splits into one subtask per
//! object, and the policy pursues subtask i through the goal distribution
//! omega_i = h_i(s_f) = (mu_i(s_f), Sigma_i^-1) of eq 5.6, with the reward
//! -1/2 (s - mu)^T Sigma^-1 (s - mu) ([`GoalKind::Distribution`]).
//!
//! Variant implemented:
//!
//! - Subtask i's joint Gaussian over (s, s_f) is fitted (eq 5.5, smoothed as
//!   [`crate::distribution`] says) from K example pairs: s_f uniform in the square, and s
//!   uniform except that object i sits where s_f has it (the thesis' example sets). Every
//!   process fits the same distributions from `examples_seed`.
//! - Training episodes (appendix E.1): with probability `switch_prob` all subtasks in a
//!   random order, H/M steps each, otherwise one drawn subtask for the whole horizon. The
//!   hard test is the thesis' multi-step evaluation: subtasks 0..M in order, H/M steps each;
//!   its score is the number of objects placed within 1 of s_f.
//! - The achieved goal of a state is [s; s_f; i; 0 ...]: the state, then the context the
//!   relabelling needs (the episode's final state and current subtask), padded to omega's
//!   length (achieved and desired goals share one width on the wire). The reward reads only
//!   its state. The replay server rebuilds each sampled transition's goal from this context
//!   ([`DiscoGoals`]), so a goal that changes inside an episode is stored exactly.
//! - Relabelling (thesis §5.1.3.2, Table E.3's 80%): a relabelled goal takes s_f from a
//!   future state (HER's `future` share) or fresh from the environment's final-state
//!   distribution (the `buffer` share: "s_f from the environment"), and a uniformly drawn
//!   subtask, i.e. a random task's covariance; `relabel_mean` and `relabel_covariance`
//!   switch either part off (the ablations of Figure 5.5).
//! - The critic's done flag is by default the success, as for every goal here: the
//!   Mahalanobis distance below 1, i.e. the weighed object within 1 of its place. The
//!   thesis states no termination and the authors' runs have none (multiworld's Flat World
//!   never ends an episode): `replay.success_is_terminal = false` is that variant. The
//!   episodes themselves run their whole horizon either way.
//! - `task = "single"` is Figure 5.4's setting instead: one unconditional distribution
//!   fitted from K states with object 0 at [`flat_world::TARGET`] and the rest uniform
//!   (eq 5.3). It is the same machinery with h(s_f) = s_f and the fitted mean as the
//!   episode's s_f, so relabelling moves the mean to a future or fresh state (the thesis'
//!   "mu <- future state"); the score is 1 when object 0 is within 1 of the target.

use crate::distribution::{
    self, goal_len, ConditionalGoal, DistributionError, GoalDistribution, Smoothing,
};
use crate::flat_world::{self, object_placed, objects_placed, state_dim, FlatWorld, OBJECTS};
use crate::{
    EnvDescription, EnvError, EnvRng, EnvSpec, GoalEnv, GoalKind, GoalReward, Task, TaskSampler,
};
use config::{DiscoConfig, DiscoTask};
use nalgebra::{DMatrix, DVector};
use rand::seq::SliceRandom;
use rand::{Rng, RngCore, SeedableRng};

/// omega's length in the thesis' 4-object world (65): see [`goal_dim`].
pub const GOAL_DIM: usize = goal_dim(OBJECTS);

/// omega's length in a world of `objects` objects: mu, then the precision's upper triangle.
pub const fn goal_dim(objects: usize) -> usize {
    goal_len(state_dim(objects))
}

/// Where the achieved goal of a world whose states are `n` long keeps its context: s_f at
/// `n..2n`, then the subtask index at `2n`.
const fn subtask_at(n: usize) -> usize {
    2 * n
}

/// A task's goal: s_f, then the schedule (0: training draw, 1: the multi-step test).
pub const fn task_goal_len(objects: usize) -> usize {
    state_dim(objects) + 1
}

/// The subtasks' conditionals, as the affine maps mu_i(s_f) = offset_i + gain_i s_f and
/// their packed precisions, and the relabelling switches.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscoGoals {
    /// The world's object count.
    objects: usize,
    subtasks: Vec<Subtask>,
    /// `single`: the fitted mean, which the episodes take as their s_f.
    single_mean: Option<Vec<f32>>,
    relabel_mean: bool,
    relabel_covariance: bool,
}

#[derive(Debug, Clone, PartialEq)]
struct Subtask {
    offset: Vec<f32>,
    /// Row-major n x n, n the state's length.
    gain: Vec<f32>,
    /// The precision's upper triangle, row by row.
    precision: Vec<f32>,
}

impl Subtask {
    /// mu(s_f) = offset + gain s_f with a fixed precision, in f32.
    fn new(offset: DVector<f64>, gain: &DMatrix<f64>, precision: DMatrix<f64>) -> Self {
        let packed = GoalDistribution {
            mean: offset,
            precision,
        }
        .to_goal();
        let n = gain.nrows();
        Self {
            offset: packed[..n].to_vec(),
            gain: (0..n * n).map(|k| gain[(k / n, k % n)] as f32).collect(),
            precision: packed[n..].to_vec(),
        }
    }

    /// Object `i`'s subtask in a world of `objects` objects: the conditional of a joint
    /// fitted from `k` pairs (s, s_f), s_f uniform and s uniform but for object i at its
    /// place in s_f.
    fn object(
        i: usize,
        objects: usize,
        k: u32,
        smoothing: &Smoothing,
        rng: &mut EnvRng,
    ) -> Result<Self, DistributionError> {
        let pairs: Vec<(Vec<f32>, Vec<f32>)> = (0..k)
            .map(|_| {
                let last = flat_world::random_state_of(objects, rng);
                let mut done = flat_world::random_state_of(objects, rng);
                done[2 * i..2 * i + 2].copy_from_slice(&last[2 * i..2 * i + 2]);
                (done, last)
            })
            .collect();
        let fitted = ConditionalGoal::fit(&pairs, smoothing, rng)?;
        let (offset, gain, precision) = fitted.affine();
        Ok(Self::new(offset, gain, precision.clone()))
    }

    /// The single task's distribution in a world of `objects` objects, fitted from `k`
    /// states with object 0 at the target, as h(s_f) = s_f; and its fitted mean (the
    /// episodes' s_f).
    fn single(
        objects: usize,
        k: u32,
        smoothing: &Smoothing,
        rng: &mut EnvRng,
    ) -> Result<(Self, Vec<f32>), DistributionError> {
        let examples: Vec<Vec<f32>> = (0..k)
            .map(|_| {
                let mut s = flat_world::random_state_of(objects, rng);
                s[..2].copy_from_slice(&flat_world::TARGET);
                s
            })
            .collect();
        let fitted = distribution::fit(&examples, smoothing, rng)?;
        let mean = fitted.mean.iter().map(|&v| v as f32).collect();
        let n = state_dim(objects);
        Ok((
            Self::new(
                DVector::zeros(n),
                &DMatrix::identity(n, n),
                fitted.precision,
            ),
            mean,
        ))
    }
}

impl DiscoGoals {
    /// Fits the task's distributions, over a world of `objects` objects, from their
    /// examples.
    pub fn fit(config: &DiscoConfig, objects: usize) -> Result<Self, DistributionError> {
        let smoothing = Smoothing {
            noise_std: config.noise_std,
            max_condition: config.max_condition,
            threshold: config.threshold,
        };
        let mut rng = EnvRng::seed_from_u64(config.examples_seed);
        let (subtasks, single_mean) = match config.task {
            DiscoTask::Single => {
                let (task, mean) = Subtask::single(objects, config.examples, &smoothing, &mut rng)?;
                (vec![task], Some(mean))
            }
            DiscoTask::Subtasks => (
                (0..objects)
                    .map(|i| Subtask::object(i, objects, config.examples, &smoothing, &mut rng))
                    .collect::<Result<_, _>>()?,
                None,
            ),
        };
        Ok(Self {
            objects,
            subtasks,
            single_mean,
            relabel_mean: config.relabel_mean,
            relabel_covariance: config.relabel_covariance,
        })
    }

    /// The subtask an achieved goal records (clamped: the replay server validated the
    /// values as finite, not as indices).
    fn subtask_of(&self, own: &[f32]) -> usize {
        (own[subtask_at(self.state_dim())].max(0.0) as usize).min(self.subtasks.len() - 1)
    }

    /// The length of the world's states.
    fn state_dim(&self) -> usize {
        state_dim(self.objects)
    }

    /// The length of a goal (omega): see [`goal_dim`].
    pub fn goal_dim(&self) -> usize {
        goal_dim(self.objects)
    }

    pub fn subtasks(&self) -> usize {
        self.subtasks.len()
    }

    /// omega = h_i(s_f) into `out` ([`Self::goal_dim`] values).
    pub fn goal(&self, subtask: usize, final_state: &[f32], out: &mut [f32]) {
        let t = &self.subtasks[subtask];
        let n = self.state_dim();
        for (r, mu) in out[..n].iter_mut().enumerate() {
            let row = &t.gain[r * n..(r + 1) * n];
            *mu = t.offset[r] + row.iter().zip(final_state).map(|(g, f)| g * f).sum::<f32>();
        }
        out[n..].copy_from_slice(&t.precision);
    }

    /// The goal the episode pursued at the state whose achieved goal is `own`.
    pub fn original(&self, own: &[f32], out: &mut [f32]) {
        let n = self.state_dim();
        self.goal(self.subtask_of(own), &own[n..subtask_at(n)], out);
    }

    /// A relabelled goal for the state whose achieved goal is `own`: s_f from `source`
    /// (another state's achieved goal), or fresh from the environment where `source` is
    /// `None`, and a uniformly drawn subtask, each as the switches allow.
    pub fn relabelled(
        &self,
        own: &[f32],
        source: Option<&[f32]>,
        rng: &mut dyn RngCore,
        out: &mut [f32],
    ) {
        let subtask = if self.relabel_covariance {
            rng.random_range(0..self.subtasks.len())
        } else {
            self.subtask_of(own)
        };
        let n = self.state_dim();
        let fresh;
        let final_state = if !self.relabel_mean {
            &own[n..subtask_at(n)]
        } else if let Some(s) = source {
            &s[..n]
        } else {
            let mut fresh_rng = EnvRng::seed_from_u64(rng.next_u64());
            fresh = flat_world::random_state_of(self.objects, &mut fresh_rng);
            &fresh[..]
        };
        self.goal(subtask, final_state, out);
    }
}

/// The replay server's goal rebuilder for a run whose `[env]` has DisCo goals.
pub fn goals_for(config: &config::EnvConfig) -> Result<Option<DiscoGoals>, EnvError> {
    let objects = config.flat_world_objects as usize;
    config
        .disco
        .as_ref()
        .map(|disco| DiscoGoals::fit(disco, objects))
        .transpose()
        .map_err(EnvError::Distribution)
}

/// The description of DisCo's Flat World of `objects` objects.
pub fn describe(max_episode_steps: Option<u32>, objects: usize) -> EnvDescription {
    let inner = flat_world::describe(
        max_episode_steps,
        config::FlatWorldTask::AllObjects,
        objects,
    );
    let goal_dim = goal_dim(objects);
    let mut bounds = inner.goal_bounds.clone();
    bounds.resize(goal_dim, (-1.0, 1.0));
    EnvDescription {
        spec: EnvSpec {
            goal_dim,
            ..inner.spec
        },
        goal_reward: GoalReward {
            goals: GoalKind::Distribution {
                state_dim: state_dim(objects),
            },
            ..GoalReward::xy(goal_dim, flat_world::SUCCESS_RADIUS)
        },
        goal_bounds: bounds,
        tasks: TaskSampler::Disco { objects },
    }
}

/// A training task: everything uniform, and the final state s_f uniform (Table E.1).
pub(crate) fn task(objects: usize, rng: &mut EnvRng) -> Task {
    let Task { start, mut goal } =
        flat_world::task(config::FlatWorldTask::AllObjects, objects, rng);
    goal.push(0.0);
    Task { start, goal }
}

/// Flat World whose goals are the subtasks' distributions.
pub struct DiscoFlatWorld {
    description: EnvDescription,
    world: FlatWorld,
    goals: DiscoGoals,
    switch_prob: f32,
    /// The subtasks of this episode, in order, each for `segment` steps.
    schedule: Vec<usize>,
    segment: usize,
    steps: usize,
    horizon: usize,
    /// Per subtask, whether it was done when its segment ended (`None` before).
    at_segment_end: Vec<Option<bool>>,
    final_state: Vec<f32>,
    omega: Vec<f32>,
    achieved: Vec<f32>,
    rng: EnvRng,
}

impl DiscoFlatWorld {
    /// A world of `objects` objects (1 to 4: the config checks it).
    pub fn new(
        max_episode_steps: Option<u32>,
        config: &DiscoConfig,
        objects: usize,
    ) -> Result<Self, EnvError> {
        let goals = DiscoGoals::fit(config, objects).map_err(EnvError::Distribution)?;
        Ok(Self {
            description: describe(max_episode_steps, objects),
            world: FlatWorld::new(
                max_episode_steps,
                config::FlatWorldTask::AllObjects,
                objects,
            ),
            switch_prob: config.switch_prob,
            schedule: vec![0],
            segment: 1,
            steps: 0,
            horizon: 1,
            at_segment_end: Vec::new(),
            final_state: vec![0.0; state_dim(objects)],
            omega: vec![0.0; goals.goal_dim()],
            achieved: vec![0.0; goals.goal_dim()],
            rng: EnvRng::seed_from_u64(0),
            goals,
        })
    }

    /// The single task (one distribution, no subtasks) rather than the conditional one.
    fn is_single(&self) -> bool {
        self.goals.single_mean.is_some()
    }

    /// The subtask being pursued now.
    pub fn subtask(&self) -> usize {
        self.schedule[(self.steps / self.segment).min(self.schedule.len() - 1)]
    }

    fn refresh(&mut self) {
        let i = self.subtask();
        self.goals.goal(i, &self.final_state, &mut self.omega);
        let s = self.world.observation();
        let n = s.len();
        self.achieved[..n].copy_from_slice(s);
        self.achieved[n..subtask_at(n)].copy_from_slice(&self.final_state);
        self.achieved[subtask_at(n)] = i as f32;
    }
}

impl GoalEnv for DiscoFlatWorld {
    fn description(&self) -> &EnvDescription {
        &self.description
    }

    fn sample_hard_task(&self, rng: &mut EnvRng) -> Task {
        let mut t = task(self.goals.objects, rng);
        *t.goal
            .last_mut()
            .expect("a task goal ends with its schedule") = 1.0;
        t
    }

    fn reset(&mut self, task: &Task) -> Result<(), EnvError> {
        let expected = task_goal_len(self.goals.objects);
        if task.goal.len() != expected {
            return Err(EnvError::Shape {
                what: "DisCo task goal (final state, then the schedule)",
                got: task.goal.len(),
                expected,
            });
        }
        let (last, schedule) = task.goal.split_at(self.goals.state_dim());
        self.world.reset(&Task {
            start: task.start.clone(),
            goal: last.to_vec(),
        })?;
        match &self.goals.single_mean {
            Some(mean) => self.final_state.copy_from_slice(mean),
            None => self.final_state.copy_from_slice(last),
        }
        self.horizon = self.world.spec().max_episode_steps;
        let all: Vec<usize> = (0..self.goals.subtasks()).collect();
        self.schedule = match schedule[0] {
            1.0 => all,
            0.0 => {
                if self.rng.random::<f32>() < self.switch_prob {
                    let mut order = all;
                    order.shuffle(&mut self.rng);
                    order
                } else {
                    vec![self.rng.random_range(0..self.goals.subtasks())]
                }
            }
            _ => {
                return Err(EnvError::Invalid(
                    "DisCo schedule: the task goal's last value must be 0 or 1",
                ))
            }
        };
        self.segment = self.horizon.div_ceil(self.schedule.len()).max(1);
        self.steps = 0;
        self.at_segment_end = vec![None; self.goals.subtasks()];
        self.refresh();
        Ok(())
    }

    fn step(&mut self, action: &[f32]) {
        self.world.step(action);
        // Segment k (of the step just taken) ends after k + 1 segments or at the horizon.
        let k = self.steps / self.segment;
        self.steps += 1;
        if self.steps == ((k + 1) * self.segment).min(self.horizon) && !self.is_single() {
            if let Some(&i) = self.schedule.get(k) {
                let placed = object_placed(self.world.observation(), &self.final_state, i);
                self.at_segment_end[i] = Some(placed);
            }
        }
        self.refresh();
    }

    fn ends_at_success(&self) -> bool {
        false
    }

    fn reseed(&mut self, seed: u64) {
        self.rng = EnvRng::seed_from_u64(seed);
    }

    fn observation(&self) -> &[f32] {
        self.world.observation()
    }

    fn achieved_goal(&self) -> &[f32] {
        &self.achieved
    }

    fn desired_goal(&self) -> &[f32] {
        &self.omega
    }

    /// The whole task: every object at its place in s_f (`single`: object 0 at the target).
    fn is_success(&self) -> bool {
        let whole = if self.is_single() {
            1
        } else {
            self.goals.objects
        };
        self.score() == Some(whole as f32)
    }

    /// Object i within 1 of its place in s_f, per subtask i (`subtasks` only: the single
    /// task has none beyond its success).
    fn subtask_success(&self) -> Vec<bool> {
        if self.is_single() {
            return Vec::new();
        }
        let s = self.world.observation();
        (0..self.goals.objects)
            .map(|i| object_placed(s, &self.final_state, i))
            .collect()
    }

    /// Object i within 1 of its place in s_f when subtask i's segment ended (`subtasks`
    /// only, once every subtask's segment has ended: the multi-step test's schedule).
    fn segment_success(&self) -> Vec<bool> {
        self.at_segment_end
            .iter()
            .copied()
            .collect::<Option<_>>()
            .unwrap_or_default()
    }

    fn score(&self) -> Option<f32> {
        let s = self.world.observation();
        Some(if self.is_single() {
            flat_world::first_object_placed(s) as u8 as f32
        } else {
            objects_placed(s, &self.final_state) as f32
        })
    }
}

#[cfg(test)]
mod tests;

//! The actor's rollout logic, independent of any transport (the binary ships its episodes).

pub mod leap;
pub mod service;

use anyhow::{Context, Result};
use config::{ActionHead, ActorPolicy, ActorStart, ExperimentConfig};
use envs::{EnvRng, EnvSpec, GoalEnv, Task};
use nets::{Policy, PolicyHead};
use rand::{Rng, SeedableRng};
use wire::layout::{EpisodeLayout, EpisodeView};

/// The policy the configured method's actors run, with fresh parameters (the learner's
/// weights replace them).
pub fn new_policy(config: &ExperimentConfig, spec: &EnvSpec, rng: &mut EnvRng) -> Policy {
    let ActorPolicy {
        head, max_horizon, ..
    } = config.actor_policy();
    let head = match head {
        ActionHead::TanhGaussian => PolicyHead::TanhGaussian,
        ActionHead::Deterministic { exploration_noise } => PolicyHead::Deterministic {
            noise_std: exploration_noise,
        },
    };
    let (o, g, a, hidden) = (
        spec.obs_dim,
        spec.goal_dim,
        spec.act_dim,
        &config.algorithm.hidden,
    );
    Policy::with_horizon(o, g, a, hidden, head, max_horizon, rng)
}

/// One episode's data, laid out as the episode payload.
pub struct Episode {
    pub observations: Vec<f32>,
    pub achieved: Vec<f32>,
    pub actions: Vec<f32>,
    pub goal: Vec<f32>,
    pub success: bool,
    pub final_distance: f32,
    /// The environment's own task score at the end ([`GoalEnv::score`]; NaN where none).
    pub score: f32,
    /// Each subtask's success at the end ([`GoalEnv::subtask_success`]; empty where none).
    pub subtask_success: Vec<bool>,
    /// Each subtask's success when its segment ended ([`GoalEnv::segment_success`]).
    pub segment_success: Vec<bool>,
}

impl Episode {
    /// The episode's shape, as its message header states it.
    pub fn layout(&self, spec: &EnvSpec) -> EpisodeLayout {
        spec.episode_layout((self.actions.len() / spec.act_dim) as u32)
    }

    /// The episode as the replay server stores it.
    pub fn view(&self) -> EpisodeView<'_> {
        EpisodeView {
            observations: &self.observations,
            achieved_goals: &self.achieved,
            actions: &self.actions,
            desired_goal: &self.goal,
        }
    }
}

/// How a training episode chooses its actions.
pub enum Behaviour<'a> {
    /// Uniform in [-1, 1] per dimension (the run's first `actor.random_steps` steps).
    Random,
    /// The actor's copy of the policy: sampled, or tanh of its mean when `deterministic`;
    /// each step's action is uniform instead with probability `random_action_prob`, and
    /// then the previous step's with probability `repeat_action_prob`.
    Policy {
        policy: &'a mut Policy,
        deterministic: bool,
        random_action_prob: f32,
        repeat_action_prob: f32,
    },
}

impl<'a> Behaviour<'a> {
    /// The policy, acting as `[actor]` says (after its random steps).
    pub fn configured(policy: &'a mut Policy, actor: &config::ActorConfig) -> Self {
        Behaviour::Policy {
            policy,
            deterministic: actor.deterministic,
            random_action_prob: actor.random_action_prob,
            repeat_action_prob: actor.repeat_action_prob,
        }
    }
}

/// A task of the training distribution, its start chosen by `actor.start`.
pub fn training_task(env: &dyn GoalEnv, start: ActorStart, rng: &mut EnvRng) -> Task {
    match start {
        ActorStart::Training => env.sample_task(rng),
        ActorStart::HardTest => {
            let start = env.sample_hard_task(rng).start;
            Task {
                start,
                ..env.sample_task(rng)
            }
        }
    }
}

/// Runs one training episode of `task`; its action noise comes from a generator seeded by
/// one draw of `rng`, so `rng` advances by the same amount whatever the episode's length.
pub fn run_training_episode(
    env: &mut dyn GoalEnv,
    task: &Task,
    behaviour: Behaviour,
    rng: &mut EnvRng,
) -> Result<Episode> {
    let mut noise = EnvRng::seed_from_u64(rng.random());
    match behaviour {
        Behaviour::Random => run_episode(env, task, |_, _, _, action| {
            for a in action.iter_mut() {
                *a = noise.random_range(-1.0..=1.0);
            }
        }),
        Behaviour::Policy {
            policy,
            deterministic,
            random_action_prob,
            repeat_action_prob,
        } => run_episode(env, task, |step, obs, goal, action| {
            // No draws at probability 0, so runs without them keep their streams.
            // `action` still holds the previous step's action.
            if step > 0 && repeat_action_prob > 0.0 && noise.random::<f32>() < repeat_action_prob {
                return;
            }
            if random_action_prob > 0.0 && noise.random::<f32>() < random_action_prob {
                action
                    .iter_mut()
                    .for_each(|a| *a = noise.random_range(-1.0..=1.0));
            } else {
                policy.act(obs, goal, step, deterministic, &mut noise, action)
            }
        }),
    }
}

/// Runs one episode of `task`, choosing actions with `choose(step, obs, goal, action)`; it
/// ends after the environment's horizon, or at success where the environment ends there.
/// Its success is whether it ended at the goal (within the radius).
pub fn run_episode(
    env: &mut dyn GoalEnv,
    task: &Task,
    mut choose: impl FnMut(usize, &[f32], &[f32], &mut [f32]),
) -> Result<Episode> {
    env.reset(task).context("resetting the environment")?;
    let spec = env.spec();
    let mut ep = Episode {
        observations: env.observation().to_vec(),
        achieved: env.achieved_goal().to_vec(),
        actions: Vec::with_capacity(spec.max_episode_steps * spec.act_dim),
        goal: env.desired_goal().to_vec(),
        success: false,
        final_distance: 0.0,
        score: f32::NAN,
        subtask_success: Vec::new(),
        segment_success: Vec::new(),
    };
    let mut action = vec![0.0; spec.act_dim];
    for step in 0..spec.max_episode_steps {
        choose(step, env.observation(), env.desired_goal(), &mut action);
        env.step(&action);
        ep.actions.extend_from_slice(&action);
        ep.observations.extend_from_slice(env.observation());
        ep.achieved.extend_from_slice(env.achieved_goal());
        if let Some(e) = env.failure() {
            anyhow::bail!("the environment failed at step {step}: {e}");
        }
        if env.terminated() || (env.ends_at_success() && env.is_success()) {
            break;
        }
    }
    ep.success = env.is_success();
    ep.final_distance = env
        .goal_reward()
        .distance(env.achieved_goal(), env.desired_goal());
    ep.score = env.score().unwrap_or(f32::NAN);
    ep.subtask_success = env.subtask_success();
    ep.segment_success = env.segment_success();
    Ok(ep)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env() -> Box<dyn GoalEnv> {
        envs::make(&config::EnvConfig::default()).unwrap()
    }

    #[test]
    fn training_episodes_are_reproducible_and_random_actions_stay_in_range() {
        let mut env = env();
        let spec = env.spec();
        let mut rng = EnvRng::seed_from_u64(3);
        let task = training_task(env.as_ref(), ActorStart::Training, &mut rng);
        let mut again = rng.clone();
        let a = run_training_episode(env.as_mut(), &task, Behaviour::Random, &mut rng).unwrap();
        let b = run_training_episode(env.as_mut(), &task, Behaviour::Random, &mut again).unwrap();
        assert_eq!(a.actions, b.actions);
        assert_eq!(a.observations, b.observations);
        assert!(a.actions.iter().all(|x| (-1.0..=1.0).contains(x)));
        // One draw per episode, whatever its length: both generators are at the same place.
        assert_eq!(rng.get_word_pos(), again.get_word_pos());
        let layout = a.layout(&spec);
        assert_eq!(layout.len as usize * spec.act_dim, a.actions.len());
        let payload_len = a.observations.len() + a.achieved.len() + a.actions.len() + a.goal.len();
        assert_eq!(layout.payload_len(), payload_len);
        assert_eq!(a.view().desired_goal, task.goal.as_slice());
    }

    #[test]
    fn a_policy_episode_depends_on_the_generator_unless_deterministic() {
        let mut env = env();
        let spec = env.spec();
        let mut policy = Policy::new(
            spec.obs_dim,
            spec.goal_dim,
            spec.act_dim,
            &[16],
            &mut EnvRng::seed_from_u64(1),
        );
        let task = training_task(
            env.as_ref(),
            ActorStart::HardTest,
            &mut EnvRng::seed_from_u64(2),
        );
        let mut run_repeating = |policy: &mut Policy, seed: u64, det: bool, p: f32, repeat: f32| {
            let behaviour = Behaviour::Policy {
                policy,
                deterministic: det,
                random_action_prob: p,
                repeat_action_prob: repeat,
            };
            run_training_episode(
                env.as_mut(),
                &task,
                behaviour,
                &mut EnvRng::seed_from_u64(seed),
            )
            .unwrap()
            .actions
        };
        let mut run_with = |policy: &mut Policy, seed: u64, det: bool, p: f32| {
            run_repeating(policy, seed, det, p, 0.0)
        };
        let p = &mut policy;
        assert_ne!(run_with(p, 1, false, 0.0), run_with(p, 2, false, 0.0));
        assert_eq!(run_with(p, 1, true, 0.0), run_with(p, 2, true, 0.0));
        // With all weights 0 the deterministic policy's action is exactly 0: random actions
        // replace it on about the stated fraction of steps.
        policy.load_flat(&vec![0.0; policy.param_count()]).unwrap();
        let mixed = run_with(&mut policy, 3, true, 0.3);
        let n = mixed.len() / 2;
        let replaced = mixed.chunks(2).filter(|a| a != &[0.0, 0.0]).count();
        let fraction = replaced as f32 / n as f32;
        assert!(
            n >= 50 && (0.2..0.4).contains(&fraction),
            "{replaced} of {n}"
        );
        // All random, each step repeating the previous action with probability 0.5.
        let repeating = run_repeating(&mut policy, 4, true, 1.0, 0.5);
        let steps: Vec<&[f32]> = repeating.chunks(2).collect();
        let repeats = steps.windows(2).filter(|w| w[0] == w[1]).count();
        let fraction = repeats as f32 / (steps.len() - 1) as f32;
        assert!(
            (0.35..0.65).contains(&fraction),
            "{repeats} of {}",
            steps.len()
        );
        assert!(mixed.iter().all(|a| (-1.0..=1.0).contains(a)));
    }
}

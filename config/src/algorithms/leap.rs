//! `[leap]`: latent embeddings for abstracted planning (Nasiriany, Pong, Lin & Levine,
//! NeurIPS 2019; thesis §4.2): TDM (`[tdm]`, `[td3]`) trained as usual, a state VAE trained
//! by the learner during its first `vae_updates` updates (`vae_steps_per_update` steps each,
//! on the environment's goals or the replay's states) and then frozen, and a planner in the
//! evaluation actor that chooses `subgoals` latent subgoals by the cross-entropy method and
//! follows each for one TDM horizon (`tdm.max_horizon + 1` steps).

use crate::{all_positive, invalid, ConfigError};
use serde::{Deserialize, Serialize};

/// The most segment columns the evaluation actor's planners may hold (about 1 GB).
pub const MAX_PLANNER_COLUMNS: u64 = 20_000_000;

/// The most `leap.vae_updates`: 2^24, exact as the f32 scalar a checkpoint keeps the count
/// left in.
pub const MAX_VAE_UPDATES: u64 = 1 << 24;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LeapConfig {
    /// K, the subgoals of an episode's first plan; each replan at a segment's end plans one
    /// fewer (the RIS paper's Table 2: 11 for the mazes, 3 for manipulation).
    pub subgoals: u32,
    /// Weight of the latents' prior log-density in the plan's cost (thesis appendix
    /// D.2.1.3 and the RIS paper's re-implementation: 0.1 for navigation).
    pub lambda: f32,
    /// CEM population, iterations and elite fraction (thesis appendix D.2.3.2).
    pub cem_samples: u32,
    pub cem_iterations: u32,
    pub cem_elite_fraction: f32,
    /// Std of the CEM's first distribution N(0, std^2 I) over the latents (LEAP's code).
    pub cem_initial_std: f32,
    /// The state VAE: the RIS paper's ant VAE, an MLP [64, 128, 64] with 8 latents and an
    /// MSE reconstruction (a fixed-variance Gaussian decoder of std `vae_decoder_std`).
    pub vae_hidden: Vec<usize>,
    pub vae_latent: u32,
    pub vae_beta: f32,
    pub vae_decoder_std: f32,
    pub vae_lr: f32,
    /// The learner trains the VAE on the states of its first this many batches, then
    /// freezes it ("pretrained" in the RIS paper).
    pub vae_updates: u64,
    /// VAE steps during each of those updates. Measured on the point U-maze (`leap_probe`
    /// with `LEAP_PROBE_VAE`, a VAE of these shapes trained on uniform free-space states):
    /// after 10k steps 68% of the decoded prior samples lay in free space, after 50k 94%,
    /// after 200k 96%; the planner's subgoals followed (with one trained critic, 250 x 10
    /// CEM: 64, 100 and 104 of 110 in free space). The default gives 200k steps within the
    /// first 10k updates.
    pub vae_steps_per_update: u32,
    /// What the VAE trains on (see [`VaeData`]).
    pub vae_data: VaeData,
    /// How many subgoals the evaluation plans for each goal of the maze's increasing-horizon
    /// set (see [`GoalSetSubgoals`]).
    pub goal_set_subgoals: GoalSetSubgoals,
    /// Also replan the subgoals still ahead (the pursued one included, same horizons) every
    /// this many steps within a segment; 0 replans only at a segment's end, as the thesis'
    /// Algorithm 5 and LEAP's code by default (its `replan_freq`: -1). Measured on the point
    /// omega-maze (`bench/leap_acting.sh`): every 10 steps, 164 of 480 hard episodes over 24
    /// checkpoints reached the goal against 168 with 0, and on 24 fresh ones 151 against
    /// 124, at 4x the planning.
    pub replan_every: u32,
    /// The horizon the last segment, the one that pursues the goal itself, counts down from
    /// (and wraps back to while steps remain); at most `tdm.max_horizon`, which it is when
    /// unset (the thesis' acting, pi(s, g, T) counting down and wrapping to tau_max).
    /// Measured on the point omega-maze (`bench/leap_acting.sh`, 24 checkpoints, 20 hard
    /// tasks each): 8 instead of 36 reached the goal in 217 of 480 episodes against 168,
    /// and on 24 fresh checkpoints in 185 against 124 (4: 204).
    pub goal_horizon: Option<u32>,
}

/// The subgoals LEAP plans for the goals of an increasing-horizon set (RIS Figure 7).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum GoalSetSubgoals {
    /// Scaled to the goal's distance: K_i = ceil(K L_i / L_hard), clamped to 1..=K, with L
    /// the shortest free path from the hard test's start to goal i and to the hard test's
    /// goal. The RIS paper "adapted the number of subgoals according to the difficulty of
    /// each configuration" for Figure 7 without saying how; the path length is that
    /// difficulty here.
    #[default]
    ByPathLength,
    /// K for every goal, as for the hard test.
    Fixed,
}

/// The states LEAP's VAE is trained on.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum VaeData {
    /// Every step a fresh batch of the environment's training goals (on the point mazes
    /// uniform over the free space), as LEAP's code pre-trains its state VAE on goals set
    /// uniformly over the maze (its "oracle" dataset). Measured on the point U-maze, with the
    /// same trained TDM networks: planned hard-test success 10/10 and 103 of 110 first-plan
    /// subgoals in free space, against 1/10 and 84 of 110 with `replay`.
    #[default]
    Goals,
    /// The states of the update's replay batch: the states the agent visited, which on the
    /// mazes crowd along the walls it slides on.
    Replay,
}

impl Default for LeapConfig {
    fn default() -> Self {
        Self {
            subgoals: 11,
            lambda: 0.1,
            cem_samples: 1000,
            cem_iterations: 15,
            cem_elite_fraction: 0.05,
            cem_initial_std: 1.5,
            vae_hidden: vec![64, 128, 64],
            vae_latent: 8,
            vae_beta: 1.0,
            vae_decoder_std: 0.15,
            vae_lr: 1e-3,
            vae_updates: 10_000,
            vae_steps_per_update: 20,
            vae_data: VaeData::Goals,
            goal_set_subgoals: GoalSetSubgoals::ByPathLength,
            replan_every: 0,
            goal_horizon: None,
        }
    }
}

impl LeapConfig {
    /// Segment columns the evaluation actor's planners hold together: the planner for k
    /// subgoals scores `cem_samples` plans of k + 1 segments, for k = 1..=K.
    pub fn planner_columns(&self) -> u64 {
        let (p, k) = (self.cem_samples as u64, self.subgoals as u64);
        p * (k + 1) * (k + 2) / 2
    }

    /// Checks every range of this section; errors name the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=64).contains(&self.subgoals) {
            return Err(invalid("leap.subgoals", "must lie in 1..=64"));
        }
        if !(1..=100_000).contains(&self.cem_samples) {
            return Err(invalid("leap.cem_samples", "must lie in 1..=100000"));
        }
        if self.planner_columns() > MAX_PLANNER_COLUMNS {
            return Err(invalid(
                "leap.cem_samples",
                format!(
                    "cem_samples x (subgoals + 1)(subgoals + 2) / 2 = {} segment columns \
                     exceeds {MAX_PLANNER_COLUMNS}: use fewer samples or subgoals",
                    self.planner_columns()
                ),
            ));
        }
        if self.vae_updates > MAX_VAE_UPDATES {
            return Err(invalid(
                "leap.vae_updates",
                format!("must be at most 2^24 ({MAX_VAE_UPDATES})"),
            ));
        }
        if !(1..=1000).contains(&self.vae_steps_per_update) {
            return Err(invalid("leap.vae_steps_per_update", "must lie in 1..=1000"));
        }
        if !(1..=1000).contains(&self.cem_iterations) {
            return Err(invalid("leap.cem_iterations", "must lie in 1..=1000"));
        }
        let f = self.cem_elite_fraction;
        if !(f.is_finite() && f > 0.0 && f <= 1.0) {
            return Err(invalid("leap.cem_elite_fraction", "must lie in (0, 1]"));
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return Err(invalid("leap.lambda", "must be a finite number >= 0"));
        }
        crate::hidden_layers("leap.vae_hidden", &self.vae_hidden)?;
        if !(1..=256).contains(&self.vae_latent) {
            return Err(invalid("leap.vae_latent", "must lie in 1..=256"));
        }
        all_positive(&[
            ("leap.cem_initial_std", self.cem_initial_std),
            ("leap.vae_beta", self.vae_beta),
            ("leap.vae_decoder_std", self.vae_decoder_std),
            ("leap.vae_lr", self.vae_lr),
        ])
    }
}

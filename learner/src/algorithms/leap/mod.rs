//! LEAP, the learner's half (Nasiriany, Pong, Lin & Levine, NeurIPS 2019; thesis §4.2):
//! TDM exactly as `algorithms::tdm` trains it, plus the state VAE the planner searches in.
//! The RIS paper pre-trains that VAE and freezes it; here the learner trains it during its
//! first `leap.vae_updates` updates and then freezes it:
//!
//!   every update:            TDM's critic, actor and target steps on the batch
//!   first vae_updates ones:  vae_steps_per_update beta-VAE steps (MSE decoder), each on
//!                            B fresh training goals of the environment (`vae_data =
//!                            "goals"`, as LEAP's code pre-trains on goals spread over the
//!                            maze) or on the batch's states s (`"replay"`)
//!
//! The actors receive the TDM policy, then the planner's networks: the critic f_1 and the
//! decoder mean psi (`actor::leap` plans with them; training actors act with the policy
//! alone, as TDM's do).

use super::tdm::Tdm;
use super::{ActorParams, Algorithm, AlgorithmError, EnvDims, Scalars};
use config::algorithms::BatchSpec;
use config::{ExperimentConfig, VaeData};
use envs::GoalEnv;
use nets::checkpoint::{CheckpointError, Tensors};
use nets::{Vae, VaeTrainer};
use rand::SeedableRng;
use wire::layout::BatchView;

type Rng = rand_chacha::ChaCha8Rng;

/// The registry's constructor.
pub fn build(
    config: &ExperimentConfig,
    dims: EnvDims,
    seed: u64,
) -> Result<Box<dyn Algorithm>, AlgorithmError> {
    Ok(Box::new(Leap::new(config, dims, seed)?))
}

const SCALARS: &[&str] = &[
    "critic_loss",
    "actor_loss",
    "q_mean",
    "terminal_fraction",
    "vae_loss",
];

pub struct Leap {
    pub tdm: Tdm,
    pub vae: VaeTrainer,
    /// Updates that still train the VAE; 0: frozen.
    vae_updates_left: u64,
    vae_steps_per_update: u32,
    /// The environment whose training goals the VAE trains on (`vae_data = "goals"`).
    goals: Option<Box<dyn GoalEnv>>,
    /// The last VAE loss (reported as it was once the VAE is frozen; NaN before its first
    /// step).
    last_vae_loss: f32,
    rng: Rng,
}

impl Leap {
    pub fn new(
        config: &ExperimentConfig,
        dims: EnvDims,
        seed: u64,
    ) -> Result<Self, AlgorithmError> {
        let l = &config.leap;
        let tdm = Tdm::new(
            config.tdm.clone(),
            config.td3.clone(),
            dims,
            &config.algorithm.hidden,
            seed,
        );
        let mut rng = Rng::seed_from_u64(seed ^ 0x0056_4145);
        // The posterior variance floor of the rlkit VAE (1e-3), as Skew-Fit's.
        let vae = Vae::new(
            dims.obs,
            &l.vae_hidden,
            l.vae_latent as usize,
            l.vae_beta,
            l.vae_decoder_std,
            1e-3,
            &mut rng,
        );
        let batch = config.learner.batch_size as usize;
        let goals = match l.vae_data {
            VaeData::Goals => Some(envs::make(&config.env).map_err(AlgorithmError::Env)?),
            VaeData::Replay => None,
        };
        Ok(Self {
            tdm,
            // One thread: split over two, its batch-128 steps on [64, 128, 64] ran 3-7x
            // slower (0.41 ms against 1.3-3.1 ms a step, this 2-core Xeon with a second run
            // beside it), the halves too small to pay for the fork-join.
            vae: VaeTrainer::with_threads(vae, batch, l.vae_lr, 1),
            vae_updates_left: l.vae_updates,
            vae_steps_per_update: l.vae_steps_per_update,
            goals,
            last_vae_loss: f32::NAN,
            rng,
        })
    }

    /// Whether the VAE is frozen.
    pub fn vae_frozen(&self) -> bool {
        self.vae_updates_left == 0
    }
}

impl Algorithm for Leap {
    fn batch_spec(&self) -> BatchSpec {
        self.tdm.batch_spec()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn update(&mut self, batch: &BatchView) -> Scalars {
        let tdm = self.tdm.update(batch);
        if self.vae_updates_left > 0 {
            // The learner checked the batch against the run's layout: B = learner.batch_size.
            assert_eq!(batch.reward.len(), self.vae.batch(), "batch size");
            for _ in 0..self.vae_steps_per_update {
                let states = self.vae.input_mut().as_mut_slice();
                match &self.goals {
                    Some(env) => {
                        for s in states.chunks_exact_mut(env.spec().goal_dim) {
                            s.copy_from_slice(&env.sample_task(&mut self.rng).goal);
                        }
                    }
                    None => states.copy_from_slice(batch.obs),
                }
                self.last_vae_loss = self.vae.step(&mut self.rng).loss;
            }
            self.vae_updates_left -= 1;
        }
        let mut scalars: Vec<(&'static str, f32)> = tdm.iter().collect();
        scalars.push(("vae_loss", self.last_vae_loss));
        Scalars::new(&scalars)
    }

    /// The TDM policy, then the planner's critic f_1 and the VAE's decoder.
    fn actor_params(&self) -> ActorParams<'_> {
        ActorParams {
            policy: &self.tdm.policy.params,
            planner: vec![&self.tdm.critics[0].params, &self.vae.vae.decoder.params],
        }
    }

    fn export(&self, out: &mut Tensors) {
        self.tdm.export(out);
        self.vae.export("vae", out);
        // Exact: config bounds vae_updates to 2^24 (config::MAX_VAE_UPDATES).
        out.insert_scalar("leap.vae_updates_left", self.vae_updates_left as f32);
        out.insert_scalar("leap.last_vae_loss", self.last_vae_loss);
        out.insert_rng("leap.rng", &self.rng);
    }

    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        self.tdm.import(tensors)?;
        self.vae.import("vae", tensors)?;
        self.vae_updates_left = tensors
            .count("leap.vae_updates_left", config::MAX_VAE_UPDATES as u32)?
            .into();
        self.last_vae_loss = tensors.scalar("leap.last_vae_loss")?;
        self.rng = tensors.rng("leap.rng")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;

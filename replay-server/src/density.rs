//! Skew-Fit's density model and weights (thesis §3.2.2-3.2.3 and appendix C.2.3.1), shared by
//! the replay server and the four-rooms oracle experiment.
//!
//! - States are goal-space rows (what goals are made of), mapped affinely from the
//!   environment's bounds to [-1, 1] before the VAE sees them; log q is reported in those
//!   normalised units (a constant shift of d log(scale), which no weight depends on).
//! - Weights: w_n = q(x_n)^alpha, normalised: w_n = exp(alpha log q_n - m) with m the largest
//!   alpha log q over the states of the last refresh, so the largest weight is 1 and
//!   p_skewed = w / sum(w) (sampling importance resampling through a [`SumTree`]).

use crate::sum_tree::SumTree;
use config::{SkewFitConfig, SkewFitEstimator};
use nets::{DensityWorkspace, LikelihoodEstimator, Vae, VaeLoss, VaeTrainer};
use rand::Rng;

/// A state weight's exponent relative to the reference may exceed 0 by at most this much (a
/// state inserted after a refresh that is rarer than every refreshed one): its weight is then
/// e^50 times the largest, which already takes every draw, and sums stay finite in f64.
pub const MAX_LOG_WEIGHT: f32 = 50.0;

/// Maps goal-space rows from per-coordinate bounds to [-1, 1] and back.
#[derive(Debug, Clone, PartialEq)]
pub struct Normaliser {
    centre: Vec<f32>,
    half_width: Vec<f32>,
}

impl Normaliser {
    pub fn new(bounds: &[(f32, f32)]) -> Self {
        Self {
            centre: bounds.iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect(),
            half_width: bounds
                .iter()
                .map(|(lo, hi)| (0.5 * (hi - lo)).max(f32::MIN_POSITIVE))
                .collect(),
        }
    }

    pub fn dim(&self) -> usize {
        self.centre.len()
    }

    pub fn normalise_in_place(&self, rows: &mut [f32]) {
        let d = self.dim();
        for (i, x) in rows.iter_mut().enumerate() {
            *x = (*x - self.centre[i % d]) / self.half_width[i % d];
        }
    }

    pub fn normalise(&self, rows: &[f32], out: &mut [f32]) {
        let d = self.dim();
        for (i, (o, x)) in out.iter_mut().zip(rows).enumerate() {
            *o = (x - self.centre[i % d]) / self.half_width[i % d];
        }
    }

    pub fn denormalise(&self, rows: &mut [f32]) {
        let d = self.dim();
        for (i, x) in rows.iter_mut().enumerate() {
            *x = self.centre[i % d] + *x * self.half_width[i % d];
        }
    }
}

/// Which VAE an estimate uses: the published one (its version tags the weights) or the one
/// being trained (the next version, estimated during a refresh before it is published).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Model {
    Published,
    Trained,
}

/// Skew-Fit's density model: the VAE being trained with its optimiser, the published copy
/// that estimates and samples until the next refresh ends, and buffers for estimates.
pub struct DensityModel {
    trainer: VaeTrainer,
    published: Vae,
    /// Version of `published`: 0 until the first training round ends.
    version: u64,
    normaliser: Normaliser,
    estimator: LikelihoodEstimator,
    density_ws: DensityWorkspace,
    scratch: Vec<f32>,
}

impl DensityModel {
    pub fn new(config: &SkewFitConfig, bounds: &[(f32, f32)], rng: &mut impl Rng) -> Self {
        let vae = Vae::new(
            bounds.len(),
            &config.hidden,
            config.latent,
            config.beta,
            config.decoder_std,
            config.min_posterior_var,
            rng,
        );
        let density_ws = vae.density_workspace_with_threads(
            config.refresh_chunk,
            config.likelihood_samples,
            config.refresh_threads,
        );
        Self {
            published: vae.clone(),
            trainer: VaeTrainer::new(vae, config.batch_size, config.lr),
            version: 0,
            normaliser: Normaliser::new(bounds),
            estimator: match config.estimator {
                SkewFitEstimator::LogSumExp => LikelihoodEstimator::LogSumExp,
                SkewFitEstimator::MeanLogWeight => LikelihoodEstimator::MeanLogWeight,
            },
            density_ws,
            scratch: Vec::new(),
        }
    }

    pub fn dim(&self) -> usize {
        self.normaliser.dim()
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    /// Floating-point operations of one state's density estimate.
    pub fn likelihood_flops(&self) -> u64 {
        self.published.likelihood_flops(self.density_ws.latents())
    }

    /// States per [`Self::log_likelihood`] call.
    pub fn chunk(&self) -> usize {
        self.density_ws.chunk()
    }

    /// One VAE step on a batch whose rows `fill(rng, row)` writes (in world units).
    pub fn train_step<R: Rng>(
        &mut self,
        mut fill: impl FnMut(&mut R, &mut [f32]),
        rng: &mut R,
    ) -> VaeLoss {
        let d = self.dim();
        let input = self.trainer.input_mut();
        for row in input.as_mut_slice().chunks_exact_mut(d) {
            fill(rng, row);
            self.normaliser.normalise_in_place(row);
        }
        self.trainer.step(rng)
    }

    /// Both VAEs, the optimiser and the version, under `skew_fit.*`.
    pub fn export(&self, out: &mut nets::Tensors) {
        self.trainer.export("skew_fit.trained", out);
        self.published.export("skew_fit.published", out);
        out.metadata
            .insert("skew_fit.version".into(), self.version.to_string());
    }

    /// Restores what [`Self::export`] wrote (same sizes); on an error nothing changes.
    pub fn import(&mut self, t: &nets::Tensors) -> Result<(), nets::CheckpointError> {
        let key = "skew_fit.version";
        let version = t
            .metadata
            .get(key)
            .ok_or_else(|| nets::CheckpointError::Missing(key.into()))?
            .parse()
            .map_err(|_| nets::CheckpointError::Invalid(format!("`{key}`")))?;
        let mut published = self.published.clone();
        published.import("skew_fit.published", t)?;
        self.trainer.import("skew_fit.trained", t)?;
        (self.published, self.version) = (published, version);
        Ok(())
    }

    /// Makes the trained VAE the published one, as the next version.
    pub fn publish(&mut self) {
        self.published.clone_from(&self.trainer.vae);
        self.version += 1;
    }

    /// log q of each row of `states` (world units, at most [`Self::chunk`] rows) into `out`.
    pub fn log_likelihood(
        &mut self,
        model: Model,
        states: &[f32],
        rng: &mut impl Rng,
        out: &mut [f32],
    ) {
        self.scratch.resize(states.len(), 0.0);
        self.normaliser.normalise(states, &mut self.scratch);
        let vae = match model {
            Model::Published => &self.published,
            Model::Trained => &self.trainer.vae,
        };
        vae.log_likelihood(
            &mut self.density_ws,
            &self.scratch,
            self.estimator,
            rng,
            out,
        );
    }

    /// log q of every row of `states`, chunk by chunk.
    pub fn log_likelihood_all(
        &mut self,
        model: Model,
        states: &[f32],
        rng: &mut impl Rng,
        out: &mut [f32],
    ) {
        let d = self.dim();
        let chunk = self.chunk();
        for (rows, o) in states.chunks(chunk * d).zip(out.chunks_mut(chunk)) {
            self.log_likelihood(model, rows, rng, o);
        }
    }

    /// `count` samples of the published model (rows, world units): goals drawn from q_phi^G.
    pub fn sample_goals(&self, count: usize, rng: &mut impl Rng) -> Vec<f32> {
        let mut rows = self.published.sample(count, rng);
        self.normaliser.denormalise(&mut rows);
        rows
    }
}

/// Skew-Fit's reference exponent over a refresh: max alpha log q (0 if there are none).
pub fn weight_reference(log_q: impl Iterator<Item = f32>, alpha: f32) -> f32 {
    let max = log_q
        .map(|l| alpha * l)
        .filter(|v| v.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    if max.is_finite() {
        max
    } else {
        0.0
    }
}

/// A state's unnormalised weight exp(alpha log q - reference), capped (see [`MAX_LOG_WEIGHT`]).
pub fn skew_weight(log_q: f32, alpha: f32, reference: f32) -> f64 {
    if alpha == 0.0 {
        return 1.0;
    }
    let e = alpha * log_q - reference;
    if e.is_nan() {
        return 0.0;
    }
    (e.min(MAX_LOG_WEIGHT) as f64).exp()
}

/// Fills `tree` with the weights of `log_q` (slot by slot) and returns the reference used.
pub fn rebuild_weights(tree: &mut SumTree, log_q: &[f32], alpha: f32) -> f32 {
    let reference = weight_reference(log_q.iter().copied(), alpha);
    tree.rebuild(log_q.iter().map(|&l| skew_weight(l, alpha, reference)));
    reference
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn weights_favour_rare_states_and_peak_at_one() {
        let log_q = [-1.0, -3.0, 0.5];
        let mut tree = SumTree::new(3);
        let r = rebuild_weights(&mut tree, &log_q, -1.0);
        assert_eq!(r, 3.0);
        assert_eq!(tree.get(1), 1.0); // the rarest state
        assert!((tree.get(0) - (-2f64).exp()).abs() < 1e-6);
        assert!(tree.get(2) < tree.get(0));
        // alpha = 0 is plain uniform sampling.
        rebuild_weights(&mut tree, &log_q, 0.0);
        assert_eq!((tree.get(0), tree.get(1), tree.get(2)), (1.0, 1.0, 1.0));
        // A much rarer newcomer is capped, not infinite.
        assert_eq!(skew_weight(-1e6, -1.0, 3.0), (MAX_LOG_WEIGHT as f64).exp());
        assert_eq!(skew_weight(f32::NAN, -1.0, 3.0), 0.0);
    }

    #[test]
    fn a_refresh_split_over_two_threads_estimates_what_one_thread_does() {
        let bounds = [(-10.0, 10.0), (-10.0, 10.0)];
        let model = |threads| {
            let config = SkewFitConfig {
                hidden: vec![64, 64],
                refresh_chunk: 300,
                refresh_threads: threads,
                ..SkewFitConfig::default()
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            DensityModel::new(&config, &bounds, &mut rng)
        };
        let (mut one, mut two) = (model(1), model(2));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let states: Vec<f32> = (0..2 * 1000)
            .map(|_| rng.random_range(-10.0..10.0))
            .collect();
        let (mut a, mut b) = (vec![0.0; 1000], vec![0.0; 1000]);
        let seeded = || rand_chacha::ChaCha8Rng::seed_from_u64(3);
        one.log_likelihood_all(Model::Published, &states, &mut seeded(), &mut a);
        two.log_likelihood_all(Model::Published, &states, &mut seeded(), &mut b);
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(
                (x - y).abs() <= 1e-4 * x.abs().max(1.0),
                "state {i}: {x} vs {y}"
            );
        }
    }

    #[test]
    fn normalising_maps_bounds_to_unit_box_and_back() {
        let n = Normaliser::new(&[(0.0, 11.0), (-9.0, 9.0)]);
        let mut out = [0.0; 4];
        n.normalise(&[0.0, 9.0, 5.5, 0.0], &mut out);
        assert_eq!(out, [-1.0, 1.0, 0.0, 0.0]);
        n.denormalise(&mut out);
        assert_eq!(out, [0.0, 9.0, 5.5, 0.0]);
    }
}

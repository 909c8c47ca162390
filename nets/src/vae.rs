//! A beta-VAE over low-dimensional states: Skew-Fit's density model q_phi (thesis §3.2.3 and
//! appendix C.2.3.1).
//!
//! - Encoder q(z | x) = N(mu(x), diag var(x)), the variance floored as in the rlkit
//!   reference code: log var = log(min_var) + |raw| (the thesis' RIG variant fixes the
//!   posterior variance instead).
//! - Decoder p(x | z) = N(mu_dec(z), sigma_x^2 I) with a fixed variance (an MSE loss).
//! - Prior p(z) = N(0, I); training minimises -log p(x | z) + beta KL(q(z | x) || p(z)) with the
//!   reparameterisation z = mu + sigma * eps, averaged over the batch.
//! - Density estimate by importance sampling with N latents z_i ~ q(z | x):
//!   log q(x) ~= logsumexp_i [log p(z_i) + log p(x | z_i) - log q(z_i | x)] - log N
//!   (the thesis' formula), or the mean of the log-weights (the rlkit code's variant, an ELBO).
//!
//! Columns are samples (the crate's convention): a batch of B states of dimension d is a
//! `d x B` matrix.

use crate::adam::Adam;
use crate::checkpoint::{CheckpointError, Tensors};
use crate::mlp::{Mlp, MlpWorkspace};
use nalgebra::DMatrix;
use rand::Rng;
use rand_distr::StandardNormal;

const LN_2PI: f32 = 1.837_877_1;

/// How [`Vae::log_likelihood`] combines the N importance weights of a state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LikelihoodEstimator {
    /// log mean_i w_i (the thesis; tends to log p(x) as N grows).
    LogSumExp,
    /// mean_i log w_i (the rlkit code; a lower bound, the ELBO, for every N).
    MeanLogWeight,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Vae {
    /// `[d, hidden..., 2L]`: rows `0..L` of its output are the posterior mean, rows `L..2L`
    /// the raw log-variance.
    pub encoder: Mlp,
    /// `[L, hidden..., d]`: the decoder mean.
    pub decoder: Mlp,
    pub latent: usize,
    pub beta: f32,
    /// log sigma_x^2 of the fixed-variance decoder.
    pub decoder_log_var: f32,
    /// log of the posterior variance floor.
    pub min_log_var: f32,
}

/// The loss terms of one training batch, per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VaeLoss {
    /// -log p(x | z) (with its Gaussian constant).
    pub reconstruction: f32,
    /// KL(q(z | x) || N(0, I)).
    pub kl: f32,
    /// reconstruction + beta * kl: what the step minimises.
    pub loss: f32,
}

impl Vae {
    /// Encoder and decoder both get `hidden` (the thesis: [400, 300] for each).
    pub fn new(
        data_dim: usize,
        hidden: &[usize],
        latent: usize,
        beta: f32,
        decoder_std: f32,
        min_posterior_var: f32,
        rng: &mut impl Rng,
    ) -> Self {
        assert!(
            data_dim > 0 && latent > 0,
            "VAE dimensions must be positive"
        );
        let sizes = |from: usize, to: usize| {
            let mut s = vec![from];
            s.extend_from_slice(hidden);
            s.push(to);
            s
        };
        Self {
            encoder: Mlp::new(&sizes(data_dim, 2 * latent), rng),
            decoder: Mlp::new(&sizes(latent, data_dim), rng),
            latent,
            beta,
            decoder_log_var: 2.0 * decoder_std.ln(),
            min_log_var: min_posterior_var.ln(),
        }
    }

    pub fn data_dim(&self) -> usize {
        self.encoder.inputs()
    }

    /// Floating-point operations of one state's density estimate with `n` latents.
    pub fn likelihood_flops(&self, n: usize) -> u64 {
        let mlp = |m: &Mlp| 2 * (m.params.len() as u64);
        mlp(&self.encoder) + n as u64 * mlp(&self.decoder)
    }

    /// Workspaces for density estimates of up to `chunk` states at a time with `n` latents,
    /// split over [`crate::parallel::threads`] threads.
    pub fn density_workspace(&self, chunk: usize, n: usize) -> DensityWorkspace {
        self.density_workspace_with_threads(chunk, n, crate::parallel::threads())
    }

    /// [`Self::density_workspace`] with its columns split over `threads` threads.
    pub fn density_workspace_with_threads(
        &self,
        chunk: usize,
        n: usize,
        threads: usize,
    ) -> DensityWorkspace {
        assert!(
            chunk > 0 && n > 0,
            "density workspace needs chunk > 0 and n > 0"
        );
        DensityWorkspace {
            n,
            encoder: self.encoder.forward_workspace_with_threads(chunk, threads),
            decoder: self
                .decoder
                .forward_workspace_with_threads(chunk * n, threads),
            eps: DMatrix::zeros(self.latent, chunk * n),
            log_w: vec![0.0; chunk * n],
        }
    }

    /// Estimates log q(x) of each state in `states` (rows of `data_dim`, at most the
    /// workspace's chunk of them) into `out`.
    pub fn log_likelihood(
        &self,
        ws: &mut DensityWorkspace,
        states: &[f32],
        estimator: LikelihoodEstimator,
        rng: &mut impl Rng,
        out: &mut [f32],
    ) {
        let (d, l, n) = (self.data_dim(), self.latent, ws.n);
        let count = states.len() / d;
        assert_eq!(states.len(), count * d, "states must be whole rows of {d}");
        assert_eq!(out.len(), count, "one output per state");
        assert!(
            count <= ws.encoder.batch(),
            "more states than the workspace's chunk"
        );
        let input = ws.encoder.input_mut();
        input.as_mut_slice()[..states.len()].copy_from_slice(states);
        input.as_mut_slice()[states.len()..].fill(0.0);
        self.encoder.forward(&mut ws.encoder);
        for e in ws.eps.iter_mut() {
            *e = rng.sample(StandardNormal);
        }
        // log w = log p(z) - log q(z | x) + log p(x | z); the first two need only eps and lv:
        // log p(z) - log q(z | x) = -0.5 sum(z^2) + 0.5 sum(eps^2 + lv).
        let enc = ws.encoder.output();
        let z = ws.decoder.input_mut();
        for c in 0..count {
            let (mu, raw) = enc.as_slice()[2 * l * c..2 * l * (c + 1)].split_at(l);
            for i in 0..n {
                let col = c * n + i;
                let mut log_w = 0.0;
                let eps = ws.eps.column(col);
                for k in 0..l {
                    let lv = self.min_log_var + raw[k].abs();
                    let zk = mu[k] + (0.5 * lv).exp() * eps[k];
                    z[(k, col)] = zk;
                    log_w += 0.5 * (eps[k] * eps[k] + lv - zk * zk);
                }
                ws.log_w[col] = log_w;
            }
        }
        z.as_mut_slice()[count * n * l..].fill(0.0);
        self.decoder.forward(&mut ws.decoder);
        let inv_var = (-self.decoder_log_var).exp();
        let log_norm = -0.5 * d as f32 * (LN_2PI + self.decoder_log_var);
        let dec = ws.decoder.output();
        for (c, o) in out.iter_mut().enumerate() {
            let x = &states[c * d..(c + 1) * d];
            let log_w = &mut ws.log_w[c * n..(c + 1) * n];
            for (i, w) in log_w.iter_mut().enumerate() {
                let sq: f32 = dec
                    .column(c * n + i)
                    .iter()
                    .zip(x)
                    .map(|(m, x)| (x - m) * (x - m))
                    .sum();
                *w += log_norm - 0.5 * inv_var * sq;
            }
            *o = match estimator {
                LikelihoodEstimator::LogSumExp => {
                    let max = log_w.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let sum: f32 = log_w.iter().map(|w| (w - max).exp()).sum();
                    max + (sum / n as f32).ln()
                }
                LikelihoodEstimator::MeanLogWeight => log_w.iter().sum::<f32>() / n as f32,
            };
        }
    }

    /// Encoder and decoder as tensors `<prefix>.encoder.*`, `<prefix>.decoder.*`.
    pub fn export(&self, prefix: &str, out: &mut Tensors) {
        self.encoder.export(&format!("{prefix}.encoder"), out);
        self.decoder.export(&format!("{prefix}.decoder"), out);
    }

    /// Restores what [`Self::export`] wrote; on an error nothing changes.
    pub fn import(&mut self, prefix: &str, tensors: &Tensors) -> Result<(), CheckpointError> {
        let mut encoder = self.encoder.clone();
        encoder.import(&format!("{prefix}.encoder"), tensors)?;
        self.decoder.import(&format!("{prefix}.decoder"), tensors)?;
        self.encoder = encoder;
        Ok(())
    }

    /// `count` samples of the model, as rows: z ~ N(0, I), then x ~ N(mu_dec(z), sigma_x^2 I).
    pub fn sample(&self, count: usize, rng: &mut impl Rng) -> Vec<f32> {
        let mut ws = self.decoder.forward_workspace(count.max(1));
        for z in ws.input_mut().iter_mut() {
            *z = rng.sample(StandardNormal);
        }
        self.decoder.forward(&mut ws);
        let std = (0.5 * self.decoder_log_var).exp();
        ws.output().as_slice()[..count * self.data_dim()]
            .iter()
            .map(|m| m + std * rng.sample::<f32, _>(StandardNormal))
            .collect()
    }
}

/// Buffers for chunked density estimates (see [`Vae::density_workspace`]).
pub struct DensityWorkspace {
    n: usize,
    encoder: MlpWorkspace,
    decoder: MlpWorkspace,
    eps: DMatrix<f32>,
    log_w: Vec<f32>,
}

impl DensityWorkspace {
    pub fn chunk(&self) -> usize {
        self.encoder.batch()
    }

    /// Importance samples per state.
    pub fn latents(&self) -> usize {
        self.n
    }
}

/// A VAE with its optimiser and training buffers for batches of `batch` states.
pub struct VaeTrainer {
    pub vae: Vae,
    encoder_adam: Adam,
    decoder_adam: Adam,
    encoder_ws: MlpWorkspace,
    decoder_ws: MlpWorkspace,
    encoder_grads: Vec<f32>,
    decoder_grads: Vec<f32>,
    eps: DMatrix<f32>,
    d_encoder_out: DMatrix<f32>,
    d_decoder_out: DMatrix<f32>,
}

impl VaeTrainer {
    /// A trainer whose batches split over the process's threads (`crate::parallel`).
    pub fn new(vae: Vae, batch: usize, lr: f32) -> Self {
        Self::with_threads(vae, batch, lr, crate::parallel::threads())
    }

    /// A trainer whose batches split over `threads` threads.
    pub fn with_threads(vae: Vae, batch: usize, lr: f32, threads: usize) -> Self {
        let (d, l) = (vae.data_dim(), vae.latent);
        Self {
            encoder_adam: Adam::new(vae.encoder.params.len(), lr),
            decoder_adam: Adam::new(vae.decoder.params.len(), lr),
            encoder_ws: vae.encoder.workspace_with_threads(batch, threads),
            decoder_ws: vae.decoder.workspace_with_threads(batch, threads),
            encoder_grads: vec![0.0; vae.encoder.params.len()],
            decoder_grads: vec![0.0; vae.decoder.params.len()],
            eps: DMatrix::zeros(l, batch),
            d_encoder_out: DMatrix::zeros(2 * l, batch),
            d_decoder_out: DMatrix::zeros(d, batch),
            vae,
        }
    }

    pub fn batch(&self) -> usize {
        self.eps.ncols()
    }

    /// The VAE and its optimisers' moments (everything further training depends on).
    pub fn export(&self, prefix: &str, out: &mut Tensors) {
        self.vae.export(prefix, out);
        self.encoder_adam
            .export(&format!("{prefix}.encoder.adam"), out);
        self.decoder_adam
            .export(&format!("{prefix}.decoder.adam"), out);
    }

    /// Restores what [`Self::export`] wrote; on an error nothing changes.
    pub fn import(&mut self, prefix: &str, tensors: &Tensors) -> Result<(), CheckpointError> {
        let (mut encoder_adam, mut decoder_adam) =
            (self.encoder_adam.clone(), self.decoder_adam.clone());
        encoder_adam.import(&format!("{prefix}.encoder.adam"), tensors)?;
        decoder_adam.import(&format!("{prefix}.decoder.adam"), tensors)?;
        self.vae.import(prefix, tensors)?;
        (self.encoder_adam, self.decoder_adam) = (encoder_adam, decoder_adam);
        Ok(())
    }

    /// The batch (`d x B`) the next [`Self::step`] trains on.
    pub fn input_mut(&mut self) -> &mut DMatrix<f32> {
        self.encoder_ws.input_mut()
    }

    /// One Adam step on the batch in [`Self::input_mut`] with fresh reparameterisation noise.
    pub fn step(&mut self, rng: &mut impl Rng) -> VaeLoss {
        for e in self.eps.iter_mut() {
            *e = rng.sample(StandardNormal);
        }
        let loss = self.loss_and_gradients();
        self.encoder_adam
            .step(&mut self.vae.encoder.params, &self.encoder_grads);
        self.decoder_adam
            .step(&mut self.vae.decoder.params, &self.decoder_grads);
        loss
    }

    /// The batch loss with the current noise, leaving its gradients in the gradient buffers.
    fn loss_and_gradients(&mut self) -> VaeLoss {
        let vae = &self.vae;
        let (d, l, b) = (vae.data_dim(), vae.latent, self.batch());
        vae.encoder.forward(&mut self.encoder_ws);
        let enc = self.encoder_ws.output();
        let z = self.decoder_ws.input_mut();
        let mut kl = 0.0f64;
        for c in 0..b {
            let (mu, raw) = enc.as_slice()[2 * l * c..2 * l * (c + 1)].split_at(l);
            for k in 0..l {
                let lv = vae.min_log_var + raw[k].abs();
                let var = lv.exp();
                z[(k, c)] = mu[k] + var.sqrt() * self.eps[(k, c)];
                kl += 0.5 * (mu[k] * mu[k] + var - 1.0 - lv) as f64;
            }
        }
        vae.decoder.forward(&mut self.decoder_ws);
        let inv_var = (-vae.decoder_log_var).exp();
        let x = self.encoder_ws.input();
        let mut sq = 0.0f64;
        for ((dd, m), x) in self
            .d_decoder_out
            .iter_mut()
            .zip(self.decoder_ws.output().iter())
            .zip(x.iter())
        {
            sq += ((m - x) * (m - x)) as f64;
            *dd = inv_var * (m - x) / b as f32;
        }
        vae.decoder.backward(
            &mut self.decoder_ws,
            &self.d_decoder_out,
            Some(&mut self.decoder_grads),
            true,
        );
        // Through z = mu + exp(lv / 2) eps and lv = min_log_var + |raw|, plus beta * KL.
        let dz = self.decoder_ws.input_grad();
        let scale = vae.beta / b as f32;
        for c in 0..b {
            let (mu, raw) = enc.as_slice()[2 * l * c..2 * l * (c + 1)].split_at(l);
            for k in 0..l {
                let lv = vae.min_log_var + raw[k].abs();
                let var = lv.exp();
                let d_mu = dz[(k, c)] + scale * mu[k];
                let d_lv =
                    dz[(k, c)] * 0.5 * var.sqrt() * self.eps[(k, c)] + scale * 0.5 * (var - 1.0);
                self.d_encoder_out[(k, c)] = d_mu;
                self.d_encoder_out[(l + k, c)] = d_lv * raw[k].signum();
            }
        }
        vae.encoder.backward(
            &mut self.encoder_ws,
            &self.d_encoder_out,
            Some(&mut self.encoder_grads),
            false,
        );
        let reconstruction = (0.5 * inv_var as f64 * sq / b as f64) as f32
            + 0.5 * d as f32 * (LN_2PI + vae.decoder_log_var);
        let kl = (kl / b as f64) as f32;
        VaeLoss {
            reconstruction,
            kl,
            loss: reconstruction + vae.beta * kl,
        }
    }
}

#[cfg(test)]
mod tests;

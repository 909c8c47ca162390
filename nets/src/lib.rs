//! Small neural networks with hand-written backward passes, shared by the actor (inference)
//! and the learner (training).
//!
//! Conventions: a batch of B vectors of n features is an `n x B` column-major
//! [`nalgebra::DMatrix`], i.e. row-major per sample, exactly the layout of the replay
//! server's batches, so no transposes happen at the process boundary. Each network keeps all
//! of its parameters in one flat `Vec<f32>` (per layer the weight as a column-major
//! `out x in` matrix, then the bias; checkpoints transpose to PyTorch's `[out, in]`
//! row-major), which makes Adam, Polyak averaging, weight broadcast and checkpoints
//! loops over one slice. Why no autograd framework: on this project's machine, before this
//! crate was written, a twin-critic update (60-256-256-1 x 2, MSE, Adam, one thread) took
//! a median 2.5 ms at batch 256 and 22 ms at 2048 written by hand on the `gemm` crate,
//! 4.7 and 40 ms on burn-flex 0.22 (about 2x) and 8.1 and 64 ms on candle 0.11 (about 3x);
//! and every pass here is checked against finite differences in unit tests ([`gradcheck`],
//! which the learner's tests use too).

pub mod adam;
pub mod cem;
pub mod checkpoint;
pub mod gaussian;
pub mod gradcheck;
pub mod kernels;
pub mod laplace;
pub mod linalg;
pub mod mlp;
pub mod parallel;
pub mod policy;
pub mod vae;

pub use adam::Adam;
pub use checkpoint::{CheckpointError, Generations, Tensors};
pub use gaussian::TanhGaussian;
pub use laplace::Laplace;
pub use mlp::{concat_rows, GradScratch, Mlp, MlpWorkspace};
pub use policy::{countdown, critic_sizes, policy_sizes, Policy, PolicyHead};
pub use vae::{DensityWorkspace, LikelihoodEstimator, Vae, VaeLoss, VaeTrainer};

/// Polyak averaging: `target <- tau * online + (1 - tau) * target`.
pub fn polyak(target: &mut [f32], online: &[f32], tau: f32) {
    assert_eq!(
        target.len(),
        online.len(),
        "polyak: parameter counts differ"
    );
    // Elementwise, so split over the threads with the same bits as one pass.
    let (parts, len) = parallel::split(target.len());
    let mut work: [(&mut [f32], &[f32]); parallel::MAX_SPLIT] = Default::default();
    for (w, part) in work
        .iter_mut()
        .zip(target.chunks_mut(len).zip(online.chunks(len)))
    {
        *w = part;
    }
    parallel::for_each_mut(&mut work[..parts], |_, (t, o)| kernels::polyak(t, o, tau));
}

#[cfg(test)]
mod tests {
    #[test]
    fn polyak_moves_a_fraction_tau_toward_online() {
        let mut t = vec![0.0, 10.0];
        super::polyak(&mut t, &[1.0, 0.0], 0.25);
        assert_eq!(t, vec![0.25, 7.5]);
    }
}

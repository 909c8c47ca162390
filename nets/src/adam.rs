//! Adam (Kingma & Ba), as `torch.optim.Adam` with default betas, no weight decay.

use crate::checkpoint::{CheckpointError, Tensors};

/// One thread's share of an Adam step: parameters, gradients, first and second moments.
type Part<'a> = (&'a mut [f32], &'a [f32], &'a mut [f32], &'a mut [f32]);

#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// Steps taken (for bias correction).
    pub step: u64,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

impl Adam {
    pub fn new(n_params: usize, lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            step: 0,
            m: vec![0.0; n_params],
            v: vec![0.0; n_params],
        }
    }

    /// The moments as tensors `<prefix>.m`, `<prefix>.v` and the step count (exact, as
    /// metadata `<prefix>.step`), so that a resumed run continues the same optimisation.
    pub fn export(&self, prefix: &str, out: &mut Tensors) {
        out.insert(format!("{prefix}.m"), vec![self.m.len()], self.m.clone());
        out.insert(format!("{prefix}.v"), vec![self.v.len()], self.v.clone());
        out.metadata
            .insert(format!("{prefix}.step"), self.step.to_string());
    }

    pub fn import(&mut self, prefix: &str, tensors: &Tensors) -> Result<(), CheckpointError> {
        let n = self.m.len();
        let m = tensors.get(&format!("{prefix}.m"), &[n])?.to_vec();
        let v = tensors.get(&format!("{prefix}.v"), &[n])?.to_vec();
        if v.iter().any(|&x| x < 0.0) {
            return Err(CheckpointError::Invalid(format!(
                "`{prefix}.v` holds negative second moments"
            )));
        }
        let key = format!("{prefix}.step");
        let step = tensors
            .metadata
            .get(&key)
            .ok_or_else(|| CheckpointError::Missing(key.clone()))?
            .parse()
            .map_err(|_| CheckpointError::Invalid(format!("`{key}` is not a step count")))?;
        (self.m, self.v, self.step) = (m, v, step);
        Ok(())
    }

    /// One update of `params` with `grads`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        assert_eq!(params.len(), self.m.len(), "adam: parameter count");
        assert_eq!(grads.len(), self.m.len(), "adam: gradient count");
        // Saturating: a resumed count may be anything a u64 holds, and past 2^31 steps both
        // bias corrections are 1 to the last bit anyway.
        self.step = self.step.saturating_add(1);
        let t = self.step.min(i32::MAX as u64) as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        let step_size = self.lr / bc1;
        let bc2_sqrt = bc2.sqrt();
        // Elementwise (subnormal moments flushed, see the kernel), so split over the threads
        // with the same bits as one pass.
        let (parts, len) = crate::parallel::split(params.len());
        let mut work: [Part; crate::parallel::MAX_SPLIT] = Default::default();
        let chunks = params
            .chunks_mut(len)
            .zip(grads.chunks(len))
            .zip(self.m.chunks_mut(len))
            .zip(self.v.chunks_mut(len));
        for (w, (((p, g), m), v)) in work.iter_mut().zip(chunks) {
            *w = (p, g, m, v);
        }
        let hyper = (self.beta1, self.beta2, self.eps);
        crate::parallel::for_each_mut(&mut work[..parts], |_, (p, g, m, v)| {
            crate::kernels::adam_update(p, g, m, v, hyper, step_size, bc2_sqrt)
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_parameter_by_lr_against_its_gradient_sign() {
        let mut adam = Adam::new(3, 0.1);
        let mut p = vec![1.0, 1.0, 1.0];
        adam.step(&mut p, &[2.0, -0.5, 0.0]);
        assert!((p[0] - 0.9).abs() < 1e-6);
        assert!((p[1] - 1.1).abs() < 1e-6);
        assert_eq!(p[2], 1.0);
    }

    #[test]
    fn any_resumed_step_count_gives_the_uncorrected_step() {
        // Long past the bias corrections' end: p -= lr m / (sqrt(v) + eps) with the first
        // moments m = (1 - beta1) g and v = (1 - beta2) g^2.
        let (lr, g) = (0.1f32, 2.0f32);
        let (m, v) = (0.1 * g, 0.001 * g * g);
        let expected = 1.0 - lr * m / (v.sqrt() + 1e-8);
        for step in [(1u64 << 31) - 1, (1 << 32) - 1, 1 << 40, u64::MAX] {
            let mut adam = Adam::new(1, lr);
            adam.step = step;
            let mut p = vec![1.0];
            adam.step(&mut p, &[g]);
            assert!((p[0] - expected).abs() < 1e-5, "step {step}: {}", p[0]);
        }
    }

    #[test]
    fn vanishing_moments_are_flushed_to_zero_not_left_subnormal() {
        let mut adam = Adam::new(1, 0.1);
        let mut p = vec![0.0];
        adam.step(&mut p, &[1e-20]); // g^2 = 1e-40 is subnormal
        assert_eq!(adam.v[0], 0.0);
        assert!(adam.m[0] > 0.0);
        adam.m[0] = 1e-38;
        adam.step(&mut p, &[0.0]);
        assert_eq!(adam.m[0], 0.0);
    }

    #[test]
    fn state_round_trips_and_bad_state_is_refused() {
        let mut a = Adam::new(3, 0.1);
        let mut p = vec![1.0, 2.0, 3.0];
        for _ in 0..5 {
            a.step(&mut p, &[0.5, -1.0, 2.0]);
        }
        let mut t = Tensors::default();
        a.export("opt", &mut t);
        let mut b = Adam::new(3, 0.1);
        b.import(
            "opt",
            &Tensors::from_bytes(&t.to_bytes().unwrap(), "mem").unwrap(),
        )
        .unwrap();
        assert_eq!(a, b);
        assert!(Adam::new(4, 0.1).import("opt", &t).is_err(), "wrong size");
        t.metadata.insert("opt.step".into(), "many".into());
        assert!(b.import("opt", &t).is_err());
    }

    #[test]
    fn minimises_a_quadratic() {
        let mut adam = Adam::new(2, 0.05);
        let mut p = vec![3.0, -2.0];
        for _ in 0..2000 {
            let g = vec![2.0 * (p[0] - 1.0), 2.0 * (p[1] + 1.0)];
            adam.step(&mut p, &g);
        }
        assert!(
            (p[0] - 1.0).abs() < 1e-3 && (p[1] + 1.0).abs() < 1e-3,
            "{p:?}"
        );
    }
}

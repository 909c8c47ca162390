//! The running reward scale C <- (1 - lambda) C + lambda max_b |r_b| that rewards are
//! divided by before they enter a critic target. ODAC always normalises its log-likelihood
//! reward this way (thesis appendix B.4.3); SAC does with `sac.normalise_rewards`, as the
//! DisCo and ODAC authors' launch scripts do (rlkit's reward scale
//! `auto_normalize_by_max_magnitude`: momentum 0.999 on the batch's largest magnitude).
//! C starts at 1 and is updated after each batch's update.

use nets::checkpoint::{CheckpointError, Tensors};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunningScale {
    /// C, the current divisor.
    pub value: f32,
    /// lambda.
    rate: f32,
}

impl RunningScale {
    /// The tensor a checkpoint holds C under.
    const TENSOR: &'static str = "reward_scale";

    pub fn new(rate: f32) -> Self {
        Self { value: 1.0, rate }
    }

    /// Moves C toward the batch's largest |r|; floored so that rewards that are all 0
    /// cannot make it vanish.
    pub fn observe(&mut self, rewards: &[f32]) {
        let max_abs = rewards.iter().fold(0.0f32, |m, r| m.max(r.abs()));
        self.value = ((1.0 - self.rate) * self.value + self.rate * max_abs).max(1e-6);
    }

    pub fn export(&self, out: &mut Tensors) {
        out.insert_scalar(Self::TENSOR, self.value);
    }

    pub fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        // `observe` keeps it at or above 1e-6: 0 or below would scale rewards to inf or
        // flip their sign.
        self.value = tensors.scalar_in(Self::TENSOR, 1e-6..=f32::MAX)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_moves_toward_each_batch_largest_magnitude_from_one() {
        let mut c = RunningScale::new(0.25);
        c.observe(&[-3.0, 2.0, 0.5]);
        assert_eq!(c.value, 0.75 * 1.0 + 0.25 * 3.0);
        c.observe(&[0.0; 4]);
        assert_eq!(c.value, 0.75 * 1.5);
        let mut zero = RunningScale::new(1.0);
        zero.observe(&[0.0]);
        assert_eq!(zero.value, 1e-6);
    }
}

//! A sum tree over non-negative weights: O(log n) weight updates and O(log n) draws with
//! probability proportional to weight (sampling importance resampling over the buffer).
//!
//! Written by hand: the replay server changes weights one slot at a time as episodes arrive
//! and leave, which `rand::distr::weighted::WeightedIndex` (rebuild on every change) cannot do
//! cheaply, and the structure is a few lines of index arithmetic.

use rand::Rng;

#[derive(Debug, Clone)]
pub struct SumTree {
    /// Leaves start at `leaves`; node i's children are 2i and 2i + 1; node 1 is the root.
    nodes: Vec<f64>,
    leaves: usize,
    len: usize,
}

impl SumTree {
    /// `len` slots, all of weight 0.
    pub fn new(len: usize) -> Self {
        let leaves = len.next_power_of_two().max(1);
        Self {
            nodes: vec![0.0; 2 * leaves],
            leaves,
            len,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    pub fn get(&self, slot: usize) -> f64 {
        self.nodes[self.leaves + slot]
    }

    /// Sets one slot's weight (finite and non-negative; anything else counts as 0).
    pub fn set(&mut self, slot: usize, weight: f64) {
        assert!(slot < self.len, "slot {slot} of {}", self.len);
        let weight = if weight.is_finite() && weight > 0.0 {
            weight
        } else {
            0.0
        };
        let mut i = self.leaves + slot;
        self.nodes[i] = weight;
        while i > 1 {
            i /= 2;
            self.nodes[i] = self.nodes[2 * i] + self.nodes[2 * i + 1];
        }
    }

    /// Replaces every weight at once in O(n) (`weights.len()` must equal `len`).
    pub fn rebuild(&mut self, weights: impl ExactSizeIterator<Item = f64>) {
        assert_eq!(weights.len(), self.len, "one weight per slot");
        for (leaf, w) in self.nodes[self.leaves..].iter_mut().zip(weights) {
            *leaf = if w.is_finite() && w > 0.0 { w } else { 0.0 };
        }
        for i in (1..self.leaves).rev() {
            self.nodes[i] = self.nodes[2 * i] + self.nodes[2 * i + 1];
        }
    }

    /// A slot drawn with probability weight / total, or `None` when every weight is 0.
    pub fn sample(&self, rng: &mut impl Rng) -> Option<usize> {
        let total = self.total();
        if total <= 0.0 {
            return None;
        }
        let mut u = rng.random::<f64>() * total;
        let mut i = 1;
        while i < self.leaves {
            let left = self.nodes[2 * i];
            // A right subtree of weight 0 is never entered, whatever the rounding of u.
            if u < left || self.nodes[2 * i + 1] <= 0.0 {
                i *= 2;
            } else {
                u -= left;
                i = 2 * i + 1;
            }
        }
        Some(i - self.leaves)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn draws_follow_the_weights_by_a_chi_square_test() {
        let weights = [5.0, 0.0, 1.0, 2.5, 0.5, 8.0, 3.0];
        let mut tree = SumTree::new(weights.len());
        for (i, &w) in weights.iter().enumerate() {
            tree.set(i, w);
        }
        assert_eq!(tree.total(), weights.iter().sum::<f64>());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 100_000;
        let mut counts = [0usize; 7];
        for _ in 0..n {
            counts[tree.sample(&mut rng).unwrap()] += 1;
        }
        assert_eq!(counts[1], 0, "a slot of weight 0 is never drawn");
        let total: f64 = weights.iter().sum();
        let chi2: f64 = weights
            .iter()
            .zip(counts)
            .filter(|(w, _)| **w > 0.0)
            .map(|(w, c)| {
                let expected = n as f64 * w / total;
                (c as f64 - expected).powi(2) / expected
            })
            .sum();
        // 6 non-zero cells, 5 degrees of freedom: P(chi2 > 20.5) = 0.001.
        assert!(chi2 < 20.5, "chi-square {chi2}, counts {counts:?}");
    }

    #[test]
    fn updates_and_rebuilds_agree() {
        let mut a = SumTree::new(5);
        a.set(0, 1.0);
        a.set(3, 2.0);
        a.set(0, 0.0); // overwritten: gone
        a.set(4, f64::NAN); // non-finite counts as 0
        let mut b = SumTree::new(5);
        b.rebuild([0.0, 0.0, 0.0, 2.0, 0.0].into_iter());
        assert_eq!(a.total(), 2.0);
        assert_eq!(a.nodes, b.nodes);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        assert!((0..100).all(|_| a.sample(&mut rng) == Some(3)));
        assert_eq!(SumTree::new(3).sample(&mut rng), None);
    }
}

//! The cross-entropy method over R^n with a diagonal Gaussian: LEAP's planner (thesis
//! §4.2.2, appendix D.2.3.2). Each iteration draws a population from N(mean, diag std^2),
//! scores it with one call of the cost (a whole population at once, so a planner can push
//! every candidate through its networks as one batch), and refits mean and std to the
//! elite fraction with the lowest cost.

use rand::Rng;
use rand_distr::StandardNormal;

/// Population size, iterations and elite fraction of one minimisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CemConfig {
    pub samples: usize,
    pub iterations: usize,
    /// The fraction of each population the distribution is refitted to (at least one).
    pub elite_fraction: f32,
}

impl CemConfig {
    /// LEAP's 2-D navigation setting: 1000 samples x 15 iterations, the top 5 %
    /// (thesis appendix D.2.3.2).
    pub const LEAP: CemConfig = CemConfig {
        samples: 1000,
        iterations: 15,
        elite_fraction: 0.05,
    };

    fn elites(&self) -> usize {
        ((self.samples as f32 * self.elite_fraction).ceil() as usize).clamp(1, self.samples)
    }
}

/// The best point a minimisation found.
#[derive(Debug, Clone, PartialEq)]
pub struct CemResult {
    pub best: Vec<f32>,
    pub best_cost: f32,
    /// The distribution after the last refit (a warm start for the next plan).
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// Buffers of one problem size, reused across minimisations.
pub struct Cem {
    dim: usize,
    config: CemConfig,
    /// The population, `samples` rows of `dim`.
    population: Vec<f32>,
    costs: Vec<f32>,
    order: Vec<usize>,
}

impl Cem {
    pub fn new(dim: usize, config: CemConfig) -> Self {
        assert!(
            dim > 0 && config.samples > 0,
            "CEM needs a dimension and samples"
        );
        Self {
            dim,
            config,
            population: vec![0.0; config.samples * dim],
            costs: vec![0.0; config.samples],
            order: (0..config.samples).collect(),
        }
    }

    /// Minimises `cost`, starting from N(mean, diag std^2). `cost(population, costs)`
    /// writes the cost of each row of `population` (`samples` rows of `dim`) into `costs`;
    /// a non-finite cost ranks last.
    pub fn minimise(
        &mut self,
        mean: &[f32],
        std: &[f32],
        rng: &mut impl Rng,
        mut cost: impl FnMut(&[f32], &mut [f32]),
    ) -> CemResult {
        assert_eq!((mean.len(), std.len()), (self.dim, self.dim), "CEM start");
        let (mut mean, mut std) = (mean.to_vec(), std.to_vec());
        let mut best = (f32::INFINITY, mean.clone());
        let (d, elites) = (self.dim, self.config.elites());
        for _ in 0..self.config.iterations {
            for row in self.population.chunks_exact_mut(d) {
                for ((x, &m), &s) in row.iter_mut().zip(&mean).zip(&std) {
                    *x = m + s * rng.sample::<f32, _>(StandardNormal);
                }
            }
            cost(&self.population, &mut self.costs);
            let costs = &self.costs;
            let rank = |&i: &usize| {
                let c = costs[i];
                if c.is_finite() {
                    c
                } else {
                    f32::INFINITY
                }
            };
            self.order
                .select_nth_unstable_by(elites - 1, |a, b| rank(a).total_cmp(&rank(b)));
            let elite = &self.order[..elites];
            if let Some(&i) = elite.iter().min_by(|a, b| rank(a).total_cmp(&rank(b))) {
                if rank(&i) < best.0 {
                    best = (rank(&i), self.population[i * d..(i + 1) * d].to_vec());
                }
            }
            // Refit: the elites' mean and (population) standard deviation per coordinate.
            let n = elites as f32;
            for k in 0..d {
                let m = elite
                    .iter()
                    .map(|&i| self.population[i * d + k])
                    .sum::<f32>()
                    / n;
                let var = elite
                    .iter()
                    .map(|&i| (self.population[i * d + k] - m).powi(2))
                    .sum::<f32>()
                    / n;
                (mean[k], std[k]) = (m, var.sqrt());
            }
        }
        CemResult {
            best: best.1,
            best_cost: best.0,
            mean,
            std,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn finds_the_minimum_of_a_shifted_quadratic_from_far_away() {
        // f(x) = sum_k w_k (x_k - c_k)^2, minimum 0 at c, 24 dimensions (K = 3 subgoals of 8
        // latents), started at N(0, 1.5^2 I) as LEAP's code does.
        let d = 24;
        let c: Vec<f32> = (0..d).map(|k| (k as f32 * 0.37).sin() * 2.0).collect();
        let w: Vec<f32> = (0..d).map(|k| 1.0 + (k % 3) as f32).collect();
        let mut cem = Cem::new(d, CemConfig::LEAP);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut calls = 0;
        let r = cem.minimise(&vec![0.0; d], &vec![1.5; d], &mut rng, |pop, costs| {
            calls += 1;
            for (row, cost) in pop.chunks_exact(d).zip(costs.iter_mut()) {
                *cost = row
                    .iter()
                    .zip(&c)
                    .zip(&w)
                    .map(|((x, c), w)| w * (x - c).powi(2))
                    .sum();
            }
        });
        assert_eq!(calls, 15, "one batched call per iteration");
        let error = r
            .best
            .iter()
            .zip(&c)
            .map(|(x, c)| (x - c).abs())
            .fold(0.0, f32::max);
        assert!(error < 0.1, "best {:?} vs {c:?}: max error {error}", r.best);
        assert!(r.best_cost < 0.05, "cost {}", r.best_cost);
        // The distribution contracted around the minimum.
        assert!(r.std.iter().all(|&s| s < 0.1), "std {:?}", r.std);
    }

    #[test]
    fn the_elites_decide_and_non_finite_costs_rank_last() {
        // A 1-d cost that is NaN right of 0 and |x + 1| elsewhere: the minimum is -1.
        let mut cem = Cem::new(
            1,
            CemConfig {
                samples: 200,
                iterations: 10,
                elite_fraction: 0.1,
            },
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let r = cem.minimise(&[0.5], &[2.0], &mut rng, |pop, costs| {
            for (&x, c) in pop.iter().zip(costs.iter_mut()) {
                *c = if x > 0.0 { f32::NAN } else { (x + 1.0).abs() };
            }
        });
        assert!((r.best[0] + 1.0).abs() < 0.05, "{:?}", r.best);
        assert!(r.best_cost.is_finite());
    }
}

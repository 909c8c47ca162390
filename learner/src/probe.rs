//! The subgoal-quality metric of the RIS paper's Figure 4: for a fixed set of (s, g) pairs,
//! the mean xy distance between pi_H's predicted subgoal (its location) and the oracle
//! midpoint of a shortest free-space path from s to g, plus the fraction of predicted
//! subgoals inside the maze's interior. Any state layout that starts with xy: the probe's
//! states are made from xy positions by a function (point mazes: the xy itself; ant mazes:
//! the ant's reset pose there, `envs::ant::goal_state`).

use crate::PredictSubgoals;
use envs::raster::Raster;
use envs::{EnvRng, Maze};
use rand::SeedableRng;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SubgoalQuality {
    pub mean_error: f32,
    pub in_bounds: f32,
}

pub struct SubgoalProbe {
    obs: Vec<f32>,
    goal: Vec<f32>,
    dim: usize,
    midpoints: Vec<[f32; 2]>,
    maze: Maze,
}

impl SubgoalProbe {
    /// `pairs` (s, g) pairs drawn from the maze's free space with a fixed seed, keeping those
    /// at least 4 units of path apart (where a subgoal matters); `state` makes the state
    /// (and goal) of an xy position, its first two numbers that xy.
    pub fn new(maze: &Maze, pairs: usize, seed: u64, state: impl Fn([f32; 2]) -> Vec<f32>) -> Self {
        let raster = Raster::new(maze);
        let mut rng = EnvRng::seed_from_u64(seed);
        let (mut obs, mut goal, mut midpoints) = (Vec::new(), Vec::new(), Vec::new());
        let mut attempts = 0;
        while midpoints.len() < pairs && attempts < 100 * pairs {
            attempts += 1;
            let (s, g) = (maze.sample_free(&mut rng), maze.sample_free(&mut rng));
            let Some((len, _)) = raster.shortest_path(s, g) else {
                continue;
            };
            let Some(mid) = raster.midpoint(s, g) else {
                continue;
            };
            if len >= 4.0 {
                obs.extend(state(s));
                goal.extend(state(g));
                midpoints.push(mid);
            }
        }
        Self {
            dim: obs.len() / midpoints.len().max(1),
            obs,
            goal,
            midpoints,
            maze: maze.clone(),
        }
    }

    pub fn len(&self) -> usize {
        self.midpoints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.midpoints.is_empty()
    }

    pub fn measure(&self, high_level: &dyn PredictSubgoals) -> SubgoalQuality {
        let predicted = high_level.predict_subgoals(&self.obs, &self.goal);
        let (mut error, mut inside) = (0.0, 0usize);
        for (p, m) in predicted.chunks_exact(self.dim).zip(&self.midpoints) {
            error += ((p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2)).sqrt();
            inside += self.maze.interior.contains([p[0], p[1]]) as usize;
        }
        let n = self.len().max(1) as f32;
        SubgoalQuality {
            mean_error: error / n,
            in_bounds: inside as f32 / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Ris;
    use config::RisConfig;

    #[test]
    fn probe_pairs_are_far_apart_and_an_untrained_policy_is_measured() {
        let maze = Maze::resolve("U").unwrap();
        let probe = SubgoalProbe::new(&maze, 32, 0, |xy| xy.to_vec());
        assert_eq!(probe.len(), 32);
        for (s, m) in probe.obs.chunks(2).zip(&probe.midpoints) {
            assert!(maze.is_free([s[0], s[1]]) && maze.is_free(*m));
        }
        let ris = Ris::new(RisConfig::default(), 2, 2, 2, &[16], 0).unwrap();
        let q = probe.measure(&ris);
        // An untrained pi_H predicts near the origin: errors of a few units, all finite.
        assert!(q.mean_error.is_finite() && q.mean_error > 0.0);
        assert!((0.0..=1.0).contains(&q.in_bounds));
    }

    #[test]
    fn the_probe_works_on_full_ant_states() {
        let maze = Maze::resolve("U").unwrap();
        let state = |xy| envs::ant::goal_state(xy).to_vec();
        let probe = SubgoalProbe::new(&maze, 16, 0, state);
        let point = SubgoalProbe::new(&maze, 16, 0, |xy| xy.to_vec());
        // The same pairs, in the ant's 31-number layout.
        assert_eq!(probe.midpoints, point.midpoints);
        assert_eq!(probe.obs.len(), 16 * envs::ant::OBS_DIM);
        for (s, p) in probe
            .obs
            .chunks(envs::ant::OBS_DIM)
            .zip(point.obs.chunks(2))
        {
            assert_eq!(&s[..2], p);
        }
        let d = envs::ant::OBS_DIM;
        let ris = Ris::new(RisConfig::default(), d, d, envs::ant::ACT_DIM, &[16], 0).unwrap();
        let q = probe.measure(&ris);
        assert!(q.mean_error.is_finite() && q.mean_error > 0.0);
        assert!((0.0..=1.0).contains(&q.in_bounds));
    }
}

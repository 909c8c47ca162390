//! Four Rooms, the Skew-Fit oracle experiment's world (thesis §3.2.4, Figure 3.11, and
//! appendices C.2.3.2 and C.2.4): a 2-D point in the classic four-rooms layout with a
//! near-perfect goal-reaching "policy".
//!
//! Variant implemented: the world is 11 x 11 units (the thesis' main text; its appendix says
//! 20 x 20) made of 1 x 1 cells, the layout of Sutton, Precup and Singh's four rooms without
//! its outer wall: a wall column and two wall half-rows split it into rooms of 25, 25, 30 and
//! 20 cells joined by four one-cell doorways, 104 free cells in all. The policy moves the
//! point to the free position nearest to goal + N(0, 0.06^2 I) (the thesis' noise; the world
//! clips the rest). Entropy is measured on the 11 x 11 grid of cells, at most ln 104.

use rand::Rng;
use rand_distr::{Distribution, Normal};

pub const SIZE: usize = 11;

/// Top row first; `#` is a wall cell.
const LAYOUT: [&str; SIZE] = [
    ".....#.....",
    ".....#.....",
    "...........",
    ".....#.....",
    ".....#.....",
    "#.####.....",
    ".....###.##",
    ".....#.....",
    ".....#.....",
    "...........",
    ".....#.....",
];

/// Standard deviation of the policy's noise (thesis: 0.06 in the text, 0.0605 in the appendix).
pub const POLICY_NOISE: f32 = 0.06;

/// How far inside a cell's far edges a projected point stays.
const EDGE: f32 = 1e-4;

#[derive(Debug, Clone)]
pub struct FourRooms {
    /// `free[x][y]` with y counted from the bottom.
    free: [[bool; SIZE]; SIZE],
    free_cells: Vec<(usize, usize)>,
}

impl Default for FourRooms {
    fn default() -> Self {
        Self::new()
    }
}

impl FourRooms {
    pub fn new() -> Self {
        let mut free = [[false; SIZE]; SIZE];
        let mut free_cells = Vec::new();
        for (row, line) in LAYOUT.iter().enumerate() {
            for (x, c) in line.bytes().enumerate() {
                let y = SIZE - 1 - row;
                free[x][y] = c == b'.';
                if c == b'.' {
                    free_cells.push((x, y));
                }
            }
        }
        Self { free, free_cells }
    }

    /// Where every episode starts: near the bottom-left corner (the thesis initialises the
    /// density model there).
    pub fn start(&self) -> [f32; 2] {
        [1.5, 1.5]
    }

    pub fn free_cell_count(&self) -> usize {
        self.free_cells.len()
    }

    /// The cell holding `p` (clamped into the world).
    pub fn cell(&self, p: [f32; 2]) -> (usize, usize) {
        let c = |v: f32| (v.max(0.0) as usize).min(SIZE - 1);
        (c(p[0]), c(p[1]))
    }

    pub fn is_free(&self, p: [f32; 2]) -> bool {
        let inside = (0.0..SIZE as f32).contains(&p[0]) && (0.0..SIZE as f32).contains(&p[1]);
        let (x, y) = self.cell(p);
        inside && self.free[x][y]
    }

    /// The free position nearest to `p` (non-finite coordinates count as the start).
    pub fn nearest_free(&self, p: [f32; 2]) -> [f32; 2] {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return self.start();
        }
        if self.is_free(p) {
            return p;
        }
        let mut best = (f32::INFINITY, p);
        for &(x, y) in &self.free_cells {
            // Cells are half-open, [x, x + 1): stay a hair inside the cell's far edges.
            let q = [
                p[0].clamp(x as f32, x as f32 + 1.0 - EDGE),
                p[1].clamp(y as f32, y as f32 + 1.0 - EDGE),
            ];
            let d = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
            if d < best.0 {
                best = (d, q);
            }
        }
        best.1
    }

    /// One rollout of the near-perfect policy toward `goal`: the state it ends in.
    pub fn reach(&self, goal: [f32; 2], rng: &mut impl Rng) -> [f32; 2] {
        let noise = Normal::new(0.0, POLICY_NOISE).expect("valid noise");
        self.nearest_free([goal[0] + noise.sample(rng), goal[1] + noise.sample(rng)])
    }

    /// Entropy (nats) of the histogram of `points` (rows of 2) on the 11 x 11 cell grid.
    pub fn entropy(&self, points: &[f32]) -> f64 {
        let world = (0.0, SIZE as f32);
        let cells = points.chunks_exact(2).map(|p| (p[0], p[1]));
        crate::grid_entropy(cells, &[world, world], 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn layout_has_four_rooms_and_four_doorways() {
        let w = FourRooms::new();
        assert_eq!(w.free_cell_count(), 104);
        // The doorways: in the wall column x = 5 at y = 1 and y = 8; in the left half-row
        // y = 5 at x = 1; in the right half-row y = 4 at x = 8.
        for (x, y) in [(5, 1), (5, 8), (1, 5), (8, 4)] {
            assert!(w.free[x][y], "doorway ({x}, {y})");
        }
        for (x, y) in [(5, 0), (5, 4), (0, 5), (10, 4), (6, 4)] {
            assert!(!w.free[x][y], "wall ({x}, {y})");
        }
        assert!(w.is_free(w.start()));
    }

    #[test]
    fn the_policy_reaches_the_nearest_free_point() {
        let w = FourRooms::new();
        // Inside a wall cell near its left edge: pushed out to x = 5.
        assert_eq!(w.nearest_free([5.2, 3.5]), [5.0 - EDGE, 3.5]);
        // Outside the world: clamped to its corner.
        assert_eq!(w.nearest_free([-3.0, 20.0]), [0.0, 11.0 - EDGE]);
        assert_eq!(w.nearest_free([2.5, 2.5]), [2.5, 2.5]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let reached: Vec<f32> = (0..1000)
            .flat_map(|_| w.reach([8.5, 8.5], &mut rng))
            .collect();
        let mean_x = reached.chunks(2).map(|p| p[0]).sum::<f32>() / 1000.0;
        assert!((mean_x - 8.5).abs() < 0.01, "{mean_x}");
        assert!(reached.chunks(2).all(|p| w.is_free([p[0], p[1]])));
    }

    #[test]
    fn entropy_is_zero_for_one_cell_and_ln_n_for_uniform_cells() {
        let w = FourRooms::new();
        assert_eq!(w.entropy(&[2.5, 2.5, 2.7, 2.1]), 0.0);
        let uniform: Vec<f32> = w
            .free_cells
            .iter()
            .flat_map(|&(x, y)| [x as f32 + 0.5, y as f32 + 0.5])
            .collect();
        assert!((w.entropy(&uniform) - (104f64).ln()).abs() < 1e-12);
    }
}

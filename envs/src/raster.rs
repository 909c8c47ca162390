//! A 0.25-unit raster of a maze's free space (exact: every wall edge lies on that grid) and
//! shortest free-space paths on it (8-connected Dijkstra; a diagonal move needs both of its
//! orthogonal neighbours free). Used to size episode horizons, and later for oracle subgoals
//! and coverage metrics.

use crate::maze::{Maze, MazeError};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

pub const CELL: f32 = 0.25;

pub struct Raster {
    pub origin: [f32; 2],
    pub cols: usize,
    pub rows: usize,
    pub free: Vec<bool>,
}

impl Raster {
    /// Columns and rows of `maze`'s raster.
    fn size(maze: &Maze) -> (usize, usize) {
        let i = &maze.interior;
        let cols = ((i.x[1] - i.x[0]) / CELL).round() as usize;
        let rows = ((i.y[1] - i.y[0]) / CELL).round() as usize;
        (cols, rows)
    }

    /// How many cells `maze`'s raster has, without making it.
    pub fn cells(maze: &Maze) -> usize {
        let (cols, rows) = Self::size(maze);
        cols * rows
    }

    pub fn new(maze: &Maze) -> Self {
        let origin = [maze.interior.x[0], maze.interior.y[0]];
        let (cols, rows) = Self::size(maze);
        let mut free = vec![false; cols * rows];
        for r in 0..rows {
            for c in 0..cols {
                free[r * cols + c] = maze.is_free(Self::center_of(origin, c, r));
            }
        }
        Self {
            origin,
            cols,
            rows,
            free,
        }
    }

    fn center_of(origin: [f32; 2], c: usize, r: usize) -> [f32; 2] {
        [
            origin[0] + (c as f32 + 0.5) * CELL,
            origin[1] + (r as f32 + 0.5) * CELL,
        ]
    }

    pub fn cell_of(&self, p: [f32; 2]) -> Option<(usize, usize)> {
        let c = ((p[0] - self.origin[0]) / CELL).floor();
        let r = ((p[1] - self.origin[1]) / CELL).floor();
        if c < 0.0 || r < 0.0 || c as usize >= self.cols || r as usize >= self.rows {
            return None;
        }
        Some((c as usize, r as usize))
    }

    pub fn center(&self, cell: (usize, usize)) -> [f32; 2] {
        Self::center_of(self.origin, cell.0, cell.1)
    }

    pub fn free_cells(&self) -> usize {
        self.free.iter().filter(|&&f| f).count()
    }

    fn is_free_cell(&self, c: i64, r: i64) -> bool {
        c >= 0
            && r >= 0
            && (c as usize) < self.cols
            && (r as usize) < self.rows
            && self.free[r as usize * self.cols + c as usize]
    }

    /// Index of the free cell containing `p`, if any.
    fn free_index(&self, p: [f32; 2]) -> Option<usize> {
        let (c, r) = self.cell_of(p)?;
        let i = r * self.cols + c;
        self.free[i].then_some(i)
    }

    fn center_of_index(&self, i: usize) -> [f32; 2] {
        self.center((i % self.cols, i / self.cols))
    }

    /// Dijkstra from cell `from` (8-connected; a diagonal move needs both orthogonal
    /// neighbours free): distances in world units and each cell's predecessor on its
    /// shortest path from `from`. Stops once `until` is settled, when given.
    fn dijkstra(&self, from: usize, until: Option<usize>) -> (Vec<f32>, Vec<usize>) {
        let n = self.cols * self.rows;
        let mut dist = vec![f32::INFINITY; n];
        let mut prev = vec![usize::MAX; n];
        dist[from] = 0.0;
        // Distances are scaled to integers (micro-cells) so the heap can order them exactly.
        let mut heap = BinaryHeap::new();
        heap.push(Reverse((0u64, from)));
        while let Some(Reverse((d, i))) = heap.pop() {
            if Some(i) == until {
                break;
            }
            if (d as f32) * 1e-6 > dist[i] + 1e-3 {
                continue;
            }
            let (c, r) = ((i % self.cols) as i64, (i / self.cols) as i64);
            for (dc, dr) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (nc, nr) = (c + dc, r + dr);
                if !self.is_free_cell(nc, nr) {
                    continue;
                }
                let diagonal = dc != 0 && dr != 0;
                if diagonal && !(self.is_free_cell(c + dc, r) && self.is_free_cell(c, r + dr)) {
                    continue;
                }
                let step = if diagonal {
                    CELL * std::f32::consts::SQRT_2
                } else {
                    CELL
                };
                let j = nr as usize * self.cols + nc as usize;
                let nd = dist[i] + step;
                if nd < dist[j] {
                    dist[j] = nd;
                    prev[j] = i;
                    heap.push(Reverse(((nd * 1e6) as u64, j)));
                }
            }
        }
        (dist, prev)
    }

    /// Shortest free path between the cells of `a` and `b`: its length in world units and
    /// its cell centres from a to b. `None` when either end is blocked or unreachable.
    pub fn shortest_path(&self, a: [f32; 2], b: [f32; 2]) -> Option<(f32, Vec<[f32; 2]>)> {
        let start = self.free_index(a)?;
        let target = self.free_index(b)?;
        let (dist, prev) = self.dijkstra(start, Some(target));
        if !dist[target].is_finite() {
            return None;
        }
        let mut path = vec![target];
        while *path.last().unwrap() != start {
            path.push(prev[*path.last().unwrap()]);
        }
        path.reverse();
        let centres = path.into_iter().map(|i| self.center_of_index(i)).collect();
        Some((dist[target], centres))
    }

    /// The point halfway along the shortest free path from `a` to `b` (the oracle subgoal
    /// of the RIS paper's Figure 4), or `None` when there is no path.
    pub fn midpoint(&self, a: [f32; 2], b: [f32; 2]) -> Option<[f32; 2]> {
        let (len, path) = self.shortest_path(a, b)?;
        let mut walked = 0.0;
        for w in path.windows(2) {
            let step = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            if walked + step >= 0.5 * len {
                return Some(w[1]);
            }
            walked += step;
        }
        path.last().copied()
    }
}

/// Oracle subgoals for many (s, g) pairs: midpoints of shortest free paths, answered from
/// one Dijkstra per goal cell (kept for later queries), so a batch costs a walk along each
/// path instead of a search per pair. Memory grows by 12-16 bytes per raster cell for every
/// distinct goal cell seen and is released past `MAX_GOALS` of them, or past `MAX_BYTES`.
pub struct OracleMidpoints {
    raster: Raster,
    /// Per goal cell: (distance to the goal, next cell toward the goal) for every cell.
    by_goal: std::collections::HashMap<usize, (Vec<f32>, Vec<usize>)>,
}

impl OracleMidpoints {
    const MAX_GOALS: usize = 4096;
    /// The most the kept searches may hold: on a built-in maze (at most 4,096 cells) all
    /// 4,096 goals fit; on a larger maze file fewer are kept (128 at the most cells).
    const MAX_BYTES: usize = 512 << 20;

    /// The most raster cells a maze may have for the oracle: 65,536 (an interior of 64 x 64
    /// units; the built-in mazes have at most 4,096). Each new goal costs a search of them all.
    pub const MAX_CELLS: usize = 1 << 16;

    pub fn new(maze: &Maze) -> Result<Self, MazeError> {
        let cells = Raster::cells(maze);
        if cells > Self::MAX_CELLS {
            return Err(MazeError::Invalid {
                maze: maze.name.clone(),
                origin: maze.origin.clone(),
                reason: format!(
                    "the oracle prior searches the maze's raster of {CELL}-unit cells for each \
                     goal: its {cells} cells exceed the {} allowed",
                    Self::MAX_CELLS
                ),
            });
        }
        Ok(Self {
            raster: Raster::new(maze),
            by_goal: Default::default(),
        })
    }

    /// Halfway along the shortest free path from `s` to `g` (a cell centre), or `None`
    /// when either is outside free space or no path joins them.
    pub fn midpoint(&mut self, s: [f32; 2], g: [f32; 2]) -> Option<[f32; 2]> {
        let from = self.raster.free_index(s)?;
        let goal = self.raster.free_index(g)?;
        let cells = self.raster.free.len().max(1);
        let bytes_per_goal = cells * (size_of::<f32>() + size_of::<usize>());
        let max_goals = (Self::MAX_BYTES / bytes_per_goal).clamp(1, Self::MAX_GOALS);
        if !self.by_goal.contains_key(&goal) && self.by_goal.len() >= max_goals {
            self.by_goal.clear();
        }
        let raster = &self.raster;
        // The graph is symmetric, so predecessors from the goal are next steps toward it.
        let (dist, next) = self
            .by_goal
            .entry(goal)
            .or_insert_with(|| raster.dijkstra(goal, None));
        if !dist[from].is_finite() {
            return None;
        }
        let half = 0.5 * dist[from];
        let mut at = from;
        while at != goal && dist[from] - dist[at] < half {
            at = next[at];
        }
        Some(raster.center_of_index(at))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maze::BUILTIN_MAZES;

    #[test]
    fn straight_path_in_open_space_has_euclidean_length() {
        let u = Maze::resolve("U").unwrap();
        let r = Raster::new(&u);
        let (len, path) = r.shortest_path([-2.125, 0.125], [-2.125, 5.125]).unwrap();
        assert!((len - 5.0).abs() < 1e-4, "{len}");
        assert_eq!(path.len(), 21);
    }

    #[test]
    fn oracle_midpoints_agree_with_the_single_pair_search() {
        for name in ["U", "S"] {
            let maze = Maze::resolve(name).unwrap();
            let r = Raster::new(&maze);
            let mut oracle = OracleMidpoints::new(&maze).unwrap();
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
            let mut checked = 0;
            while checked < 40 {
                let mut draw = || {
                    use rand::Rng;
                    [
                        rng.random_range(maze.interior.x[0]..maze.interior.x[1]),
                        rng.random_range(maze.interior.y[0]..maze.interior.y[1]),
                    ]
                };
                let (s, g) = (draw(), draw());
                let (Some((len, _)), Some(m)) = (r.shortest_path(s, g), oracle.midpoint(s, g))
                else {
                    assert!(oracle.midpoint(s, g).is_none() || r.shortest_path(s, g).is_some());
                    continue;
                };
                // Halfway: the two legs through the oracle midpoint are each about len / 2
                // (ties between equally short paths may differ from the single search).
                let to = r.shortest_path(s, m).unwrap().0;
                let from = r.shortest_path(m, g).unwrap().0;
                assert!(
                    (to + from - len).abs() < 0.8,
                    "{name}: {to} + {from} vs {len}"
                );
                assert!((to - from).abs() < 0.8, "{name}: legs {to} and {from}");
                checked += 1;
            }
        }
    }

    #[test]
    fn the_midpoint_of_the_u_maze_hard_test_is_in_the_passage() {
        let u = Maze::resolve("U").unwrap();
        let r = Raster::new(&u);
        let m = r.midpoint([-2.25, 7.5], [2.25, 7.5]).unwrap();
        // Halfway around the wall: at the bottom passage, near x = 0.
        assert!(m[1] < -6.0 && m[0].abs() < 1.0, "{m:?}");
        assert!(u.is_free(m));
    }

    #[test]
    fn hard_test_paths_go_around_the_walls_and_fit_the_horizon() {
        for name in BUILTIN_MAZES {
            let m = Maze::resolve(name).unwrap();
            let r = Raster::new(&m);
            let (len, path) = r
                .shortest_path(m.hard_test.start.center(), m.hard_test.goal.center())
                .unwrap_or_else(|| panic!("{name}: hard test unreachable"));
            let straight = {
                let (a, b) = (m.hard_test.start.center(), m.hard_test.goal.center());
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
            };
            assert!(
                len > 2.0 * straight,
                "{name}: path {len} vs straight {straight}"
            );
            assert!(path.iter().all(|&p| m.is_free(p)));
            // Horizon: about 3x the shortest path in steps of 0.5, so that the hard test is
            // reachable (this project's choice: docs/DESIGN.md, "Point-mass mazes").
            let steps = len / 0.5;
            let ratio = m.max_episode_steps as f32 / steps;
            eprintln!(
                "{name}: path {len:.2} units = {steps:.0} steps, horizon {}",
                m.max_episode_steps
            );
            assert!(
                (2.5..=4.0).contains(&ratio),
                "{name}: {} steps for a {steps:.0}-step path",
                m.max_episode_steps
            );
        }
    }

    #[test]
    fn the_oracle_refuses_a_raster_too_large_to_search_per_goal() {
        let u = include_str!("../mazes/U.toml");
        let interior = "interior = { x = [-3.75, 3.75], y = [-9.0, 9.0] }";
        // 64 x 64 units is 65,536 cells, the bound; 64.25 wide is over it.
        for (x, fits) in [(32.0, true), (32.125, false)] {
            let text = u.replace(
                interior,
                &format!("interior = {{ x = [-{x}, {x}], y = [-32.0, 32.0] }}"),
            );
            assert_ne!(text, u);
            let maze = Maze::parse(&text, "big").unwrap();
            match OracleMidpoints::new(&maze) {
                Ok(_) => assert!(fits, "{x}"),
                Err(e) => assert!(!fits && e.to_string().contains("oracle prior"), "{x}: {e}"),
            }
        }
    }
}

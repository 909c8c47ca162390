//! Maze layouts as data. A maze is a free interior rectangle, a list of axis-aligned wall
//! boxes inside it, an agent footprint radius and its test configurations, read from a small
//! TOML file: new layouts need no recompile. The four mazes of the RIS paper are built in.
//!
//! Collision model (a documented simplification): the footprint is an axis-aligned square
//! of half-width `agent_radius`. Its Minkowski sum with a wall box is again a box, so free
//! space is "inside the shrunk interior and outside every inflated wall", and an
//! axis-separated sweep against those boxes is exact: it slides along walls and never
//! tunnels, whatever the step size. Near convex wall corners a disc of the same radius could
//! come up to 0.31 units closer than this square does.

use rand::Rng;
use serde::Deserialize;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum MazeError {
    #[error(
        "unknown built-in maze `{0}` (built in: U, S, Pi, omega; or give a path to a .toml file)"
    )]
    Unknown(String),
    #[error("cannot read maze file {path}: {cause}")]
    Read { path: String, cause: std::io::Error },
    #[error("maze file {path} is not valid: {message}")]
    Parse { path: String, message: String },
    #[error("maze `{maze}` ({origin}): {reason}")]
    Invalid {
        maze: String,
        /// The file it came from, or the built-in maze's name.
        origin: String,
        reason: String,
    },
}

/// A closed axis-aligned box `[x0, x1] x [y0, y1]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rect {
    pub x: [f32; 2],
    pub y: [f32; 2],
}

impl Rect {
    pub fn inflate(&self, r: f32) -> Rect {
        Rect {
            x: [self.x[0] - r, self.x[1] + r],
            y: [self.y[0] - r, self.y[1] + r],
        }
    }

    /// True when `p` lies strictly inside (touching the boundary is allowed).
    pub fn strictly_contains(&self, p: [f32; 2]) -> bool {
        p[0] > self.x[0] && p[0] < self.x[1] && p[1] > self.y[0] && p[1] < self.y[1]
    }

    pub fn contains(&self, p: [f32; 2]) -> bool {
        p[0] >= self.x[0] && p[0] <= self.x[1] && p[1] >= self.y[0] && p[1] <= self.y[1]
    }

    pub fn sample(&self, rng: &mut impl Rng) -> [f32; 2] {
        [
            rng.random_range(self.x[0]..=self.x[1]),
            rng.random_range(self.y[0]..=self.y[1]),
        ]
    }

    pub fn center(&self) -> [f32; 2] {
        [0.5 * (self.x[0] + self.x[1]), 0.5 * (self.y[0] + self.y[1])]
    }

    /// Finite corners within [`MAX_COORD`] of the origin, low corner below the high one.
    fn is_proper(&self) -> bool {
        self.x.iter().chain(&self.y).all(|v| v.abs() <= MAX_COORD)
            && self.x[0] < self.x[1]
            && self.y[0] < self.y[1]
    }
}

/// A start box and a goal box; tasks are drawn uniformly inside each.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskBoxes {
    pub start: Rect,
    pub goal: Rect,
}

/// Increasing-horizon goals (RIS Figure 7): boxes of `half_width` around `centers`, started
/// from the hard test's start box.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalSet {
    pub half_width: f32,
    pub centers: Vec<[f32; 2]>,
}

impl GoalSet {
    /// The box of goal `index`, if there is one.
    pub fn goal_box(&self, index: usize) -> Option<Rect> {
        let c = self.centers.get(index)?;
        let h = self.half_width;
        Some(Rect {
            x: [c[0] - h, c[0] + h],
            y: [c[1] - h, c[1] + h],
        })
    }
}

/// How far from the origin a maze file's coordinates may lie: 30x the built-in mazes,
/// whose rasters (`envs::raster`, cells of 0.25) then stay under 16M cells.
pub const MAX_COORD: f32 = 500.0;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct MazeFile {
    name: String,
    interior: Rect,
    wall_thickness: f32,
    agent_radius: f32,
    max_episode_steps: u32,
    #[serde(default)]
    walls: Vec<Rect>,
    hard_test: TaskBoxes,
    goal_set: Option<GoalSet>,
}

/// The most walls a maze file may have: checking that its test goals are reachable cuts
/// the free space into up to (2 x walls + 1)^2 cells ([`FreeCells`]).
pub const MAX_WALLS: usize = 1024;

/// The least share of the interior a maze's free space may be: tasks are drawn by rejection
/// sampling, at about 1 / this many tries per draw at most.
pub const MIN_FREE_FRACTION: f32 = 1e-3;

/// A validated maze with its collision geometry precomputed.
#[derive(Debug, Clone)]
pub struct Maze {
    pub name: String,
    /// The file it was loaded from, or the built-in maze's name (named in errors).
    pub origin: String,
    pub interior: Rect,
    pub wall_thickness: f32,
    pub agent_radius: f32,
    pub max_episode_steps: u32,
    pub walls: Vec<Rect>,
    pub hard_test: TaskBoxes,
    pub goal_set: Option<GoalSet>,
    /// Where the footprint's centre may be: the interior shrunk by the radius...
    center_bounds: Rect,
    /// ...and outside each wall inflated by the radius.
    blocked: Vec<Rect>,
    /// The free space a path joins to the hard test's start: where tasks are drawn from.
    joined: JoinedCells,
}

pub const BUILTIN_MAZES: [&str; 4] = ["U", "S", "Pi", "omega"];

fn builtin_text(name: &str) -> Option<&'static str> {
    Some(match name {
        "U" => include_str!("../mazes/U.toml"),
        "S" => include_str!("../mazes/S.toml"),
        "Pi" => include_str!("../mazes/Pi.toml"),
        "omega" => include_str!("../mazes/omega.toml"),
        _ => return None,
    })
}

impl Maze {
    /// A built-in maze by name, or a maze file if `name_or_path` ends in `.toml`.
    pub fn resolve(name_or_path: &str) -> Result<Self, MazeError> {
        if name_or_path.ends_with(".toml") {
            return Self::load(Path::new(name_or_path));
        }
        let text =
            builtin_text(name_or_path).ok_or_else(|| MazeError::Unknown(name_or_path.into()))?;
        Self::parse(text, name_or_path)
    }

    pub fn load(path: &Path) -> Result<Self, MazeError> {
        let text = std::fs::read_to_string(path).map_err(|source| MazeError::Read {
            path: path.display().to_string(),
            cause: source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses maze TOML; `origin` names the source in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, MazeError> {
        let file: MazeFile = toml::from_str(text).map_err(|e| MazeError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        let bad = |reason: String| MazeError::Invalid {
            maze: file.name.clone(),
            origin: origin.into(),
            reason,
        };
        if !file.interior.is_proper() {
            return Err(bad(format!(
                "interior is not a proper rectangle (low corner below the high one, \
                 coordinates within {MAX_COORD} of 0)"
            )));
        }
        let r = file.agent_radius;
        if !(r.is_finite() && r >= 0.0) {
            return Err(bad("agent_radius must be a non-negative number".into()));
        }
        let max_steps = config::env::MAX_EPISODE_STEPS;
        if !(1..=max_steps).contains(&file.max_episode_steps) {
            return Err(bad(format!(
                "max_episode_steps must be from 1 to {max_steps}, got {}",
                file.max_episode_steps
            )));
        }
        let t = file.wall_thickness;
        if !(t.is_finite() && t > 0.0 && t <= MAX_COORD) {
            return Err(bad(format!(
                "wall_thickness must be a positive number of at most {MAX_COORD}, got {t}"
            )));
        }
        if file.walls.len() > MAX_WALLS {
            return Err(bad(format!(
                "{} walls, more than the {MAX_WALLS} a maze may have",
                file.walls.len()
            )));
        }
        for (i, w) in file.walls.iter().enumerate() {
            if !w.is_proper() {
                return Err(bad(format!("wall {i} is not a proper rectangle")));
            }
        }
        let center_bounds = file.interior.inflate(-r);
        if !center_bounds.is_proper() {
            return Err(bad("interior is narrower than the agent".into()));
        }
        let blocked: Vec<Rect> = file.walls.iter().map(|w| w.inflate(r)).collect();
        // Training tasks are drawn from the free space joined to the hard test's start (a
        // goal in a walled-off pocket would be a task no policy can solve, and would score
        // a success rate that can never reach 1).
        let joined =
            FreeCells::new(center_bounds, &blocked).joined_to(file.hard_test.start.center());
        let maze = Maze {
            blocked,
            center_bounds,
            name: file.name,
            origin: origin.into(),
            interior: file.interior,
            wall_thickness: file.wall_thickness,
            agent_radius: r,
            max_episode_steps: file.max_episode_steps,
            walls: file.walls,
            hard_test: file.hard_test,
            goal_set: file.goal_set,
            joined,
        };
        for (what, rect) in [
            ("hard_test.start", maze.hard_test.start),
            ("hard_test.goal", maze.hard_test.goal),
        ] {
            if !rect.is_proper() || !maze.rect_is_free(&rect) {
                return Err(MazeError::Invalid {
                    maze: maze.name.clone(),
                    origin: origin.into(),
                    reason: format!("{what} is not entirely in free space"),
                });
            }
        }
        // Tasks draw starts and goals by rejection over the interior: free space that is a
        // sliver of it would make each draw take ever longer (a reset that never returns).
        let free = maze.free_fraction();
        if free < MIN_FREE_FRACTION {
            return Err(MazeError::Invalid {
                maze: maze.name.clone(),
                origin: origin.into(),
                reason: format!(
                    "about {free:.1e} of the interior is free space joined to \
                     hard_test.start, less than the {MIN_FREE_FRACTION:.0e} that drawing \
                     tasks by rejection needs"
                ),
            });
        }
        if let Some(set) = &maze.goal_set {
            let h = set.half_width;
            if !(h.is_finite() && h > 0.0) {
                return Err(MazeError::Invalid {
                    maze: maze.name.clone(),
                    origin: origin.into(),
                    reason: format!("goal_set half_width must be a positive number, got {h}"),
                });
            }
            for c in &set.centers {
                let b = Rect {
                    x: [c[0] - set.half_width, c[0] + set.half_width],
                    y: [c[1] - set.half_width, c[1] + set.half_width],
                };
                if !maze.rect_is_free(&b) {
                    return Err(MazeError::Invalid {
                        maze: maze.name.clone(),
                        origin: origin.into(),
                        reason: format!("goal_set centre {c:?} is not in free space"),
                    });
                }
            }
        }
        // The hard test and the goal set are what the agent is scored on: a goal that no
        // free path joins to the hard test's start would score 0 whatever it learns.
        let goals = std::iter::once(("hard_test.goal".to_string(), maze.hard_test.goal.center()))
            .chain(maze.goal_set.iter().flat_map(|set| {
                set.centers
                    .iter()
                    .map(|&c| (format!("goal_set centre {c:?}"), c))
            }));
        for (what, goal) in goals {
            if !maze.joined.contains(goal) {
                return Err(MazeError::Invalid {
                    maze: maze.name.clone(),
                    origin: origin.into(),
                    reason: format!(
                        "{what} cannot be reached from hard_test.start: no free path joins \
                         them for an agent of radius {r}"
                    ),
                });
            }
        }
        Ok(maze)
    }

    /// Where the agent's centre can be: the interior shrunk by the agent's radius.
    pub fn center_bounds(&self) -> Rect {
        self.center_bounds
    }

    /// Whether the footprint centred at `p` overlaps no wall.
    pub fn is_free(&self, p: [f32; 2]) -> bool {
        self.center_bounds.contains(p) && !self.blocked.iter().any(|b| b.strictly_contains(p))
    }

    /// Whether a free point lies within about `r` of `p`: `p` itself or one of 16 points on
    /// the circle of radius `r` around it (a distance scale for points off the free space,
    /// such as planned subgoals; exact where the free space's boxes are wider than `r`).
    pub fn free_within(&self, p: [f32; 2], r: f32) -> bool {
        self.is_free(p)
            || (0..16).any(|i| {
                let a = i as f32 * std::f32::consts::TAU / 16.0;
                self.is_free([p[0] + r * a.cos(), p[1] + r * a.sin()])
            })
    }

    fn rect_is_free(&self, r: &Rect) -> bool {
        // Free space is a union of boxes with edges on the same grid as `r`, so checking the
        // corners and centre is exact for the layouts here (no wall fits inside a test box).
        let pts = [
            [r.x[0], r.y[0]],
            [r.x[0], r.y[1]],
            [r.x[1], r.y[0]],
            [r.x[1], r.y[1]],
            r.center(),
        ];
        pts.iter().all(|&p| self.is_free(p))
            && !self
                .blocked
                .iter()
                .any(|b| b.x[0] < r.x[1] && b.x[1] > r.x[0] && b.y[0] < r.y[1] && b.y[1] > r.y[0])
    }

    /// Whether `p` is free and a free path joins it to the hard test's start.
    pub fn is_joined(&self, p: [f32; 2]) -> bool {
        self.is_free(p) && self.joined.contains(p)
    }

    /// The share of the agent's centre's bounds that tasks are drawn from (free and joined
    /// to the hard test's start), on a 256 x 256 grid.
    fn free_fraction(&self) -> f32 {
        const N: usize = 256;
        let b = self.center_bounds;
        let at = |lo: f32, hi: f32, i: usize| lo + (hi - lo) * (i as f32 + 0.5) / N as f32;
        let free = (0..N * N)
            .filter(|i| self.is_joined([at(b.x[0], b.x[1], i % N), at(b.y[0], b.y[1], i / N)]))
            .count();
        free as f32 / (N * N) as f32
    }

    /// Uniform sample of the free space joined to the hard test's start (rejection
    /// sampling over the interior; in a maze whose free space is all one piece, as the
    /// built-in ones', that is all of it).
    pub fn sample_free(&self, rng: &mut impl Rng) -> [f32; 2] {
        loop {
            let p = self.center_bounds.sample(rng);
            if self.is_joined(p) {
                return p;
            }
        }
    }

    /// Moves the footprint from `p` by `delta`, first along x then along y, stopping at
    /// walls (so it slides along them). Never ends strictly inside a wall.
    pub fn slide(&self, p: [f32; 2], delta: [f32; 2]) -> [f32; 2] {
        let x = self.sweep_axis(p, delta[0], 0);
        let y = self.sweep_axis([x, p[1]], delta[1], 1);
        [x, y]
    }

    fn sweep_axis(&self, p: [f32; 2], d: f32, axis: usize) -> f32 {
        let other = 1 - axis;
        let from = p[axis];
        let mut to = from + d;
        for b in &self.blocked {
            let (lo, hi) = if axis == 0 {
                (b.x[0], b.x[1])
            } else {
                (b.y[0], b.y[1])
            };
            let (olo, ohi) = if axis == 0 {
                (b.y[0], b.y[1])
            } else {
                (b.x[0], b.x[1])
            };
            if !(p[other] > olo && p[other] < ohi) {
                continue;
            }
            if d > 0.0 && from <= lo && to > lo {
                to = lo;
            } else if d < 0.0 && from >= hi && to < hi {
                to = hi;
            }
        }
        let (lo, hi) = if axis == 0 {
            (self.center_bounds.x[0], self.center_bounds.x[1])
        } else {
            (self.center_bounds.y[0], self.center_bounds.y[1])
        };
        to.clamp(lo, hi)
    }
}

/// The free space of the agent's centre cut along every edge of its bounds and of the
/// inflated walls: a grid of cells, each wholly free or wholly inside a wall, two free cells
/// sharing an edge joined. Exact whatever the walls' coordinates (the 0.25 raster of
/// `envs::raster` is exact only for edges on its grid); passing through a single corner
/// point, where two walls touch diagonally, does not count as a path.
struct FreeCells {
    xs: Vec<f32>,
    ys: Vec<f32>,
    free: Vec<bool>,
}

impl FreeCells {
    /// The grid for a footprint centre within `b`, outside the inflated walls `blocked`.
    fn new(b: Rect, blocked: &[Rect]) -> Self {
        fn cuts(bounds: [f32; 2], edges: impl Iterator<Item = f32>) -> Vec<f32> {
            let mut v: Vec<f32> = bounds
                .into_iter()
                .chain(edges.map(|e| e.clamp(bounds[0], bounds[1])))
                .collect();
            v.sort_by(f32::total_cmp);
            v.dedup();
            v
        }
        let xs = cuts(b.x, blocked.iter().flat_map(|w| w.x));
        let ys = cuts(b.y, blocked.iter().flat_map(|w| w.y));
        let cols = xs.len() - 1;
        let mut free = vec![true; cols * (ys.len() - 1)];
        // Edges are cut positions, so a wall covers the cells between its edges' indices.
        let at = |cuts: &[f32], v: f32, bounds: [f32; 2]| {
            cuts.partition_point(|&c| c < v.clamp(bounds[0], bounds[1]))
        };
        for w in blocked {
            for r in at(&ys, w.y[0], b.y)..at(&ys, w.y[1], b.y) {
                for c in at(&xs, w.x[0], b.x)..at(&xs, w.x[1], b.x) {
                    free[r * cols + c] = false;
                }
            }
        }
        Self { xs, ys, free }
    }

    /// The cells a free path joins to the one holding `start`.
    fn joined_to(self, start: [f32; 2]) -> JoinedCells {
        let cols = self.xs.len() - 1;
        let rows = self.ys.len() - 1;
        let mut joined = vec![false; self.free.len()];
        let first = cell_of(&self.xs, &self.ys, start);
        let mut stack = vec![first];
        joined[first] = true;
        while let Some(i) = stack.pop() {
            let (c, r) = (i % cols, i / cols);
            let neighbours = [
                (c > 0).then(|| i - 1),
                (c + 1 < cols).then(|| i + 1),
                (r > 0).then(|| i - cols),
                (r + 1 < rows).then(|| i + cols),
            ];
            for j in neighbours.into_iter().flatten() {
                if self.free[j] && !joined[j] {
                    joined[j] = true;
                    stack.push(j);
                }
            }
        }
        JoinedCells {
            xs: self.xs,
            ys: self.ys,
            joined,
        }
    }
}

/// The cell of the grid cut at `xs` and `ys` holding `p` (the one above and to the right
/// where `p` is on a cut).
fn cell_of(xs: &[f32], ys: &[f32], p: [f32; 2]) -> usize {
    let index = |cuts: &[f32], v: f32| {
        cuts.partition_point(|&c| c <= v)
            .saturating_sub(1)
            .min(cuts.len() - 2)
    };
    index(ys, p[1]) * (xs.len() - 1) + index(xs, p[0])
}

/// The cells of a [`FreeCells`] grid that a free path joins to one point.
#[derive(Debug, Clone)]
struct JoinedCells {
    xs: Vec<f32>,
    ys: Vec<f32>,
    joined: Vec<bool>,
}

impl JoinedCells {
    /// Whether `p`, a point in free space with free space around it, is joined.
    fn contains(&self, p: [f32; 2]) -> bool {
        self.joined[cell_of(&self.xs, &self.ys, p)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raster::Raster;
    use rand::SeedableRng;

    fn all() -> Vec<Maze> {
        BUILTIN_MAZES
            .iter()
            .map(|n| Maze::resolve(n).unwrap())
            .collect()
    }

    #[test]
    fn builtin_mazes_match_the_spec_geometry() {
        let u = Maze::resolve("U").unwrap();
        assert_eq!(
            u.interior,
            Rect {
                x: [-3.75, 3.75],
                y: [-9.0, 9.0]
            }
        );
        assert_eq!(
            u.walls,
            vec![Rect {
                x: [-0.75, 0.75],
                y: [-6.0, 9.0]
            }]
        );
        let s = Maze::resolve("S").unwrap();
        assert_eq!(s.walls.len(), 2);
        assert_eq!(s.goal_set.as_ref().unwrap().centers.len(), 8);
        assert_eq!(Maze::resolve("Pi").unwrap().walls.len(), 5);
        let o = Maze::resolve("omega").unwrap();
        assert_eq!(o.walls.len(), 4);
        assert_eq!(o.goal_set.as_ref().unwrap().centers.len(), 7);
        // Every wall edge lies on the 0.25 grid (envs/mazes/U.toml), so the 0.25 raster is exact.
        for m in all() {
            for w in m.walls.iter().chain([&m.interior]) {
                for v in w.x.iter().chain(&w.y) {
                    assert_eq!((v * 4.0).fract(), 0.0, "{} edge {v}", m.name);
                }
            }
        }
    }

    #[test]
    fn free_space_respects_walls_and_radius() {
        let u = Maze::resolve("U").unwrap();
        assert!(u.is_free([-2.25, 7.5]));
        assert!(!u.is_free([0.0, 0.0])); // inside the wall
        assert!(!u.is_free([-1.0, 0.0])); // within 0.75 of the wall
        assert!(u.is_free([-1.5, 0.0])); // touching is allowed
        assert!(!u.is_free([-3.5, 0.0])); // within 0.75 of the outer wall
        assert!(u.is_free([0.0, -7.5])); // the passage
        let half_from_the_edge = [-1.0, 0.0]; // the free space ends at x = -1.5
        assert!(!u.free_within(half_from_the_edge, 0.4) && u.free_within(half_from_the_edge, 0.6));
        assert!(u.free_within([-1.5, 0.0], 0.0) && !u.free_within([0.0, 0.0], 1.0));
    }

    #[test]
    fn walls_block_and_agent_slides() {
        let u = Maze::resolve("U").unwrap();
        // Moving right into the inner wall stops at its inflated face, y still moves.
        let p = u.slide([-2.0, 0.0], [1.0, 0.4]);
        assert_eq!(p, [-1.5, 0.4]);
        // Far larger than the wall is thick: still no tunnelling.
        let p = u.slide([-2.0, 0.0], [100.0, 0.0]);
        assert_eq!(p, [-1.5, 0.0]);
        // Through the passage nothing blocks.
        let p = u.slide([-2.0, -7.5], [4.0, 0.0]);
        assert_eq!(p, [2.0, -7.5]);
    }

    #[test]
    fn millions_of_random_steps_never_enter_a_wall() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let steps_per_maze = 1_000_000;
        for m in all() {
            let mut p = m.sample_free(&mut rng);
            for i in 0..steps_per_maze {
                // Mostly unit-scale steps, sometimes huge ones, sometimes exact grid values.
                let scale = match i % 100 {
                    0 => 20.0,
                    1..=9 => 0.25,
                    _ => 0.5,
                };
                let d = [
                    rng.random_range(-1.0f32..=1.0) * scale,
                    rng.random_range(-1.0f32..=1.0) * scale,
                ];
                let q = m.slide(p, d);
                assert!(
                    m.is_free(q),
                    "{}: {p:?} + {d:?} -> {q:?} is inside a wall",
                    m.name
                );
                // Never moves further than asked along either axis.
                assert!((q[0] - p[0]).abs() <= d[0].abs() + 1e-6);
                assert!((q[1] - p[1]).abs() <= d[1].abs() + 1e-6);
                p = q;
                if i % 5000 == 0 {
                    p = m.sample_free(&mut rng);
                }
            }
        }
    }

    #[test]
    fn samples_cover_free_space_only() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for m in all() {
            for _ in 0..10_000 {
                assert!(m.is_free(m.sample_free(&mut rng)));
            }
            // Each built-in maze is one piece: tasks are drawn from all of its free space.
            let cells = FreeCells::new(m.center_bounds, &m.blocked);
            assert_eq!(cells.free, m.joined.joined, "{}", m.name);
        }
    }

    #[test]
    fn bad_maze_files_are_rejected_with_reasons() {
        let base = include_str!("../mazes/U.toml");
        let err = Maze::parse(&base.replace("agent_radius", "agent_radiuss"), "x").unwrap_err();
        assert!(matches!(err, MazeError::Parse { .. }), "{err}");
        let err = Maze::parse(&base.replace("[2.0, 2.5]", "[-0.5, 0.5]"), "x").unwrap_err();
        assert!(err.to_string().contains("hard_test.goal"), "{err}");
        let err = Maze::parse(&base.replace("200", "0"), "x").unwrap_err();
        assert!(err.to_string().contains("max_episode_steps"), "{err}");
        assert!(matches!(Maze::resolve("Q"), Err(MazeError::Unknown(_))));
        let interior = "interior = { x = [-3.75, 3.75], y = [-9.0, 9.0] }";
        let omega = include_str!("../mazes/omega.toml");
        for (text, field) in [
            (
                base.replace(
                    interior,
                    "interior = { x = [-3e38, 3e38], y = [-8.0, 8.0] }",
                ),
                "interior",
            ),
            (base.replace("200", "4294967295"), "max_episode_steps"),
            (
                base.replace("wall_thickness = 1.5", "wall_thickness = nan"),
                "wall_thickness",
            ),
            (
                base.replace("wall_thickness = 1.5", "wall_thickness = -100.0"),
                "wall_thickness",
            ),
            (
                omega.replace("half_width = 0.25", "half_width = -0.25"),
                "half_width",
            ),
            (
                omega.replace("half_width = 0.25", "half_width = nan"),
                "half_width",
            ),
        ] {
            assert!(
                text != base && text != omega,
                "{field}: the replacement missed"
            );
            let err = Maze::parse(&text, "x").unwrap_err().to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn a_free_space_too_small_to_draw_tasks_from_is_refused() {
        // Walls leave the box [0, w]^2 of a 20 x 20 interior free: w = 1 is 1/400 of it.
        let maze = |w: f32| {
            format!(
                "name = \"sliver\"\ninterior = {{ x = [-10.0, 10.0], y = [-10.0, 10.0] }}\n\
                 wall_thickness = 1.0\nagent_radius = 0.0\nmax_episode_steps = 10\nwalls = [\n\
                 {{ x = [-11.0, 0.0], y = [-11.0, 11.0] }},\n\
                 {{ x = [{w}, 11.0], y = [-11.0, 11.0] }},\n\
                 {{ x = [-1.0, 11.0], y = [-11.0, 0.0] }},\n\
                 {{ x = [-1.0, 11.0], y = [{w}, 11.0] }},\n]\n\
                 [hard_test]\nstart = {{ x = [0.0, 0.01], y = [0.0, 0.01] }}\n\
                 goal = {{ x = [0.0, 0.01], y = [0.0, 0.01] }}\n"
            )
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let fits = Maze::parse(&maze(1.0), "x").unwrap();
        let p = fits.sample_free(&mut rng);
        assert!(
            (0.0..=1.0).contains(&p[0]) && (0.0..=1.0).contains(&p[1]),
            "{p:?}"
        );
        for w in [0.5, 0.01] {
            let err = Maze::parse(&maze(w), "x").unwrap_err().to_string();
            assert!(err.contains("of the interior is free space"), "{w}: {err}");
        }
    }

    #[test]
    fn a_test_goal_no_free_path_reaches_is_refused() {
        let base = include_str!("../mazes/U.toml");
        let inner = "{ x = [-0.75, 0.75], y = [-6.0, 9.0] }, # passage at the bottom";
        // A wall across the right corridor, from the inner wall to `edge`. Inflated by the
        // agent's 0.75 it leaves the centre a gap of 3.0 - (edge + 0.75) at the outer wall.
        let across = |edge: &str| {
            base.replace(
                inner,
                &format!("{inner}\n  {{ x = [0.75, {edge}], y = [5.0, 5.5] }},"),
            )
        };
        for edge in ["3.75", "2.26"] {
            let text = across(edge);
            assert_ne!(text, base, "the replacement missed");
            let err = Maze::parse(&text, "x").unwrap_err().to_string();
            assert!(
                err.contains("hard_test.goal cannot be reached from hard_test.start"),
                "{edge}: {err}"
            );
        }
        // Loaded from a file, the error names the file.
        let path = std::env::temp_dir().join(format!("gcrl-blocked-{}.toml", std::process::id()));
        std::fs::write(&path, across("3.75")).unwrap();
        let err = Maze::resolve(path.to_str().unwrap())
            .unwrap_err()
            .to_string();
        let _ = std::fs::remove_file(&path);
        assert!(
            err.starts_with(&format!("maze `U` ({}): hard_test.goal", path.display())),
            "{err}"
        );
        // A gap of 0.12, narrower than one cell of the 0.25 raster, still joins them.
        let gap = Maze::parse(&across("2.13"), "x").unwrap();
        assert!(gap.is_free([2.94, 5.25]));
        assert!(Raster::new(&gap)
            .shortest_path(gap.hard_test.start.center(), gap.hard_test.goal.center())
            .is_none());
    }

    #[test]
    fn a_goal_set_centre_no_free_path_reaches_is_refused() {
        Maze::parse(&halves("[[-5.0, 0.0], [-0.75, 9.0]]"), "x").unwrap();
        let err = Maze::parse(&halves("[[-5.0, 0.0], [5.0, 0.0]]"), "x")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("goal_set centre [5.0, 0.0] cannot be reached"),
            "{err}"
        );
    }

    /// A wall from edge to edge splits a 20 x 20 interior; the hard test is on the left.
    fn halves(centers: &str) -> String {
        format!(
            "name = \"halves\"\ninterior = {{ x = [-10.0, 10.0], y = [-10.0, 10.0] }}\n\
             wall_thickness = 1.0\nagent_radius = 0.0\nmax_episode_steps = 10\n\
             walls = [{{ x = [-0.5, 0.5], y = [-11.0, 11.0] }}]\n\
             [hard_test]\nstart = {{ x = [-6.0, -5.0], y = [-6.0, -5.0] }}\n\
             goal = {{ x = [-6.0, -5.0], y = [5.0, 6.0] }}\n\
             [goal_set]\nhalf_width = 0.25\ncenters = {centers}\n"
        )
    }

    #[test]
    fn tasks_are_drawn_only_from_the_free_space_joined_to_the_hard_test() {
        let maze = Maze::parse(&halves("[[-5.0, 0.0]]"), "x").unwrap();
        assert!(maze.is_free([5.0, 0.0]) && !maze.is_joined([5.0, 0.0]));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let draws: Vec<[f32; 2]> = (0..4000).map(|_| maze.sample_free(&mut rng)).collect();
        assert!(
            draws.iter().all(|p| p[0] <= -0.5),
            "a draw right of the wall"
        );
        // Still uniform over the left half: its four quarters each get about a quarter.
        for (x_low, y_low) in [(true, true), (true, false), (false, true), (false, false)] {
            let n = draws
                .iter()
                .filter(|p| (p[0] < -5.25) == x_low && (p[1] < 0.0) == y_low)
                .count();
            assert!((850..1150).contains(&n), "{x_low} {y_low}: {n}");
        }
        // The hard test walled into the box [0, w]^2 of a 20 x 20 interior, the rest free:
        // only the box counts as room to draw tasks from (w = 1 is 1/400 of the interior).
        let boxed = |w: f32| {
            format!(
                "name = \"boxed\"\ninterior = {{ x = [-10.0, 10.0], y = [-10.0, 10.0] }}\n\
                 wall_thickness = 1.0\nagent_radius = 0.0\nmax_episode_steps = 10\nwalls = [\n\
                 {{ x = [-0.1, 0.0], y = [-0.1, {t}] }},\n\
                 {{ x = [{w}, {t}], y = [-0.1, {t}] }},\n\
                 {{ x = [-0.1, {t}], y = [-0.1, 0.0] }},\n\
                 {{ x = [-0.1, {t}], y = [{w}, {t}] }},\n]\n\
                 [hard_test]\nstart = {{ x = [0.0, 0.01], y = [0.0, 0.01] }}\n\
                 goal = {{ x = [0.0, 0.01], y = [0.0, 0.01] }}\n",
                t = w + 0.1
            )
        };
        let fits = Maze::parse(&boxed(1.0), "x").unwrap();
        let p = fits.sample_free(&mut rng);
        assert!(
            (0.0..=1.0).contains(&p[0]) && (0.0..=1.0).contains(&p[1]),
            "{p:?}"
        );
        let err = Maze::parse(&boxed(0.5), "x").unwrap_err().to_string();
        assert!(
            err.contains("free space joined to hard_test.start"),
            "{err}"
        );
    }

    #[test]
    fn a_maze_with_more_walls_than_allowed_is_refused() {
        let wall = "{ x = [9.0, 9.5], y = [9.0, 9.5] },";
        let walls = |n: usize| {
            format!(
                "name = \"many\"\ninterior = {{ x = [-10.0, 10.0], y = [-10.0, 10.0] }}\n\
                 wall_thickness = 1.0\nagent_radius = 0.0\nmax_episode_steps = 10\n\
                 walls = [{}]\n\
                 [hard_test]\nstart = {{ x = [-6.0, -5.0], y = [-6.0, -5.0] }}\n\
                 goal = {{ x = [5.0, 6.0], y = [5.0, 6.0] }}\n",
                wall.repeat(n)
            )
        };
        Maze::parse(&walls(MAX_WALLS), "x").unwrap();
        let err = Maze::parse(&walls(MAX_WALLS + 1), "x")
            .unwrap_err()
            .to_string();
        assert!(err.contains("1025 walls, more than the 1024"), "{err}");
    }
}

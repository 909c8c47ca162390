//! Push-and-reach on rapier3d (Skew-Fit/RIG's Sawyer task, without the arm): a hand moves in
//! the 40 cm x 20 cm table plane by position control (at most 2 cm per axis per step) and can
//! push a puck of radius 4 cm; the goal is a pair of targets, one for the hand and one for the
//! puck, reached when both are within 5 cm (RIS paper appendix C; thesis appendix D.2.2.2).
//!
//! Model: the table is a fixed box (top at z = 0) with a rim of walls that keeps the puck's
//! centre on the table rectangle; the puck is a dynamic cylinder (half height 2 cm, 0.1 kg)
//! that can slide and spin but not tip; the hand is a kinematic cylinder of radius 2 cm whose
//! centre is clipped to the table rectangle and moved along a straight line over the physics
//! steps of a control step, so that rapier resolves the push; table friction stops the puck.
//! The Sawyer arm itself (joint dynamics, the gripper's shape) is not modelled.
//!
//! Observation = achieved goal = goal layout: (hand x, hand y, puck x, puck y), metres.
//! [`PushAndReach::render`] draws an 84 x 84 RGB top-down image for the vision variant.

use rapier3d::prelude::*;

use crate::maze::Rect;
use crate::{
    action_entry, EnvDescription, EnvError, EnvRng, EnvSpec, GoalEnv, GoalKind, GoalReward, Task,
    TaskSampler,
};
use config::RewardKind;

pub const OBS_DIM: usize = 4;
pub const ACT_DIM: usize = 2;
/// Largest hand displacement per axis and step (m).
pub const HAND_STEP: f32 = 0.02;
pub const PUCK_RADIUS: f32 = 0.04;
pub const HAND_RADIUS: f32 = 0.02;
/// Hand and puck must both be this close to their targets (m).
pub const SUCCESS_RADIUS: f32 = 0.05;
pub const MAX_EPISODE_STEPS: u32 = 100;
/// Where the hand's and the puck's centres can be (m).
pub const TABLE: Rect = Rect {
    x: [-0.2, 0.2],
    y: [0.5, 0.7],
};
/// The hard test configuration: hand start, puck start, hand goal, puck goal.
pub const HARD_TEST: [Rect; 4] = [
    Rect {
        x: [0.15, 0.20],
        y: [0.65, 0.70],
    },
    Rect {
        x: [-0.15, -0.10],
        y: [0.55, 0.60],
    },
    Rect {
        x: [-0.20, -0.15],
        y: [0.50, 0.55],
    },
    Rect {
        x: [0.15, 0.20],
        y: [0.65, 0.70],
    },
];
/// Side of the rendered image (pixels).
pub const IMAGE_SIZE: usize = 84;
pub const IMAGE_BYTES: usize = IMAGE_SIZE * IMAGE_SIZE * 3;

const PUCK_HALF_HEIGHT: f32 = 0.02;
const PUCK_MASS: f32 = 0.1;
/// Starts keep the hand this far from the puck's rim.
const START_CLEARANCE: f32 = 0.01;

/// Physical parameters of push-and-reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushParams {
    /// Physics step (s).
    pub physics_dt: f32,
    /// Physics steps per environment step.
    pub frame_skip: u32,
    /// Friction between the puck and the table (and the hand).
    pub friction: f32,
}

impl Default for PushParams {
    fn default() -> Self {
        Self {
            physics_dt: 0.01,
            frame_skip: 5,
            friction: 0.5,
        }
    }
}

/// The hand, the puck and the table in a rapier world.
struct Scene {
    world: PhysicsWorld,
    hand: RigidBodyHandle,
    puck: RigidBodyHandle,
}

impl Scene {
    /// A fresh world (no contact or solver state carries over between episodes).
    fn new(params: &PushParams, hand: [f32; 2], puck: [f32; 2]) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = params.physics_dt;
        let table = world.insert_body(RigidBodyBuilder::fixed());
        let fixed_box = |centre: Vector, half: Vector| {
            ColliderBuilder::cuboid(half.x, half.y, half.z)
                .translation(centre)
                .friction(params.friction)
        };
        world.insert_collider(
            fixed_box(Vector::new(0.0, 0.6, -0.05), Vector::new(1.0, 1.0, 0.05)),
            Some(table),
        );
        // The rim: the puck's centre stays on TABLE, so its faces sit a radius outside it.
        let (x0, x1) = (TABLE.x[0] - PUCK_RADIUS, TABLE.x[1] + PUCK_RADIUS);
        let (y0, y1) = (TABLE.y[0] - PUCK_RADIUS, TABLE.y[1] + PUCK_RADIUS);
        let (t, h) = (0.05, 0.05);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let (hx, hy) = ((x1 - x0) / 2.0 + 2.0 * t, (y1 - y0) / 2.0 + 2.0 * t);
        for (centre, half) in [
            (Vector::new(x0 - t, cy, h), Vector::new(t, hy, h)),
            (Vector::new(x1 + t, cy, h), Vector::new(t, hy, h)),
            (Vector::new(cx, y0 - t, h), Vector::new(hx, t, h)),
            (Vector::new(cx, y1 + t, h), Vector::new(hx, t, h)),
        ] {
            world.insert_collider(fixed_box(centre, half), Some(table));
        }
        // Cylinders are y-aligned in rapier: stand them up along z.
        let upright = Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0);
        let puck = world
            .insert(
                RigidBodyBuilder::dynamic()
                    .translation(Vector::new(puck[0], puck[1], PUCK_HALF_HEIGHT))
                    .enabled_rotations(false, false, true),
                ColliderBuilder::cylinder(PUCK_HALF_HEIGHT, PUCK_RADIUS)
                    .rotation(upright)
                    .mass(PUCK_MASS)
                    .friction(params.friction),
            )
            .0;
        let hand = world
            .insert(
                RigidBodyBuilder::kinematic_position_based().translation(Vector::new(
                    hand[0],
                    hand[1],
                    PUCK_HALF_HEIGHT + 0.001,
                )),
                ColliderBuilder::cylinder(PUCK_HALF_HEIGHT, HAND_RADIUS)
                    .rotation(upright)
                    .friction(params.friction),
            )
            .0;
        Self { world, hand, puck }
    }

    fn xy(&self, body: RigidBodyHandle) -> [f32; 2] {
        let p = self.world.bodies[body].translation();
        [p.x, p.y]
    }
}

/// The push-and-reach task.
pub struct PushAndReach {
    params: PushParams,
    description: EnvDescription,
    scene: Scene,
    obs: [f32; OBS_DIM],
    goal: [f32; OBS_DIM],
}

impl PushAndReach {
    /// `max_episode_steps` overrides the horizon of 100 steps.
    pub fn new(params: PushParams, max_episode_steps: Option<u32>) -> Self {
        let [hand, puck, hand_goal, puck_goal] = HARD_TEST.map(|r| r.center());
        let scene = Scene::new(&params, hand, puck);
        let mut env = Self {
            params,
            description: describe(max_episode_steps),
            scene,
            obs: [0.0; OBS_DIM],
            goal: [hand_goal[0], hand_goal[1], puck_goal[0], puck_goal[1]],
        };
        env.observe();
        env
    }

    fn observe(&mut self) {
        let [hx, hy] = self.scene.xy(self.scene.hand);
        let [px, py] = self.scene.xy(self.scene.puck);
        self.obs = [hx, hy, px, py];
    }

    /// A start with the hand clear of the puck.
    fn sample_start(hand: Rect, puck: Rect, rng: &mut EnvRng) -> Vec<f32> {
        loop {
            let (h, p) = (hand.sample(rng), puck.sample(rng));
            if start_is_clear(h, p) {
                return vec![h[0], h[1], p[0], p[1]];
            }
        }
    }

    /// Draws the scene top-down into `image` (RGB, row-major, 84 x 84, +y up): the table
    /// grey, the puck blue, the hand red, outside the table black. The image covers the
    /// square of side 0.48 m around the table's centre, the rim included.
    pub fn render(&self, image: &mut [u8; IMAGE_BYTES]) {
        const TABLE_RGB: [u8; 3] = [128, 128, 128];
        const PUCK_RGB: [u8; 3] = [40, 90, 220];
        const HAND_RGB: [u8; 3] = [220, 50, 50];
        let [hx, hy, px, py] = self.obs;
        let table = TABLE.inflate(PUCK_RADIUS);
        for (i, row) in image.chunks_exact_mut(IMAGE_SIZE * 3).enumerate() {
            for (j, pixel) in row.chunks_exact_mut(3).enumerate() {
                let [x, y] = pixel_centre(i, j);
                let inside =
                    |cx: f32, cy: f32, r: f32| (x - cx).powi(2) + (y - cy).powi(2) <= r * r;
                let rgb = if inside(hx, hy, HAND_RADIUS) {
                    HAND_RGB
                } else if inside(px, py, PUCK_RADIUS) {
                    PUCK_RGB
                } else if table.contains([x, y]) {
                    TABLE_RGB
                } else {
                    [0, 0, 0]
                };
                pixel.copy_from_slice(&rgb);
            }
        }
    }
}

/// World xy of pixel (row `i`, column `j`)'s centre.
pub fn pixel_centre(i: usize, j: usize) -> [f32; 2] {
    let side = 0.48;
    let s = side / IMAGE_SIZE as f32;
    let (cx, cy) = (
        (TABLE.x[0] + TABLE.x[1]) / 2.0,
        (TABLE.y[0] + TABLE.y[1]) / 2.0,
    );
    [
        cx - side / 2.0 + (j as f32 + 0.5) * s,
        cy + side / 2.0 - (i as f32 + 0.5) * s,
    ]
}

fn start_is_clear(hand: [f32; 2], puck: [f32; 2]) -> bool {
    let d = ((hand[0] - puck[0]).powi(2) + (hand[1] - puck[1]).powi(2)).sqrt();
    d >= HAND_RADIUS + PUCK_RADIUS + START_CLEARANCE
}

fn goal_of(hand: [f32; 2], puck: [f32; 2]) -> Vec<f32> {
    vec![hand[0], hand[1], puck[0], puck[1]]
}

/// A training task: hand and puck anywhere on the table (apart), goals likewise.
pub(crate) fn task(rng: &mut EnvRng) -> Task {
    Task {
        start: PushAndReach::sample_start(TABLE, TABLE, rng),
        goal: goal_of(TABLE.sample(rng), TABLE.sample(rng)),
    }
}

/// Push-and-reach's dimensions, reward and goal bounds, without building its physics.
pub fn describe(max_episode_steps: Option<u32>) -> EnvDescription {
    let (x, y) = ((TABLE.x[0], TABLE.x[1]), (TABLE.y[0], TABLE.y[1]));
    EnvDescription {
        spec: EnvSpec {
            obs_dim: OBS_DIM,
            goal_dim: OBS_DIM,
            act_dim: ACT_DIM,
            max_episode_steps: max_episode_steps.unwrap_or(MAX_EPISODE_STEPS) as usize,
        },
        goal_reward: GoalReward {
            goal_dim: OBS_DIM,
            points: 2,
            success_radius: SUCCESS_RADIUS,
            kind: RewardKind::Sparse,
            goals: GoalKind::Positions,
        },
        goal_bounds: vec![x, y, x, y],
        tasks: TaskSampler::PushAndReach,
    }
}

impl GoalEnv for PushAndReach {
    fn description(&self) -> &EnvDescription {
        &self.description
    }

    fn sample_hard_task(&self, rng: &mut EnvRng) -> Task {
        let [hand, puck, hand_goal, puck_goal] = HARD_TEST;
        Task {
            start: Self::sample_start(hand, puck, rng),
            goal: goal_of(hand_goal.sample(rng), puck_goal.sample(rng)),
        }
    }

    fn reset(&mut self, task: &Task) -> Result<(), EnvError> {
        let shape = |what, got: usize| EnvError::Shape {
            what,
            got,
            expected: OBS_DIM,
        };
        let start: [f32; OBS_DIM] = task.start[..]
            .try_into()
            .map_err(|_| shape("start (hand xy, puck xy)", task.start.len()))?;
        let goal: [f32; OBS_DIM] = task.goal[..]
            .try_into()
            .map_err(|_| shape("goal (hand xy, puck xy)", task.goal.len()))?;
        let (hand, puck) = ([start[0], start[1]], [start[2], start[3]]);
        if !TABLE.contains(hand) {
            return Err(EnvError::NotFree("hand start (off the table)"));
        }
        if !TABLE.contains(puck) {
            return Err(EnvError::NotFree("puck start (off the table)"));
        }
        if !start_is_clear(hand, puck) {
            return Err(EnvError::NotFree("hand start (overlaps the puck)"));
        }
        self.scene = Scene::new(&self.params, hand, puck);
        self.goal = goal;
        self.observe();
        Ok(())
    }

    /// Moves the hand by `HAND_STEP * clip(action)` (clipped to the table; non-finite entries
    /// act as 0), along a straight line over the control step's physics steps.
    fn step(&mut self, action: &[f32]) {
        let from = self.scene.world.bodies[self.scene.hand].translation();
        let to = Vector::new(
            (from.x + action_entry(action, 0) * HAND_STEP).clamp(TABLE.x[0], TABLE.x[1]),
            (from.y + action_entry(action, 1) * HAND_STEP).clamp(TABLE.y[0], TABLE.y[1]),
            from.z,
        );
        let n = self.params.frame_skip;
        for k in 1..=n {
            let target = from.lerp(to, k as f32 / n as f32);
            self.scene.world.bodies[self.scene.hand].set_next_kinematic_translation(target);
            self.scene.world.step();
        }
        self.observe();
    }

    fn observation(&self) -> &[f32] {
        &self.obs
    }

    fn achieved_goal(&self) -> &[f32] {
        &self.obs
    }

    fn desired_goal(&self) -> &[f32] {
        &self.goal
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn env_at(hand: [f32; 2], puck: [f32; 2]) -> PushAndReach {
        let mut env = PushAndReach::new(PushParams::default(), None);
        env.reset(&Task {
            start: vec![hand[0], hand[1], puck[0], puck[1]],
            goal: vec![0.0, 0.6, 0.0, 0.6],
        })
        .unwrap();
        env
    }

    fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    #[test]
    fn the_puck_moves_only_when_pushed() {
        let puck = [0.1, 0.6];
        let mut env = env_at([-0.15, 0.52], puck);
        // The hand wanders on the far side of the table, never within reach of the puck.
        let mut rng = EnvRng::seed_from_u64(1);
        for _ in 0..200 {
            let a = [rng.random_range(-1.0..0.3), rng.random_range(-1.0..1.0)];
            env.step(&a);
            let o = env.observation();
            assert!(dist([o[0], o[1]], puck) > HAND_RADIUS + PUCK_RADIUS + 0.02);
            assert!(dist([o[2], o[3]], puck) < 1e-4, "puck drifted to {o:?}");
        }
        // Pushed along +x from behind, it moves along +x, ahead of the hand...
        let mut env = env_at([-0.1, 0.6], [0.0, 0.6]);
        for _ in 0..5 {
            env.step(&[1.0, 0.0]);
        }
        let o = env.observation().to_vec();
        assert!(o[2] > 0.03, "puck at {o:?}");
        assert!((o[3] - 0.6).abs() < 0.01, "puck left its line: {o:?}");
        assert!(
            o[2] - o[0] >= HAND_RADIUS + PUCK_RADIUS - 0.005,
            "hand went through: {o:?}"
        );
        // ...and stops by friction once the hand stops.
        env.step(&[0.0, 0.0]);
        env.step(&[0.0, 0.0]);
        let before = env.observation()[2];
        for _ in 0..20 {
            env.step(&[0.0, 0.0]);
        }
        assert!((env.observation()[2] - before).abs() < 1e-3);
    }

    #[test]
    fn the_hand_moves_at_most_two_centimetres_and_stays_on_the_table() {
        let mut env = env_at([0.0, 0.6], [0.15, 0.52]);
        env.step(&[0.5, -1.0]);
        let o = env.observation();
        assert!(
            (o[0] - 0.01).abs() < 1e-5 && (o[1] - 0.58).abs() < 1e-5,
            "{o:?}"
        );
        env.step(&[f32::NAN, 7.0]);
        assert!((env.observation()[1] - 0.60).abs() < 1e-5);
        for _ in 0..30 {
            env.step(&[-1.0, 1.0]);
        }
        let o = env.observation();
        assert_eq!((o[0], o[1]), (TABLE.x[0], TABLE.y[1]));
    }

    #[test]
    fn the_puck_stays_on_the_table_when_pushed_into_the_rim() {
        let mut env = env_at([0.08, 0.6], [0.16, 0.6]);
        for _ in 0..20 {
            env.step(&[1.0, 0.0]);
        }
        let o = env.observation();
        assert!(o[2] <= TABLE.x[1] + 1e-3, "puck off the table: {o:?}");
    }

    #[test]
    fn success_needs_both_hand_and_puck_within_five_centimetres() {
        let r = PushAndReach::new(PushParams::default(), None).goal_reward();
        let goal = [0.0, 0.6, 0.1, 0.65];
        // (achieved, success) worked out by hand: distances in cm in the comments.
        let cases = [
            ([0.0, 0.6, 0.1, 0.65], 1.0),    // both on target
            ([0.03, 0.63, 0.12, 0.61], 1.0), // hand 4.24, puck 4.47
            ([0.05, 0.61, 0.1, 0.65], 0.0),  // hand 5.10
            ([0.0, 0.6, 0.1, 0.71], 0.0),    // puck 6
            ([0.04, 0.6, 0.1, 0.701], 0.0),  // hand 4, puck 5.1
            ([0.2, 0.5, -0.2, 0.7], 0.0),    // both far
        ];
        let mut out = [0.0; 6];
        let achieved: Vec<f32> = cases.iter().flat_map(|c| c.0).collect();
        let desired: Vec<f32> = cases.iter().flat_map(|_| goal).collect();
        r.is_success(&achieved, &desired, &mut out);
        assert_eq!(out.to_vec(), cases.iter().map(|c| c.1).collect::<Vec<_>>());
        // The distance is the larger of the two.
        assert!((r.distance(&cases[1].0, &goal) - 0.02f32.hypot(0.04)).abs() < 1e-6);
    }

    #[test]
    fn tasks_and_bad_starts() {
        let mut env = PushAndReach::new(PushParams::default(), None);
        let mut rng = EnvRng::seed_from_u64(2);
        for _ in 0..100 {
            let t = env.sample_hard_task(&mut rng);
            let [h, p, hg, pg] = HARD_TEST;
            assert!(h.contains([t.start[0], t.start[1]]) && p.contains([t.start[2], t.start[3]]));
            assert!(hg.contains([t.goal[0], t.goal[1]]) && pg.contains([t.goal[2], t.goal[3]]));
            env.reset(&env.sample_task(&mut rng)).unwrap();
        }
        let task = |start: Vec<f32>| Task {
            start,
            goal: vec![0.0, 0.6, 0.0, 0.6],
        };
        assert!(matches!(
            env.reset(&task(vec![0.0, 0.6])),
            Err(EnvError::Shape { .. })
        ));
        assert!(
            env.reset(&task(vec![0.0, 0.6, 0.03, 0.6])).is_err(),
            "overlap"
        );
        assert!(
            env.reset(&task(vec![0.5, 0.6, 0.0, 0.6])).is_err(),
            "off the table"
        );
    }

    #[test]
    fn rendering_shows_the_hand_and_the_puck_where_they_are() {
        let mut env = env_at([-0.1, 0.55], [0.1, 0.65]);
        let mut image = [0u8; IMAGE_BYTES];
        env.render(&mut image);
        let centroid = |rgb: [u8; 3], image: &[u8; IMAGE_BYTES]| {
            let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
            for i in 0..IMAGE_SIZE {
                for j in 0..IMAGE_SIZE {
                    let k = 3 * (i * IMAGE_SIZE + j);
                    if image[k..k + 3] == rgb {
                        let [x, y] = pixel_centre(i, j);
                        (sx, sy, n) = (sx + x, sy + y, n + 1.0);
                    }
                }
            }
            ([sx / n, sy / n], n)
        };
        let pixel = 0.48 / IMAGE_SIZE as f32;
        let (hand, hand_pixels) = centroid([220, 50, 50], &image);
        let (puck, puck_pixels) = centroid([40, 90, 220], &image);
        assert!(dist(hand, [-0.1, 0.55]) < pixel, "{hand:?}");
        assert!(dist(puck, [0.1, 0.65]) < pixel, "{puck:?}");
        // Disc areas in pixels: pi r^2 / pixel^2 (about 11 and 48).
        let area = |r: f32| std::f32::consts::PI * r * r / (pixel * pixel);
        assert!((hand_pixels - area(HAND_RADIUS)).abs() < 0.3 * area(HAND_RADIUS));
        assert!((puck_pixels - area(PUCK_RADIUS)).abs() < 0.2 * area(PUCK_RADIUS));
        env.step(&[1.0, 0.0]);
        let mut moved = [0u8; IMAGE_BYTES];
        env.render(&mut moved);
        let (hand2, _) = centroid([220, 50, 50], &moved);
        assert!((hand2[0] - hand[0] - HAND_STEP).abs() < pixel, "{hand2:?}");
    }

    #[test]
    fn environments_are_send() {
        fn send<T: Send>() {}
        send::<PushAndReach>();
    }

    #[test]
    fn the_same_actions_give_bit_identical_trajectories() {
        let run = |env: &mut PushAndReach| {
            let mut rng = EnvRng::seed_from_u64(8);
            env.reset(&env.sample_task(&mut rng)).unwrap();
            let mut trace = Vec::new();
            for _ in 0..300 {
                let a = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                env.step(&a);
                trace.extend(env.observation().iter().map(|x| x.to_bits()));
            }
            trace
        };
        let mut a = PushAndReach::new(PushParams::default(), None);
        let mut b = PushAndReach::new(PushParams::default(), None);
        let first = run(&mut a);
        assert_eq!(first, run(&mut b));
        assert_eq!(first, run(&mut a));
    }
}

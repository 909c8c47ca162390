//! The RIS quadruped ant on rapier3d: a torso sphere with four two-segment legs, eight
//! torque-driven hinges, in one of the mazes (walls are static boxes).
//!
//! Body (the MuJoCo model of the public RIS reference code, github.com/elliotchanesane31/RIS,
//! whose ant mazes come from the LEAP code: RIS paper appendix C): torso sphere of
//! radius 0.25; per leg a fixed "aux" capsule (0 -> 0.2 d), a thigh (0.2 d -> 0.4 d) and a
//! shin (0.4 d -> 0.8 d), d = (+-1, +-1, 0), capsule radius 0.08; hips turn about z within
//! +-30 deg, ankles about the horizontal axis across the leg within [30, 70] deg (sign per
//! leg); density 5, friction 1, torque = gear 10 x action, joint damping 1.
//!
//! Deviations from MuJoCo, and why:
//! - **No armature.** MuJoCo adds a rotor inertia of 1 to each joint's generalised inertia;
//!   rapier has no joint-space inertia (adding it to the links also slows the whole body's
//!   rotations, and a rank-one added inertia made the solver blow up). Each actuator is a
//!   velocity motor instead, torque and damping solved implicitly (see [`AntBody::step`]),
//!   so a joint behaves like a damped servo (speed about torque / damping) instead of having
//!   a 1 s time constant. As explicit torques, 10 Nm on the 0.04 kg links blew up at 0.03 s.
//! - **Soft plus hard joint limits** and 10 solver substeps per physics step (rapier's
//!   default is 4), for the reasons and with the overshoot measured in [`AntBody::step`].
//! - **Physics step 0.05 s x 3** instead of 0.03 s x 5: the same 0.15 s control step, but
//!   rapier substeps every physics step (10 x 5 ms), and fewer, longer steps save collision
//!   detection: 1.4x the speed of 0.03 s x 5 with 8 substeps (`cargo bench -p envs --bench
//!   throughput`, interleaved), which alone ran at 0.96x MuJoCo's Ant-v5. Both are
//!   configurable (`[env] physics_dt`, `frame_skip`).
//! - **Impulse joints, not multibody joints**: 4-5x faster per physics step (measured on
//!   this project's machine with rapier3d 0.36, one thread: 30-35k physics steps/s against
//!   ~7.5k/s) and no worse at holding limits; the joints stretch by millimetres.
//! - **Orientation encoding**: the first two columns of the torso's rotation matrix (6
//!   numbers, continuous) in place of MuJoCo's quaternion (4 numbers, double cover).
//! - **Joint order**: hip 1, ankle 1, ..., hip 4, ankle 4 (MuJoCo's qpos order) for both
//!   actions and observations; gym's Ant lists its actuators in a rotated order.
//! - Self-collision off (collision groups), as in the reference model; legs collide with
//!   the floor and the walls (boxes 2 units tall).
//! - The goal is the full state layout (as in the RIS reference code) with the goal's xy,
//!   the reset height, joints and orientation, zero velocities; success looks at xy only.

use rapier3d::prelude::*;

use crate::maze::{Maze, Rect};
use crate::{
    action_entry, EnvDescription, EnvError, EnvRng, EnvSpec, GoalEnv, GoalReward, Task, TaskSampler,
};

/// Observation = achieved goal = goal layout: xy, z, orientation (6), joint angles (8),
/// torso linear and angular velocity (6), joint velocities (8).
pub const OBS_DIM: usize = 31;
pub const ACT_DIM: usize = 8;
/// Torso height of the reset pose and of goal states.
pub const RESET_Z: f32 = 0.565;
/// Joint angles of the reset pose and of goal states (hip, ankle per leg).
pub const RESET_JOINTS: [f32; 8] = [0.0, 1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0];
/// Episode length of the RIS ant mazes.
pub const MAX_EPISODE_STEPS: u32 = 600;
/// Success radius (xy) of every maze task.
pub const SUCCESS_RADIUS: f32 = 0.5;

const TORSO_RADIUS: f32 = 0.25;
const LEG_RADIUS: f32 = 0.08;
const WALL_HEIGHT: f32 = 2.0;
const ANT: Group = Group::GROUP_1;
const SCENERY: Group = Group::GROUP_2;

/// Physical parameters of the ant; the defaults are the reference model's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntParams {
    /// Physics step (s).
    pub physics_dt: f32,
    /// Physics steps per environment step (control step = `physics_dt * frame_skip`).
    pub frame_skip: u32,
    /// Torque (Nm) at |action| = 1.
    pub gear: f32,
    /// Joint damping (Nm s / rad); must be positive (the actuators are damped motors).
    pub damping: f32,
    /// Stiffness (Nm / rad) of the soft joint limits.
    pub limit_stiffness: f32,
    pub density: f32,
    pub friction: f32,
    /// Rapier's solver substeps per physics step. Its default of 4 held the joints of only
    /// the first-built leg well (see [`AntBody::step`]); 10 (5 ms substeps) holds all four.
    pub solver_iterations: usize,
}

impl Default for AntParams {
    fn default() -> Self {
        Self {
            physics_dt: 0.05,
            frame_skip: 3,
            gear: 10.0,
            damping: 1.0,
            limit_stiffness: 300.0,
            density: 5.0,
            friction: 1.0,
            solver_iterations: 10,
        }
    }
}

/// Where an ant starts: torso xy, yaw (rad), joint angles; upright at [`RESET_Z`], at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntPose {
    pub xy: [f32; 2],
    pub yaw: f32,
    pub joints: [f32; 8],
}

/// One hinge: which bodies it joins, its axis in the parent's frame, its range.
#[derive(Debug, Clone, Copy)]
struct Hinge {
    parent: RigidBodyHandle,
    child: RigidBodyHandle,
    axis: Vector,
    range: [f32; 2],
    joint: ImpulseJointHandle,
}

/// Leg directions in MuJoCo's order (front left, front right, back, right back).
const LEG_DIRS: [[f32; 2]; 4] = [[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]];

/// Ankle axis and range (rad) of each leg; the positive direction bends legs 1 and 4 down
/// and legs 2 and 3 up, hence the mirrored ranges.
fn ankle(leg: usize) -> (Vector, [f32; 2]) {
    let (lo, hi) = (30f32.to_radians(), 70f32.to_radians());
    match leg {
        0 => (Vector::new(-1.0, 1.0, 0.0).normalize(), [lo, hi]),
        1 => (Vector::new(1.0, 1.0, 0.0).normalize(), [-hi, -lo]),
        2 => (Vector::new(-1.0, 1.0, 0.0).normalize(), [-hi, -lo]),
        _ => (Vector::new(1.0, 1.0, 0.0).normalize(), [lo, hi]),
    }
}

const HIP_RANGE_DEG: f32 = 30.0;

/// An ant in a static scene of boxes (floor and walls): the physics world and its handles.
pub struct AntBody {
    world: PhysicsWorld,
    params: AntParams,
    torso: RigidBodyHandle,
    hinges: [Hinge; 8],
}

impl AntBody {
    /// A fresh world with the ant at `pose` among `walls` (xy rectangles, `WALL_HEIGHT` tall).
    /// Every reset builds a new world, so no contact or solver state carries over between
    /// episodes (a trajectory depends only on its pose and actions).
    pub fn new(params: AntParams, walls: &[Rect], pose: &AntPose) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = params.physics_dt;
        world.integration_parameters.num_solver_iterations = params.solver_iterations;
        let scenery = |b: ColliderBuilder| {
            b.friction(params.friction)
                .collision_groups(InteractionGroups::new(
                    SCENERY,
                    ANT,
                    InteractionTestMode::And,
                ))
        };
        let ground = world.insert_body(RigidBodyBuilder::fixed());
        world.insert_collider(
            scenery(ColliderBuilder::cuboid(1e3, 1e3, 0.5))
                .translation(Vector::new(0.0, 0.0, -0.5)),
            Some(ground),
        );
        for w in walls {
            let (cx, cy) = ((w.x[0] + w.x[1]) / 2.0, (w.y[0] + w.y[1]) / 2.0);
            let (hx, hy) = ((w.x[1] - w.x[0]) / 2.0, (w.y[1] - w.y[0]) / 2.0);
            world.insert_collider(
                scenery(ColliderBuilder::cuboid(hx, hy, WALL_HEIGHT / 2.0))
                    .translation(Vector::new(cx, cy, WALL_HEIGHT / 2.0)),
                Some(ground),
            );
        }
        let part = |b: ColliderBuilder| {
            b.density(params.density)
                .friction(params.friction)
                .collision_groups(InteractionGroups::new(
                    ANT,
                    SCENERY,
                    InteractionTestMode::And,
                ))
        };
        let body = |pose: Pose| RigidBodyBuilder::dynamic().pose(pose).can_sleep(false);

        let torso_pose = Pose::from_parts(
            Vector::new(pose.xy[0], pose.xy[1], RESET_Z),
            Rotation::from_rotation_z(pose.yaw),
        );
        let torso = world
            .insert(body(torso_pose), part(ColliderBuilder::ball(TORSO_RADIUS)))
            .0;
        let mut hinges = Vec::with_capacity(8);
        for (leg, dir) in LEG_DIRS.iter().enumerate() {
            let d = Vector::new(dir[0], dir[1], 0.0);
            world.insert_collider(
                part(ColliderBuilder::capsule_from_endpoints(
                    Vector::ZERO,
                    0.2 * d,
                    LEG_RADIUS,
                )),
                Some(torso),
            );
            let hip_axis = Vector::Z;
            let (ankle_axis, ankle_range) = ankle(leg);
            let hip = pose.joints[2 * leg];
            let ank = pose.joints[2 * leg + 1];
            // Forward kinematics of the reset pose: each link's frame sits at its joint, with
            // the parent's orientation turned by the joint angle.
            let thigh_pose = Pose::from_parts(
                torso_pose.transform_point(0.2 * d),
                torso_pose.rotation * Rotation::from_axis_angle(hip_axis, hip),
            );
            let shin_pose = Pose::from_parts(
                thigh_pose.transform_point(0.2 * d),
                thigh_pose.rotation * Rotation::from_axis_angle(ankle_axis, ank),
            );
            let capsule = |len: f32| {
                part(ColliderBuilder::capsule_from_endpoints(
                    Vector::ZERO,
                    len * d,
                    LEG_RADIUS,
                ))
            };
            let thigh = world.insert(body(thigh_pose), capsule(0.2)).0;
            let shin = world.insert(body(shin_pose), capsule(0.4)).0;
            let hip_range = HIP_RANGE_DEG.to_radians();
            for (parent, child, axis, range) in [
                (torso, thigh, hip_axis, [-hip_range, hip_range]),
                (thigh, shin, ankle_axis, ankle_range),
            ] {
                let joint = RevoluteJointBuilder::new(axis)
                    .local_anchor1(0.2 * d)
                    .local_anchor2(Vector::ZERO)
                    .limits(range)
                    .motor_model(MotorModel::ForceBased)
                    .motor_velocity(0.0, params.damping)
                    .contacts_enabled(false);
                let joint = world.insert_impulse_joint(parent, child, joint);
                hinges.push(Hinge {
                    parent,
                    child,
                    axis,
                    range,
                    joint,
                });
            }
        }
        Self {
            world,
            params,
            torso,
            hinges: hinges.try_into().expect("eight hinges"),
        }
    }

    /// One control step: torques `gear * clip(action)` held for `frame_skip` physics steps
    /// (non-finite entries act as 0).
    ///
    /// A torque tau with damping d is the motor law d (tau / d - v) = tau - d v, so each
    /// actuator is a velocity motor (target tau / d, force-based gain d) that the solver
    /// applies implicitly. As explicit body torques instead, 10 Nm on a 0.04 kg link with
    /// 0.03 s steps turned into hundreds of rad/s in one step and the ant jumped.
    ///
    /// Joint limits are enforced twice: by rapier's revolute limits and, outside the range,
    /// by a spring of stiffness `limit_stiffness` back to the limit in the same motor. With
    /// rapier's default 4 solver substeps, the limits of legs 2-4 (in build order) held far
    /// worse than leg 1's (a joint started 0.22 rad outside its range came back 0.09 rad per
    /// step on leg 1, 0.02 on legs 2-4; random actions pushed ankles 1.3 rad past their
    /// limits). With 8-12 substeps and the spring, the worst transient overshoot of any joint
    /// under 3e4 random steps was 0.3-0.4 rad (MuJoCo's limits are soft too); the 10^5-step
    /// test bounds it by 0.6. Multibody joints were no better here (0.1-0.37 rad, and the
    /// ant flipped over more often).
    pub fn step(&mut self, action: &[f32]) {
        let d = self.params.damping;
        let k = self.params.limit_stiffness;
        let mut speed = [0.0f32; ACT_DIM];
        for (i, s) in speed.iter_mut().enumerate() {
            *s = action_entry(action, i) * self.params.gear / d;
        }
        for _ in 0..self.params.frame_skip {
            let angles = self.joint_angles();
            for ((h, &s), q) in self.hinges.iter().zip(&speed).zip(angles) {
                // F = stiffness (limit - q) + d (s - v) = spring + torque - d v.
                let (limit, stiffness) = if q > h.range[1] {
                    (h.range[1], k)
                } else if q < h.range[0] {
                    (h.range[0], k)
                } else {
                    (q, 0.0)
                };
                if let Some(j) = self.world.impulse_joints.get_mut(h.joint, false) {
                    j.data.set_motor(JointAxis::AngX, limit, s, stiffness, d);
                }
            }
            self.world.step();
        }
    }

    pub fn torso_position(&self) -> Vector {
        self.world.bodies[self.torso].translation()
    }

    /// Hinge angles (rad, rapier's and the limits' sign convention): the twist of the
    /// child's rotation relative to its parent about the hinge axis.
    pub fn joint_angles(&self) -> [f32; 8] {
        self.hinges.map(|h| {
            let rel = self.world.bodies[h.parent].rotation().inverse()
                * *self.world.bodies[h.child].rotation();
            let rel = if rel.w < 0.0 { -rel } else { rel };
            2.0 * Vector::new(rel.x, rel.y, rel.z).dot(h.axis).atan2(rel.w)
        })
    }

    /// Writes the 31-number state (see [`OBS_DIM`]).
    pub fn observe(&self, out: &mut [f32; OBS_DIM]) {
        let torso = &self.world.bodies[self.torso];
        let p = torso.translation();
        let r = torso.rotation();
        let (ex, ey) = (*r * Vector::X, *r * Vector::Y);
        out[..9].copy_from_slice(&[p.x, p.y, p.z, ex.x, ex.y, ex.z, ey.x, ey.y, ey.z]);
        out[9..17].copy_from_slice(&self.joint_angles());
        let (v, w) = (torso.linvel(), torso.angvel());
        out[17..23].copy_from_slice(&[v.x, v.y, v.z, w.x, w.y, w.z]);
        for (o, h) in out[23..].iter_mut().zip(&self.hinges) {
            let (parent, child) = (&self.world.bodies[h.parent], &self.world.bodies[h.child]);
            *o = (child.angvel() - parent.angvel()).dot(*parent.rotation() * h.axis);
        }
    }
}

/// The goal state of an xy target: upright at [`RESET_Z`], reset joints, at rest.
pub fn goal_state(xy: [f32; 2]) -> [f32; OBS_DIM] {
    let mut g = [0.0; OBS_DIM];
    g[..9].copy_from_slice(&[xy[0], xy[1], RESET_Z, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    g[9..17].copy_from_slice(&RESET_JOINTS);
    g
}

/// The maze's walls as boxes: the outer wall around the interior and the inner walls.
fn maze_walls(maze: &Maze) -> Vec<Rect> {
    let (i, t) = (maze.interior, maze.wall_thickness);
    let mut walls = vec![
        Rect {
            x: [i.x[0] - t, i.x[0]],
            y: [i.y[0] - t, i.y[1] + t],
        },
        Rect {
            x: [i.x[1], i.x[1] + t],
            y: [i.y[0] - t, i.y[1] + t],
        },
        Rect {
            x: [i.x[0], i.x[1]],
            y: [i.y[0] - t, i.y[0]],
        },
        Rect {
            x: [i.x[0], i.x[1]],
            y: [i.y[1], i.y[1] + t],
        },
    ];
    walls.extend(maze.walls.iter().copied());
    walls
}

/// The RIS ant-maze task: reach the goal's xy (within 0.5) from a start in free space.
pub struct AntMaze {
    maze: Maze,
    walls: Vec<Rect>,
    params: AntParams,
    max_episode_steps: usize,
    body: AntBody,
    obs: [f32; OBS_DIM],
    goal: [f32; OBS_DIM],
}

impl AntMaze {
    /// `max_episode_steps` overrides the RIS horizon of 600 steps.
    pub fn new(maze: Maze, params: AntParams, max_episode_steps: Option<u32>) -> Self {
        let walls = maze_walls(&maze);
        let start = AntPose {
            xy: maze.hard_test.start.center(),
            yaw: 0.0,
            joints: RESET_JOINTS,
        };
        let body = AntBody::new(params, &walls, &start);
        let mut obs = [0.0; OBS_DIM];
        body.observe(&mut obs);
        Self {
            goal: goal_state(maze.hard_test.goal.center()),
            maze,
            walls,
            params,
            max_episode_steps: max_episode_steps.unwrap_or(MAX_EPISODE_STEPS) as usize,
            body,
            obs,
        }
    }

    pub fn maze(&self) -> &Maze {
        &self.maze
    }

    pub fn body(&self) -> &AntBody {
        &self.body
    }

    /// A start: xy, and a yaw from {0, 90, 180, 270} degrees.
    fn start(xy: [f32; 2], rng: &mut EnvRng) -> Vec<f32> {
        use rand::Rng;
        let quarter = rng.random_range(0..4u8) as f32;
        vec![xy[0], xy[1], quarter * std::f32::consts::FRAC_PI_2]
    }
}

fn spec(max_episode_steps: usize) -> EnvSpec {
    EnvSpec {
        obs_dim: OBS_DIM,
        goal_dim: OBS_DIM,
        act_dim: ACT_DIM,
        max_episode_steps,
    }
}

fn goal_bounds(maze: &Maze) -> Vec<(f32, f32)> {
    let b = maze.center_bounds();
    let mut bounds = vec![(b.x[0], b.x[1]), (b.y[0], b.y[1]), (0.0, 1.5)];
    bounds.extend([(-1.0, 1.0); 6]);
    bounds.extend([(-1.3, 1.3); 8]);
    bounds.extend([(-10.0, 10.0); 14]);
    bounds
}

/// A training task: the ant's reset pose at a free cell, and a goal at another.
pub(crate) fn task(maze: &Maze, rng: &mut EnvRng) -> Task {
    Task {
        start: AntMaze::start(maze.sample_free(rng), rng),
        goal: goal_state(maze.sample_free(rng)).to_vec(),
    }
}

/// The ant maze's dimensions, reward and goal bounds, without building its physics.
pub fn describe(maze: &Maze, max_episode_steps: Option<u32>) -> EnvDescription {
    EnvDescription {
        spec: spec(max_episode_steps.unwrap_or(MAX_EPISODE_STEPS) as usize),
        goal_reward: GoalReward::xy(OBS_DIM, SUCCESS_RADIUS),
        goal_bounds: goal_bounds(maze),
        tasks: TaskSampler::AntMaze(maze.clone()),
    }
}

impl GoalEnv for AntMaze {
    fn spec(&self) -> EnvSpec {
        spec(self.max_episode_steps)
    }

    fn goal_reward(&self) -> GoalReward {
        GoalReward::xy(OBS_DIM, SUCCESS_RADIUS)
    }

    fn goal_bounds(&self) -> Vec<(f32, f32)> {
        goal_bounds(&self.maze)
    }

    fn sample_task(&self, rng: &mut EnvRng) -> Task {
        task(&self.maze, rng)
    }

    fn sample_hard_task(&self, rng: &mut EnvRng) -> Task {
        Task {
            start: Self::start(self.maze.hard_test.start.sample(rng), rng),
            goal: goal_state(self.maze.hard_test.goal.sample(rng)).to_vec(),
        }
    }

    fn goal_set_len(&self) -> usize {
        self.maze.goal_set.as_ref().map_or(0, |s| s.centers.len())
    }

    fn sample_goal_set_task(&self, index: usize, rng: &mut EnvRng) -> Option<Task> {
        let goal = self.maze.goal_set.as_ref()?.goal_box(index)?;
        Some(Task {
            start: Self::start(self.maze.hard_test.start.sample(rng), rng),
            goal: goal_state(goal.sample(rng)).to_vec(),
        })
    }

    fn reset(&mut self, task: &Task) -> Result<(), EnvError> {
        let [x, y, yaw] = task.start[..] else {
            return Err(EnvError::Shape {
                what: "start (x, y, yaw)",
                got: task.start.len(),
                expected: 3,
            });
        };
        let goal: [f32; OBS_DIM] = task.goal[..].try_into().map_err(|_| EnvError::Shape {
            what: "goal",
            got: task.goal.len(),
            expected: OBS_DIM,
        })?;
        if !yaw.is_finite() || !self.maze.is_free([x, y]) {
            return Err(EnvError::NotFree("start"));
        }
        let pose = AntPose {
            xy: [x, y],
            yaw,
            joints: RESET_JOINTS,
        };
        self.body = AntBody::new(self.params, &self.walls, &pose);
        self.body.observe(&mut self.obs);
        self.goal = goal;
        Ok(())
    }

    fn step(&mut self, action: &[f32]) {
        self.body.step(action);
        self.body.observe(&mut self.obs);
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

    /// An open-loop gait found by a small random search over sine phases (quarter turns,
    /// 1.5 Hz) with the default parameters: it walks about 9 units in 100 steps from the
    /// reset pose on open ground, in whatever direction the ant faces.
    const GAIT_PHASES: [f32; 8] = [1.0, 3.0, 3.0, 0.0, 3.0, 0.0, 0.0, 1.0];

    fn gait(t: usize) -> [f32; 8] {
        let time = t as f32 * 0.15;
        GAIT_PHASES
            .map(|p| (std::f32::consts::TAU * 1.5 * time + p * std::f32::consts::FRAC_PI_2).sin())
    }

    fn pose_at(xy: [f32; 2], yaw: f32) -> AntPose {
        AntPose {
            xy,
            yaw,
            joints: RESET_JOINTS,
        }
    }

    fn observe(b: &AntBody) -> [f32; OBS_DIM] {
        let mut o = [0.0; OBS_DIM];
        b.observe(&mut o);
        o
    }

    /// Distance from `p` to the rectangle `r` (0 inside).
    fn distance_to(r: &Rect, p: [f32; 2]) -> f32 {
        let dx = (r.x[0] - p[0]).max(p[0] - r.x[1]).max(0.0);
        let dy = (r.y[0] - p[1]).max(p[1] - r.y[1]).max(0.0);
        dx.hypot(dy)
    }

    fn upright(o: &[f32]) -> f32 {
        // z of the torso's z axis = (e_x x e_y).z
        o[3] * o[7] - o[4] * o[6]
    }

    #[test]
    fn the_reset_pose_and_observation_layout_match_the_spec() {
        let maze = Maze::resolve("U").unwrap();
        let mut env = AntMaze::new(maze, AntParams::default(), None);
        assert_eq!(
            env.spec(),
            EnvSpec {
                obs_dim: 31,
                goal_dim: 31,
                act_dim: 8,
                max_episode_steps: 600
            }
        );
        let goal = goal_state([2.25, 7.5]);
        env.reset(&Task {
            start: vec![-2.25, 7.5, std::f32::consts::FRAC_PI_2],
            goal: goal.to_vec(),
        })
        .unwrap();
        let o = env.observation();
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5);
        // xy, z, then e_x = (0, 1, 0) and e_y = (-1, 0, 0) after a quarter turn.
        assert!(
            close(
                &o[..9],
                &[-2.25, 7.5, RESET_Z, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0]
            ),
            "{o:?}"
        );
        assert!(close(&o[9..17], &RESET_JOINTS), "{:?}", &o[9..17]);
        assert!(o[17..].iter().all(|v| *v == 0.0), "at rest: {:?}", &o[17..]);
        assert_eq!(env.achieved_goal(), o);
        assert_eq!(env.desired_goal(), &goal[..]);
        // The goal layout: upright, reset joints, at rest.
        assert_eq!(&goal[2..9], &[RESET_Z, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        assert!(!env.is_success());
        assert_eq!(env.goal_bounds().len(), OBS_DIM);
    }

    #[test]
    fn bad_tasks_are_refused() {
        let mut env = AntMaze::new(Maze::resolve("U").unwrap(), AntParams::default(), None);
        let goal = goal_state([0.0, 0.0]).to_vec();
        let bad = |start: Vec<f32>, goal: Vec<f32>| Task { start, goal };
        assert!(matches!(
            env.reset(&bad(vec![-2.25, 7.5], goal.clone())),
            Err(EnvError::Shape { expected: 3, .. })
        ));
        assert!(matches!(
            env.reset(&bad(vec![-2.25, 7.5, 0.0], vec![1.0, 2.0])),
            Err(EnvError::Shape { expected: 31, .. })
        ));
        // Inside the inner wall of the U.
        assert!(matches!(
            env.reset(&bad(vec![0.0, 0.0, 0.0], goal.clone())),
            Err(EnvError::NotFree(_))
        ));
        assert!(env.reset(&bad(vec![-2.25, 7.5, f32::NAN], goal)).is_err());
    }

    #[test]
    fn tasks_start_in_free_space_with_a_quarter_turn_yaw() {
        let env = AntMaze::new(Maze::resolve("S").unwrap(), AntParams::default(), None);
        let mut rng = EnvRng::seed_from_u64(4);
        let mut yaws = std::collections::BTreeSet::new();
        for _ in 0..200 {
            let t = env.sample_task(&mut rng);
            assert!(env.maze().is_free([t.start[0], t.start[1]]));
            assert!(env.maze().is_free([t.goal[0], t.goal[1]]));
            yaws.insert((t.start[2] / std::f32::consts::FRAC_PI_2).round() as i32);
            assert_eq!(t.goal.len(), OBS_DIM);
        }
        assert_eq!(yaws.into_iter().collect::<Vec<_>>(), vec![0, 1, 2, 3]);
        let hard = env.sample_hard_task(&mut rng);
        assert!(env
            .maze()
            .hard_test
            .start
            .contains([hard.start[0], hard.start[1]]));
        assert!(env
            .maze()
            .hard_test
            .goal
            .contains([hard.goal[0], hard.goal[1]]));
        assert_eq!(env.goal_set_len(), 8);
    }

    #[test]
    fn a_scripted_gait_walks_more_than_two_units() {
        let mut b = AntBody::new(AntParams::default(), &[], &pose_at([0.0, 0.0], 0.0));
        for t in 0..100 {
            b.step(&gait(t));
            assert!(upright(&observe(&b)) > 0.5, "fell over at step {t}");
        }
        let p = b.torso_position();
        let travelled = (p.x * p.x + p.y * p.y).sqrt();
        assert!(travelled > 2.0, "travelled {travelled}");
    }

    /// The gait's walk from the origin with the ant turned by `yaw`, among `walls`: the
    /// torso's positions.
    fn walk(yaw: f32, walls: &[Rect]) -> Vec<Vector> {
        let mut b = AntBody::new(AntParams::default(), walls, &pose_at([0.0, 0.0], yaw));
        (0..100)
            .map(|t| {
                b.step(&gait(t));
                b.torso_position()
            })
            .collect()
    }

    #[test]
    fn a_wall_blocks_the_ant() {
        // Turn the ant so that the gait walks along +x on open ground...
        let end = *walk(0.0, &[]).last().unwrap();
        let yaw = -end.y.atan2(end.x);
        let free = *walk(yaw, &[]).last().unwrap();
        assert!(free.x > 4.0, "free walk: {free:?}");
        // ...then put a wall across its path, 2 units ahead.
        let wall = Rect {
            x: [2.0, 4.0],
            y: [-50.0, 50.0],
        };
        let path = walk(yaw, &[wall]);
        let furthest = path.iter().map(|p| p.x).fold(f32::MIN, f32::max);
        assert!(
            furthest < 2.0 - TORSO_RADIUS + 0.05,
            "the torso reached x = {furthest}"
        );
        assert!(furthest > 1.0, "the ant never got to the wall: {furthest}");
    }

    #[test]
    fn the_same_seed_and_actions_give_bit_identical_trajectories() {
        let maze = Maze::resolve("U").unwrap();
        let run = |env: &mut AntMaze| {
            let mut rng = EnvRng::seed_from_u64(11);
            let task = env.sample_task(&mut rng);
            env.reset(&task).unwrap();
            let mut trace = Vec::new();
            for _ in 0..200 {
                let a: Vec<f32> = (0..ACT_DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
                env.step(&a);
                trace.extend(env.observation().iter().map(|x| x.to_bits()));
            }
            trace
        };
        let mut a = AntMaze::new(maze.clone(), AntParams::default(), None);
        let mut b = AntMaze::new(maze, AntParams::default(), None);
        let first = run(&mut a);
        // A fresh environment, and the used one after a reset, replay it exactly.
        assert_eq!(first, run(&mut b));
        assert_eq!(first, run(&mut a));
    }

    #[test]
    fn environments_are_send() {
        fn send<T: Send>() {}
        send::<AntMaze>();
    }

    /// 10^5 random steps in the U-maze (episodes of 600 steps from uniform starts): every
    /// number stays finite, the torso never leaves the interior or enters a wall, and the
    /// joints stay near their ranges (soft limits).
    #[test]
    fn random_actions_neither_explode_nor_escape_the_maze() {
        let maze = Maze::resolve("U").unwrap();
        let walls = maze_walls(&maze);
        let mut env = AntMaze::new(maze.clone(), AntParams::default(), None);
        let mut rng = EnvRng::seed_from_u64(5);
        let ranges: Vec<[f32; 2]> = (0..4)
            .flat_map(|leg| {
                let h = HIP_RANGE_DEG.to_radians();
                [[-h, h], ankle(leg).1]
            })
            .collect();
        let (mut worst_limit, mut worst_speed, mut upright_steps) = (0.0f32, 0.0f32, 0);
        let steps = 100_000;
        for t in 0..steps {
            if t % 600 == 0 {
                let task = env.sample_task(&mut rng);
                env.reset(&task).unwrap();
            }
            let a: Vec<f32> = (0..ACT_DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
            env.step(&a);
            let o = env.observation();
            assert!(o.iter().all(|x| x.is_finite()), "step {t}: {o:?}");
            let xy = [o[0], o[1]];
            assert!(
                o[2] > TORSO_RADIUS - 0.05,
                "below the floor at step {t}: {}",
                o[2]
            );
            assert!(
                maze.interior.contains(xy),
                "left the maze at step {t}: {xy:?}"
            );
            for w in &walls {
                assert!(
                    distance_to(w, xy) > TORSO_RADIUS - 0.05,
                    "in a wall at {t}: {xy:?}"
                );
            }
            for (q, r) in o[9..17].iter().zip(&ranges) {
                worst_limit = worst_limit.max(r[0] - q).max(q - r[1]);
            }
            worst_speed = o[17..].iter().fold(worst_speed, |m, v| m.max(v.abs()));
            upright_steps += (upright(o) > 0.0) as usize;
        }
        assert!(worst_limit < 0.6, "joint limit overshoot {worst_limit} rad");
        assert!(worst_speed < 50.0, "velocity {worst_speed}");
        assert!(
            upright_steps > steps * 8 / 10,
            "upright {upright_steps} of {steps}"
        );
    }
}

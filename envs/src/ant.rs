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
    description: EnvDescription,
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
            description: describe(&maze, max_episode_steps),
            maze,
            walls,
            params,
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
        spec: EnvSpec {
            obs_dim: OBS_DIM,
            goal_dim: OBS_DIM,
            act_dim: ACT_DIM,
            max_episode_steps: max_episode_steps.unwrap_or(MAX_EPISODE_STEPS) as usize,
        },
        goal_reward: GoalReward::xy(OBS_DIM, SUCCESS_RADIUS),
        goal_bounds: goal_bounds(maze),
        tasks: TaskSampler::AntMaze(maze.clone()),
    }
}

impl GoalEnv for AntMaze {
    fn description(&self) -> &EnvDescription {
        &self.description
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
mod tests;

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

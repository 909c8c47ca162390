//! Environment throughput and physics accuracy of the rapier3d ant (and push-and-reach), the
//! Rust half of `bench/env_throughput.sh` (the MuJoCo half is `bench/mujoco_ant.py`).
//!
//!   cargo bench -p envs --bench throughput -- [SECONDS [NAME...]]  throughput
//!                                       (only the configurations whose names contain a NAME)
//!   cargo bench -p envs --bench throughput -- accuracy      convergence errors
//!
//! Throughput: environment steps per second of one environment on the calling thread, with
//! uniformly random actions (drawn before timing) and a reset (a fresh physics world) at the
//! end of every 600-step episode (push-and-reach: 100), as a training actor runs them. One CSV
//! line per configuration:
//! `sim,env,physics_dt,frame_skip,substeps,sim_s_per_step,steps,seconds,steps_per_s,sim_s_per_s`
//! (`substeps`: rapier's solver substeps per physics step).
//!
//! Accuracy: see [`accuracy`]; one CSV line per configuration and horizon:
//! `sim,config,physics_dt,substeps,ref_dt,seqs,horizon_s,pos_err_m,pos_err_p90_m,joint_err_rad,ref_path_m,limit_overshoot_rad`.

use envs::ant::{AntBody, AntParams, AntPose, RESET_JOINTS};
use envs::{EnvRng, GoalEnv};
use rand::{Rng, SeedableRng};
use std::time::{Duration, Instant};

fn measure(name: &str, env: &mut dyn GoalEnv, seconds: f64, dt: f32, frame_skip: u32, sub: usize) {
    let spec = env.spec();
    let mut rng = EnvRng::seed_from_u64(0);
    let actions: Vec<f32> = (0..4096 * spec.act_dim)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let budget = Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let mut steps = 0usize;
    while start.elapsed() < budget {
        let task = env.sample_task(&mut rng);
        env.reset(&task).expect("sampled tasks are valid");
        for t in 0..spec.max_episode_steps {
            let k = (steps + t) % 4096;
            env.step(&actions[k * spec.act_dim..(k + 1) * spec.act_dim]);
        }
        steps += spec.max_episode_steps;
    }
    let secs = start.elapsed().as_secs_f64();
    let sim_per_step = dt as f64 * frame_skip as f64;
    let sps = steps as f64 / secs;
    println!(
        "rapier,{name},{dt},{frame_skip},{sub},{sim_per_step:.3},{steps},{secs:.3},{sps:.1},{:.1}",
        sps * sim_per_step
    );
}

/// Runs the configurations whose names contain one of `only` (all when empty).
fn throughput(seconds: f64, only: &[String]) {
    let maze = || envs::Maze::resolve("U").expect("built-in maze");
    let default = AntParams::default();
    // The configured step (0.05 s x 3 = 0.15 s, deploy/configs/ant-u-*.toml), then the 0.05 s
    // control step of gymnasium's Ant-v5 with rapier's physics step and with MuJoCo's.
    let ants = [
        (default.physics_dt, default.frame_skip),
        (0.05, 1),
        (0.01, 5),
    ]
    .map(|(dt, fs)| (format!("ant_maze_u_dt{dt}x{fs}"), dt, fs));
    let pp = envs::push::PushParams::default();
    let push = format!("push_and_reach_dt{}x{}", pp.physics_dt, pp.frame_skip);
    let names: Vec<&str> = ants
        .iter()
        .map(|a| a.0.as_str())
        .chain([push.as_str()])
        .collect();
    let wanted = |name: &str| only.is_empty() || only.iter().any(|o| name.contains(o.as_str()));
    if !names.iter().any(|n| wanted(n)) {
        eprintln!("throughput bench: no configuration's name contains any of {only:?}; the names: {names:?}");
        std::process::exit(2)
    }
    for (name, dt, fs) in &ants {
        if wanted(name) {
            let params = AntParams {
                physics_dt: *dt,
                frame_skip: *fs,
                ..default
            };
            let mut ant = envs::AntMaze::new(maze(), params, None);
            measure(name, &mut ant, seconds, *dt, *fs, params.solver_iterations);
        }
    }
    if wanted(&push) {
        let mut env = envs::PushAndReach::new(pp, None);
        // Push-and-reach keeps rapier's default solver iterations (4).
        measure(&push, &mut env, seconds, pp.physics_dt, pp.frame_skip, 4);
    }
}

/// Hold time of each random action in the accuracy runs: 0.15 s, a whole number of control
/// steps of both the configured ant (0.15 s) and Ant-v5 (0.05 s), so one action signal serves
/// every configuration and the error depends only on the physics step.
const HOLD: f64 = 0.15;
/// Trajectories are sampled every 0.05 s (a multiple of every physics step compared).
const SAMPLE: f64 = 0.05;
const HORIZONS: [f64; 4] = [0.15, 0.3, 0.6, 1.2];
const SEQS: usize = 32;

/// Torso position and joint angles every `SAMPLE` s for `HORIZONS.last()` s, from the reset
/// pose at the origin on an open floor, under `SEQS` sequences of uniformly random actions,
/// each held `HOLD` s; physics step `dt` with `substeps` solver substeps.
fn trajectories(dt: f64, substeps: usize) -> Vec<Vec<[f32; 11]>> {
    let per_sample = (SAMPLE / dt).round() as u32;
    let samples_per_hold = (HOLD / SAMPLE).round() as usize;
    let holds = (HORIZONS[HORIZONS.len() - 1] / HOLD).round() as usize;
    let params = AntParams {
        physics_dt: dt as f32,
        frame_skip: per_sample,
        solver_iterations: substeps,
        ..AntParams::default()
    };
    let mut rng = EnvRng::seed_from_u64(1);
    (0..SEQS)
        .map(|_| {
            let pose = AntPose {
                xy: [0.0, 0.0],
                yaw: 0.0,
                joints: RESET_JOINTS,
            };
            let mut body = AntBody::new(params, &[], &pose);
            let mut out = Vec::with_capacity(holds * samples_per_hold);
            for _ in 0..holds {
                let a: [f32; 8] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                for _ in 0..samples_per_hold {
                    // AntBody::step runs `frame_skip` physics steps with the same action, the
                    // same physics as one step with a larger frame skip.
                    body.step(&a);
                    let p = body.torso_position();
                    let q = body.joint_angles();
                    let mut s = [0.0f32; 11];
                    s[..3].copy_from_slice(&[p.x, p.y, p.z]);
                    s[3..].copy_from_slice(&q);
                    out.push(s);
                }
            }
            out
        })
        .collect()
}

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let i = q * (v.len() - 1) as f64;
    let (lo, hi) = (i.floor() as usize, i.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (i - lo as f64)
}

/// Largest excursion (rad) of any hinge beyond its range over the whole trajectory.
fn overshoot(traj: &[[f32; 11]]) -> f64 {
    let (h, lo, hi) = (30f64.to_radians(), 30f64.to_radians(), 70f64.to_radians());
    let ranges = [
        [-h, h],
        [lo, hi],
        [-h, h],
        [-hi, -lo],
        [-h, h],
        [-hi, -lo],
        [-h, h],
        [lo, hi],
    ];
    traj.iter()
        .flat_map(|s| {
            s[3..].iter().zip(&ranges).map(|(&q, r)| {
                let q = q as f64;
                (r[0] - q).max(q - r[1]).max(0.0)
            })
        })
        .fold(0.0, f64::max)
}

/// Convergence error of each physics step: the trajectory at `dt` (with rapier's `substeps`
/// solver substeps per step) against the same model, actions and start at `dt / 10` (same
/// substep count, so substeps 10x shorter too), at each horizon: median and 90th percentile
/// over the sequences of the torso position error (m), median of the RMS joint-angle error
/// (rad); `ref_path_m` is the median torso path length of the reference up to the horizon
/// (the scale of the motion). `limit_overshoot_rad` is the median over sequences of the worst
/// joint-limit excursion over 1.2 s at `dt`. The `reference_check` row (`dt / 10` against
/// `dt / 100`) shows how far the reference itself is from converged.
fn accuracy() {
    let sample = |h: f64| (h / SAMPLE).round() as usize - 1;
    let base = AntParams::default();
    let sub = base.solver_iterations;
    // f32 -> f64 without the binary tail (0.05f32 is 0.05000000074...).
    let dt0 = (base.physics_dt as f64 * 1e6).round() / 1e6;
    let r = |x: f64| (x * 1e7).round() / 1e7;
    let runs: [(f64, usize, f64, &str); 3] = [
        (dt0, sub, r(dt0 / 10.0), "configured"),
        (0.01, sub, 0.001, "mujoco_dt"),
        (r(dt0 / 10.0), sub, r(dt0 / 100.0), "reference_check"),
    ];
    let mut cache: Vec<(f64, Vec<Vec<[f32; 11]>>)> = Vec::new();
    let mut get = |dt: f64| -> Vec<Vec<[f32; 11]>> {
        if let Some((_, t)) = cache.iter().find(|(d, _)| (d - dt).abs() < 1e-12) {
            return t.clone();
        }
        let t = trajectories(dt, sub);
        cache.push((dt, t.clone()));
        t
    };
    for (dt, sub, ref_dt, what) in runs {
        let (a, r) = (get(dt), get(ref_dt));
        let over = quantile(a.iter().map(|t| overshoot(t)).collect(), 0.5);
        for h in HORIZONS {
            let i = sample(h);
            let pos: Vec<f64> = a
                .iter()
                .zip(&r)
                .map(|(x, y)| {
                    (0..3)
                        .map(|k| (x[i][k] as f64 - y[i][k] as f64).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .collect();
            let joint: Vec<f64> = a
                .iter()
                .zip(&r)
                .map(|(x, y)| {
                    ((3..11)
                        .map(|k| (x[i][k] as f64 - y[i][k] as f64).powi(2))
                        .sum::<f64>()
                        / 8.0)
                        .sqrt()
                })
                .collect();
            let path: Vec<f64> = r
                .iter()
                .map(|y| {
                    let mut prev = [0.0, 0.0, envs::ant::RESET_Z as f64];
                    let mut len = 0.0;
                    for s in &y[..=i] {
                        let p = [s[0] as f64, s[1] as f64, s[2] as f64];
                        len += (0..3).map(|k| (p[k] - prev[k]).powi(2)).sum::<f64>().sqrt();
                        prev = p;
                    }
                    len
                })
                .collect();
            println!(
                "rapier,{what},{dt},{sub},{ref_dt},{SEQS},{h},{:.5},{:.5},{:.5},{:.4},{over:.4}",
                quantile(pos.clone(), 0.5),
                quantile(pos, 0.9),
                quantile(joint, 0.5),
                quantile(path, 0.5),
            );
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    match args.first().map(String::as_str) {
        Some("accuracy") => accuracy(),
        other => throughput(
            other.map_or(3.0, |a| {
                a.parse()
                    .ok()
                    .filter(|s: &f64| *s > 0.0 && s.is_finite())
                    .unwrap_or_else(|| {
                        eprintln!("throughput bench: SECONDS must be a positive number, not {a:?}");
                        std::process::exit(2)
                    })
            }),
            args.get(1..).unwrap_or(&[]),
        ),
    }
}

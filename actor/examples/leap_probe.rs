//! Probes a LEAP run's checkpoint offline: success of the evaluation actor's planned
//! episodes against the TDM policy alone (countdown, no subgoals) on hard-test and training
//! tasks, where each failed planned hard episode went (closest approach, end, distance
//! every 25 steps), how many of the subgoals planned at hard tasks' starts are free space,
//! and one hard task's plan (its cost, its subgoals, and whether each is free space), and
//! the success on each goal of the maze's goal set with K subgoals and with K scaled to the
//! goal's path length.
//!   cargo run --release -p actor --example leap_probe -- RUN_DIR [EPISODES] [EXPORT]
//! RUN_DIR holds the run's `config.toml` and `learner.safetensors`; EXPORT, if given, is
//! where the planner's networks (policy, critic1, vae.decoder) are written.
//! `LEAP_PROBE_VAE=BETA,DECODER_STD,STEPS` plans with the decoder of a VAE trained here
//! instead (the run's shapes, on training goals: uniform over the free space).

use actor::leap::{segment_lengths, LeapAgent, PlannerConfig, SubgoalPlanner};
use actor::{run_episode, training_task};
use anyhow::{Context, Result};
use config::ExperimentConfig;
use envs::maze::Maze;
use envs::raster::Raster;
use envs::EnvRng;
use nets::checkpoint::Tensors;
use nets::{Policy, PolicyHead};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;

/// A decoder trained here instead of the run's: a fresh VAE of the run's shapes trained on
/// training tasks' goals (uniform over the free space), `spec` = "BETA,DECODER_STD,UPDATES".
fn fresh_decoder(
    config: &ExperimentConfig,
    env: &dyn envs::GoalEnv,
    spec: &str,
    rng: &mut EnvRng,
) -> Result<nets::Mlp> {
    let v: Vec<f32> = spec
        .split(',')
        .map(|x| x.parse())
        .collect::<Result<_, _>>()
        .context("LEAP_PROBE_VAE: expected BETA,DECODER_STD,UPDATES")?;
    let [beta, std, updates] = v[..] else {
        anyhow::bail!("LEAP_PROBE_VAE: expected BETA,DECODER_STD,UPDATES");
    };
    let l = &config.leap;
    let vae = nets::Vae::new(
        2,
        &l.vae_hidden,
        l.vae_latent as usize,
        beta,
        std,
        1e-3,
        rng,
    );
    let mut trainer = nets::VaeTrainer::new(vae, 128, l.vae_lr);
    let mut loss = 0.0;
    for _ in 0..updates as usize {
        for x in trainer.input_mut().as_mut_slice().chunks_mut(2) {
            x.copy_from_slice(&env.sample_task(rng).goal);
        }
        loss = trainer.step(rng).loss;
    }
    println!("fresh VAE (beta {beta}, decoder std {std}, {updates} updates): last loss {loss:.3}");
    Ok(trainer.vae.decoder)
}

/// Where a failed planned hard episode went: its closest approach to the goal (distance
/// and step), its final distance and position, and its distance to the goal every 25
/// steps, beside the free path's length from its start.
struct FailedEpisode {
    path_length: Option<f32>,
    closest: (f32, usize),
    final_distance: f32,
    end: [f32; 2],
    steps: usize,
    every_25: Vec<f32>,
}

impl FailedEpisode {
    fn of(ep: &actor::Episode, task: &envs::Task, raster: &Raster) -> Self {
        let goal = [ep.goal[0], ep.goal[1]];
        let distances: Vec<f32> = ep
            .achieved
            .chunks(2)
            .map(|p| (p[0] - goal[0]).hypot(p[1] - goal[1]))
            .collect();
        let closest = distances
            .iter()
            .enumerate()
            .fold(
                (f32::INFINITY, 0),
                |best, (t, &d)| if d < best.0 { (d, t) } else { best },
            );
        let start = [task.start[0], task.start[1]];
        Self {
            path_length: raster.shortest_path(start, goal).map(|(len, _)| len),
            closest,
            final_distance: ep.final_distance,
            end: {
                let last = &ep.achieved[ep.achieved.len() - 2..];
                [last[0], last[1]]
            },
            steps: distances.len() - 1,
            every_25: distances.iter().step_by(25).copied().collect(),
        }
    }
}

impl std::fmt::Display for FailedEpisode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let path = self
            .path_length
            .map_or("no path".into(), |l| format!("{l:.1}"));
        let trace: Vec<String> = self.every_25.iter().map(|d| format!("{d:.1}")).collect();
        write!(
            f,
            "failed hard episode: free path {path}, {} steps, closest {:.2} at step {}, \
             final {:.2} at ({:.2}, {:.2}); distance every 25 steps: {}",
            self.steps,
            self.closest.0,
            self.closest.1,
            self.final_distance,
            self.end[0],
            self.end[1],
            trace.join(" ")
        )
    }
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(
        args.next()
            .context("usage: leap_probe RUN_DIR [EPISODES]")?,
    );
    let episodes: u32 = args.next().map_or(Ok(20), |a| a.parse())?;
    let export = args.next().map(PathBuf::from);
    let config = ExperimentConfig::from_file(&dir.join("config.toml"))?;
    // The probes are xy positions in the maze's raster.
    if config.algorithm.name != config::AlgorithmName::Leap
        || config.env.kind != config::EnvKind::PointMaze
    {
        anyhow::bail!(
            "{}: leap_probe reads a LEAP run on a point maze, this one is {:?} on {:?}",
            dir.display(),
            config.algorithm.name,
            config.env.kind
        );
    }
    let tensors = Tensors::load(&dir.join("learner.safetensors"))?;
    let mut env = envs::make(&config.env)?;
    let spec = env.spec();
    let mut rng = EnvRng::seed_from_u64(7);
    let mut leap = LeapAgent::new(&config, &spec, &mut rng);
    leap.nets.policy.import("policy", &tensors)?;
    leap.nets.critic.import("critic1", &tensors)?;
    leap.nets.decoder.import("vae.decoder", &tensors)?;
    if let Ok(spec) = std::env::var("LEAP_PROBE_VAE") {
        leap.nets.decoder = fresh_decoder(&config, env.as_ref(), &spec, &mut rng)?;
    }
    if let Some(path) = export {
        let mut out = Tensors::default();
        leap.nets.policy.export("policy", &mut out);
        leap.nets.critic.export("critic1", &mut out);
        leap.nets.decoder.export("vae.decoder", &mut out);
        out.save(&path)?;
        println!("wrote {}", path.display());
    }
    let head = PolicyHead::Deterministic { noise_std: 0.0 };
    let tau_max = config.tdm.max_horizon;
    let mut policy =
        Policy::with_horizon(2, 2, 2, &config.algorithm.hidden, head, tau_max, &mut rng);
    policy.load_flat(&leap.nets.policy.params)?;
    let maze = Maze::resolve(&config.env.maze)?;
    let raster = Raster::new(&maze);
    let mut failures = Vec::new();

    for hard in [true, false] {
        let (mut planned, mut alone) = (0, 0);
        for _ in 0..episodes {
            let task = if hard {
                env.sample_hard_task(&mut rng)
            } else {
                training_task(env.as_ref(), config.actor.start, &mut rng)
            };
            let k = leap.subgoals();
            let (ep, _) = leap.episode(env.as_mut(), &task, k, &mut rng)?;
            planned += ep.success as u32;
            if hard && !ep.success {
                failures.push(FailedEpisode::of(&ep, &task, &raster));
            }
            let mut unused = EnvRng::seed_from_u64(0);
            let ep = run_episode(env.as_mut(), &task, |t, o, g, a| {
                policy.act(o, g, t, true, &mut unused, a)
            })?;
            alone += ep.success as u32;
        }
        let what = if hard { "hard test" } else { "training tasks" };
        println!("{what}: planned {planned}/{episodes}, TDM policy alone {alone}/{episodes}");
    }
    for f in &failures {
        println!("{f}");
    }

    // The goal set (RIS Figure 7) after training, as the paper reports it: each goal with
    // K subgoals and with K scaled to its path length (`leap.goal_set_subgoals`).
    let fixed = leap.subgoals();
    let by_length = {
        let mut c = config.clone();
        c.leap.goal_set_subgoals = config::GoalSetSubgoals::ByPathLength;
        actor::leap::goal_set_subgoals(&c)?
    };
    for (i, &adapted) in by_length.iter().enumerate() {
        let mut solved = [0u32; 2];
        for (n, k) in solved.iter_mut().zip([fixed, adapted]) {
            for _ in 0..episodes {
                let task = env
                    .sample_goal_set_task(i, &mut rng)
                    .context("goal-set task")?;
                *n += leap.episode(env.as_mut(), &task, k, &mut rng)?.0.success as u32;
            }
        }
        println!(
            "goal set {}: K = {fixed}: {}/{episodes}; K = {adapted} (by path length): {}/{episodes}",
            i + 1,
            solved[0],
            solved[1]
        );
    }

    let k = config.leap.subgoals as usize;
    let mut planner = SubgoalPlanner::new(&leap.nets, PlannerConfig::new(&config.leap, k));
    let taus: Vec<u32> = segment_lengths(spec.max_episode_steps, k + 1, tau_max)
        .into_iter()
        .map(|n| n as u32 - 1)
        .collect();
    // How far each planned subgoal is from free space: the smallest of these radii with a
    // free point on its circle (16 directions), or "further".
    let radii = [0.0f32, 0.1, 0.25, 0.5, 1.0];
    let distances = |points: &[f32]| {
        let mut within = vec![0usize; radii.len() + 1];
        for x in points.chunks(2) {
            let near = radii
                .iter()
                .position(|&r| maze.free_within([x[0], x[1]], r));
            within[near.unwrap_or(radii.len())] += 1;
        }
        format!(
            "{} points: in free space {}, within 0.1 / 0.25 / 0.5 / 1.0 of it {:?}, further {}",
            points.len() / 2,
            within[0],
            &within[1..radii.len()],
            within[radii.len()]
        )
    };
    let mut subgoals = Vec::new();
    for _ in 0..episodes {
        let task = env.sample_hard_task(&mut rng);
        let plan = planner.plan(&leap.nets, &task.start, &task.goal, &taus, None, &mut rng);
        subgoals.extend(plan.subgoals);
    }
    println!(
        "hard tasks' first plans' subgoals, {}",
        distances(&subgoals)
    );
    // The decoder's image of its prior: where latents the planner's prior term favours land.
    let latent = leap.nets.decoder.inputs();
    let mut ws = leap.nets.decoder.forward_workspace(10_000);
    let normal = rand_distr::StandardNormal;
    for (name, bound) in [
        ("N(0, I)", f32::INFINITY),
        ("N(0, I) clipped to 1.75", 1.75),
    ] {
        for z in ws.input_mut().as_mut_slice() {
            let x: f32 = rng.sample(normal);
            *z = x.clamp(-bound, bound);
        }
        leap.nets.decoder.forward(&mut ws);
        println!(
            "decoded {name} latents ({latent}), {}",
            distances(ws.output().as_slice())
        );
    }
    let task = env.sample_hard_task(&mut rng);
    let plan = planner.plan(&leap.nets, &task.start, &task.goal, &taus, None, &mut rng);
    println!(
        "hard task {:?} -> {:?}: plan cost {:.2}",
        task.start, task.goal, plan.cost
    );
    let mut points = vec![[task.start[0], task.start[1]]];
    points.extend(plan.subgoals.chunks(2).map(|x| [x[0], x[1]]));
    points.push([task.goal[0], task.goal[1]]);
    // The plan's cost is the critic's largest predicted segment distance; beside it, each
    // segment's straight L1 length and whether its end is free space.
    for (j, w) in points.windows(2).enumerate() {
        let l1 = (w[0][0] - w[1][0]).abs() + (w[0][1] - w[1][1]).abs();
        println!(
            "  segment {j}: {:?} -> {:?}, L1 {l1:.2}, end free: {}",
            w[0],
            w[1],
            maze.is_free(w[1])
        );
    }
    Ok(())
}

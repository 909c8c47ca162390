//! LEAP's planning cost in the actor, one thread: time per replan at the thesis' CEM size
//! (1000 samples x 15 iterations) with a LEAP config's networks and environment (default
//! `deploy/configs/point-u-leap.toml`: the RIS paper's [400, 300] policy and vector critic,
//! a [64, 128, 64] decoder from 8 latents, the point U-maze's xy states); its FLOPs, the
//! rate they run at, and that rate as a fraction of one core's GEMM rate at the planner's
//! largest product (300 x 400 times 4000 columns), measured in the same command. Then the
//! actor's env steps/s with and without planning, for a hard-test episode that replans at
//! the end of each segment (K, K - 1, ..., 1 subgoals).
//! Run: `cargo bench -p actor --bench leap_plan [K] [CONFIG]` (default K = 3); the
//! config's CEM size is replaced by the thesis' (its planner runs may plan smaller).

use actor::leap::{PlannerConfig, PlannerNets, SubgoalPlanner};
use actor::run_episode;
use envs::EnvRng;
use nets::cem::CemConfig;
use nets::linalg::{gemm, Operand};
use nets::{Policy, PolicyHead};
use rand::SeedableRng;
use std::time::Instant;

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// Median seconds of `rounds` calls of `f`.
fn time(rounds: usize, mut f: impl FnMut()) -> f64 {
    median(
        (0..rounds)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

/// The config's planner with K subgoals at the thesis' CEM size.
fn planner(nets: &PlannerNets, k: usize, l: &config::LeapConfig) -> SubgoalPlanner {
    let config = PlannerConfig {
        subgoals: k,
        lambda: l.lambda,
        initial_std: l.cem_initial_std,
        cem: CemConfig::LEAP,
    };
    SubgoalPlanner::new(nets, config)
}

/// Reports bad command-line input and exits non-zero.
fn exit_with(message: String) -> ! {
    eprintln!("leap_plan bench: {message}");
    std::process::exit(2)
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let k: usize = args
        .first()
        .map_or(Ok(3), |a| a.parse())
        .ok()
        .filter(|&k| k > 0)
        .unwrap_or_else(|| {
            exit_with(format!(
                "K must be a positive whole number, not {:?}",
                args[0]
            ))
        });
    let path = args.get(1).cloned().unwrap_or_else(|| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../deploy/configs/point-u-leap.toml"
        )
        .into()
    });
    let config = config::ExperimentConfig::from_file(std::path::Path::new(&path))
        .unwrap_or_else(|e| exit_with(format!("{path}: {e}")));
    // A LEAP config is checked to plan in an environment whose states are goals.
    if config.algorithm.name != config::AlgorithmName::Leap {
        exit_with(format!(
            "{path}: a LEAP config is needed ([algorithm] name = \"leap\"), not {:?}",
            format!("{:?}", config.algorithm.name).to_lowercase()
        ));
    }
    let mut rng = EnvRng::seed_from_u64(1);
    let mut env =
        envs::make(&config.env).unwrap_or_else(|e| exit_with(format!("{path}: environment: {e}")));
    let spec = env.spec();
    let task = env.sample_hard_task(&mut rng);
    env.reset(&task).expect("the hard test's start");
    let (s, g) = (env.observation().to_vec(), task.goal.clone());
    let (hidden, tau) = (&config.algorithm.hidden, config.tdm.max_horizon);

    // One core's GEMM rate at the planner's largest product.
    let (m, kk, n) = (300, 400, 4000);
    let (wa, xb) = (vec![0.01f32; m * kk], vec![0.5f32; kk * n]);
    let mut c = vec![0.0f32; m * n];
    let gemm_s = time(7, || {
        gemm(
            1.0,
            Operand::new(&wa, m, kk),
            Operand::new(&xb, kk, n),
            0.0,
            &mut c,
            m,
            n,
        )
    });
    let gemm_rate = 2.0 * (m * kk * n) as f64 / gemm_s;

    let l = &config.leap;
    let nets = PlannerNets::new(
        spec.goal_dim,
        spec.act_dim,
        hidden,
        &l.vae_hidden,
        l.vae_latent as usize,
        &mut rng,
    );
    let mut p = planner(&nets, k, l);
    let flops = 15.0 * p.iteration_flops(&nets);
    let taus = vec![tau; k + 1];
    let replan_s = time(5, || {
        p.plan(&nets, &s, &g, &taus, None, &mut rng);
    });
    let rate = flops / replan_s;
    println!(
        "K = {k}: {:.0} ms per replan (median of 5), {:.1} GFLOP per replan ({:.2} MFLOP per \
         candidate plan and iteration), {:.1} GFLOP/s = {:.2} of one core's GEMM rate \
         ({:.1} GFLOP/s at {m} x {kk} x {n})",
        replan_s * 1e3,
        flops / 1e9,
        flops / 15.0 / 1000.0 / 1e6,
        rate / 1e9,
        rate / gemm_rate,
        gemm_rate / 1e9
    );

    // An episode replans with K, K - 1, ..., 1 subgoals (the last segment needs no plan).
    let per_episode_s: f64 = (1..=k)
        .map(|kk| {
            let mut p = planner(&nets, kk, l);
            let taus = vec![tau; kk + 1];
            time(3, || {
                p.plan(&nets, &s, &g, &taus, None, &mut rng);
            })
        })
        .sum();
    let head = PolicyHead::Deterministic { noise_std: 0.1 };
    let (d, a) = (spec.goal_dim, spec.act_dim);
    let mut policy = Policy::with_horizon(d, d, a, hidden, head, tau, &mut rng);
    let mut noise = EnvRng::seed_from_u64(2);
    let mut steps = 0usize;
    let episode_s = time(5, || {
        let ep = run_episode(env.as_mut(), &task, |t, o, g, a| {
            policy.act(o, g, t, false, &mut noise, a)
        })
        .expect("an episode");
        steps = ep.actions.len() / spec.act_dim;
    });
    println!(
        "episode of {steps} steps: {:.0} env steps/s without planning, {:.1} with {k} replans \
         ({:.2} s of planning per episode)",
        steps as f64 / episode_s,
        steps as f64 / (episode_s + per_episode_s),
        per_episode_s
    );
}

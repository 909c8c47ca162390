//! LEAP's planning cost in the actor, one thread: time per replan at the thesis' CEM size
//! (1000 samples x 15 iterations) with the RIS paper's networks ([400, 300] policy and
//! vector critic, a [64, 128, 64] decoder from 8 latents) on the point mazes' xy states;
//! its FLOPs, the rate they run at, and that rate as a fraction of one core's GEMM rate at
//! the planner's largest product (300 x 400 times 4000 columns), measured in the same
//! command. Then the actor's env steps/s with and without planning, for an episode of
//! 200 steps that replans at the end of each segment (K, K - 1, ..., 1 subgoals).
//! Run: `cargo bench -p actor --bench leap_plan [K]` (default K = 3).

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

fn planner(nets: &PlannerNets, k: usize) -> SubgoalPlanner {
    let config = PlannerConfig {
        subgoals: k,
        lambda: 0.1,
        initial_std: 1.5,
        cem: CemConfig::LEAP,
    };
    SubgoalPlanner::new(nets, config)
}

fn main() {
    let k: usize = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .map_or(3, |a| a.parse().expect("K, a whole number"));
    let mut rng = EnvRng::seed_from_u64(1);
    let (s, g) = ([0.0f32, 0.0], [4.0f32, 4.0]);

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

    let nets = PlannerNets::new(2, 2, &[400, 300], &[64, 128, 64], 8, &mut rng);
    let mut p = planner(&nets, k);
    let flops = 15.0 * p.iteration_flops(&nets);
    let taus = vec![16; k + 1];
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
            let mut p = planner(&nets, kk);
            let taus = vec![16; kk + 1];
            time(3, || {
                p.plan(&nets, &s, &g, &taus, None, &mut rng);
            })
        })
        .sum();
    let env_config = config::EnvConfig::default();
    let mut env = envs::make(&env_config).expect("the default environment");
    let spec = env.spec();
    let head = PolicyHead::Deterministic { noise_std: 0.1 };
    let mut policy = Policy::with_horizon(2, 2, 2, &[400, 300], head, 16, &mut rng);
    let task = env.sample_hard_task(&mut rng);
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

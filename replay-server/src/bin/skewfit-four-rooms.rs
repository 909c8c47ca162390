//! Skew-Fit's oracle experiment (thesis §3.2.4, Figure 3.11; Algorithm 3): in Four Rooms,
//! with a near-perfect goal-reaching policy, iterate collect -> skew -> fit and record the
//! entropy of the visited states on the 11 x 11 grid. One (alpha, seed) per invocation; rows
//! go to `--out` as CSV. `bench/skewfit_four_rooms.sh` runs the grid of alphas and seeds.
//!
//! Iteration t: draw `rollouts` goals from q_t (z ~ N(0, I), x ~ p(x | z); or stored
//! states from p_skewed with `--goals skewed`), let the policy reach each (one state per
//! rollout, added to the buffer), estimate log q_t of every stored state, skew (w = q^alpha),
//! and fit q_{t+1} by `batches` MLE batches drawn from p_skewed. Iteration 0 has no model
//! yet: its goals are the start state and its fit is plain MLE (the thesis initialises the
//! VAE at the start corner).

use anyhow::{bail, Context, Result};
use clap::Parser;
use config::{ConfigError, SkewFitConfig, SkewFitGoals};
use envs::four_rooms::FourRooms;
use rand::SeedableRng;
use replay::density::{rebuild_weights, DensityModel, Model};
use replay::SumTree;
use std::io::Write;
use std::time::Instant;
use tracing::info;

#[derive(Parser)]
#[command(
    about = "Skew-Fit's four-rooms oracle experiment (entropy of visited states per iteration)"
)]
struct Args {
    /// Skew exponent (0 = no Skew-Fit).
    #[arg(long, allow_hyphen_values = true)]
    alpha: f32,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 30)]
    iterations: u32,
    /// Rollouts (states collected) per iteration; the thesis retrains every 1000.
    #[arg(long, default_value_t = 1000)]
    rollouts: usize,
    /// VAE batches per iteration (thesis: 1000 of 256).
    #[arg(long, default_value_t = 1000)]
    batches: u32,
    #[arg(long, default_value_t = 256)]
    batch_size: usize,
    /// Hidden layers of encoder and decoder (thesis: 400,300).
    #[arg(long, value_delimiter = ',', default_value = "400,300")]
    hidden: Vec<usize>,
    #[arg(long, default_value_t = 8)]
    latent: usize,
    /// Decoder standard deviation in normalised units (the world mapped to [-1, 1]).
    #[arg(long, default_value_t = 0.15)]
    decoder_std: f32,
    /// Where goals come from: `vae` (q_t's samples) or `skewed` (stored states, p_skewed).
    #[arg(long, default_value = "vae")]
    goals: String,
    /// CSV file to append rows to (written with a header if new).
    #[arg(long)]
    out: std::path::PathBuf,
}

fn main() {
    transport::role::init_logging();
    if let Err(e) = run(Args::parse()) {
        transport::role::exit_failed("skewfit-four-rooms", &format!("{e:#}"));
    }
}

fn run(args: Args) -> Result<()> {
    let goals = match args.goals.as_str() {
        "vae" => SkewFitGoals::Vae,
        "skewed" => SkewFitGoals::Skewed,
        other => bail!("--goals must be `vae` or `skewed`, not `{other}`"),
    };
    let config = SkewFitConfig {
        enabled: true,
        alpha: args.alpha,
        hidden: args.hidden.clone(),
        latent: args.latent,
        decoder_std: args.decoder_std,
        batch_size: args.batch_size,
        goals,
        ..SkewFitConfig::default()
    };
    // An error in a setting this binary takes as a flag names the flag.
    let flags = [
        ("skew_fit.alpha", "--alpha"),
        ("skew_fit.hidden", "--hidden"),
        ("skew_fit.latent", "--latent"),
        ("skew_fit.decoder_std", "--decoder-std"),
        ("skew_fit.batch_size", "--batch-size"),
    ];
    config.validate().map_err(|e| match e {
        ConfigError::Invalid { field, reason } => match flags.iter().find(|(f, _)| *f == field) {
            Some((_, flag)) => anyhow::anyhow!("{flag}: {reason}"),
            None => anyhow::anyhow!("{field} (from --hidden and the defaults): {reason}"),
        },
        e => anyhow::Error::new(e).context("experiment settings"),
    })?;
    for (flag, value, max) in [
        ("--iterations", args.iterations as usize, 1_000_000),
        ("--rollouts", args.rollouts, 10_000_000),
        ("--batches", args.batches as usize, 1_000_000),
    ] {
        if !(1..=max).contains(&value) {
            bail!("{flag} must lie in 1..={max}, got {value}");
        }
    }
    let world = FourRooms::new();
    let size = envs::four_rooms::SIZE as f32;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let mut model = DensityModel::new(&config, &[(0.0, size), (0.0, size)], &mut rng);
    let new_file = !args.out.exists();
    let mut out = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&args.out)
        .with_context(|| format!("opening {}", args.out.display()))?;
    if new_file {
        writeln!(out, "alpha,seed,iteration,states,visited_entropy,goal_entropy,buffer_entropy,vae_loss,seconds")?;
    }
    let ceiling = (world.free_cell_count() as f64).ln();
    let mut states: Vec<f32> = Vec::new();
    let mut log_q: Vec<f32> = Vec::new();
    let mut tree = SumTree::new(0);
    for iteration in 0..args.iterations {
        let started = Instant::now();
        // 1. Collect: goals from q_t (or p_skewed_{t-1}), one reached state per rollout.
        let goal_rows: Vec<f32> = if iteration == 0 {
            world.start().repeat(args.rollouts)
        } else {
            match goals {
                SkewFitGoals::Vae => model.sample_goals(args.rollouts, &mut rng),
                SkewFitGoals::Skewed => (0..args.rollouts)
                    .flat_map(|_| {
                        let i = tree.sample(&mut rng).expect("weights exist");
                        [states[2 * i], states[2 * i + 1]]
                    })
                    .collect(),
            }
        };
        let visited: Vec<f32> = goal_rows
            .chunks_exact(2)
            .flat_map(|g| world.reach([g[0], g[1]], &mut rng))
            .collect();
        let projected: Vec<f32> = goal_rows
            .chunks_exact(2)
            .flat_map(|g| world.nearest_free([g[0], g[1]]))
            .collect();
        states.extend_from_slice(&visited);
        // 2. Skew: log q_t of every stored state, w = q^alpha (plain MLE before a model exists).
        let n = states.len() / 2;
        log_q.resize(n, 0.0);
        model.log_likelihood_all(Model::Published, &states, &mut rng, &mut log_q);
        tree = SumTree::new(n);
        let alpha = if iteration == 0 { 0.0 } else { args.alpha };
        rebuild_weights(&mut tree, &log_q, alpha);
        // 3. Fit q_{t+1} to p_skewed by maximum likelihood on resampled batches.
        let mut loss = 0.0;
        for _ in 0..args.batches {
            let l = model.train_step(
                |rng, row| {
                    let i = tree.sample(rng).expect("weights exist");
                    row.copy_from_slice(&states[2 * i..2 * i + 2]);
                },
                &mut rng,
            );
            loss += l.loss / args.batches as f32;
        }
        model.publish();
        let (visited_h, goal_h, buffer_h) = (
            world.entropy(&visited),
            world.entropy(&projected),
            world.entropy(&states),
        );
        let seconds = started.elapsed().as_secs_f32();
        writeln!(
            out,
            "{},{},{iteration},{n},{visited_h:.4},{goal_h:.4},{buffer_h:.4},{loss:.4},{seconds:.2}",
            args.alpha, args.seed
        )?;
        info!(
            alpha = args.alpha,
            seed = args.seed,
            iteration,
            visited_entropy = format!("{visited_h:.3}"),
            ceiling = format!("{ceiling:.3}"),
            vae_loss = loss,
            seconds,
            "iteration done"
        );
    }
    Ok(())
}

//! Time of a full Skew-Fit refresh (log q of every stored state) at the default density
//! model (thesis sizes: [400, 300], latent 8, N = 10 importance samples, chunks of 256), and
//! of one chunk: the longest the replay server's loop waits for a refresh at a time.
//!   cargo bench -p replay-server --bench refresh -- [--threads T] [--chunk C] [STATES...]
//! (default 1 thread, chunks of 256, 100000 and 1000000 states). The fraction of GEMM is
//! over the rate of T cores at the dominant product, measured in the same process.

use config::SkewFitConfig;
use nets::linalg::Operand;
use rand::{Rng, SeedableRng};
use replay::density::{DensityModel, Model};
use std::time::Instant;

/// Reports bad command-line input and exits non-zero.
fn exit_with(message: String) -> ! {
    eprintln!("refresh bench: {message}");
    std::process::exit(2)
}

fn main() {
    let (mut counts, mut threads, mut chunk) = (Vec::new(), 1usize, 256usize);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |flag: &str| -> usize {
            let v = args
                .next()
                .unwrap_or_else(|| exit_with(format!("{flag} needs a value")));
            v.parse()
                .unwrap_or_else(|_| exit_with(format!("{flag} takes a whole number, not {v:?}")))
        };
        match a.as_str() {
            "--threads" => threads = value("--threads"),
            "--chunk" => chunk = value("--chunk"),
            "--bench" => {}
            _ => counts.push(a.parse().unwrap_or_else(|_| {
                exit_with(format!("state counts are whole numbers, not {a:?}"))
            })),
        }
    }
    let counts = if counts.is_empty() {
        vec![100_000, 1_000_000]
    } else {
        counts
    };
    let config = SkewFitConfig {
        refresh_threads: threads,
        refresh_chunk: chunk,
        ..SkewFitConfig::default()
    };
    if let Err(e) = config.validate() {
        exit_with(format!("--threads / --chunk: {e}"));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut model = DensityModel::new(&config, &[(-10.0, 10.0), (-10.0, 10.0)], &mut rng);
    let flops_per_state = model.likelihood_flops() as f64;
    let chunk = model.chunk();
    let states: Vec<f32> = (0..2 * counts.iter().max().unwrap())
        .map(|_| rng.random_range(-10.0..10.0))
        .collect();
    let mut out = vec![0.0; states.len() / 2];
    // One chunk, repeated: the stall a refresh adds to one turn of the server's loop.
    model.log_likelihood(
        Model::Published,
        &states[..2 * chunk],
        &mut rng,
        &mut out[..chunk],
    );
    let reps = 20;
    let t = Instant::now();
    for _ in 0..reps {
        model.log_likelihood(
            Model::Published,
            &states[..2 * chunk],
            &mut rng,
            &mut out[..chunk],
        );
    }
    let chunk_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
    // The machine's rate at the refresh's dominant product (the decoder's 300 x 400 layer on
    // chunk x N columns) on `threads` cores: that many single-threaded products side by
    // side, each on its share of the columns, measured in the same process. This machine is
    // shared and its speed comes in phases of seconds, so rounds of it run before and after
    // every refresh and the best of them all is the reference (the steadiest estimate of
    // what the cores can do; a refresh is never measured against a slow moment alone).
    let (m, k, n) = (300, 400, chunk * config.likelihood_samples);
    let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-0.1..0.1)).collect();
    let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-0.1..0.1)).collect();
    let cols = n.div_ceil(threads);
    let mut c = vec![0.0f32; m * n];
    let gemm_rounds = |c: &mut [f32]| {
        let round = |c: &mut [f32]| {
            let t = Instant::now();
            std::thread::scope(|s| {
                for (i, part) in c.chunks_mut(m * cols).enumerate() {
                    let (a, b) = (&a, &b[i * cols * k..]);
                    s.spawn(move || {
                        let w = part.len() / m;
                        for _ in 0..reps {
                            let (a, b) = (Operand::new(a, m, k), Operand::new(b, k, w));
                            nets::linalg::gemm(1.0, a, b, 0.0, part, m, w);
                        }
                    });
                }
            });
            2.0 * (m * k * n) as f64 * reps as f64 / t.elapsed().as_secs_f64() * 1e-9
        };
        (0..5).map(|_| round(c)).fold(0.0, f64::max)
    };
    let mut gemm_gflops = gemm_rounds(&mut c);
    let mut rows = Vec::new();
    for &n in &counts {
        let t = Instant::now();
        model.log_likelihood_all(Model::Published, &states[..2 * n], &mut rng, &mut out[..n]);
        let s = t.elapsed().as_secs_f64();
        assert!(out[..n].iter().all(|v| v.is_finite()));
        gemm_gflops = gemm_gflops.max(gemm_rounds(&mut c));
        rows.push((n, s));
    }
    println!(
        "config: hidden {:?}, latent {}, N = {}, chunk {chunk}",
        config.hidden, config.latent, config.likelihood_samples
    );
    println!(
        "GEMM baseline ({m}x{k} by {k}x{n} on {threads} cores, best of the rounds around the \
         refreshes): {gemm_gflops:.1} GFLOP/s"
    );
    println!("one chunk of {chunk} states: {chunk_ms:.2} ms");
    println!("states,seconds,us_per_state,gflops,fraction_of_gemm");
    for (n, s) in rows {
        let gflops = flops_per_state * n as f64 / s * 1e-9;
        let us = s * 1e6 / n as f64;
        println!("{n},{s:.3},{us:.2},{gflops:.1},{:.2}", gflops / gemm_gflops);
    }
}

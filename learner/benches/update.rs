//! Learner update time on synthetic batches (no processes involved), median and best of
//! interleaved rounds. Run: `cargo bench -p learner --bench update [-- B ... ]
//! [--threads 1,2] [--only NAME]` (default batch sizes 256 and 2048, one thread; `--only`
//! keeps the cases whose name contains NAME, e.g. `--only "state 31"`). Shapes: SAC on the
//! point mazes (state 2, action 2) and RIS on both the point mazes and the ant's shapes
//! (state 31, action 8, as in `bench/torch_ris_update.py`); networks [256, 256].
//! With T threads the networks split their batches over T threads (`nets::parallel`). Also prints the update's FLOP count and rate (RIS at the
//! ant's shapes), to compare with the machine's sgemm rate. With `GCRL_MKL_LIB` set
//! (`deploy/install-mkl.sh`) the products run on Intel MKL instead of the `gemm` crate.

use config::{RisConfig, SacConfig};
use learner::{Algorithm, Ris, Sac, Scalars};
use rand::{Rng, SeedableRng};
use std::time::Instant;
use wire::layout::BatchLayout;

fn batch(b: u32, dim: u32, act: u32, rng: &mut impl Rng) -> (BatchLayout, Vec<f32>) {
    let l = BatchLayout {
        batch: b,
        obs_dim: dim,
        goal_dim: dim,
        act_dim: act,
        subgoals: b,
        max_horizon: 0,
        achieved: false,
    };
    let mut data: Vec<f32> = (0..l.payload_len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let v = l.split_mut(&mut data).unwrap();
    v.reward.fill(-1.0);
    v.done.iter_mut().for_each(|d| *d = (*d > 0.8) as u8 as f32);
    (l, data)
}

/// One benchmarked configuration.
struct Case {
    name: String,
    update: Box<dyn FnMut(&wire::layout::BatchView) -> Scalars>,
    threads: usize,
    layout: BatchLayout,
    data: Vec<f32>,
    /// GEMM FLOPs of one update, where known.
    flops: Option<f64>,
    times_ms: Vec<f64>,
}

struct Args {
    sizes: Vec<u32>,
    threads: Vec<usize>,
    only: Option<String>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        sizes: Vec::new(),
        threads: vec![1],
        only: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--threads" => {
                let v = it.next().ok_or("--threads needs a value, e.g. 1,2")?;
                args.threads = v
                    .split(',')
                    .map(|t| t.parse().map_err(|_| format!("bad thread count {t:?}")))
                    .collect::<Result<_, _>>()?;
            }
            "--only" => args.only = Some(it.next().ok_or("--only needs a value")?),
            // cargo bench passes --bench to harness-less benches.
            "--bench" => {}
            _ => args.sizes.push(
                a.parse()
                    .ok()
                    .filter(|b| (1..=65_536).contains(b))
                    .ok_or(format!("bad batch size {a:?}: expected 1..=65536"))?,
            ),
        }
    }
    if args.sizes.is_empty() {
        args.sizes = vec![256, 2048];
    }
    Ok(args)
}

fn main() {
    let args = parse_args().unwrap_or_else(|e| {
        eprintln!("update bench: {e}");
        std::process::exit(2)
    });
    match nets::linalg::use_mkl_from_env() {
        Ok(_) => println!(
            "matrix products: {}\nkernels: {}",
            nets::linalg::backend(),
            nets::linalg::kernel_isa()
        ),
        Err(e) => {
            eprintln!("update bench: GCRL_MKL_LIB: {e}");
            std::process::exit(2)
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut cases = Vec::new();
    for &threads in &args.threads {
        for &b in &args.sizes {
            for (algo, dim, act) in [("SAC", 2u32, 2u32), ("RIS", 2, 2), ("RIS", 31, 8)] {
                let name = format!(
                    "{algo} state {dim:2} action {act}, batch {b:4}, {threads} thread{}",
                    if threads == 1 { "" } else { "s" }
                );
                if args
                    .only
                    .as_ref()
                    .is_some_and(|o| !name.contains(o.as_str()))
                {
                    continue;
                }
                let (layout, data) = batch(b, dim, act, &mut rng);
                let (d, a) = (dim as usize, act as usize);
                let mut flops = None;
                let update: Box<dyn FnMut(&wire::layout::BatchView) -> Scalars> = if algo == "SAC" {
                    let mut sac = Sac::new(SacConfig::default(), d, d, a, &[256, 256], 1);
                    Box::new(move |batch| sac.update(batch))
                } else {
                    let mut ris = Ris::new(RisConfig::default(), d, d, a, &[256, 256], 1).unwrap();
                    flops = Some(ris.update_flops(b as usize));
                    Box::new(move |batch| ris.update(batch))
                };
                cases.push(Case {
                    name,
                    update,
                    threads,
                    layout,
                    data,
                    flops,
                    times_ms: Vec::new(),
                });
            }
        }
    }
    // Warm-up; the workspaces are made in the first update, with the case's thread count.
    for case in cases.iter_mut() {
        nets::parallel::set_threads(case.threads);
        for _ in 0..3 {
            (case.update)(&case.layout.split(&case.data).unwrap());
        }
    }
    for _round in 0..5 {
        for case in cases.iter_mut() {
            let n = if case.layout.batch >= 1024 { 3 } else { 10 };
            let t = Instant::now();
            for _ in 0..n {
                (case.update)(&case.layout.split(&case.data).unwrap());
            }
            case.times_ms
                .push(t.elapsed().as_secs_f64() * 1e3 / n as f64);
        }
    }
    for case in cases.iter_mut() {
        case.times_ms.sort_by(|a, b| a.total_cmp(b));
        let median = case.times_ms[case.times_ms.len() / 2];
        let rate = case
            .flops
            .map(|f| format!(", {:.1} GFLOP/s", f / median / 1e6))
            .unwrap_or_default();
        println!(
            "{}: median {median:8.2} ms, best {:8.2} ms ({:.0} updates/s at the median){rate}",
            case.name,
            case.times_ms[0],
            1e3 / median
        );
    }
}

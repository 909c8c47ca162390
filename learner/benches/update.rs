//! Learner update time on synthetic batches (no processes involved), median and best of
//! interleaved rounds. Run: `cargo bench -p learner --bench update [-- B ... ]
//! [--threads 1,2] [--only NAME]` (default batch sizes 256 and 2048, one thread; `--only`
//! keeps the cases whose name contains NAME, e.g. `--only "state 31"`). Shapes: SAC on the
//! point mazes (state 2, action 2) and RIS on both the point mazes and the ant's shapes
//! (state 31, action 8, as in `bench/torch_ris_update.py`); networks [256, 256].
//! With T threads the networks split their batches over T threads (`nets::parallel`). Also
//! prints each update's rate over its products' FLOPs (`Algorithm::update_flops`), to
//! compare with the machine's sgemm rate, and that rate as a fraction of a reference
//! product's, timed before each update of a round in this process ([`ReferenceProduct`]).
//! With `GCRL_MKL_LIB` set (`deploy/install-mkl.sh`) the products run on Intel MKL instead
//! of the `gemm` crate.

use config::{RisConfig, SacConfig};
use learner::synthetic::batch;
use learner::{Algorithm, Ris, Sac, Scalars};
use rand::SeedableRng;
use std::time::Instant;
use wire::layout::BatchLayout;

/// One benchmarked configuration.
struct Case {
    name: String,
    update: Box<dyn FnMut(&wire::layout::BatchView) -> Scalars>,
    threads: usize,
    layout: BatchLayout,
    data: Vec<f32>,
    /// GEMM FLOPs of one update.
    flops: Option<f64>,
    times_ms: Vec<f64>,
    /// Per round: the update's GFLOP/s over the reference product's, one product timed before
    /// each update of the round.
    fractions: Vec<f64>,
    reference_gflops: Vec<f64>,
}

fn median_of(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The update's yardstick, measured in the same process and the same seconds as the update:
/// a 256 x 256 by 256 x 2048 product (a hidden layer at batch 2048) on the library the
/// update's products use (`nets::linalg`), its columns split over the case's thread count as
/// the networks split their batches. On this project's shared hosts the cores' speed moves
/// from second to second, so a rate measured in another process or minutes apart says
/// little about the overhead of one update; this one alternates with the updates.
struct ReferenceProduct {
    a: Vec<f32>,
    b: Vec<f32>,
    /// One output block per thread, for up to the largest thread count asked for.
    c: Vec<std::sync::Mutex<Vec<f32>>>,
}

impl ReferenceProduct {
    const M: usize = 256;
    const K: usize = 256;
    const N: usize = 2048;

    fn new() -> Self {
        Self {
            a: vec![0.5; Self::M * Self::K],
            b: vec![0.25; Self::K * Self::N],
            c: Vec::new(),
        }
    }

    /// FLOPs of one product.
    const FLOPS: f64 = 2.0 * (Self::M * Self::K * Self::N) as f64;

    /// The time of one product on `threads` threads.
    fn seconds(&mut self, threads: usize) -> f64 {
        use nets::linalg::{gemm, Operand};
        while self.c.len() < threads {
            self.c
                .push(std::sync::Mutex::new(vec![0.0; Self::M * Self::N]));
        }
        let (a, b, c) = (&self.a, &self.b, &self.c);
        let t = Instant::now();
        nets::parallel::run(threads, |i| {
            let (start, end) = (Self::N * i / threads, Self::N * (i + 1) / threads);
            let cols = end - start;
            let mut c = c[i].lock().unwrap();
            gemm(
                1.0,
                Operand::new(&a[..], Self::M, Self::K),
                Operand::new(&b[start * Self::K..end * Self::K], Self::K, cols),
                0.0,
                &mut c[..Self::M * cols],
                Self::M,
                cols,
            );
        });
        t.elapsed().as_secs_f64()
    }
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
                    .map(|t| {
                        t.parse()
                            .ok()
                            .filter(|&t| t >= 1)
                            .ok_or(format!("bad thread count {t:?}: expected 1 or more"))
                    })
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
                let mut agent: Box<dyn Algorithm> = if algo == "SAC" {
                    Box::new(Sac::new(SacConfig::default(), d, d, a, &[256, 256], 1))
                } else {
                    Box::new(Ris::new(RisConfig::default(), d, d, a, &[256, 256], 1).unwrap())
                };
                let flops = agent.update_flops(b as usize);
                let update: Box<dyn FnMut(&wire::layout::BatchView) -> Scalars> =
                    Box::new(move |batch| agent.update(batch));
                cases.push(Case {
                    name,
                    update,
                    threads,
                    layout,
                    data,
                    flops,
                    times_ms: Vec::new(),
                    fractions: Vec::new(),
                    reference_gflops: Vec::new(),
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
    let mut reference = ReferenceProduct::new();
    for &threads in &args.threads {
        reference.seconds(threads);
    }
    for _round in 0..5 {
        for case in cases.iter_mut() {
            let n = if case.layout.batch >= 1024 { 3 } else { 10 };
            // The updates alternate with the reference products, so both see the same
            // seconds of the host. (Each update then starts after 4 MB of another product's
            // operands went through the caches; on the AMD EPYC the RIS update's median at
            // batch 256 on one thread was 57-64 ms so, 58 ms with the updates back to back.)
            let (mut update_s, mut reference_s) = (0.0, 0.0);
            for _ in 0..n {
                reference_s += reference.seconds(case.threads);
                let t = Instant::now();
                (case.update)(&case.layout.split(&case.data).unwrap());
                update_s += t.elapsed().as_secs_f64();
            }
            case.times_ms.push(update_s * 1e3 / n as f64);
            if let Some(f) = case.flops {
                let reference_gflops = ReferenceProduct::FLOPS * n as f64 / reference_s / 1e9;
                case.fractions
                    .push(f * n as f64 / update_s / 1e9 / reference_gflops);
                case.reference_gflops.push(reference_gflops);
            }
        }
    }
    for case in cases.iter_mut() {
        case.times_ms.sort_by(|a, b| a.total_cmp(b));
        let median = case.times_ms[case.times_ms.len() / 2];
        let rate = case
            .flops
            .map(|f| {
                format!(
                    ", {:.1} GFLOP/s, {:.2} of the reference product's rate \
                     ({:.1} GFLOP/s, one before each update)",
                    f / median / 1e6,
                    median_of(&mut case.fractions),
                    median_of(&mut case.reference_gflops)
                )
            })
            .unwrap_or_default();
        println!(
            "{}: median {median:8.2} ms, best {:8.2} ms ({:.0} updates/s at the median){rate}",
            case.name,
            case.times_ms[0],
            1e3 / median
        );
    }
}

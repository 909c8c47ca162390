//! GEMM throughput at the networks' shapes (m x k x n, f32, column-major, one thread) of
//! matrixmultiply, the gemm crate and `nets::linalg` (the gemm crate, or for 4 to 16 rows
//! the crate's own narrow kernel), best of 5 interleaved rounds; then hidden layers,
//! `relu(w x + bias)`, as the gemm crate's product followed by the bias-and-ReLU pass
//! against `nets::linalg::relu_layer` (on AVX-512 one fused kernel). Run:
//! `cargo bench -p nets --bench gemm`.
//!
//! `cargo bench -p nets --bench gemm -- --trace SECONDS` instead runs the 256 x 256 x 256
//! product on `nets::linalg` without a break for SECONDS and prints its rate in every
//! 100 ms window (`t_s,gflops`): how steady one core's arithmetic is on this host
//! (`bench/host_phases.sh`).

use std::time::Instant;

type Kernel = fn(usize, usize, usize, &[f32], &[f32], &mut [f32]);

fn with_matrixmultiply(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    // SAFETY: a is m x k, b is k x n, c is m x n, all column-major and sized accordingly.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            1,
            m as isize,
            b.as_ptr(),
            1,
            k as isize,
            0.0,
            c.as_mut_ptr(),
            1,
            m as isize,
        )
    }
}

fn with_gemm_crate(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    // SAFETY: as in `with_matrixmultiply`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            m as isize,
            1,
            false,
            a.as_ptr(),
            m as isize,
            1,
            b.as_ptr(),
            k as isize,
            1,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

fn with_nets(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    use nets::linalg::{gemm, Operand};
    gemm(
        1.0,
        Operand::new(a, m, k),
        Operand::new(b, k, n),
        0.0,
        c,
        m,
        n,
    );
}

/// A hidden layer as the gemm crate's product then `kernels::add_bias_relu`.
fn layer_on_gemm_crate(
    m: usize,
    k: usize,
    n: usize,
    w: &[f32],
    x: &[f32],
    b: &[f32],
    y: &mut [f32],
) {
    with_gemm_crate(m, k, n, w, x, y);
    nets::kernels::add_bias_relu(y, b);
}

/// A hidden layer on `nets::linalg::relu_layer`.
fn layer_on_nets(m: usize, k: usize, n: usize, w: &[f32], x: &[f32], b: &[f32], y: &mut [f32]) {
    nets::linalg::relu_layer(w, x, b, y, m, n, k);
}

/// Best-of-5 seconds of each of `kernels` at one shape, interleaved.
fn best_times<F: Fn(&mut [f32])>(flops: f64, kernels: &[F], out: &mut [f32]) -> Vec<f64> {
    let reps = (2e9 / flops).clamp(10.0, 100_000.0) as usize;
    let mut best = vec![f64::MAX; kernels.len()];
    for _ in 0..5 {
        for (i, f) in kernels.iter().enumerate() {
            let t = Instant::now();
            for _ in 0..reps {
                f(out);
            }
            best[i] = best[i].min(t.elapsed().as_secs_f64() / reps as f64);
        }
    }
    best
}

/// Prints the 256^3 product's rate per 100 ms window for `seconds`.
fn trace(seconds: f64) {
    let n = 256;
    let (a, b) = (vec![0.5f32; n * n], vec![0.25f32; n * n]);
    let mut c = vec![0.0f32; n * n];
    let flops = 2.0 * (n * n * n) as f64;
    println!("t_s,gflops");
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        let (window, mut products) = (Instant::now(), 0u32);
        while window.elapsed().as_secs_f64() < 0.1 {
            with_nets(n, n, n, &a, &b, &mut c);
            products += 1;
        }
        let dt = window.elapsed().as_secs_f64();
        println!(
            "{:.2},{:.2}",
            start.elapsed().as_secs_f64(),
            flops * f64::from(products) / dt / 1e9
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Some(i) = args.iter().position(|a| a == "--trace") {
        match args.get(i + 1).and_then(|s| s.parse::<f64>().ok()) {
            Some(s) if s > 0.0 && s.is_finite() => return trace(s),
            _ => {
                eprintln!("gemm bench: --trace needs a positive number of seconds");
                std::process::exit(2)
            }
        }
    }
    println!(
        "shape (m x k x n)      matrixmultiply       gemm crate     nets::linalg   \
         nets::linalg over matrixmultiply, over the gemm crate"
    );
    for &(m, k, n) in &[
        (256, 256, 256),
        (256, 256, 2048),
        (256, 2048, 256),
        (256, 6, 2048),
        (16, 256, 256),
        (4, 256, 2048),
        (256, 256, 1),
    ] {
        let (a, b) = (&vec![0.5f32; m * k], &vec![0.25f32; k * n]);
        let mut c = vec![0.0f32; m * n];
        let flops = 2.0 * (m * k * n) as f64;
        let kernels = [with_matrixmultiply as Kernel, with_gemm_crate, with_nets]
            .map(|f| move |c: &mut [f32]| f(m, k, n, a, b, c));
        let best = best_times(flops, &kernels, &mut c);
        let gflops = |t: f64| 2.0 * (m * k * n) as f64 / t / 1e9;
        println!(
            "{:>4} x {:>4} x {:>4}   {:>8.1} GFLOP/s {:>8.1} GFLOP/s {:>8.1} GFLOP/s   {:.2}x, {:.2}x",
            m,
            k,
            n,
            gflops(best[0]),
            gflops(best[1]),
            gflops(best[2]),
            best[0] / best[2],
            best[1] / best[2]
        );
    }
    println!(
        "\nhidden layer relu(w x + b) (m x k x n)   gemm crate + pass   nets::linalg::relu_layer   ratio"
    );
    for &(m, k, n) in &[
        (256, 256, 256),
        (256, 256, 2048),
        (256, 70, 256),
        (256, 6, 2048),
    ] {
        let (w, x, bias) = (
            &vec![0.5f32; m * k],
            &vec![0.25f32; k * n],
            &vec![-0.1f32; m],
        );
        let mut y = vec![0.0f32; m * n];
        let kernels = [layer_on_gemm_crate, layer_on_nets]
            .map(|f| move |y: &mut [f32]| f(m, k, n, w, x, bias, y));
        let best = best_times(2.0 * (m * k * n) as f64, &kernels, &mut y);
        let gflops = |t: f64| 2.0 * (m * k * n) as f64 / t / 1e9;
        println!(
            "{:>4} x {:>4} x {:>4}                        {:>8.1} GFLOP/s   {:>8.1} GFLOP/s         {:.2}x",
            m,
            k,
            n,
            gflops(best[0]),
            gflops(best[1]),
            best[0] / best[1]
        );
    }
}

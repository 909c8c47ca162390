//! Adam, Polyak, the Laplace draws, the Gaussian head and a shared prefix's product split
//! their passes over the threads of `nets::parallel`; the result must not depend on the
//! thread count. (Its own test binary: its tests set the process-wide
//! thread count, one at a time.)

use nets::{parallel, polyak, Adam};
use std::sync::Mutex;

/// The tests of this binary take turns: each sets the process-wide thread count.
static THREAD_COUNT: Mutex<()> = Mutex::new(());

fn values(n: usize, seed: u32) -> Vec<f32> {
    // A cheap deterministic spread of values in [-1, 1).
    (0..n as u32)
        .map(|i| ((i.wrapping_mul(2_654_435_761) ^ seed) % 20_000) as f32 / 10_000.0 - 1.0)
        .collect()
}

#[test]
fn adam_and_polyak_give_the_same_bits_with_any_thread_count() {
    let _turn = THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner());
    // Long enough to split into 3 parts (3 x MIN_SPLIT + a remainder).
    let n = 3 * parallel::MIN_SPLIT + 123;
    let run = |threads: usize| {
        parallel::set_threads(threads);
        assert_eq!(parallel::split(n).0, threads.min(3));
        let mut params = values(n, 1);
        let mut adam = Adam::new(n, 1e-3);
        for step in 0..3 {
            adam.step(&mut params, &values(n, 10 + step));
        }
        let mut target = values(n, 2);
        polyak(&mut target, &params, 0.005);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        [bits(&params), bits(&adam.m), bits(&adam.v), bits(&target)]
    };
    let one = run(1);
    for threads in [2, 3, 5] {
        assert!(run(threads) == one, "{threads} threads changed the result");
    }
    let start: Vec<u32> = values(n, 1).iter().map(|x| x.to_bits()).collect();
    assert_ne!(one[0], start, "Adam moved the parameters");
}

#[test]
fn add_all_sums_every_source_into_every_part_with_any_thread_count() {
    let _turn = THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner());
    let n = 3 * parallel::MIN_SPLIT + 5;
    let (a, b, start) = (values(n, 3), values(n, 4), values(n, 5));
    for threads in [1, 2, 3] {
        parallel::set_threads(threads);
        let mut dst = start.clone();
        parallel::add_all(&mut dst, 2, |k| [&a, &b][k]);
        for (i, d) in dst.iter().enumerate() {
            let want = start[i] + a[i] + b[i];
            assert_eq!(
                d.to_bits(),
                want.to_bits(),
                "element {i}, {threads} threads"
            );
        }
    }
}

/// The Laplace draws split over the threads read the generator's stream in stretches: the
/// values and the generator's next output are those of one pass on one thread (written here
/// from `rand` and the closed-form inverse CDF, not through the sampler's kernels).
#[test]
fn laplace_draws_are_the_same_with_any_thread_count() {
    use nalgebra::DMatrix;
    use rand::{Rng, RngCore, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    let _turn = THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner());
    // 7 rows x 3 samples x 2401 columns: 50421 values, 3 parts of whole columns at 3 threads.
    let (d, b, samples) = (7, 2401, 3);
    let mut laplace = nets::Laplace::new(d, b);
    let out = DMatrix::from_fn(2 * d, b, |i, j| ((i * 31 + j * 17) % 23) as f32 * 0.1 - 1.1);
    laplace.set(&out);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let _ = rng.next_u32(); // start mid-block
    let reference = {
        let mut rng = rng.clone();
        let bits: Vec<u32> = (0..d * b * samples).map(|_| rng.random()).collect();
        let x = DMatrix::from_fn(d, b * samples, |i, c| {
            let r = bits[c * d + i];
            // The sampler's mapping: bit 0 the sign, bits 8..32 a uniform u in (0, 1), and
            // the magnitude -ln u.
            let sign = if r & 1 == 1 { 1.0 } else { -1.0 };
            let u = ((r >> 8) as f64 + 0.5) / 2f64.powi(24);
            let j = c % b;
            laplace.loc[(i, j)] as f64 - sign * laplace.scale[(i, j)] as f64 * u.ln()
        });
        (x, rng.next_u64())
    };
    for threads in [1, 2, 3] {
        parallel::set_threads(threads);
        assert_eq!(parallel::split(d * b * samples).0, threads);
        let mut rng = rng.clone();
        let mut x = DMatrix::zeros(d, b * samples);
        laplace.sample_into(samples, &mut rng, &mut x);
        let worst = x
            .iter()
            .zip(reference.0.iter())
            .map(|(&a, &e)| (a as f64 - e).abs() / (1.0 + e.abs()))
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "{threads} threads: off by {worst}");
        assert_eq!(
            rng.next_u64(),
            reference.1,
            "{threads} threads: generator position"
        );
    }
    parallel::set_threads(1);
}

/// The Gaussian head's parameters and mean action over many columns (the RIS prior's, V's
/// pairs), split over the threads: the bits of one thread.
#[test]
fn gaussian_head_parameters_are_the_same_with_any_thread_count() {
    use nalgebra::DMatrix;
    let _turn = THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner());
    let (a, b) = (3, 3 * 1024 + 7);
    let out = DMatrix::from_column_slice(
        2 * a,
        b,
        &values(2 * a * b, 6)
            .iter()
            .map(|v| 30.0 * v)
            .collect::<Vec<_>>(),
    );
    let run = |threads: usize| {
        parallel::set_threads(threads);
        assert_eq!(parallel::split_with(b, 1024).0, threads.min(3));
        assert_eq!(parallel::split_with(b, 256).0, threads.min(3));
        let mut head = nets::TanhGaussian::new(a, b);
        head.set_params(&out);
        let bits = |m: &DMatrix<f32>| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let params = [bits(&head.mean), bits(&head.log_std), bits(&head.std)];
        head.mean_action(&out);
        let [mean, log_std, std] = params;
        [mean, log_std, std, bits(&head.action)]
    };
    let one = run(1);
    for threads in [2, 3] {
        assert!(
            run(threads) == one,
            "{threads} threads changed the parameters"
        );
    }
    // The raw log-stds (up to +-30) reach both clamps.
    assert!(one[1]
        .iter()
        .any(|&x| f32::from_bits(x) == nets::gaussian::LOG_STD_MAX));
    assert!(one[1]
        .iter()
        .any(|&x| f32::from_bits(x) == nets::gaussian::LOG_STD_MIN));
    parallel::set_threads(1);
}

/// A forward pass whose first layer shares the prefix rows' product (the RIS prior's
/// states), that product's columns split over the shards' threads: the bits of one thread,
/// also with fewer prefix columns than threads.
#[test]
fn a_shared_prefix_forward_is_the_same_with_any_thread_count() {
    use rand::SeedableRng;
    let _turn = THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mlp = nets::Mlp::new(&[7, 40, 40, 3], &mut rng);
    for period in [2, 301] {
        let b = 100 * period; // three shards at three threads
        let (p, x) = (values(3 * period, 7), values(4 * b, 8));
        let run = |threads: usize| {
            parallel::set_threads(threads);
            let mut ws = mlp.forward_workspace_with_prefix(b, 3, period);
            ws.prefix_input_mut().as_mut_slice().copy_from_slice(&p);
            ws.input_mut().as_mut_slice().copy_from_slice(&x);
            mlp.forward(&mut ws);
            ws.output().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        let one = run(1);
        for threads in [2, 3] {
            assert!(
                run(threads) == one,
                "{threads} threads changed the output (period {period})"
            );
        }
    }
    parallel::set_threads(1);
}

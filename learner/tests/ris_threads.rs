//! A RIS update split over 2 and 3 threads (network shards, the prior's Laplace draws in
//! stretches of the generator's stream, the mixture's columns) gives the one-thread update
//! up to the rounding of the shards' gradient sums. (Its own test binary: it sets the
//! process-wide thread count.)

use config::RisConfig;
use learner::synthetic::batch;
use learner::{Algorithm, Ris};
use nets::Tensors;
use rand::SeedableRng;

/// Every scalar and exported tensor after two updates at batch 640 (state 8, I = 10: 51,200
/// prior draws, three parts of the draws and of the mixture's columns at three threads).
fn update(threads: usize) -> (Vec<f32>, Tensors) {
    nets::parallel::set_threads(threads);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (layout, data) = batch(640, 8, 2, &mut rng);
    let mut ris = Ris::new(RisConfig::default(), 8, 8, 2, &[32, 32], 1).unwrap();
    let mut scalars = Vec::new();
    for _ in 0..2 {
        let s = ris.update(&layout.split(&data).unwrap());
        scalars.extend(s.iter().map(|(_, v)| v));
    }
    let mut tensors = Tensors::default();
    ris.export(&mut tensors);
    (scalars, tensors)
}

#[test]
fn a_split_update_matches_the_one_thread_update() {
    let (scalars, tensors) = update(1);
    assert!(scalars.iter().all(|v| v.is_finite()));
    for threads in [2, 3] {
        let (s, t) = update(threads);
        for (k, (a, b)) in scalars.iter().zip(&s).enumerate() {
            assert!(
                (a - b).abs() <= 1e-4 * (1.0 + a.abs()),
                "scalar {k}: {a} with one thread, {b} with {threads}"
            );
        }
        for (name, shape, want) in tensors.iter() {
            let got = t.get(name, shape).unwrap_or_else(|e| panic!("{name}: {e}"));
            let worst = want
                .iter()
                .zip(got)
                .map(|(a, b)| (a - b).abs() / (1e-3 + a.abs()))
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-3, "{name} off by {worst} with {threads} threads");
        }
    }
    nets::parallel::set_threads(1);
}

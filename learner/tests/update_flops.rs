//! Each method's FLOP formula (`Algorithm::update_flops`, which the update benchmark's rates
//! and fractions of the sgemm rate divide by) against the products one update really runs,
//! counted in `nets::linalg` (its `count-flops` feature). Its own test binary: the count is
//! process-wide.

use config::{RisBaseline, RisConfig, RisPrior, SacConfig};
use learner::{Algorithm, Ris, Sac};
use nets::linalg::flop_count;
use rand::SeedableRng;
use std::sync::Mutex;

/// The count is one per process: the tests take turns.
static TURN: Mutex<()> = Mutex::new(());

/// FLOPs of the products of one update (the second: the first also makes the workspaces),
/// and the method's own formula, at batch `b`.
fn counted_and_formula(agent: &mut dyn Algorithm, dim: u32, act: u32, b: u32) -> (u64, f64) {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (layout, data) = learner::synthetic::batch(b, dim, act, &mut rng);
    agent.update(&layout.split(&data).unwrap());
    flop_count::take();
    agent.update(&layout.split(&data).unwrap());
    let counted = flop_count::take();
    let formula = agent
        .update_flops(b as usize)
        .expect("the method counts its FLOPs");
    (counted, formula)
}

/// Hidden sizes that differ, so that a formula mixing up layers is caught.
const HIDDEN: [usize; 2] = [40, 24];

#[test]
fn ris_counts_the_products_it_runs_with_every_prior_and_baseline() {
    let variants = [
        ("RIS", RisConfig::default()),
        (
            "expectation baseline",
            RisConfig {
                baseline: RisBaseline::Expectation,
                ..RisConfig::default()
            },
        ),
        (
            "EMA-policy prior",
            RisConfig {
                prior: RisPrior::EmaPolicy,
                ..RisConfig::default()
            },
        ),
        (
            "uniform prior",
            RisConfig {
                prior: RisPrior::Uniform,
                ..RisConfig::default()
            },
        ),
    ];
    for (name, config) in variants {
        for (dim, act) in [(2, 2), (31, 8)] {
            let mut ris = Ris::new(
                config.clone(),
                dim as usize,
                dim as usize,
                act as usize,
                &HIDDEN,
                1,
            )
            .unwrap();
            let (counted, formula) = counted_and_formula(&mut ris, dim, act, 24);
            assert_eq!(
                counted as f64, formula,
                "{name}, state {dim}, action {act}: counted {counted}, formula {formula}"
            );
        }
    }
}

#[test]
fn sac_counts_the_products_it_runs() {
    for (dim, act) in [(2, 2), (31, 8)] {
        let mut sac = Sac::new(
            SacConfig::default(),
            dim as usize,
            dim as usize,
            act as usize,
            &HIDDEN,
            1,
        );
        let (counted, formula) = counted_and_formula(&mut sac, dim, act, 24);
        assert_eq!(
            counted as f64, formula,
            "state {dim}, action {act}: counted {counted}, formula {formula}"
        );
    }
}

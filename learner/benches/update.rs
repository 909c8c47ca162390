//! Learner update time on synthetic batches (no processes involved), one thread, median and
//! best of interleaved rounds. Run: `cargo bench -p learner --bench update [-- B ...]`
//! (default batch sizes 256 and 2048). Shapes: SAC on the point mazes (state 2, action 2)
//! and RIS on both the point mazes and the ant's shapes (state 31, action 8, as in
//! `shared/anchors/torch_ris_update.py`); networks [256, 256].

use learner::{Metrics, Ris, Sac};
use protocol::config::{RisConfig, SacConfig};
use protocol::layout::BatchLayout;
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn batch(b: u32, dim: u32, act: u32, rng: &mut impl Rng) -> (BatchLayout, Vec<f32>) {
    let l = BatchLayout {
        batch: b,
        obs_dim: dim,
        goal_dim: dim,
        act_dim: act,
        subgoals: b,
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
    update: Box<dyn FnMut(&protocol::layout::BatchView) -> Metrics>,
    layout: BatchLayout,
    data: Vec<f32>,
    times_ms: Vec<f64>,
}

fn main() {
    let sizes: Vec<u32> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![256, 2048]
    } else {
        sizes
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut cases = Vec::new();
    for &b in &sizes {
        for (algo, dim, act) in [("SAC", 2u32, 2u32), ("RIS", 2, 2), ("RIS", 31, 8)] {
            let (layout, data) = batch(b, dim, act, &mut rng);
            let (d, a) = (dim as usize, act as usize);
            let update: Box<dyn FnMut(&protocol::layout::BatchView) -> Metrics> = if algo == "SAC" {
                let mut sac = Sac::new(SacConfig::default(), d, d, a, &[256, 256], 1);
                Box::new(move |batch| sac.update(batch))
            } else {
                let mut ris = Ris::new(RisConfig::default(), d, d, a, &[256, 256], 1).unwrap();
                Box::new(move |batch| ris.update(batch))
            };
            cases.push(Case {
                name: format!("{algo} state {dim:2} action {act}, batch {b:4}"),
                update,
                layout,
                data,
                times_ms: Vec::new(),
            });
        }
    }
    for case in cases.iter_mut() {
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
        println!(
            "{}: median {median:8.2} ms, best {:8.2} ms ({:.0} updates/s at the median), 1 thread",
            case.name,
            case.times_ms[0],
            1e3 / median
        );
    }
}

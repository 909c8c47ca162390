//! Learner update throughput on synthetic point-maze batches (no processes involved).
//! Run: `cargo bench -p learner --bench update [-- B ...]` (default batch sizes 256 and 2048).
//! Prints the median and best milliseconds per SAC update over interleaved rounds.

use learner::Sac;
use protocol::config::SacConfig;
use protocol::layout::BatchLayout;
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn batch(b: u32, rng: &mut impl Rng) -> (BatchLayout, Vec<f32>) {
    let l = BatchLayout {
        batch: b,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
        subgoals: 0,
    };
    let mut data: Vec<f32> = (0..l.payload_len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let v = l.split_mut(&mut data).unwrap();
    v.reward.fill(-1.0);
    v.done.iter_mut().for_each(|d| *d = (*d > 0.8) as u8 as f32);
    (l, data)
}

/// One benchmarked configuration: batch size, agent, batch, and per-round timings (ms).
type Case = (u32, Sac, BatchLayout, Vec<f32>, Vec<f64>);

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
    let mut agents: Vec<Case> = sizes
        .iter()
        .map(|&b| {
            let (l, d) = batch(b, &mut rng);
            (
                b,
                Sac::new(SacConfig::default(), 2, 2, 2, &[256, 256], 1),
                l,
                d,
                Vec::new(),
            )
        })
        .collect();
    for (_, sac, l, d, _) in agents.iter_mut() {
        for _ in 0..5 {
            sac.update(&l.split(d).unwrap());
        }
    }
    for _round in 0..7 {
        for (b, sac, l, d, times) in agents.iter_mut() {
            let n = if *b >= 1024 { 5 } else { 20 };
            let t = Instant::now();
            for _ in 0..n {
                sac.update(&l.split(d).unwrap());
            }
            times.push(t.elapsed().as_secs_f64() * 1e3 / n as f64);
        }
    }
    for (b, _, _, _, times) in agents.iter_mut() {
        times.sort_by(|a, b| a.total_cmp(b));
        println!("SAC update, batch {b:5}: median {:7.2} ms, best {:7.2} ms ({:.0} updates/s at the median), 1 thread", times[times.len() / 2], times[0], 1e3 / times[times.len() / 2]);
    }
}

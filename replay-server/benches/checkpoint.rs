//! What a replay checkpoint costs: the copy of the state (the only part the server's loop
//! waits for) and the whole write (serialise with checksum, write, fsync, rename; on a
//! writer thread in the server), at 1e5 and 1e6 stored transitions (point-maze shapes).
//!   cargo bench -p replay-server --bench checkpoint

use envs::GoalReward;
use replay::EpisodeBuffer;
use std::time::Instant;
use wire::layout::EpisodeLayout;

fn main() {
    let dims = EpisodeLayout {
        len: 0,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
    };
    let reward = GoalReward::xy(2, 0.5);
    let dir = std::env::temp_dir().join(format!("replay-ckpt-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    println!("stored,export_ms,total_ms,bytes");
    for n in [100_000usize, 1_000_000] {
        let mut buffer = EpisodeBuffer::new(n, dims, reward);
        let layout = EpisodeLayout { len: 100, ..dims };
        let data: Vec<f32> = (0..layout.payload_len()).map(|i| i as f32 * 1e-3).collect();
        for _ in 0..n / 100 {
            buffer
                .insert(layout, &layout.split(&data).unwrap(), 1, 1)
                .unwrap();
        }
        let started = Instant::now();
        let mut t = nets::Tensors::default();
        buffer.export(&mut t);
        let export_ms = started.elapsed().as_secs_f64() * 1e3;
        let path = dir.join("replay.safetensors");
        t.save(&path).unwrap();
        let total_ms = started.elapsed().as_secs_f64() * 1e3;
        let bytes = std::fs::metadata(&path).unwrap().len();
        println!("{n},{export_ms:.1},{total_ms:.1},{bytes}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

//! The committed fixtures of `python/tests/test_policy.py` still describe this code: each
//! checkpoint's policy, read back through its metadata and its PyTorch-layout tensors, takes
//! the stored actions at the stored inputs in the actors' forward pass (`nets::Policy`).
//! Regenerate them with `cargo run --release -p learner --example policy_fixture`.

use nets::{Mlp, Policy, PolicyHead, Tensors};
use rand::SeedableRng;
use std::path::Path;

fn fixture(name: &str) -> (Tensors, Tensors) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/tests/fixtures");
    let load = |file: String| Tensors::load(&dir.join(file)).unwrap();
    (
        load(format!("{name}.safetensors")),
        load(format!("{name}.io.safetensors")),
    )
}

fn meta(t: &Tensors, key: &str) -> usize {
    t.metadata[key].parse().unwrap()
}

#[test]
fn the_stored_actions_are_the_forward_pass_of_the_stored_checkpoints() {
    for name in ["sac", "tdm"] {
        let (ckpt, io) = fixture(name);
        let (o, g, a) = (
            meta(&ckpt, "policy.obs_dim"),
            meta(&ckpt, "policy.goal_dim"),
            meta(&ckpt, "policy.act_dim"),
        );
        let max_horizon = meta(&ckpt, "policy.max_horizon") as u32;
        let head = match ckpt.metadata["policy.head"].as_str() {
            "tanh_gaussian" => PolicyHead::TanhGaussian,
            "deterministic" => PolicyHead::Deterministic { noise_std: 0.0 },
            other => panic!("head {other}"),
        };
        // Layer sizes from the tensors' shapes: policy.{l}.weight is [out, in].
        let mut sizes = Vec::new();
        for (n, shape, _) in ckpt.iter() {
            if let Some(l) = n
                .strip_prefix("policy.")
                .and_then(|r| r.strip_suffix(".weight"))
                .and_then(|l| l.parse::<usize>().ok())
            {
                sizes.push((l, shape[1], shape[0]));
            }
        }
        sizes.sort();
        let hidden: Vec<usize> = sizes[1..].iter().map(|&(_, i, _)| i).collect();
        let mut layers: Vec<usize> = vec![sizes[0].1];
        layers.extend(sizes.iter().map(|&(_, _, out)| out));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut mlp = Mlp::new(&layers, &mut rng);
        mlp.import("policy", &ckpt).unwrap();
        let mut policy = Policy::with_horizon(o, g, a, &hidden, head, max_horizon, &mut rng);
        policy.load_flat(&mlp.params).unwrap();
        let n = io.iter().find(|(k, _, _)| *k == "tau").unwrap().1[0];
        let obs = io.get("obs", &[n, o]).unwrap();
        let goal = io.get("goal", &[n, g]).unwrap();
        let tau = io.get("tau", &[n]).unwrap();
        let stored = io.get("action", &[n, a]).unwrap();
        let mut action = vec![0.0; a];
        for i in 0..n {
            policy.act_with_horizon(
                &obs[i * o..(i + 1) * o],
                &goal[i * g..(i + 1) * g],
                tau[i] as u32,
                true,
                &mut rng,
                &mut action,
            );
            assert_eq!(action, &stored[i * a..(i + 1) * a], "{name}, input {i}");
        }
        assert!(
            stored.iter().any(|&v| v.abs() > 0.05),
            "{name}: trivial actions"
        );
        let rows: Vec<u64> = (0..n as u64).map(|i| u64::MAX - i).collect();
        assert_eq!(io.u64_rows("row", 1).unwrap(), rows, "{name}: row ids");
    }
}

//! Mutation test of checkpoint decoding (see wire/tests/robustness.rs for the method):
//! `Tensors::from_bytes` answers `Ok` or `Err` for any mutation of a valid checkpoint, never
//! panics, and whatever it accepts carries exactly the original content (the checksum).

use nets::{Mlp, Tensors};
use rand::{Rng, SeedableRng};

#[test]
fn checkpoint_decoding_never_panics_and_accepts_only_intact_content() {
    let iterations: usize = std::env::var("ROBUSTNESS_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut t = Tensors::default();
    Mlp::new(&[3, 5, 2], &mut rng).export("policy", &mut t);
    t.metadata.insert("updates".into(), "123".into());
    let bytes = t.to_bytes().unwrap();
    let mut accepted = 0;
    for _ in 0..iterations {
        let mut v = bytes.clone();
        for _ in 0..rng.random_range(1..=3) {
            let at = rng.random_range(0..v.len());
            match rng.random_range(0..4) {
                0 => v[at] ^= 1 << rng.random_range(0..8),
                1 => v[at] = rng.random(),
                2 => v.truncate(at),
                _ => v.insert(at, rng.random()),
            }
            if v.is_empty() {
                break;
            }
        }
        let result = std::panic::catch_unwind(|| Tensors::from_bytes(&v, "mutated"));
        match result {
            Err(_) => panic!("checkpoint decoding panicked on {v:?}"),
            Ok(Ok(back)) => {
                assert_eq!(
                    back, t,
                    "a corrupted checkpoint was accepted with other content"
                );
                accepted += 1;
            }
            Ok(Err(_)) => {}
        }
    }
    // Only mutations of insignificant header bytes (JSON whitespace) can be accepted.
    assert!(
        accepted < iterations / 10,
        "{accepted} of {iterations} accepted"
    );
}

//! Writes the fixtures that `python/tests/test_policy.py` checks `gcrl.load_policy` with:
//! for SAC (tanh-Gaussian head) and TDM (deterministic head with a horizon input), a
//! checkpoint as the learner writes it, and inputs with the actions the actors' forward pass
//! (`nets::Policy`, deterministic) takes there. `learner/tests/policy_fixture.rs` checks
//! that the committed fixtures still match this code.
//!   cargo run --release -p learner --example policy_fixture -- python/tests/fixtures

use config::ExperimentConfig;
use learner::EnvDims;
use nets::{Policy, PolicyHead, Tensors};
use rand::{Rng, SeedableRng};
use std::path::Path;

/// The two fixtures: name and config.
pub const FIXTURES: [(&str, &str); 2] = [
    ("sac", "[algorithm]\nname = \"sac\"\nhidden = [32, 16]\n"),
    (
        "tdm",
        "[algorithm]\nname = \"tdm\"\nhidden = [24, 24]\n[tdm]\nmax_horizon = 9\n",
    ),
];

const DIMS: EnvDims = EnvDims {
    obs: 2,
    goal: 2,
    act: 2,
};
const INPUTS: usize = 16;

fn main() -> anyhow::Result<()> {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or("python/tests/fixtures".into());
    std::fs::create_dir_all(&dir)?;
    for (name, text) in FIXTURES {
        let config = ExperimentConfig::from_toml(text)?;
        let agent = learner::build(&config, DIMS)?;
        let mut checkpoint = Tensors::default();
        agent.export(&mut checkpoint);
        checkpoint
            .metadata
            .extend(learner::policy_metadata(&config, DIMS));
        checkpoint.save(&Path::new(&dir).join(format!("{name}.safetensors")))?;

        let p = config.actor_policy();
        let head = match p.head {
            config::ActionHead::TanhGaussian => PolicyHead::TanhGaussian,
            config::ActionHead::Deterministic { exploration_noise } => PolicyHead::Deterministic {
                noise_std: exploration_noise,
            },
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut policy = Policy::with_horizon(
            DIMS.obs,
            DIMS.goal,
            DIMS.act,
            &config.algorithm.hidden,
            head,
            p.max_horizon,
            &mut rng,
        );
        policy.load_flat(agent.actor_params().policy)?;
        let mut draw =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-3.0..3.0)).collect() };
        let (obs, goal) = (draw(INPUTS * DIMS.obs), draw(INPUTS * DIMS.goal));
        let tau: Vec<f32> = (0..INPUTS)
            .map(|i| (i as u32 % (p.max_horizon + 1)) as f32)
            .collect();
        let mut action = vec![0.0; INPUTS * DIMS.act];
        let mut unused = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for i in 0..INPUTS {
            policy.act_with_horizon(
                &obs[i * DIMS.obs..(i + 1) * DIMS.obs],
                &goal[i * DIMS.goal..(i + 1) * DIMS.goal],
                tau[i] as u32,
                true,
                &mut unused,
                &mut action[i * DIMS.act..(i + 1) * DIMS.act],
            );
        }
        let mut io = Tensors::default();
        io.insert("obs".into(), vec![INPUTS, DIMS.obs], obs);
        io.insert("goal".into(), vec![INPUTS, DIMS.goal], goal);
        io.insert("tau".into(), vec![INPUTS], tau);
        io.insert("action".into(), vec![INPUTS, DIMS.act], action);
        // Row ids counting down from u64::MAX: a uint64 tensor, which f32 could not hold,
        // for read_safetensors' integer path and its checksum.
        let rows = (0..INPUTS as u64).map(|i| u64::MAX - i).collect();
        io.insert_u64("row".into(), vec![INPUTS, 1], rows);
        io.save(&Path::new(&dir).join(format!("{name}.io.safetensors")))?;
        println!("wrote {dir}/{name}.safetensors and {name}.io.safetensors");
    }
    Ok(())
}

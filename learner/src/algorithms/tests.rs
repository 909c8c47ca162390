use super::*;
use config::AlgorithmName;

const DIMS: EnvDims = EnvDims {
    obs: 2,
    goal: 2,
    act: 2,
};

#[test]
fn a_scalars_window_reports_the_mean_and_starts_afresh() {
    let mut w = ScalarsWindow::default();
    assert_eq!(w.take(), None);
    let at = |x: f32| Scalars::new(&[("critic_loss", x), ("alpha", 0.1), ("kl", 3.0 * x)]);
    w.add(&at(1.0));
    w.add(&at(3.0));
    let m = w.take().unwrap();
    assert_eq!(m.get("critic_loss"), Some(2.0));
    assert_eq!(m.get("kl"), Some(6.0));
    assert!((m.get("alpha").unwrap() - 0.1).abs() < 1e-7);
    assert_eq!(
        m.get("high_loss"),
        None,
        "a method's missing quantity is absent"
    );
    assert_eq!(w.take(), None);
    w.add(&at(5.0));
    assert_eq!(w.take().unwrap().get("critic_loss"), Some(5.0));
    // NaN (not measured by that update) is left out of the mean; all NaN stays NaN.
    let actor = |x: f32| Scalars::new(&[("actor_loss", x), ("critic_loss", 1.0)]);
    w.add(&actor(f32::NAN));
    w.add(&actor(4.0));
    w.add(&actor(2.0));
    let m = w.take().unwrap();
    assert_eq!(
        (m.get("actor_loss"), m.get("critic_loss")),
        (Some(3.0), Some(1.0))
    );
    w.add(&actor(f32::NAN));
    assert!(w.take().unwrap().get("actor_loss").unwrap().is_nan());
}

#[test]
fn every_method_is_registered_and_reports_the_scalars_it_names() {
    for &name in AlgorithmName::ALL {
        let mut config = ExperimentConfig::default();
        config.algorithm.name = name;
        config.algorithm.hidden = vec![8];
        config.learner.batch_size = 8;
        let mut agent = build(&config, DIMS).unwrap();
        assert_eq!(
            agent.batch_spec(),
            config.batch_spec(),
            "{name:?}: batch spec"
        );
        let (l, data) = batches_for(agent.batch_spec(), 1, 0);
        let scalars = agent.update(&l.validate(&data[0]).unwrap());
        let names: Vec<_> = scalars.iter().map(|(n, _)| n).collect();
        assert_eq!(names, agent.scalar_names(), "{name:?}");
    }
}

/// A method that only counts its updates: what adding a method takes (one type, one
/// registry line) without touching the learner loop.
struct Counter {
    updates: Vec<f32>,
}

impl Algorithm for Counter {
    fn batch_spec(&self) -> BatchSpec {
        BatchSpec::default()
    }
    fn scalar_names(&self) -> &'static [&'static str] {
        &["updates"]
    }
    fn update(&mut self, _batch: &BatchView) -> Scalars {
        self.updates[0] += 1.0;
        Scalars::new(&[("updates", self.updates[0])])
    }
    fn actor_params(&self) -> ActorParams<'_> {
        ActorParams::policy(&self.updates)
    }
    fn export(&self, out: &mut Tensors) {
        out.insert_scalar("updates", self.updates[0]);
    }
    fn import(&mut self, tensors: &Tensors) -> Result<(), CheckpointError> {
        self.updates[0] = tensors.scalar("updates")?;
        Ok(())
    }
}

#[test]
fn a_method_needs_nothing_but_the_trait() {
    let mut agent: Box<dyn Algorithm> = Box::new(Counter { updates: vec![0.0] });
    let (l, data) = batches(3, 1);
    let mut window = ScalarsWindow::default();
    for d in &data {
        window.add(&agent.update(&l.split(d).unwrap()));
    }
    assert_eq!(window.take().unwrap().get("updates"), Some(2.0));
    let mut saved = Tensors::default();
    agent.export(&mut saved);
    let mut resumed = Counter { updates: vec![0.0] };
    resumed.import(&saved).unwrap();
    assert_eq!(resumed.actor_params().policy, &[3.0]);
    assert!(agent.subgoals().is_none() && agent.update_flops(8).is_none());
}

fn config(ris: &str, maze: &str) -> ExperimentConfig {
    let text = format!(
        "[env]\nmaze = \"{maze}\"\n[algorithm]\nname = \"ris\"\nhidden = [8]\n[ris]\n{ris}\n"
    );
    ExperimentConfig::from_toml(&text).unwrap()
}

/// Random batches (the same for a given seed), with subgoal candidates.
fn batches(n: usize, seed: u64) -> (wire::layout::BatchLayout, Vec<Vec<f32>>) {
    let spec = BatchSpec {
        subgoal_candidates: true,
        ..BatchSpec::default()
    };
    batches_for(spec, n, seed)
}

/// Random batches of 8 transitions carrying what `spec` asks for.
fn batches_for(spec: BatchSpec, n: usize, seed: u64) -> (wire::layout::BatchLayout, Vec<Vec<f32>>) {
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
    let l = wire::layout::BatchLayout {
        batch: 8,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
        subgoals: if spec.subgoal_candidates { 8 } else { 0 },
        max_horizon: spec.max_horizon,
        achieved: spec.achieved_goals,
    };
    let data = (0..n)
        .map(|_| {
            let mut d: Vec<f32> = (0..l.payload_len())
                .map(|_| rand::Rng::random_range(&mut rng, -2.0..2.0))
                .collect();
            let v = l.split_mut(&mut d).unwrap();
            v.reward.fill(-1.0);
            v.done.iter_mut().for_each(|x| *x = (*x > 1.5) as u8 as f32);
            for (k, tau) in v.horizon.iter_mut().enumerate() {
                *tau = (k as u32 % (spec.max_horizon + 1)) as f32;
            }
            d
        })
        .collect();
    (l, data)
}

#[test]
fn a_resumed_agent_trains_bit_for_bit_like_an_uninterrupted_one() {
    for name in ["sac", "ris", "td3"] {
        let text = format!("[algorithm]\nname = \"{name}\"\nhidden = [8]\n");
        let config = ExperimentConfig::from_toml(&text).unwrap();
        let (l, data) = batches(6, 3);
        let mut whole = build(&config, DIMS).unwrap();
        for d in &data {
            whole.update(&l.split(d).unwrap());
        }
        // Interrupted after 3 updates; resumed into an agent built with another seed.
        let mut first = build(&config, DIMS).unwrap();
        for d in &data[..3] {
            first.update(&l.split(d).unwrap());
        }
        let mut saved = Tensors::default();
        first.export(&mut saved);
        let bytes = saved.to_bytes().unwrap();
        drop(first);
        let mut other = config.clone();
        other.run.seed = 99;
        let mut resumed = build(&other, DIMS).unwrap();
        resumed
            .import(&Tensors::from_bytes(&bytes, "mem").unwrap())
            .unwrap();
        for d in &data[3..] {
            resumed.update(&l.split(d).unwrap());
        }
        let (mut a, mut b) = (Tensors::default(), Tensors::default());
        whole.export(&mut a);
        resumed.export(&mut b);
        assert_eq!(a, b, "{name}: resumed training diverged");
        // The other seed alone would have given different weights.
        let mut fresh = build(&other, DIMS).unwrap();
        for d in &data {
            fresh.update(&l.split(d).unwrap());
        }
        let mut c = Tensors::default();
        fresh.export(&mut c);
        assert_ne!(a, c, "{name}: the seed should matter");
    }
}

#[test]
fn the_oracle_prior_is_built_from_the_configured_maze() {
    let agent = build(&config("prior = \"oracle\"", "U"), DIMS).unwrap();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let l = wire::layout::BatchLayout {
        batch: 4,
        obs_dim: 2,
        goal_dim: 2,
        act_dim: 2,
        subgoals: 4,
        max_horizon: 0,
        achieved: false,
    };
    let mut data: Vec<f32> = (0..l.payload_len())
        .map(|_| rand::Rng::random_range(&mut rng, -2.0..2.0))
        .collect();
    l.split_mut(&mut data).unwrap().reward.fill(-1.0);
    let mut agent = agent;
    assert!(agent
        .update(&l.split(&data).unwrap())
        .get("actor_loss")
        .unwrap()
        .is_finite());
    // A missing maze file is an error naming it, not a panic.
    match build(&config("prior = \"oracle\"", "nowhere.toml"), DIMS) {
        Err(AlgorithmError::Maze(e)) => assert!(e.to_string().contains("nowhere.toml"), "{e}"),
        other => panic!("expected a maze error, got {:?}", other.err()),
    }
    // Oracle subgoals are xy positions.
    assert!(matches!(
        build(
            &config("prior = \"oracle\"", "U"),
            EnvDims {
                obs: 4,
                goal: 4,
                act: 2
            }
        ),
        Err(AlgorithmError::Ris(super::ris::RisError::Oracle(4)))
    ));
}

#[test]
fn a_non_finite_parameter_in_any_part_is_divergence() {
    let (policy, planner) = (vec![0.5f32; 4], vec![1.0f32; 3]);
    let params = ActorParams {
        policy: &policy,
        planner: vec![&planner],
    };
    assert_eq!(params.check_finite(7), Ok(()));
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut p = planner.clone();
        p[2] = bad;
        let params = ActorParams {
            policy: &policy,
            planner: vec![&p],
        };
        assert_eq!(params.check_finite(7), Err(Diverged { updates: 7 }));
        let mut q = policy.clone();
        q[0] = bad;
        assert!(ActorParams::policy(&q).check_finite(8).is_err());
    }
    let message = Diverged { updates: 9 }.to_string();
    assert!(
        message.contains("diverged") && message.contains("update 9"),
        "{message}"
    );
}

use super::*;
use crate::algorithms::test_batches;
use wire::layout::BatchLayout;

const DIMS: EnvDims = EnvDims {
    obs: 2,
    goal: 2,
    act: 2,
};

fn config(vae_updates: u64) -> ExperimentConfig {
    config_with(vae_updates, 20, "goals")
}

fn config_with(vae_updates: u64, steps_per_update: u32, data: &str) -> ExperimentConfig {
    let text = format!(
        "[algorithm]\nname = \"leap\"\nhidden = [16, 16]\n[learner]\nbatch_size = 32\n\
         [replay]\nmin_size_to_sample = 32\n[tdm]\nmax_horizon = 4\n\
         [leap]\nvae_hidden = [16]\nvae_latent = 3\nvae_updates = {vae_updates}\n\
         vae_steps_per_update = {steps_per_update}\nvae_data = \"{data}\"\n"
    );
    ExperimentConfig::from_toml(&text).unwrap()
}

fn layout() -> BatchLayout {
    BatchLayout {
        max_horizon: 4,
        achieved: true,
        ..test_batches::layout(32, 0)
    }
}

fn batches(n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| test_batches::random_batch(layout(), 0.0, &mut rng))
        .collect()
}

#[test]
fn its_tdm_trains_bit_for_bit_like_tdm_alone_and_the_vae_freezes_after_its_updates() {
    let c = config(3);
    let mut leap = Leap::new(&c, DIMS, 7).unwrap();
    let mut tdm = Tdm::new(c.tdm.clone(), c.td3.clone(), DIMS, &c.algorithm.hidden, 7);
    let mut decoders = vec![leap.vae.vae.decoder.params.clone()];
    for (i, data) in batches(6, 1).iter().enumerate() {
        let batch = layout().validate(data).unwrap();
        let s = leap.update(&batch);
        let alone = tdm.update(&batch);
        for (name, v) in alone.iter() {
            // Bit for bit (NaN, the actor loss before its first delayed step, included).
            let got = s.get(name).unwrap();
            assert_eq!(got.to_bits(), v.to_bits(), "update {i}: {name}");
        }
        assert!(s.get("vae_loss").unwrap().is_finite(), "update {i}");
        assert_eq!(leap.vae_frozen(), i >= 2, "update {i}");
        decoders.push(leap.vae.vae.decoder.params.clone());
    }
    assert_eq!(leap.tdm.critics, tdm.critics);
    assert_eq!(leap.tdm.policy, tdm.policy);
    // Three VAE steps moved the decoder; after them it stays put.
    assert!(decoders[0] != decoders[1] && decoders[2] != decoders[3]);
    assert!(decoders[3..].windows(2).all(|w| w[0] == w[1]));
}

#[test]
fn actors_get_the_policy_then_the_planners_critic_and_decoder() {
    let leap = Leap::new(&config(1), DIMS, 1).unwrap();
    let p = leap.actor_params();
    assert_eq!(p.policy, &leap.tdm.policy.params[..]);
    assert_eq!(p.planner.len(), 2);
    assert_eq!(p.planner[0], &leap.tdm.critics[0].params[..]);
    assert_eq!(p.planner[1], &leap.vae.vae.decoder.params[..]);
    let parts = p.parts();
    assert_eq!(parts.len(), 3);
    assert_eq!(p.count(), parts.iter().map(|x| x.len()).sum::<usize>());
    // The decoder maps the latents back to states.
    let sizes = leap.vae.vae.decoder.sizes();
    assert_eq!((sizes[0], *sizes.last().unwrap()), (3, 2));
}

/// Each VAE update takes `vae_steps_per_update` steps, each on the replay batch's states or
/// on fresh training goals of the environment, checked against the same VAE built and stepped
/// by hand: Leap's generator, seeded as Leap seeds it, builds the VAE and then draws each
/// step's goals and noise.
#[test]
fn each_vae_update_takes_its_steps_on_the_batchs_states_or_on_fresh_goals() {
    for data in ["replay", "goals"] {
        let c = config_with(2, 3, data);
        let mut leap = Leap::new(&c, DIMS, 5).unwrap();
        let l = &c.leap;
        let mut rng = Rng::seed_from_u64(5 ^ 0x0056_4145);
        let vae = Vae::new(
            2,
            &l.vae_hidden,
            3,
            l.vae_beta,
            l.vae_decoder_std,
            1e-3,
            &mut rng,
        );
        let mut by_hand = VaeTrainer::with_threads(vae, 32, l.vae_lr, 1);
        let env = envs::make(&c.env).unwrap();
        assert_eq!(leap.vae.vae, by_hand.vae);
        let mut loss = f32::NAN;
        for (i, d) in batches(4, 6).iter().enumerate() {
            let batch = layout().validate(d).unwrap();
            let s = leap.update(&batch);
            // Two updates of three steps each, then frozen.
            if i < 2 {
                for _ in 0..3 {
                    let states = by_hand.input_mut().as_mut_slice();
                    if data == "goals" {
                        for x in states.chunks_mut(2) {
                            x.copy_from_slice(&env.sample_task(&mut rng).goal);
                        }
                    } else {
                        states.copy_from_slice(batch.obs);
                    }
                    loss = by_hand.step(&mut rng).loss;
                }
            }
            assert_eq!(leap.vae.vae, by_hand.vae, "{data}: update {i}");
            let got = s.get("vae_loss").unwrap();
            assert_eq!(got.to_bits(), loss.to_bits(), "{data}: update {i}");
        }
    }
}

#[test]
fn the_vae_learns_the_batches_states() {
    let c = config_with(400, 1, "replay");
    let mut leap = Leap::new(&c, DIMS, 2).unwrap();
    let data = batches(400, 3);
    let mut losses = Vec::new();
    for d in &data {
        let s = leap.update(&layout().validate(d).unwrap());
        losses.push(s.get("vae_loss").unwrap());
    }
    let mean = |xs: &[f32]| xs.iter().sum::<f32>() / xs.len() as f32;
    let (first, last) = (mean(&losses[..20]), mean(&losses[380..]));
    assert!(last < first - 1.0, "VAE loss {first} -> {last}");
}

#[test]
fn checkpoint_round_trip_keeps_the_vaes_schedule() {
    let c = config(5);
    let mut a = Leap::new(&c, DIMS, 1).unwrap();
    let data = batches(3, 4);
    for d in &data {
        a.update(&layout().validate(d).unwrap());
    }
    let mut saved = Tensors::default();
    a.export(&mut saved);
    let mut b = Leap::new(&c, DIMS, 9).unwrap();
    b.import(&Tensors::from_bytes(&saved.to_bytes().unwrap(), "mem").unwrap())
        .unwrap();
    assert_eq!(b.vae_updates_left, 2);
    assert_eq!(a.vae.vae, b.vae.vae);
    // Both continue identically.
    for d in batches(3, 5) {
        let batch = layout().validate(&d).unwrap();
        assert_eq!(a.update(&batch), b.update(&batch));
    }
    assert!(a.vae_frozen() && b.vae_frozen());
}

/// The planner searches the decoder's image of the prior, so the VAE must map the prior into
/// the maze's free space: with `[leap]`'s default VAE and training budget (vae_updates x
/// vae_steps_per_update steps, batch 128 as the point-maze configs), trained on the point
/// U-maze's training goals (uniform over its free space, as `vae_data = "goals"` trains it),
/// at least 90% of the decoder means of
/// prior samples lie in free space. Measured here: above 90% (`leap_probe`'s VAE of the same
/// budget, another seed: 96%); with one step per update (10k steps) 75%, and the test fails.
#[test]
fn the_default_vae_budget_maps_its_prior_into_the_mazes_free_space() {
    let l = config::LeapConfig::default();
    let maze = envs::maze::Maze::resolve("U").unwrap();
    let mut rng = Rng::seed_from_u64(11);
    let latent = l.vae_latent as usize;
    let vae = Vae::new(
        2,
        &l.vae_hidden,
        latent,
        l.vae_beta,
        l.vae_decoder_std,
        1e-3,
        &mut rng,
    );
    let mut trainer = VaeTrainer::new(vae, 128, l.vae_lr);
    for _ in 0..l.vae_updates * u64::from(l.vae_steps_per_update) {
        for x in trainer.input_mut().as_mut_slice().chunks_mut(2) {
            x.copy_from_slice(&maze.sample_free(&mut rng));
        }
        trainer.step(&mut rng);
    }
    let decoder = &trainer.vae.decoder;
    let mut ws = decoder.forward_workspace(10_000);
    for z in ws.input_mut().iter_mut() {
        *z = rand::Rng::sample(&mut rng, rand_distr::StandardNormal);
    }
    decoder.forward(&mut ws);
    let free = ws
        .output()
        .as_slice()
        .chunks(2)
        .filter(|x| maze.is_free([x[0], x[1]]))
        .count();
    assert!(
        free >= 9_000,
        "{free} of 10000 decoded prior samples in free space"
    );
}

//! `Session` calls: deterministic bits, the documented semantics (masking, mixing), and a clear
//! error for every wrong input.

mod common;

use mmvae_runtime::kernels::Isa;
use mmvae_runtime::{
    Error, GenerateOptions, Inputs, Mixing, Modality, Model, ScoredDraws, Session,
};

const MIXINGS: [Mixing; 3] = [Mixing::Mvae, Mixing::Mmvae, Mixing::Mopoe];
const T: usize = 12;
const Z: usize = 8;
const WORDS: [u32; 4] = [1, 2, 6, 9]; // move left the soap

/// The trajectory generated from the fixture image and `words` under `opts`.
fn generate_with(s: &mut Session, m: &Model, words: &[u32], opts: &GenerateOptions) -> Vec<f32> {
    let mut out = vec![0.0; T * 4];
    assert_eq!(
        s.generate(m, &common::image(), words, &mut out, opts),
        Ok(T)
    );
    out
}

fn generate(s: &mut Session, m: &Model, seed: Option<u64>) -> Vec<f32> {
    let opts = GenerateOptions {
        sample_seed: seed,
        ..GenerateOptions::default()
    };
    generate_with(s, m, &WORDS, &opts)
}

fn encode(s: &mut Session, m: &Model, inputs: &Inputs<'_>) -> (Vec<f32>, Vec<f32>) {
    let (mut mu, mut var) = (vec![0.0; Z], vec![0.0; Z]);
    s.encode(m, inputs, &mut mu, &mut var).unwrap();
    (mu, var)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn same_inputs_same_bits_across_calls_and_sessions() {
    for mixing in MIXINGS {
        let m = common::model(mixing, 4);
        let (mut a, mut b) = (Session::new(&m).unwrap(), Session::new(&m).unwrap());
        let first = generate(&mut a, &m, None);
        assert!(first.iter().all(|v| v.is_finite()));
        for _ in 0..3 {
            assert_eq!(bits(&generate(&mut a, &m, None)), bits(&first));
        }
        assert_eq!(
            bits(&generate(&mut b, &m, None)),
            bits(&first),
            "{mixing:?}"
        );
        let traj = common::trajectory();
        let mut words = ([0u32; 4], [0u32; 4]);
        let na = a
            .caption(&m, &traj, T, &common::image(), &mut words.0)
            .unwrap();
        let nb = b
            .caption(&m, &traj, T, &common::image(), &mut words.1)
            .unwrap();
        assert_eq!((na, words.0), (nb, words.1));
        assert!(words.0[..na].iter().all(|&w| (1..10).contains(&w)));
    }
}

/// Every instruction set this CPU has gives the scalar session's bits: generate (sampled and
/// not), caption and encode, for every mixing.
#[test]
fn every_instruction_set_gives_the_same_bits() {
    let isas: Vec<Isa> = Isa::available().into_iter().flatten().collect();
    eprintln!(
        "instruction sets: {:?}",
        isas.iter().map(|i| i.name()).collect::<Vec<_>>()
    );
    for mixing in MIXINGS {
        let m = common::model(mixing, 4);
        let traj = common::trajectory();
        let run = |isa: Isa| {
            let mut s = Session::with_isa(&m, isa).unwrap();
            let mut words = [0u32; 4];
            let n = s
                .caption(&m, &traj, T, &common::image(), &mut words)
                .unwrap();
            let inputs = Inputs {
                image: Some(&common::image()),
                trajectory: Some((&traj, T)),
                tokens: Some(&WORDS),
            };
            let (mu, var) = encode(&mut s, &m, &inputs);
            let outs = [
                generate(&mut s, &m, None),
                generate(&mut s, &m, Some(7)),
                mu,
                var,
            ];
            (outs.map(|v| bits(&v)), words[..n].to_vec())
        };
        let scalar = run(Isa::Scalar);
        for &isa in &isas {
            assert_eq!(run(isa), scalar, "{mixing:?} on {}", isa.name());
        }
    }
}

#[test]
fn same_seed_same_sample_other_seed_other_sample() {
    for mixing in MIXINGS {
        let m = common::model(mixing, 5);
        let mut s = Session::new(&m).unwrap();
        let a = generate(&mut s, &m, Some(11));
        assert_eq!(bits(&generate(&mut s, &m, Some(11))), bits(&a));
        assert_ne!(bits(&generate(&mut s, &m, Some(12))), bits(&a));
        assert_ne!(bits(&generate(&mut s, &m, None)), bits(&a));
    }
}

#[test]
fn padded_steps_and_pad_tokens_do_not_change_the_encoding() {
    let m = common::model(Mixing::Mvae, 6);
    let mut s = Session::new(&m).unwrap();
    let mut traj = common::trajectory();
    let short = Inputs {
        trajectory: Some((&traj[..5 * 4], 5)),
        ..Default::default()
    };
    let reference = encode(&mut s, &m, &short);
    traj[5 * 4..].fill(1e6);
    let padded = Inputs {
        trajectory: Some((&traj, 5)),
        ..Default::default()
    };
    assert_eq!(encode(&mut s, &m, &padded), reference);
    let words = |t: &'static [u32]| Inputs {
        tokens: Some(t),
        ..Default::default()
    };
    assert_eq!(
        encode(&mut s, &m, &words(&[4, 6])),
        encode(&mut s, &m, &words(&[4, 6, 0, 0]))
    );
    assert_ne!(
        encode(&mut s, &m, &words(&[4, 6])),
        encode(&mut s, &m, &words(&[4, 7]))
    );
}

#[test]
fn one_modality_moe_and_mopoe_agree_and_the_prior_shrinks_the_poe() {
    // Same weights (same seed), only the mixing differs.
    let models = MIXINGS.map(|mx| common::model(mx, 7));
    let img = common::image();
    let only_image = Inputs {
        image: Some(&img),
        ..Default::default()
    };
    let [poe, moe, mopoe] = [0, 1, 2].map(|i| {
        let mut s = Session::new(&models[i]).unwrap();
        encode(&mut s, &models[i], &only_image)
    });
    // One expert: both mixtures are that expert.
    assert_eq!(moe.0, mopoe.0);
    for j in 0..Z {
        assert!((moe.1[j] - mopoe.1[j]).abs() <= 1e-6 * moe.1[j].abs().max(1.0));
        // PoE with the N(0, 1) prior: precision 1 + 1/var, mean shrunk toward 0.
        let var = 1.0 / (1.0 + 1.0 / moe.1[j]);
        assert!((poe.1[j] - var).abs() <= 1e-5 * var, "dim {j}");
        assert!((poe.0[j] - var * moe.0[j] / moe.1[j]).abs() <= 1e-5 * (1.0 + poe.0[j].abs()));
    }
}

#[test]
fn the_mixtures_point_is_its_most_probable_expert_mean() {
    let m = common::model(Mixing::Mmvae, 8);
    let mut s = Session::new(&m).unwrap();
    let (img, traj) = (common::image(), common::trajectory());
    let a = encode(
        &mut s,
        &m,
        &Inputs {
            image: Some(&img),
            ..Default::default()
        },
    );
    let b = encode(
        &mut s,
        &m,
        &Inputs {
            trajectory: Some((&traj, T)),
            ..Default::default()
        },
    );
    let both = encode(
        &mut s,
        &m,
        &Inputs {
            image: Some(&img),
            trajectory: Some((&traj, T)),
            tokens: None,
        },
    );
    // The mixture's density at x, in f64 (docs/model-format.md, "Inference semantics").
    let density = |x: &[f32]| {
        [&a, &b]
            .iter()
            .map(|(mu, var)| {
                (0..Z)
                    .map(|j| {
                        let (d, v) = (f64::from(x[j] - mu[j]), f64::from(var[j]));
                        -0.5 * (d * d / v + v.ln())
                    })
                    .sum::<f64>()
                    .exp()
            })
            .sum::<f64>()
    };
    let want = if density(&a.0) >= density(&b.0) {
        &a
    } else {
        &b
    };
    assert!(
        (density(&a.0) / density(&b.0)).ln().abs() > 1e-3,
        "a near tie proves nothing"
    );
    assert_eq!(&both, want);
}

#[test]
fn wrong_inputs_name_the_argument() {
    let m = common::model(Mixing::Mopoe, 9);
    let mut s = Session::new(&m).unwrap();
    let (img, traj) = (common::image(), common::trajectory());
    let opts = GenerateOptions::default();
    let mut out = vec![0.0; T * 4];
    let err = |r: Result<usize, Error>| r.unwrap_err();
    assert_eq!(
        err(s.generate(&m, &img, &WORDS, &mut out[..10], &opts)),
        Error::BufferTooSmall {
            arg: "out",
            needed: 48,
            got: 10
        }
    );
    assert!(matches!(
        err(s.generate(&m, &img[1..], &WORDS, &mut out, &opts)),
        Error::InvalidInput { arg: "image", .. }
    ));
    for bad in [
        &[][..],
        &[0, 1][..],
        &[1, 10][..],
        &[1, 0, 2][..],
        &[1, 2, 3, 4, 5][..],
    ] {
        assert!(
            matches!(
                err(s.generate(&m, &img, bad, &mut out, &opts)),
                Error::InvalidInput { arg: "tokens", .. }
            ),
            "{bad:?}"
        );
    }
    let mut words = [0u32; 4];
    let mut nan = traj.clone();
    nan[7] = f32::NAN;
    assert_eq!(
        err(s.caption(&m, &nan, T, &img, &mut words)),
        Error::NonFiniteInput {
            arg: "trajectory",
            index: 7
        }
    );
    assert!(matches!(
        err(s.caption(&m, &traj, 0, &img, &mut words)),
        Error::InvalidInput { arg: "steps", .. }
    ));
    assert!(matches!(
        err(s.caption(&m, &traj, T + 1, &img, &mut words)),
        Error::InvalidInput { arg: "steps", .. }
    ));
    assert!(matches!(
        err(s.caption(&m, &traj[..8], 3, &img, &mut words)),
        Error::BufferTooSmall {
            arg: "trajectory",
            needed: 12,
            got: 8
        }
    ));
    assert!(matches!(
        err(s.caption(&m, &traj, T, &img, &mut words[..3])),
        Error::BufferTooSmall {
            arg: "out_tokens",
            ..
        }
    ));
    let (mut mu, mut var) = ([0.0; Z], [0.0; Z]);
    assert_eq!(
        s.encode(&m, &Inputs::default(), &mut mu, &mut var),
        Err(Error::MissingInput { arg: "inputs" })
    );
    assert!(matches!(
        s.encode(
            &m,
            &Inputs {
                image: Some(&img),
                ..Default::default()
            },
            &mut mu[..7],
            &mut var
        ),
        Err(Error::BufferTooSmall { arg: "mu", .. })
    ));
}

#[test]
fn absent_modalities_and_other_models_are_refused() {
    let mut cfg = common::small_config();
    cfg.language = None;
    let m = Model::from_safetensors(&mmvae_runtime::synth::random_model_bytes(&cfg, 1)).unwrap();
    let mut s = Session::new(&m).unwrap();
    let (img, traj) = (common::image(), common::trajectory());
    let mut out = vec![0.0; T * 4];
    let opts = GenerateOptions::default();
    // No language: the instruction must be empty, and captions are impossible.
    assert_eq!(s.generate(&m, &img, &[], &mut out, &opts), Ok(T));
    assert_eq!(
        s.generate(&m, &img, &[1], &mut out, &opts),
        Err(Error::ModalityAbsent {
            modality: Modality::Language
        })
    );
    assert_eq!(
        s.caption(&m, &traj, T, &img, &mut [0; 4]),
        Err(Error::ModalityAbsent {
            modality: Modality::Language
        })
    );
    assert_eq!(
        s.generate(&m, &[], &[], &mut out, &opts).unwrap_err(),
        Error::InvalidInput {
            arg: "image",
            reason: "needs size * size * channels bytes (HWC)"
        }
    );
    // A session sized for another model.
    let other = common::model(Mixing::Mvae, 1);
    assert_eq!(
        s.generate(&other, &img, &WORDS, &mut out, &opts),
        Err(Error::ModelMismatch)
    );
}

fn scored(s: &mut Session, m: &Model, words: &[u32], count: u32, seed: u64) -> Vec<f32> {
    let opts = GenerateOptions {
        scored_draws: Some(ScoredDraws { count, seed }),
        ..GenerateOptions::default()
    };
    generate_with(s, m, words, &opts)
}

#[test]
fn scored_draws_let_the_instruction_choose_among_the_image_s_proposals() {
    let m = common::model(Mixing::Mmvae, 21);
    let mut s = Session::new(&m).unwrap();
    // move right the apple
    let other = [1, 3, 6, 8];
    // No draws: the one candidate is the image expert's mean, whatever the instruction says.
    assert_eq!(
        bits(&scored(&mut s, &m, &WORDS, 0, 1)),
        bits(&scored(&mut s, &m, &other, 0, 1))
    );
    // With draws the instruction picks the candidate; the same seed gives the same bits.
    let a = scored(&mut s, &m, &WORDS, 64, 1);
    assert_ne!(bits(&a), bits(&scored(&mut s, &m, &other, 64, 1)));
    assert_eq!(bits(&a), bits(&scored(&mut s, &m, &WORDS, 64, 1)));
    assert_ne!(bits(&a), bits(&scored(&mut s, &m, &WORDS, 64, 2)));
    // Scored draws take precedence over sample_seed.
    let mut out = vec![0.0; T * 4];
    let both = GenerateOptions {
        sample_seed: Some(5),
        scored_draws: Some(ScoredDraws { count: 64, seed: 1 }),
    };
    s.generate(&m, &common::image(), &WORDS, &mut out, &both)
        .unwrap();
    assert_eq!(bits(&out), bits(&a));
}

#[test]
fn no_draws_on_a_product_of_experts_is_its_point_estimate() {
    let m = common::model(Mixing::Mvae, 22);
    let mut s = Session::new(&m).unwrap();
    assert_eq!(
        bits(&scored(&mut s, &m, &WORDS, 0, 9)),
        bits(&generate(&mut s, &m, None))
    );
}

#[test]
fn scored_draws_without_an_instruction_are_refused() {
    let mut cfg = common::config_with(Mixing::Mmvae);
    cfg.language = None;
    let bytes = mmvae_runtime::synth::random_model_bytes(&cfg, 23);
    let m = Model::from_safetensors(&bytes).unwrap();
    let mut s = Session::new(&m).unwrap();
    let mut out = vec![0.0; T * 4];
    let opts = GenerateOptions {
        scored_draws: Some(ScoredDraws { count: 4, seed: 1 }),
        ..GenerateOptions::default()
    };
    assert!(matches!(
        s.generate(&m, &common::image(), &[], &mut out, &opts),
        Err(Error::InvalidInput { arg: "opts", .. })
    ));
}

#[test]
fn more_scored_draws_than_the_maximum_are_refused_before_any_work() {
    let m = common::model(Mixing::Mmvae, 24);
    let mut s = Session::new(&m).unwrap();
    let mut out = vec![f32::NAN; T * 4];
    let opts = |count| GenerateOptions {
        scored_draws: Some(ScoredDraws { count, seed: 1 }),
        ..GenerateOptions::default()
    };
    let too_many = opts(ScoredDraws::MAX_COUNT + 1);
    assert!(matches!(
        s.generate(&m, &common::image(), &WORDS, &mut out, &too_many),
        Err(Error::InvalidInput { arg: "opts", .. })
    ));
    assert!(out.iter().all(|v| v.is_nan()), "the output is left alone");
    let most = opts(ScoredDraws::MAX_COUNT);
    assert_eq!(
        s.generate(&m, &common::image(), &WORDS, &mut out, &most),
        Ok(T)
    );
}

#[test]
fn scores_that_are_not_numbers_still_give_a_latent_of_this_call() {
    // Language logits that overflow to infinity make every score NaN: the first candidate (the
    // image expert's mean) is decoded, never the latent a previous call left behind.
    let cfg = common::config_with(Mixing::Mmvae);
    let mut tensors = mmvae_runtime::synth::random_tensors(&cfg, 25);
    for (name, _, data) in &mut tensors {
        if name.starts_with("lang_dec.output") {
            data.iter_mut()
                .for_each(|v| *v = if *v < 0.0 { -3e38 } else { 3e38 });
        }
    }
    let bytes = mmvae_runtime::synth::safetensors_bytes(Some(&cfg.to_json()), &tensors);
    let m = Model::from_safetensors(&bytes).unwrap();
    let (mut used, mut fresh) = (Session::new(&m).unwrap(), Session::new(&m).unwrap());
    let mut out = vec![0.0; T * 4];
    let dark = vec![0u8; common::image().len()];
    used.generate(&m, &dark, &[2, 5], &mut out, &GenerateOptions::default())
        .unwrap();
    assert_eq!(
        bits(&scored(&mut used, &m, &WORDS, 8, 1)),
        bits(&scored(&mut fresh, &m, &WORDS, 8, 1))
    );
}

/// The fixture's `mixing` model with seeded weights and, when `film` is given, a FiLM layer of
/// those weight and bias values added to the same other weights.
fn with_film(mixing: Mixing, film: Option<(f32, f32)>) -> Model {
    film_model(mixing, film, false)
}

/// [`with_film`], with a FiLM layer of the trajectory's (the same values) when `by_trajectory`.
fn film_model(mixing: Mixing, film: Option<(f32, f32)>, by_trajectory: bool) -> Model {
    let mut cfg = common::config_with(mixing);
    let mut tensors = mmvae_runtime::synth::random_tensors(&cfg, 33);
    if let Some((w, b)) = film {
        let (h, z) = (cfg.image.as_ref().unwrap().enc_hidden, cfg.latent_dim);
        cfg.image.as_mut().unwrap().film = true;

        let weight: Vec<f32> = (0..2 * h * z).map(|i| w * (i as f32).sin()).collect();
        let bias: Vec<f32> = (0..2 * h).map(|i| b * (i as f32).cos()).collect();
        tensors.push(("img_enc.film.weight".into(), vec![2 * h, z], weight.clone()));
        tensors.push(("img_enc.film.bias".into(), vec![2 * h], bias.clone()));
        if by_trajectory {
            cfg.image.as_mut().unwrap().film_trajectory = true;
            tensors.push((
                "img_enc.film_trajectory.weight".into(),
                vec![2 * h, z],
                weight,
            ));
            tensors.push(("img_enc.film_trajectory.bias".into(), vec![2 * h], bias));
        }
    }
    let bytes = mmvae_runtime::synth::safetensors_bytes(Some(&cfg.to_json()), &tensors);
    Model::from_safetensors(&bytes).unwrap()
}

#[test]
fn a_film_image_expert_reads_the_words_and_without_them_is_the_plain_encoder() {
    let img = common::image();
    let alone = Inputs {
        image: Some(&img),
        ..Inputs::default()
    };
    let with_words = Inputs {
        tokens: Some(&WORDS),
        ..alone
    };
    for mixing in MIXINGS {
        let models = [None, Some((0.0, 0.0)), Some((0.5, 0.3))].map(|f| with_film(mixing, f));
        let mut sessions = models.each_ref().map(|m| Session::new(m).unwrap());
        let mut encode_with =
            |i: usize, inputs: &Inputs<'_>| encode(&mut sessions[i], &models[i], inputs);
        let image_alone = [0, 1, 2].map(|i| encode_with(i, &alone));
        assert_eq!(
            image_alone[0], image_alone[1],
            "{mixing:?}: image alone, zero FiLM"
        );
        assert_eq!(image_alone[0], image_alone[2], "{mixing:?}: image alone");
        // a FiLM layer of zeros is the identity: scale 1 + 0, shift 0
        let plain = encode_with(0, &with_words);
        assert_eq!(plain, encode_with(1, &with_words), "{mixing:?}: zero FiLM");
        // the product of experts holds the image's expert, which now depends on the words
        if mixing == Mixing::Mvae {
            assert_ne!(plain, encode_with(2, &with_words));
        }
    }
}

#[test]
fn with_film_trajectory_the_image_expert_reads_the_trajectory_when_the_words_are_absent() {
    let (img, traj) = (common::image(), common::trajectory());
    let image_traj = Inputs {
        image: Some(&img),
        trajectory: Some((&traj, T)),
        ..Inputs::default()
    };
    let all = Inputs {
        tokens: Some(&WORDS),
        ..image_traj
    };
    let film = Some((0.5, 0.3));
    let models = [false, true].map(|t| film_model(Mixing::Mvae, film, t));
    let mut sessions = models.each_ref().map(|m| Session::new(m).unwrap());
    let mut encode_with =
        |i: usize, inputs: &Inputs<'_>| encode(&mut sessions[i], &models[i], inputs);
    // the product holds the image's expert: FiLMed by the trajectory, it moves
    assert_ne!(encode_with(0, &image_traj), encode_with(1, &image_traj));
    // given the words, both read the words
    assert_eq!(encode_with(0, &all), encode_with(1, &all));
}

//! The runtime's forward passes equal the candle trainer's on the same weights: generate and
//! encode within `Tolerance::Close` (1e-5 abs + 1e-5 rel), caption words identical, for every
//! mixing method and both image heads.

use candle_core::{Device, Tensor};
use mmvae_runtime::{synth, GenerateOptions, Inputs, Model, ModelConfig, Session};
use mmvae_testkit::tolerance::{close_enough, Tolerance};
use mmvae_trainer::model::MultimodalVae;

const B: usize = 4;

fn config(mixing: &str, head: &str, memory: usize) -> ModelConfig {
    ModelConfig::from_json(&format!(
        r#"{{"format_version": "1.0", "mixing": "{mixing}", "latent_dim": 8,
  "image": {{"size": 16, "channels": 3, "coord_conv": true,
    "enc_convs": [{{"out": 4, "kernel": 4, "stride": 2, "padding": 1}}, {{"out": 6, "kernel": 3, "stride": 1, "padding": 1}}],
    "enc_head": "{head}", "enc_hidden": 12, "dec_hidden": [32], "dec_channels": 2, "dec_size": 4,
    "dec_convs": [{{"out": 3, "kernel": 4, "stride": 2, "padding": 1}}, {{"out": 3, "kernel": 4, "stride": 2, "padding": 1}}]}},
  "trajectory": {{"max_len": 10, "dim": 4, "d_model": 8, "heads": 2, "ff": 16, "enc_layers": 2, "dec_layers": 2,
    "memory_tokens": {memory}, "mean": [0.1, 0.0, 0.2, 0.0], "std": [0.1, 0.1, 0.05, 1.0]}},
  "language": {{"vocab": ["<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap"],
    "max_len": 4, "d_model": 6, "heads": 2, "ff": 10, "enc_layers": 1, "dec_layers": 1,
    "memory_tokens": {memory}}}}}"#
    ))
    .unwrap()
}

/// Seeded inputs: images, token rows padded to L with their lengths, trajectories with lengths.
struct Batch {
    images: Vec<u8>,
    tokens: Vec<u32>,
    token_lens: Vec<usize>,
    traj: Vec<f32>,
    traj_lens: Vec<usize>,
}

fn batch(seed: u64) -> Batch {
    let mut s = seed;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 33) as u32
    };
    let images = (0..B * 16 * 16 * 3).map(|_| next() as u8).collect();
    let token_lens: Vec<usize> = (0..B).map(|i| 1 + i % 4).collect();
    let tokens = (0..B)
        .flat_map(|i| {
            (0..4)
                .map(|k| if k < token_lens[i] { 1 + next() % 9 } else { 0 })
                .collect::<Vec<_>>()
        })
        .collect();
    let traj_lens: Vec<usize> = (0..B).map(|i| 3 + 2 * i).collect();
    let traj = (0..B * 10 * 4)
        .map(|_| (next() % 1000) as f32 / 2000.0 - 0.1)
        .collect();
    Batch {
        images,
        tokens,
        token_lens,
        traj,
        traj_lens,
    }
}

fn check(mixing: &str, head: &str, memory: usize) {
    let label = format!("{mixing}/{head}/{memory} tokens");
    check_config(&config(mixing, head, memory), &label);
}

/// Candle and the runtime on seeded random weights of `cfg`.
fn check_config(cfg: &ModelConfig, label: &str) {
    let bytes = synth::random_model_bytes(cfg, 42);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    std::fs::write(&path, &bytes).unwrap();
    compare(&path, &batch(7), label);
}

/// Candle and the runtime on the model file at `path`, for every sample of `x`.
fn compare(path: &std::path::Path, x: &Batch, label: &str) {
    let candle = MultimodalVae::load(path).unwrap();
    let model = Model::from_safetensors(&std::fs::read(path).unwrap()).unwrap();
    let mut session = Session::new(&model).unwrap();
    let cfg = model.config();
    let (s, t) = (
        cfg.image.as_ref().unwrap().size,
        cfg.trajectory.as_ref().unwrap().max_len,
    );
    let (l, z) = (cfg.language.as_ref().unwrap().max_len, cfg.latent_dim);
    let (img_len, traj_len) = (s * s * 3, t * 4);
    let dev = Device::Cpu;
    let images = Tensor::from_slice(&x.images, (B, s, s, 3), &dev).unwrap();
    let tokens = Tensor::from_slice(&x.tokens, (B, l), &dev).unwrap();
    let traj = Tensor::from_slice(&x.traj, (B, t, 4), &dev).unwrap();

    let want = candle
        .generate(&images, Some(&tokens), &x.token_lens)
        .unwrap();
    let want: Vec<f32> = want.flatten_all().unwrap().to_vec1().unwrap();
    let (mu_want, var_want) = candle
        .encode(
            Some(&images),
            Some((&traj, &x.traj_lens)),
            Some((&tokens, &x.token_lens)),
        )
        .unwrap();
    let mu_want: Vec<f32> = mu_want.flatten_all().unwrap().to_vec1().unwrap();
    let var_want: Vec<f32> = var_want.flatten_all().unwrap().to_vec1().unwrap();
    // captioning's posterior: image + trajectory, no words
    let (cap_mu_want, _) = candle
        .encode(Some(&images), Some((&traj, &x.traj_lens)), None)
        .unwrap();
    let cap_mu_want: Vec<f32> = cap_mu_want.flatten_all().unwrap().to_vec1().unwrap();
    let captions: Vec<u32> = candle
        .caption(&traj, &x.traj_lens, &images)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();

    for i in 0..B {
        let image = &x.images[i * img_len..(i + 1) * img_len];
        let toks = &x.tokens[i * l..i * l + x.token_lens[i]];
        let steps = &x.traj[i * traj_len..i * traj_len + x.traj_lens[i] * 4];
        let mut out = vec![0f32; traj_len];
        let opts = GenerateOptions::default();
        let n = session
            .generate(&model, image, toks, &mut out, &opts)
            .unwrap();
        assert_eq!(n, t);
        let want_i = &want[i * traj_len..(i + 1) * traj_len];
        close_enough(
            &format!("{label} generate[{i}]"),
            &out,
            want_i,
            Tolerance::Close,
        )
        .unwrap();

        let (mut mu, mut var) = (vec![0f32; z], vec![0f32; z]);
        let inputs = Inputs {
            image: Some(image),
            trajectory: Some((steps, x.traj_lens[i])),
            tokens: Some(toks),
        };
        session.encode(&model, &inputs, &mut mu, &mut var).unwrap();
        let (mu_i, var_i) = (&mu_want[i * z..(i + 1) * z], &var_want[i * z..(i + 1) * z]);
        close_enough(
            &format!("{label} encode mu[{i}]"),
            &mu,
            mu_i,
            Tolerance::Close,
        )
        .unwrap();
        close_enough(
            &format!("{label} encode var[{i}]"),
            &var,
            var_i,
            Tolerance::Close,
        )
        .unwrap();

        let captioned = Inputs {
            tokens: None,
            ..inputs
        };
        session
            .encode(&model, &captioned, &mut mu, &mut var)
            .unwrap();
        close_enough(
            &format!("{label} encode image + trajectory mu[{i}]"),
            &mu,
            &cap_mu_want[i * z..(i + 1) * z],
            Tolerance::Close,
        )
        .unwrap();

        let mut words = vec![0u32; l];
        let n = session
            .caption(&model, steps, x.traj_lens[i], image, &mut words)
            .unwrap();
        let row = &captions[i * l..(i + 1) * l];
        let expected = row.iter().position(|&t| t == 0).unwrap_or(l);
        assert_eq!(&words[..n], &row[..expected], "{label} caption[{i}]");
    }
}

/// The shipped trained model on simulator scenes: rendered images, their instructions, and the
/// expert's demonstrations (held at their last step up to the model's length).
#[test]
fn runtime_matches_candle_on_the_shipped_trained_model() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/reach-fixed.safetensors"
    );
    let path = std::path::Path::new(path);
    let model = Model::from_path(path).unwrap();
    let t = model.config().trajectory.as_ref().unwrap().max_len;
    let preset = mmvae_sim::presets::Preset::from_name("reach-1distractor").unwrap();
    let settings = mmvae_sim::settings::SimSettings::default();
    let mut x = Batch {
        images: vec![],
        tokens: vec![],
        token_lens: vec![],
        traj: vec![],
        traj_lens: vec![],
    };
    for i in 0..B {
        let scene = mmvae_sim::test_scene(&preset, 11, i);
        x.images.extend(mmvae_sim::render(&scene));
        let tokens = mmvae_sim::instruction_tokens(&scene);
        x.token_lens.push(tokens.len());
        x.tokens
            .extend(tokens.iter().copied().chain(std::iter::repeat(0)).take(4));
        let demo = mmvae_sim::expert::demonstrate(&scene, &settings).trajectory;
        let last = *demo.last().unwrap();
        x.traj_lens.push(demo.len().min(t));
        x.traj.extend(
            demo.into_iter()
                .chain(std::iter::repeat(last))
                .take(t)
                .flatten(),
        );
    }
    compare(path, &x, "shipped reach-fixed");
}

#[test]
fn runtime_matches_candle_mvae() {
    check("mvae", "flatten", 1);
    check("mvae", "spatial_softmax", 1);
}

/// Decoder memories of several tokens: 3 (fewer than either decoder's queries) and 12 (more than
/// the longest sequence, so the key buffers outgrow the query rows).
#[test]
fn runtime_matches_candle_with_memories_of_several_tokens() {
    check("mvae", "flatten", 3);
    check("mopoe", "flatten", 12);
}

#[test]
fn runtime_matches_candle_mmvae() {
    check("mmvae", "spatial_softmax", 1);
}

/// The image expert modulated by the words' expert mean (generate), and plain (caption).
#[test]
fn runtime_matches_candle_with_film_by_the_instruction() {
    for mixing in ["mvae", "mmvae", "mopoe"] {
        let mut cfg = config(mixing, "spatial_softmax", 1);
        cfg.image.as_mut().unwrap().film = true;
        check_config(&cfg, &format!("{mixing}/film"));
    }
}

/// The image expert modulated by the trajectory's expert mean when the words are absent
/// (caption, encode of image + trajectory) and by the words' when they are given.
#[test]
fn runtime_matches_candle_with_film_by_the_trajectory() {
    for mixing in ["mvae", "mmvae", "mopoe"] {
        let mut cfg = config(mixing, "spatial_softmax", 1);
        let image = cfg.image.as_mut().unwrap();
        (image.film, image.film_trajectory) = (true, true);
        check_config(&cfg, &format!("{mixing}/film_trajectory"));
    }
}

#[test]
fn runtime_matches_candle_mopoe() {
    check("mopoe", "flatten", 1);
}

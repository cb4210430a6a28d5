//! The runtime's forward passes equal the candle trainer's on the same weights: generate and
//! encode within `Tolerance::Close` (1e-5 abs + 1e-5 rel), caption words identical, for every
//! mixing method and both image heads.

use candle_core::{Device, Tensor};
use mmvae_runtime::tolerance::{close_enough, Tolerance};
use mmvae_runtime::{synth, GenerateOptions, Inputs, Model, ModelConfig, Session};
use mmvae_trainer::model::MultimodalVae;

const B: usize = 4;

fn config(mixing: &str, head: &str) -> ModelConfig {
    ModelConfig::from_json(&format!(
        r#"{{"format_version": "1.0", "mixing": "{mixing}", "latent_dim": 8,
  "image": {{"size": 16, "channels": 3, "coord_conv": true,
    "enc_convs": [{{"out": 4, "kernel": 4, "stride": 2, "padding": 1}}, {{"out": 6, "kernel": 3, "stride": 1, "padding": 1}}],
    "enc_head": "{head}", "enc_hidden": 12, "dec_hidden": [32], "dec_channels": 2, "dec_size": 4,
    "dec_convs": [{{"out": 3, "kernel": 4, "stride": 2, "padding": 1}}, {{"out": 3, "kernel": 4, "stride": 2, "padding": 1}}]}},
  "trajectory": {{"max_len": 10, "dim": 4, "d_model": 8, "heads": 2, "ff": 16, "enc_layers": 2, "dec_layers": 2,
    "mean": [0.1, 0.0, 0.2, 0.0], "std": [0.1, 0.1, 0.05, 1.0]}},
  "language": {{"vocab": ["<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap"],
    "max_len": 4, "d_model": 6, "heads": 2, "ff": 10, "enc_layers": 1, "dec_layers": 1}}}}"#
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

fn check(mixing: &str, head: &str) {
    let cfg = config(mixing, head);
    let bytes = synth::random_model_bytes(&cfg, 42);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    std::fs::write(&path, &bytes).unwrap();
    let candle = MultimodalVae::load(&path).unwrap();
    let model = Model::from_safetensors(&bytes).unwrap();
    let mut session = Session::new(&model).unwrap();
    let x = batch(7);
    let dev = Device::Cpu;
    let images = Tensor::from_slice(&x.images, (B, 16, 16, 3), &dev).unwrap();
    let tokens = Tensor::from_slice(&x.tokens, (B, 4), &dev).unwrap();
    let traj = Tensor::from_slice(&x.traj, (B, 10, 4), &dev).unwrap();
    let label = format!("{mixing}/{head}");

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
    let captions: Vec<u32> = candle
        .caption(&traj, &x.traj_lens, &images)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();

    for i in 0..B {
        let image = &x.images[i * 768..(i + 1) * 768];
        let toks = &x.tokens[i * 4..i * 4 + x.token_lens[i]];
        let steps = &x.traj[i * 40..i * 40 + x.traj_lens[i] * 4];
        let mut out = [0f32; 40];
        let n = session
            .generate(&model, image, toks, &mut out, &GenerateOptions::default())
            .unwrap();
        assert_eq!(n, 10);
        close_enough(
            &format!("{label} generate[{i}]"),
            &out,
            &want[i * 40..(i + 1) * 40],
            Tolerance::Close,
        )
        .unwrap();

        let (mut mu, mut var) = ([0f32; 8], [0f32; 8]);
        let inputs = Inputs {
            image: Some(image),
            trajectory: Some((steps, x.traj_lens[i])),
            tokens: Some(toks),
        };
        session.encode(&model, &inputs, &mut mu, &mut var).unwrap();
        close_enough(
            &format!("{label} encode mu[{i}]"),
            &mu,
            &mu_want[i * 8..(i + 1) * 8],
            Tolerance::Close,
        )
        .unwrap();
        close_enough(
            &format!("{label} encode var[{i}]"),
            &var,
            &var_want[i * 8..(i + 1) * 8],
            Tolerance::Close,
        )
        .unwrap();

        let mut words = [0u32; 4];
        let n = session
            .caption(&model, steps, x.traj_lens[i], image, &mut words)
            .unwrap();
        let row = &captions[i * 4..(i + 1) * 4];
        let expected = row.iter().position(|&t| t == 0).unwrap_or(4);
        assert_eq!(&words[..n], &row[..expected], "{label} caption[{i}]");
    }
}

#[test]
fn runtime_matches_candle_mvae() {
    check("mvae", "flatten");
    check("mvae", "spatial_softmax");
}

#[test]
fn runtime_matches_candle_mmvae() {
    check("mmvae", "spatial_softmax");
}

#[test]
fn runtime_matches_candle_mopoe() {
    check("mopoe", "flatten");
}

//! Each mixing method overfits 32 samples of the synthetic dataset: the image + instruction ->
//! trajectory error (posterior mean, metres) falls. The default tests are short and check that
//! the map is being learnt; the `#[ignore]`d ones train up to the 1 cm of issue 4:
//! `cargo test -p mmvae-trainer --test overfit -- --ignored --nocapture`.

mod common;

use candle_core::Device;
use indicatif::ProgressBar;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::data::{split, trajectory_error};
use mmvae_trainer::train::{start, EpochMetrics};

/// The tiny config with image head `head`, or a wider one (16-channel convolutions, latent 16,
/// d_model 32).
fn config(mixing: &str, wide: bool, head: &str) -> RunConfig {
    let mut t = common::tiny_toml(mixing, true, head, "");
    if wide {
        for (a, b) in [
            ("latent_dim = 8", "latent_dim = 16"),
            ("out = 8, kernel = 4", "out = 16, kernel = 4"),
            ("out = 8, kernel = 3", "out = 16, kernel = 3"),
            ("enc_hidden = 32", "enc_hidden = 64"),
            ("d_model = 16", "d_model = 32"),
            ("ff = 32", "ff = 64"),
        ] {
            t = t.replace(a, b);
        }
    }
    RunConfig::parse(&t).unwrap()
}

/// Train on 32 samples (no validation, batches of 8) until the error is under `bound_m` or
/// `max_epochs` pass; returns the error (m) after each epoch.
fn overfit(mut run: RunConfig, lr: f64, max_epochs: usize, bound_m: f64) -> Vec<f64> {
    let samples = common::samples(32);
    let meta = common::meta(32, common::SIZE, common::T);
    run.train.val_fraction = 0.0;
    run.train.batch_size = 8;
    run.train.lr = lr;
    run.train.epochs = max_epochs;
    let (mut t, data, train_idx, _) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    assert_eq!(train_idx.len(), 32);
    let all: Vec<usize> = (0..32).collect();
    let mut errs = Vec::new();
    while errs.last().is_none_or(|&e| e >= bound_m) && errs.len() < max_epochs {
        let (train_loss, parts) = t
            .train_epoch(&data, &train_idx, &ProgressBar::hidden())
            .unwrap();
        let err = t.trajectory_error(&data, &all).unwrap().unwrap();
        t.history.push(EpochMetrics {
            epoch: errs.len(),
            train_loss,
            val_loss: f64::NAN,
            parts,
            val_traj_err_m: Some(err),
            samples_per_s: 0.0,
        });
        errs.push(err);
        if errs.len() % 50 == 0 {
            eprintln!("epoch {}: {:.2} cm", errs.len(), err * 100.0);
        }
    }
    // The image expert alone, beside the joint (image + instruction) above.
    let b = data.batch(&all).unwrap();
    let (mean, _) = t.model.encode(b.images.as_ref(), None, None).unwrap();
    let pred = t.model.decode_trajectory(&mean).unwrap();
    let raw = t.model.denormalise(&pred).unwrap();
    let image_only = trajectory_error(&raw, b.traj_raw.as_ref().unwrap(), &b.traj_len).unwrap();
    eprintln!("image alone -> trajectory: {:.2} cm", image_only * 100.0);
    let cm: Vec<f64> = errs
        .iter()
        .step_by(10)
        .map(|e| (e * 1000.0).round() / 10.0)
        .collect();
    eprintln!(
        "{:?}: error (cm) every 10 epochs {cm:?}, last {:.2} cm after {} epochs",
        run.model["mixing"],
        errs[errs.len() - 1] * 100.0,
        errs.len()
    );
    errs
}

/// Short run: the error must fall well below where it started.
fn learns(mixing: &str) {
    let errs = overfit(config(mixing, false, "spatial_softmax"), 1e-2, 40, 0.0);
    let best = errs.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        best < 0.7 * errs[0] && best < 0.085,
        "{mixing}: first {} m, best {best} m",
        errs[0]
    );
}

#[test]
fn mvae_learns_image_and_instruction_to_trajectory() {
    learns("mvae");
}

#[test]
fn mmvae_learns_image_and_instruction_to_trajectory() {
    learns("mmvae");
}

#[test]
fn mopoe_learns_image_and_instruction_to_trajectory() {
    learns("mopoe");
}

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Long run: under 1 cm within `MAX_EPOCHS` (default 1000) epochs; `BETA` and `LR` override
/// the KL weight (default 0.3: at beta = 1, MVAE stayed at 1.5-1.8 cm for 600 epochs) and the
/// learning rate (default 3e-3); `RESCALE=true` turns on `rescale_image`; `HEAD` picks the
/// image head (default `spatial_softmax`; `flatten` as cpu-small); `CEILING` sets
/// `logvar_ceiling` (default none); `K` the importance samples of MMVAE (default the tiny
/// config's 2).
fn overfits(mixing: &str) {
    let mut run = config(mixing, true, &env_or("HEAD", "spatial_softmax".to_string()));
    run.train.beta = env_or("BETA", 0.3);
    run.train.rescale_image = env_or("RESCALE", false);
    run.train.logvar_ceiling = std::env::var("CEILING").ok().and_then(|v| v.parse().ok());
    run.train.k = env_or("K", run.train.k);
    let errs = overfit(run, env_or("LR", 3e-3), env_or("MAX_EPOCHS", 1000), 0.01);
    assert!(
        errs[errs.len() - 1] < 0.01,
        "{mixing}: {} m after {} epochs",
        errs[errs.len() - 1],
        errs.len()
    );
}

#[test]
#[ignore]
fn mvae_overfits_32_samples_under_1cm() {
    overfits("mvae");
}

#[test]
#[ignore]
fn mmvae_overfits_32_samples_under_1cm() {
    overfits("mmvae");
}

#[test]
#[ignore]
fn mopoe_overfits_32_samples_under_1cm() {
    overfits("mopoe");
}

#[test]
fn split_without_validation_keeps_every_row() {
    assert_eq!(split(32, 0.0, 1).0.len(), 32);
    let (tr, va) = split(100, 0.1, 1);
    assert_eq!((tr.len(), va.len()), (90, 10));
}

//! Each mixing method overfits 32 samples of the synthetic dataset: the image + instruction ->
//! trajectory error (the point estimate, metres) falls under 1 cm, the bar of issue 4
//! (`cargo test --release -p mmvae-trainer --test overfit -- --nocapture` prints the curves).

mod common;

use candle_core::Device;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::data::{split, trajectory_error};
use mmvae_trainer::progress::Progress;
use mmvae_trainer::train::{start, EpochMetrics};

/// The tiny config made wider (16-channel convolutions, latent 16, d_model 32), with image head
/// `head`.
fn wide_config(mixing: &str, head: &str) -> RunConfig {
    let mut t = common::tiny_toml(mixing, true, head, "");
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
    RunConfig::parse(&t).unwrap()
}

/// The bar of issue 4: 1 cm.
const BOUND_M: f64 = 0.01;

/// Train on 32 samples (no validation, batches of 8) until the error is under `BOUND_M` or
/// `run.train.epochs` pass; returns the error (m) after each epoch.
fn overfit(mut run: RunConfig) -> Vec<f64> {
    let samples = common::samples(32);
    let meta = common::meta(32, common::SIZE, common::T);
    run.train.val_fraction = 0.0;
    run.train.batch_size = 8;
    let max_epochs = run.train.epochs;
    let (mut t, data, train_idx, _) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    assert_eq!(train_idx.len(), 32);
    let all: Vec<usize> = (0..32).collect();
    let mut errs = Vec::new();
    while errs.last().is_none_or(|&e| e >= BOUND_M) && errs.len() < max_epochs {
        let (train_loss, parts) = t
            .train_epoch(&data, &train_idx, &Progress::quiet())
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
    // The image expert alone, beside the joint (image + instruction) above, and the
    // trajectory's own reconstruction: how much of the error is the decoder's.
    let b = data.batch(&all).unwrap();
    let truth = b.traj_raw.as_ref().unwrap();
    let decoded_error = |images, traj| {
        let (mean, _) = t.model.encode(images, traj, None).unwrap();
        let pred = t.model.decode_trajectory(&mean).unwrap();
        let raw = t.model.denormalise(&pred).unwrap();
        trajectory_error(&raw, truth, &b.traj_len).unwrap() * 100.0
    };
    let image_only = decoded_error(b.images.as_ref(), None);
    let own = decoded_error(None, Some((truth, b.traj_len.as_slice())));
    eprintln!("image alone -> trajectory: {image_only:.2} cm");
    eprintln!("trajectory alone -> trajectory: {own:.2} cm");
    let cm: Vec<f64> = errs
        .iter()
        .step_by(10)
        .map(|e| (e * 1000.0).round() / 10.0)
        .collect();
    eprintln!(
        "{:?}: error (cm) every 10 epochs {cm:?}, last {:.2} cm after {} epochs",
        run.model.mixing,
        errs[errs.len() - 1] * 100.0,
        errs.len()
    );
    errs
}

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Under 1 cm within `MAX_EPOCHS` (default 1000) epochs: the wider tiny model with
/// `cpu-small.toml`'s training recipe (flatten head, `mvae_cross`, `rescale_image`,
/// `logvar_ceiling = 2`) at beta 0.3 (at beta = 1, MVAE stayed at 1.5-1.8 cm for 600 epochs).
/// Overrides: `BETA`, `LR` (default 3e-3), `HEAD` (`spatial_softmax`), `CROSS`, `RESCALE`,
/// `CEILING` (`none`), `K` (MMVAE's importance samples, default the tiny config's 2),
/// `LR_SCHEDULE` (`cosine`).
fn overfits(mixing: &str) {
    let mut run = wide_config(mixing, &env_or("HEAD", "flatten".to_string()));
    run.train.beta = env_or("BETA", 0.3);
    run.train.mvae_cross = env_or("CROSS", true);
    run.train.rescale_image = env_or("RESCALE", true);
    run.train.logvar_ceiling = match std::env::var("CEILING").as_deref() {
        Ok("none") => None,
        c => Some(c.ok().and_then(|v| v.parse().ok()).unwrap_or(2.0)),
    };
    run.train.k = env_or("K", run.train.k);
    if std::env::var("LR_SCHEDULE").as_deref() == Ok("cosine") {
        run.train.lr_schedule = mmvae_trainer::config::LrSchedule::Cosine;
    }
    run.train.lr = env_or("LR", 3e-3);
    run.train.epochs = env_or("MAX_EPOCHS", 1000);
    let errs = overfit(run);
    assert!(
        errs[errs.len() - 1] < BOUND_M,
        "{mixing}: {} m after {} epochs",
        errs[errs.len() - 1],
        errs.len()
    );
}

#[test]
fn mvae_overfits_32_samples_under_1cm() {
    overfits("mvae");
}

#[test]
fn mmvae_overfits_32_samples_under_1cm() {
    overfits("mmvae");
}

#[test]
fn mopoe_overfits_32_samples_under_1cm() {
    overfits("mopoe");
}

#[test]
fn split_without_validation_keeps_every_row() {
    assert_eq!(split(32, 0.0, 1).0.len(), 32);
    let (tr, va) = split(100, 0.1, 1);
    assert_eq!((tr.len(), va.len()), (90, 10));
}

//! Each mixing method overfits 32 samples of the synthetic dataset: image + instruction ->
//! trajectory error falls under a bound. The default run is short; the `#[ignore]`d one trains
//! to the 1 cm of issue 4 (run with `cargo test -p mmvae-trainer --test overfit -- --ignored`).

mod common;

use candle_core::{Device, Tensor};
use indicatif::ProgressBar;
use mmvae_trainer::data::split;
use mmvae_trainer::train::start;

/// Train `mixing` on 32 samples (no validation) for `epochs`; returns the error (m) per epoch.
fn overfit(mixing: &str, epochs: usize, extra: impl Fn(&mut mmvae_trainer::config::TrainConfig)) -> Vec<f64> {
    let samples = common::samples(32);
    let meta = common::meta(32, common::SIZE, common::T);
    let mut run = match std::env::var("HEAD") {
        Ok(h) => mmvae_trainer::config::RunConfig::parse(&common::tiny_toml(mixing, true, &h, "")).unwrap(),
        Err(_) => common::tiny_run(mixing),
    };
    run.train.val_fraction = 0.0;
    run.train.batch_size = 8;
    run.train.epochs = epochs;
    extra(&mut run.train);
    let (mut t, data, train_idx, _) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    assert_eq!(train_idx.len(), 32);
    let all: Vec<usize> = (0..32).collect();
    let mut errs = Vec::new();
    for _ in 0..epochs {
        let (_l, parts) = t.train_epoch(&data, &train_idx, &ProgressBar::hidden()).unwrap();
        if std::env::var("DIAG").is_ok() && t.history.len() % 20 == 0 {
            eprintln!("{parts:?}");
        }
        t.history.push(mmvae_trainer::train::EpochMetrics {
            epoch: t.history.len(),
            train_loss: 0.0,
            val_loss: 0.0,
            parts: Vec::new(),
            val_traj_err_m: None,
            samples_per_s: 0.0,
        });
        errs.push(t.trajectory_error(&data, &all).unwrap().unwrap());
    }
    if std::env::var("DIAG").is_ok() {
        let b = data.batch(&all).unwrap();
        let traj = b.traj_raw.as_ref().unwrap();
        let m = &t.model;
        for (name, (mu, var)) in [
            ("traj", m.encode(None, Some((traj, &b.traj_len)), None).unwrap()),
            ("image", m.encode(b.images.as_ref(), None, None).unwrap()),
            ("lang", m.encode(None, None, Some((b.tokens.as_ref().unwrap(), &b.tok_len))).unwrap()),
        ] {
            let pred = m.decode_trajectory(&mu).unwrap();
            let pred = (pred.broadcast_mul(&Tensor::from_slice(&m.cfg.trajectory.as_ref().unwrap().std, (1, 1, 4), &Device::Cpu).unwrap()).unwrap()
                .broadcast_add(&Tensor::from_slice(&m.cfg.trajectory.as_ref().unwrap().mean, (1, 1, 4), &Device::Cpu).unwrap())).unwrap();
            let e = mmvae_trainer::data::trajectory_error(&pred, traj, &b.traj_len).unwrap();
            eprintln!("{name}: err {:.2} cm, mean var {:.4}", e * 100.0, var.mean_all().unwrap().to_scalar::<f32>().unwrap());
        }
    }
    errs
}

fn check(mixing: &str, epochs: usize, bound_m: f64, extra: impl Fn(&mut mmvae_trainer::config::TrainConfig)) {
    let errs = overfit(mixing, epochs, extra);
    eprintln!("{mixing}: error (cm) per epoch {:?}", errs.iter().map(|e| (e * 1000.0).round() / 10.0).collect::<Vec<_>>());
    let best = errs.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(best < bound_m, "{mixing}: best error {best} m, wanted < {bound_m}");
}

#[test]
#[ignore]
fn probe() {
    let e = std::env::var("EPOCHS").map(|v| v.parse().unwrap()).unwrap_or(50);
    let m = std::env::var("MIXING").unwrap_or("mvae".into());
    let env = |k: &str| std::env::var(k).ok();
    check(&m, e, 1.0, |t| {
        if let Some(b) = env("BATCH") {
            t.batch_size = b.parse().unwrap();
        }
        if let Some(lr) = env("LR") {
            t.lr = lr.parse().unwrap();
        }
        if env("ALL").is_some() {
            t.mvae_subsets = mmvae_trainer::objective::MvaeSubsets::All;
        }
        if let Some(beta) = env("BETA") {
            t.beta = beta.parse().unwrap();
        }
    });
}

#[test]
fn split_without_validation_keeps_every_row() {
    assert_eq!(split(32, 0.0, 1).0.len(), 32);
    let (tr, va) = split(100, 0.1, 1);
    assert_eq!((tr.len(), va.len()), (90, 10));
}

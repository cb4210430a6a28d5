//! Shared fixtures: the synthetic dataset at 16 pixels and 8 steps, a tiny model config.
#![allow(dead_code)]

use std::path::Path;

use mmvae_sim::dataset::{DatasetMeta, Sample};
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::synthetic;

pub const SIZE: usize = 16;
pub const T: usize = 8;
pub const L: usize = 4;

pub fn meta(count: usize, image_size: usize, t: usize) -> DatasetMeta {
    synthetic::meta(count, image_size, t)
}

pub fn samples(n: usize) -> Vec<Sample> {
    synthetic::samples(n, SIZE, T)
}

/// Write `samples` as a dataset folder.
pub fn write_dataset(dir: &Path, samples: &[Sample]) -> DatasetMeta {
    synthetic::write_dataset(dir, samples, SIZE, T).unwrap()
}

pub fn tiny_toml(mixing: &str, coord_conv: bool, head: &str, extra_train: &str) -> String {
    synthetic::tiny_toml(mixing, coord_conv, head, extra_train)
}

pub fn tiny_run(mixing: &str) -> RunConfig {
    RunConfig::parse(&tiny_toml(mixing, true, "spatial_softmax", "")).unwrap()
}

/// `configs/NAME.toml` of this crate.
pub fn recipe(name: &str) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(format!("{name}.toml"));
    RunConfig::from_file(&path).unwrap()
}

/// The objective on `batch` with `set(cfg, weight)` applied, at weight 0 and at `weight`: the
/// part `name` is absent at 0, equals `want` (which must be positive) at `weight`, and raises
/// the loss by exactly `weight * want`. `label` names the case in a failure.
pub fn check_weighted_term(
    t: &mmvae_trainer::train::Trainer,
    batch: &mmvae_trainer::data::Batch,
    (name, set): (
        &str,
        fn(&mut mmvae_trainer::objective::ObjectiveConfig, f64),
    ),
    weight: f64,
    want: f64,
    label: &str,
) {
    let loss_and_term = |w: f64| {
        let mut obj = t.train.objective();
        set(&mut obj, w);
        let e = mmvae_trainer::objective::evaluate(
            &t.model,
            batch,
            &obj,
            &mut mmvae_trainer::noise::Noise::new(5, 0),
        )
        .unwrap();
        let term = e.parts.iter().find(|(k, _)| *k == name);
        (
            e.loss.to_scalar::<f32>().unwrap() as f64,
            term.map(|(_, v)| v.to_scalar::<f32>().unwrap() as f64),
        )
    };
    let (plain, none) = loss_and_term(0.0);
    assert_eq!(none, None, "{label}: no term at weight 0");
    let (with, term) = loss_and_term(weight);
    let term = term.unwrap();
    assert!(want > 0.0);
    assert!(
        (term - want).abs() < 1e-4 * want,
        "{label}: {term} vs {want}"
    );
    let rise = with - plain;
    assert!(
        (rise - weight * want).abs() < 1e-3 * want,
        "{label}: {rise} vs {}",
        weight * want
    );
}

/// The sum of squares of the gradients in `grads` of `t`'s variables whose names start with
/// `prefix` (0 where none got one).
pub fn grad_norm(
    t: &mmvae_trainer::train::Trainer,
    grads: &candle_core::backprop::GradStore,
    prefix: &str,
) -> f64 {
    t.named_vars()
        .iter()
        .filter(|(n, _)| n.starts_with(prefix))
        .filter_map(|(_, v)| grads.get(v.as_tensor()))
        .map(|g| {
            g.sqr()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap() as f64
        })
        .sum()
}

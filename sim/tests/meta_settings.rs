//! A dataset whose stored simulator settings cannot run is refused on open, naming the field.

use mmvae_sim::dataset::{DatasetMeta, GENERATOR_VERSION};
use mmvae_sim::settings::SimSettings;

#[test]
fn zero_substeps_in_dataset_json_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let meta = DatasetMeta {
        generator_version: GENERATOR_VERSION,
        preset: "reach-fixed".into(),
        seed: 0,
        count: 0,
        discarded: 0,
        shard_size: 4,
        shards: Vec::new(),
        vocab: Vec::new(),
        image_size: 64,
        max_traj_len: 100,
        max_sentence_len: 4,
        sim: SimSettings {
            substeps: 0,
            ..SimSettings::default()
        },
    };
    meta.write(dir.path()).unwrap();
    let err = DatasetMeta::read(dir.path()).unwrap_err().to_string();
    assert!(err.contains("sim.substeps"), "{err}");
}

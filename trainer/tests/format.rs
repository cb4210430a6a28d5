//! The candle model's variables are exactly `tensor_specs(cfg)` (names and shapes) for both
//! presets and the tiny fixture; an exported file holds exactly those tensors and the config,
//! and reloading it gives bit-identical outputs.

mod common;

use std::collections::BTreeSet;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mmvae_runtime::{tensor_specs, ModelConfig, CONFIG_KEY};
use mmvae_trainer::config::{DatasetFacts, RunConfig};
use mmvae_trainer::data::Tensors;
use mmvae_trainer::export::export;
use mmvae_trainer::model::MultimodalVae;
use mmvae_trainer::train::Trainer;

fn var_set(varmap: &VarMap) -> BTreeSet<(String, Vec<usize>)> {
    let data = varmap.data().lock().unwrap();
    data.iter()
        .map(|(k, v)| (k.clone(), v.dims().to_vec()))
        .collect()
}

fn spec_set(cfg: &ModelConfig) -> BTreeSet<(String, Vec<usize>)> {
    tensor_specs(cfg)
        .into_iter()
        .map(|s| (s.name, s.shape))
        .collect()
}

fn check_names(cfg: &ModelConfig) {
    let varmap = VarMap::new();
    MultimodalVae::new(
        cfg,
        VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu),
    )
    .unwrap();
    let (got, want) = (var_set(&varmap), spec_set(cfg));
    assert_eq!(
        got.difference(&want).collect::<Vec<_>>(),
        Vec::<&(String, Vec<usize>)>::new(),
        "extra variables"
    );
    assert_eq!(
        want.difference(&got).collect::<Vec<_>>(),
        Vec::<&(String, Vec<usize>)>::new(),
        "missing variables"
    );
}

/// The model configs of the runtime bench and the ONNX peers (bench/peers/configs/) are the
/// models of the run configs they name, at the simulator's sizes: one name, one model. Only
/// the normalisation statistics and the format version are the file's own.
#[test]
fn the_peers_model_configs_are_those_of_their_run_configs() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    for (json, toml) in [
        ("paper", "trainer/configs/paper.toml"),
        ("reach-fixed", "models/reach-fixed.train.toml"),
    ] {
        let path = format!("{root}/bench/peers/configs/{json}.json");
        let file = ModelConfig::from_json(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let t = file.trajectory.as_ref().unwrap();
        let run = RunConfig::from_file(std::path::Path::new(&format!("{root}/{toml}"))).unwrap();
        let meta = common::meta(1, 64, 100);
        let mut model = run
            .model
            .complete(&DatasetFacts::of(&meta, 100, &t.mean, &t.std))
            .unwrap();
        // The files are read as the oldest format version that holds them.
        model.format_version.clone_from(&file.format_version);
        assert_eq!(file, model, "{path} against {toml}");
    }
}

/// Each shipped model's recipe, completed with the model file's own dataset facts, is the
/// model file's config (but its format version), and every recipe's `[model]` written out
/// reads back the same.
#[test]
fn the_shipped_recipes_complete_to_their_model_files_configs() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut checked = 0;
    for entry in std::fs::read_dir(root.join("models")).unwrap() {
        let path = entry.unwrap().path();
        let Some(name) = path.to_str().unwrap().strip_suffix(".train.toml") else {
            continue;
        };
        let run = RunConfig::from_file(&path).unwrap();
        let bytes = std::fs::read(format!("{name}.safetensors")).unwrap();
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let file =
            ModelConfig::from_json(&header.metadata().as_ref().unwrap()[CONFIG_KEY]).unwrap();
        let (t, l) = (file.trajectory.as_ref().unwrap(), file.language.as_ref());
        let facts = DatasetFacts {
            steps: t.max_len,
            mean: &t.mean,
            std: &t.std,
            vocab: l.map_or(&[], |l| &l.vocab),
            max_sentence_len: l.map_or(0, |l| l.max_len),
            image_size: file.image.as_ref().unwrap().size,
        };
        let mut model = run.model.complete(&facts).unwrap();
        model.format_version.clone_from(&file.format_version);
        assert_eq!(model, file, "{}", path.display());
        checked += 1;
        let text = toml::to_string(&run).unwrap();
        assert_eq!(RunConfig::parse(&text).unwrap(), run, "{text}");
    }
    assert!(checked >= 6, "{checked} shipped models");
    for recipe in ["paper", "cpu-small"] {
        let run = common::recipe(recipe);
        let text = toml::to_string(&run).unwrap();
        assert_eq!(RunConfig::parse(&text).unwrap(), run, "{text}");
    }
}

#[test]
fn varmap_names_equal_tensor_specs_for_presets_and_fixture() {
    let stats = ([0.0; 4], [1.0; 4]);
    for name in ["paper", "cpu-small"] {
        let meta = common::meta(1, 64, 100);
        let cfg = common::recipe(name)
            .model
            .complete(&DatasetFacts::of(&meta, 100, &stats.0, &stats.1))
            .unwrap();
        check_names(&cfg);
    }
    for (coord, head) in [(true, "spatial_softmax"), (false, "flatten")] {
        let run =
            mmvae_trainer::config::RunConfig::parse(&common::tiny_toml("mopoe", coord, head, ""))
                .unwrap();
        let meta = common::meta(1, common::SIZE, common::T);
        let cfg = run
            .model
            .complete(&DatasetFacts::of(&meta, common::T, &stats.0, &stats.1))
            .unwrap();
        check_names(&cfg);
    }
}

#[test]
fn export_holds_exactly_the_specs_and_reloads_to_identical_outputs() {
    let samples = common::samples(6);
    let meta = common::meta(6, common::SIZE, common::T);
    let (t, data, _, _) =
        mmvae_trainer::train::start(&common::tiny_run("mmvae"), &meta, &samples, &Device::Cpu)
            .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    export(&t.varmap, &t.model.cfg, &path).unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let got: BTreeSet<(String, Vec<usize>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| {
            assert_eq!(v.dtype(), safetensors::Dtype::F32, "{n}");
            (n, v.shape().to_vec())
        })
        .collect();
    assert_eq!(got, spec_set(&t.model.cfg));
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta_map = header.metadata().clone().unwrap();
    assert_eq!(meta_map.len(), 1);
    assert_eq!(
        ModelConfig::from_json(&meta_map[CONFIG_KEY]).unwrap(),
        t.model.cfg
    );

    let loaded = MultimodalVae::load(&path).unwrap();
    let b = data.batch(&[0, 1, 2, 3, 4, 5]).unwrap();
    let (images, tokens, traj) = (
        b.images.as_ref().unwrap(),
        b.tokens.as_ref().unwrap(),
        b.traj_raw.as_ref().unwrap(),
    );
    let flat = |x: Tensor| {
        x.flatten_all()
            .unwrap()
            .to_dtype(DType::F32)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
    };
    let a = flat(t.model.generate(images, Some(tokens), &b.tok_len).unwrap());
    let c = flat(loaded.generate(images, Some(tokens), &b.tok_len).unwrap());
    assert_eq!(a, c);
    let a = flat(t.model.caption(traj, &b.traj_len, images).unwrap());
    let c = flat(loaded.caption(traj, &b.traj_len, images).unwrap());
    assert_eq!(a, c);
    let (mu_a, var_a) = t
        .model
        .encode(Some(images), Some((traj, &b.traj_len)), None)
        .unwrap();
    let (mu_c, var_c) = loaded
        .encode(Some(images), Some((traj, &b.traj_len)), None)
        .unwrap();
    assert_eq!(flat(mu_a), flat(mu_c));
    assert_eq!(flat(var_a), flat(var_c));
    let _ = Tensors::new(&samples, &loaded, &Device::Cpu).unwrap();
}

#[test]
fn a_file_with_a_foreign_tensor_is_refused_by_name() {
    let samples = common::samples(4);
    let meta = common::meta(4, common::SIZE, common::T);
    let t = Trainer::new(
        &common::tiny_run("mvae")
            .model
            .complete(&DatasetFacts::of(&meta, common::T, &[0.0; 4], &[1.0; 4]))
            .unwrap(),
        &common::tiny_run("mvae").train,
        &Device::Cpu,
    )
    .unwrap();
    let _ = samples;
    t.varmap
        .get(
            3,
            "stray.weight",
            candle_nn::init::ZERO,
            DType::F32,
            &Device::Cpu,
        )
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let err = export(&t.varmap, &t.model.cfg, &dir.path().join("m.safetensors")).unwrap_err();
    assert!(err.to_string().contains("stray.weight"), "{err}");
}

#[test]
fn the_decoder_generates_as_many_steps_as_the_longest_demonstration() {
    // The dataset stores up to 100 steps; the synthetic demonstrations take 6 or 8.
    let samples = common::samples(4);
    let longest = samples.iter().map(|s| s.trajectory.len()).max().unwrap();
    let meta = common::meta(4, common::SIZE, 100);
    let (t, data, _, _) =
        mmvae_trainer::train::start(&common::tiny_run("mvae"), &meta, &samples, &Device::Cpu)
            .unwrap();
    let traj = t.model.cfg.trajectory.as_ref().unwrap();
    assert_eq!((longest, traj.max_len), (8, 8));
    let b = data.batch(&[0, 1]).unwrap();
    assert_eq!(b.traj.unwrap().dims()[1], 8);
}

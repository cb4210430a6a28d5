//! The model config round-trips through its JSON, and invalid configs name their field.

mod common;

use mmvae_runtime::{Error, ModelConfig};

#[test]
fn config_round_trips_through_json() {
    let cfg = common::small_config();
    let back = ModelConfig::from_json(&cfg.to_json()).unwrap();
    assert_eq!(back, cfg);
    assert_eq!(back.to_json(), cfg.to_json());
}

#[test]
fn newer_major_version_is_refused() {
    let json = common::SMALL_CONFIG_JSON.replace("\"1.0\"", "\"2.0\"");
    match ModelConfig::from_json(&json) {
        Err(Error::UnsupportedVersion { found, .. }) => assert_eq!(found, "2.0"),
        other => panic!("expected UnsupportedVersion, got {other:?}"),
    }
    // A newer minor version is still read.
    let json = common::SMALL_CONFIG_JSON.replace("\"1.0\"", "\"1.7\"");
    assert!(ModelConfig::from_json(&json).is_ok());
}

#[test]
fn heads_not_dividing_width_names_the_field() {
    let json = common::SMALL_CONFIG_JSON.replace(
        "\"d_model\": 8, \"heads\": 2",
        "\"d_model\": 8, \"heads\": 3",
    );
    match ModelConfig::from_json(&json) {
        Err(Error::ConfigInvalid { field, .. }) => assert_eq!(field, "trajectory.heads"),
        other => panic!("expected ConfigInvalid, got {other:?}"),
    }
}

#[test]
fn decoder_not_ending_at_image_size_is_refused() {
    let json = common::SMALL_CONFIG_JSON.replace("\"dec_size\": 4", "\"dec_size\": 3");
    let err = ModelConfig::from_json(&json).unwrap_err();
    assert!(
        matches!(
            err,
            Error::ConfigInvalid {
                field: "image.dec_hidden",
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn missing_field_is_named() {
    let json = common::SMALL_CONFIG_JSON.replace("\"latent_dim\": 8,", "");
    let err = ModelConfig::from_json(&json).unwrap_err();
    assert!(err.to_string().contains("latent_dim"), "{err}");
}

#[test]
fn single_modality_is_refused() {
    let mut cfg = common::small_config();
    cfg.image = None;
    cfg.language = None;
    assert!(matches!(
        cfg.validate(),
        Err(Error::ConfigInvalid {
            field: "modalities",
            ..
        })
    ));
}

#[test]
fn memory_tokens_default_to_one_and_out_of_range_names_the_field() {
    // A 1.0 file has no `memory_tokens`: its decoders read one memory token, the paper's.
    let cfg = ModelConfig::from_json(common::SMALL_CONFIG_JSON).unwrap();
    assert_eq!(cfg.trajectory.as_ref().unwrap().size.memory_tokens, 1);
    assert_eq!(cfg.language.as_ref().unwrap().size.memory_tokens, 1);
    for (tokens, ok) in [(0, false), (4, true), (64, true), (65, false)] {
        let json = common::SMALL_CONFIG_JSON.replacen(
            "\"dec_layers\": ",
            &format!("\"memory_tokens\": {tokens}, \"dec_layers\": "),
            1,
        );
        match ModelConfig::from_json(&json) {
            Ok(cfg) => {
                assert!(ok, "{tokens} memory tokens were accepted");
                assert_eq!(cfg.trajectory.unwrap().size.memory_tokens, tokens);
            }
            Err(Error::ConfigInvalid { field, .. }) => {
                assert!(!ok, "{tokens} memory tokens were refused");
                assert_eq!(field, "trajectory.memory_tokens");
            }
            Err(e) => panic!("unexpected error {e:?}"),
        }
    }
}

/// The key paths of a JSON value (`trajectory.d_model`, `image.enc_convs.0.out`, ...).
fn key_paths(v: &serde_json::Value, path: &str, out: &mut Vec<String>) {
    let at = |k: &str| format!("{path}.{k}");
    match v {
        serde_json::Value::Object(m) => m.iter().for_each(|(k, v)| {
            out.push(at(k));
            key_paths(v, &at(k), out);
        }),
        serde_json::Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, v)| key_paths(v, &at(&i.to_string()), out)),
        _ => {}
    }
}

/// Every model config the repository ships (the model files, the C tests' fixture, the peers'
/// configs) loads, and writes back every key it was read with (the transformer sizes of the
/// sequence modalities are one struct in the code, flat in the JSON).
#[test]
fn every_shipped_config_loads_and_keeps_its_keys() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let mut texts = Vec::new();
    for model in ["reach-fixed", "reach-random"] {
        let bytes = std::fs::read(format!("{root}/models/{model}.safetensors")).unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let json = header["__metadata__"][mmvae_runtime::CONFIG_KEY]
            .as_str()
            .unwrap();
        mmvae_runtime::Model::from_safetensors(&bytes).unwrap();
        texts.push((model.to_string(), json.to_string()));
    }
    for file in [
        "ffi/tests/fixture_config.json",
        "bench/peers/configs/paper.json",
        "bench/peers/configs/reach-fixed.json",
    ] {
        texts.push((
            file.into(),
            std::fs::read_to_string(format!("{root}/{file}")).unwrap(),
        ));
    }
    for (name, json) in texts {
        let cfg = ModelConfig::from_json(&json).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            ModelConfig::from_json(&cfg.to_json()).unwrap(),
            cfg,
            "{name}"
        );
        let (mut read, mut written) = (Vec::new(), Vec::new());
        key_paths(&serde_json::from_str(&json).unwrap(), "", &mut read);
        key_paths(
            &serde_json::from_str(&cfg.to_json()).unwrap(),
            "",
            &mut written,
        );
        let lost: Vec<_> = read.iter().filter(|k| !written.contains(k)).collect();
        assert!(lost.is_empty(), "{name}: {lost:?}");
        let t = cfg.trajectory.as_ref().unwrap();
        assert!(t.size.d_model > 0 && t.size.heads > 0, "{name}");
    }
}

#[test]
fn film_without_language_names_the_field() {
    let mut cfg = common::small_config();
    cfg.image.as_mut().unwrap().film = true;
    assert!(cfg.validate().is_ok());
    cfg.language = None;
    assert!(matches!(
        cfg.validate(),
        Err(Error::ConfigInvalid {
            field: "image.film",
            ..
        })
    ));
}

#[test]
fn film_trajectory_without_the_trajectory_names_the_field() {
    let mut cfg = common::small_config();
    cfg.image.as_mut().unwrap().film_trajectory = true;
    assert!(cfg.validate().is_ok());
    cfg.trajectory = None;
    assert!(matches!(
        cfg.validate(),
        Err(Error::ConfigInvalid {
            field: "image.film_trajectory",
            ..
        })
    ));
}

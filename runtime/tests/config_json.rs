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
    assert_eq!(cfg.trajectory.as_ref().unwrap().memory_tokens, 1);
    assert_eq!(cfg.language.as_ref().unwrap().memory_tokens, 1);
    for (tokens, ok) in [(0, false), (4, true), (64, true), (65, false)] {
        let json = common::SMALL_CONFIG_JSON.replacen(
            "\"dec_layers\": ",
            &format!("\"memory_tokens\": {tokens}, \"dec_layers\": "),
            1,
        );
        match ModelConfig::from_json(&json) {
            Ok(cfg) => {
                assert!(ok, "{tokens} memory tokens were accepted");
                assert_eq!(cfg.trajectory.unwrap().memory_tokens, tokens);
            }
            Err(Error::ConfigInvalid { field, .. }) => {
                assert!(!ok, "{tokens} memory tokens were refused");
                assert_eq!(field, "trajectory.memory_tokens");
            }
            Err(e) => panic!("unexpected error {e:?}"),
        }
    }
}

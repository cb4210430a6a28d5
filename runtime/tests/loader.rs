//! `Model::from_safetensors` accepts exactly the files docs/model-format.md describes, and every
//! kind of malformed file gives its own error naming the culprit.

mod common;

use mmvae_runtime::synth::{random_tensors, safetensors_bytes};
use mmvae_runtime::{Error, Mixing, Model};

fn load_with(edit: impl FnOnce(&mut Vec<(String, Vec<usize>, Vec<f32>)>)) -> Result<Model, Error> {
    let cfg = common::small_config();
    let mut t = random_tensors(&cfg, 3);
    edit(&mut t);
    Model::from_safetensors(&safetensors_bytes(Some(&cfg.to_json()), &t))
}

#[test]
fn valid_files_of_every_mixing_load() {
    for mixing in [Mixing::Mvae, Mixing::Mmvae, Mixing::Mopoe] {
        let m = common::model(mixing, 1);
        assert_eq!(m.config(), &common::config_with(mixing));
    }
}

#[test]
fn same_file_same_fingerprint_other_weights_other_fingerprint() {
    let (a, b) = (
        common::model(Mixing::Mvae, 1),
        common::model(Mixing::Mvae, 1),
    );
    assert_eq!(a.fingerprint(), b.fingerprint());
    assert_ne!(
        a.fingerprint(),
        common::model(Mixing::Mvae, 2).fingerprint()
    );
}

#[test]
fn truncated_file_is_a_container_error() {
    let bytes = common::model_bytes(Mixing::Mvae, 1);
    for cut in [0, 4, 8, 20, bytes.len() / 2, bytes.len() - 1] {
        let err = Model::from_safetensors(&bytes[..cut]).unwrap_err();
        assert!(
            matches!(err, Error::Container { .. }),
            "cut at {cut}: {err:?}"
        );
    }
}

#[test]
fn oversized_header_is_a_container_error() {
    let mut bytes = common::model_bytes(Mixing::Mvae, 1);
    bytes[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(matches!(
        Model::from_safetensors(&bytes),
        Err(Error::Container { .. })
    ));
    let len = bytes.len() as u64;
    bytes[..8].copy_from_slice(&len.to_le_bytes());
    assert!(matches!(
        Model::from_safetensors(&bytes),
        Err(Error::Container { .. })
    ));
}

#[test]
fn random_bytes_are_a_container_error() {
    let mut rng = mmvae_runtime::rng::Rng::new(9);
    for len in [0, 7, 8, 100, 5000] {
        let bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
        let err = Model::from_safetensors(&bytes).unwrap_err();
        assert!(
            matches!(err, Error::Container { .. }),
            "{len} bytes: {err:?}"
        );
    }
}

#[test]
fn missing_tensor_is_named() {
    let err = load_with(|t| t.retain(|(n, _, _)| n != "traj_dec.layers.1.norm2.bias")).unwrap_err();
    assert_eq!(
        err,
        Error::MissingTensor {
            name: "traj_dec.layers.1.norm2.bias".into()
        }
    );
}

#[test]
fn wrong_shape_names_the_tensor_and_both_shapes() {
    let err = load_with(|t| {
        let e = t
            .iter_mut()
            .find(|(n, _, _)| n == "lang_enc.embed.weight")
            .unwrap();
        e.1 = vec![e.1[1], e.1[0]];
    })
    .unwrap_err();
    assert_eq!(
        err,
        Error::ShapeMismatch {
            name: "lang_enc.embed.weight".into(),
            expected: vec![10, 6],
            got: vec![6, 10],
        }
    );
}

#[test]
fn nan_weight_is_named_with_its_index() {
    let err = load_with(|t| {
        let e = t
            .iter_mut()
            .find(|(n, _, _)| n == "img_enc.fc.weight")
            .unwrap();
        e.2[5] = f32::NAN;
    })
    .unwrap_err();
    assert_eq!(
        err,
        Error::NonFinite {
            name: "img_enc.fc.weight".into(),
            index: 5
        }
    );
}

#[test]
fn extra_tensor_is_named() {
    let err = load_with(|t| t.push(("extra.weight".into(), vec![2], vec![0.0, 1.0]))).unwrap_err();
    assert_eq!(
        err,
        Error::UnexpectedTensor {
            name: "extra.weight".into()
        }
    );
}

#[test]
fn non_f32_tensor_is_a_dtype_error() {
    let cfg = common::small_config();
    let mut bytes = safetensors_bytes(Some(&cfg.to_json()), &random_tensors(&cfg, 3));
    // Rewrite one tensor's dtype in the header: F32 -> I32 keeps every size valid.
    let key = b"\"img_enc.mu.bias\":{\"dtype\":\"F32\"";
    let at = bytes.windows(key.len()).position(|w| w == key).unwrap();
    bytes[at + key.len() - 4] = b'I';
    let err = Model::from_safetensors(&bytes).unwrap_err();
    assert_eq!(
        err,
        Error::DtypeMismatch {
            name: "img_enc.mu.bias".into(),
            got: "I32".into()
        }
    );
}

#[test]
fn newer_major_version_is_refused() {
    let json = common::small_config()
        .to_json()
        .replace("\"1.0\"", "\"2.0\"");
    let bytes = safetensors_bytes(Some(&json), &random_tensors(&common::small_config(), 3));
    assert!(matches!(
        Model::from_safetensors(&bytes),
        Err(Error::UnsupportedVersion { found, .. }) if found == "2.0"
    ));
}

#[test]
fn file_without_config_is_refused() {
    let bytes = safetensors_bytes(None, &random_tensors(&common::small_config(), 3));
    assert_eq!(
        Model::from_safetensors(&bytes).unwrap_err(),
        Error::MissingConfig
    );
}

#[test]
fn tokenize_maps_words_and_names_unknown_ones() {
    let m = common::model(Mixing::Mvae, 1);
    let mut out = [9u32; 4];
    assert_eq!(m.tokenize("Move left  the SOAP", &mut out), Ok(4));
    assert_eq!(out, [1, 2, 6, 9]);
    assert_eq!(m.tokenize("lift", &mut out), Ok(1));
    assert_eq!(out, [4, 0, 0, 0]);
    match m.tokenize("lift the banana", &mut out) {
        Err(Error::UnknownWord { position: 2, word }) => assert_eq!(word.as_str(), "banana"),
        other => panic!("{other:?}"),
    }
    assert_eq!(out, [4, 0, 0, 0], "a failed call leaves the output alone");
    assert!(matches!(
        m.tokenize("move left the soap now", &mut out),
        Err(Error::InvalidInput { arg: "text", .. })
    ));
    assert!(matches!(
        m.tokenize("move left", &mut out[..1]),
        Err(Error::BufferTooSmall {
            arg: "out",
            needed: 2,
            got: 1
        })
    ));
    assert_eq!(m.word(9), Some("soap"));
    assert_eq!(m.word(0), Some("<pad>"));
    assert_eq!(m.word(10), None);
}

/// A seeded mutation run (the in-tree companion of the `cargo fuzz` target): bit flips, byte
/// overwrites, truncations and header-length edits of a valid file all end in `Ok` or an error.
#[test]
fn mutated_files_never_panic() {
    let valid = common::model_bytes(Mixing::Mopoe, 1);
    let header_end = 8 + u64::from_le_bytes(valid[..8].try_into().unwrap()) as usize;
    let mut rng = mmvae_runtime::rng::Rng::new(77);
    let mut errors = 0;
    for _ in 0..400 {
        let mut bytes = valid.clone();
        for _ in 0..1 + rng.below(4) {
            // Mostly inside the header, where the structure is.
            let at = if rng.below(4) == 0 {
                rng.below(bytes.len())
            } else {
                rng.below(header_end.min(bytes.len()))
            };
            match rng.below(4) {
                0 => bytes[at] ^= 1 << rng.below(8),
                1 => bytes[at] = rng.next_u64() as u8,
                2 => bytes.truncate(at),
                _ => bytes[..8]
                    .copy_from_slice(&(rng.next_u64() % (2 * header_end as u64)).to_le_bytes()),
            }
            if bytes.len() < 8 {
                break;
            }
        }
        if Model::from_safetensors(&bytes).is_err() {
            errors += 1;
        }
    }
    assert!(errors > 300, "only {errors} of 400 mutations were refused");
}

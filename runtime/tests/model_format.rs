//! `docs/model-format.md`'s tensor table, expanded for concrete configs, equals `tensor_specs`.
//!
//! The table is the human-readable contract; `tensor_specs` is what the runtime loads and the
//! trainer exports. This test keeps them one fact.

mod common;

use mmvae_runtime::{tensor_specs, ImageHead, ModelConfig, TensorSpec};

const DOC: &str = include_str!("../../docs/model-format.md");

/// Rows of the table between the `tensor-table` markers: (name pattern, shape pattern).
fn table_rows() -> Vec<(String, String)> {
    let start = DOC
        .find("<!-- tensor-table: begin -->")
        .expect("begin marker");
    let end = DOC.find("<!-- tensor-table: end -->").expect("end marker");
    DOC[start..end]
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(|c| c.trim().trim_matches('`')).collect();
            (cells[1].to_string(), cells[2].to_string())
        })
        .collect()
}

/// Expand `{a,b}` alternatives (not the `{i}` / `{j}` layer index) into one name per choice.
fn expand_alternatives(name: &str) -> Vec<String> {
    let Some(open) = name.find('{').filter(|&o| {
        name[o..]
            .find('}')
            .is_some_and(|c| name[o..o + c].contains(','))
    }) else {
        return vec![name.to_string()];
    };
    let close = open + name[open..].find('}').unwrap();
    name[open + 1..close]
        .split(',')
        .flat_map(|alt| {
            expand_alternatives(&format!("{}{alt}{}", &name[..open], &name[close + 1..]))
        })
        .collect()
}

/// Value of a shape symbol for layer `idx` of the row's group.
fn symbol(cfg: &ModelConfig, sym: &str, idx: usize) -> usize {
    let z = cfg.latent_dim;
    let img = cfg.image.as_ref();
    let t = cfg.trajectory.as_ref();
    let l = cfg.language.as_ref();
    match sym {
        "Z" => z,
        "Oi" => img.unwrap().enc_convs[idx].out,
        "Ki" => img.unwrap().enc_convs[idx].kernel,
        "Ii" => {
            if idx == 0 {
                img.unwrap().in_channels()
            } else {
                img.unwrap().enc_convs[idx - 1].out
            }
        }
        "F" => {
            let i = img.unwrap();
            let (c, side) = i.enc_feature_map();
            match i.enc_head {
                ImageHead::Flatten => c * side * side,
                ImageHead::SpatialSoftmax => 2 * c,
            }
        }
        "H" => img.unwrap().enc_hidden,
        "2H" => 2 * img.unwrap().enc_hidden,
        "Hj" => img.unwrap().dec_hidden[idx],
        "Hp" => {
            if idx == 0 {
                z
            } else {
                img.unwrap().dec_hidden[idx - 1]
            }
        }
        "Dj" => img.unwrap().dec_convs[idx].out,
        "Kj" => img.unwrap().dec_convs[idx].kernel,
        "Ej" => {
            if idx == 0 {
                img.unwrap().dec_channels
            } else {
                img.unwrap().dec_convs[idx - 1].out
            }
        }
        "d" => t.unwrap().size.d_model,
        "ff" => t.unwrap().size.ff,
        "n" => t.unwrap().dim,
        "M" => t.unwrap().size.memory_tokens * t.unwrap().size.d_model,
        "dl" => l.unwrap().size.d_model,
        "ffl" => l.unwrap().size.ff,
        "Ml" => l.unwrap().size.memory_tokens * l.unwrap().size.d_model,
        "V" => l.unwrap().vocab.len(),
        other => panic!("unknown symbol {other} in docs/model-format.md"),
    }
}

/// Layers a row's `{i}` / `{j}` ranges over, from its name prefix.
fn layer_count(cfg: &ModelConfig, name: &str) -> usize {
    let (img, t, l) = (
        cfg.image.as_ref(),
        cfg.trajectory.as_ref(),
        cfg.language.as_ref(),
    );
    let prefix = name.split(".{").next().unwrap();
    match prefix {
        "img_enc.convs" => img.unwrap().enc_convs.len(),
        "img_dec.fcs" => img.unwrap().dec_hidden.len(),
        "img_dec.deconvs" => img.unwrap().dec_convs.len(),
        "traj_enc.layers" => t.unwrap().size.enc_layers,
        "traj_dec.layers" => t.unwrap().size.dec_layers,
        "lang_enc.layers" => l.unwrap().size.enc_layers,
        "lang_dec.layers" => l.unwrap().size.dec_layers,
        other => panic!("unknown layer group {other}"),
    }
}

fn present(cfg: &ModelConfig, name: &str) -> bool {
    if name.starts_with("img_enc.film.") {
        return cfg.image.as_ref().is_some_and(|i| i.film);
    }
    if name.starts_with("img_enc.film_trajectory.") {
        return cfg.image.as_ref().is_some_and(|i| i.film_trajectory);
    }
    match &name[..4] {
        "img_" => cfg.image.is_some(),
        "traj" => cfg.trajectory.is_some(),
        "lang" => cfg.language.is_some(),
        _ => panic!("unknown module in {name}"),
    }
}

fn doc_specs(cfg: &ModelConfig) -> Vec<TensorSpec> {
    let mut out = Vec::new();
    for (name, shape) in table_rows().into_iter().filter(|(n, _)| present(cfg, n)) {
        let indexed = name.contains("{i}") || name.contains("{j}");
        let count = if indexed { layer_count(cfg, &name) } else { 1 };
        for idx in 0..count {
            let concrete = name
                .replace("{i}", &idx.to_string())
                .replace("{j}", &idx.to_string());
            let dims: Vec<usize> = shape
                .trim_matches(['[', ']'])
                .split(',')
                .map(|s| symbol(cfg, s.trim(), idx))
                .collect();
            for n in expand_alternatives(&concrete) {
                out.push(TensorSpec {
                    name: n,
                    shape: dims.clone(),
                });
            }
        }
    }
    out.sort();
    out
}

fn assert_doc_matches(cfg: &ModelConfig) {
    let doc = doc_specs(cfg);
    let code = tensor_specs(cfg);
    for s in &code {
        assert!(
            doc.contains(s),
            "{s:?} is produced by tensor_specs but not documented"
        );
    }
    for s in &doc {
        assert!(
            code.contains(s),
            "{s:?} is documented but not produced by tensor_specs"
        );
    }
    assert_eq!(doc.len(), code.len());
}

#[test]
fn model_format_doc_matches_tensor_specs() {
    let mut cfg = common::small_config();
    assert_doc_matches(&cfg);
    // Decoder memories of several tokens (another width of `latent_proj`).
    cfg.trajectory.as_mut().unwrap().size.memory_tokens = 3;
    cfg.language.as_mut().unwrap().size.memory_tokens = 2;
    cfg.validate().unwrap();
    assert_doc_matches(&cfg);
    // FiLM by the instruction.
    cfg.image.as_mut().unwrap().film = true;
    cfg.validate().unwrap();
    assert_doc_matches(&cfg);
    cfg.image.as_mut().unwrap().film = false;
    // FiLM by the trajectory.
    cfg.image.as_mut().unwrap().film_trajectory = true;
    cfg.validate().unwrap();
    assert_doc_matches(&cfg);
    cfg.image.as_mut().unwrap().film_trajectory = false;
    // The other head, no coordinate channels, and no language modality.
    let img = cfg.image.as_mut().unwrap();
    img.enc_head = ImageHead::Flatten;
    img.coord_conv = false;
    cfg.language = None;
    cfg.validate().unwrap();
    assert_doc_matches(&cfg);
}

#[test]
fn tensor_names_are_unique() {
    let specs = tensor_specs(&common::small_config());
    let mut names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
    names.dedup();
    assert_eq!(names.len(), specs.len());
}

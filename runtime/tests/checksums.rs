//! Every shipped model gives the output bits that `models/checksums.txt` holds, on the committed
//! test scenes (`models/scenes/`), on every instruction set this CPU has: the promise of
//! docs/model-format.md, "Numerics", checked on the robot's own kind of CPU (x86-64 here,
//! AArch64 under qemu-aarch64, the firmware of `examples/bare-metal/` on bare metal).
//!
//! Regenerate the file after retraining a model or changing the scenes:
//! `MMVAE_WRITE_CHECKSUMS=1 cargo test -p mmvae-runtime --test checksums`; it refuses to
//! write unless every instruction set of this CPU agrees on every output.

use std::collections::BTreeMap;

use mmvae_runtime::kernels::Isa;
use mmvae_runtime::{GenerateOptions, Model, ScoredDraws, Session};
use mmvae_testkit::checksum;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// The seed of the sampled outputs (`generate-sample`, `generate-scored`).
const SEED: u64 = 1;
/// Candidates of `generate-scored` beyond the component means.
const SCORED_DRAWS: u32 = 8;

/// (model, scene, output) -> checksum.
type Table = BTreeMap<(String, String, String), u64>;

/// A test scene: the image and the instruction `mmvae scene` wrote.
struct Scene {
    name: String,
    image: Vec<u8>,
    instruction: String,
}

/// The pixels of a binary PPM (P6, maximum value 255): HWC RGB, as the model reads them.
fn ppm_pixels(bytes: &[u8], path: &str) -> Vec<u8> {
    // header: magic, width, height, maximum, each followed by one whitespace byte
    let mut fields = Vec::new();
    let mut at = 0;
    while fields.len() < 4 {
        let start = at;
        while at < bytes.len() && !bytes[at].is_ascii_whitespace() {
            at += 1;
        }
        fields.push(std::str::from_utf8(&bytes[start..at]).expect("ASCII header"));
        at += 1;
    }
    assert_eq!(
        (fields[0], fields[3]),
        ("P6", "255"),
        "{path}: not a P6 PPM of 8-bit values"
    );
    let (w, h): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    let pixels = bytes.get(at..).unwrap_or_default();
    assert_eq!(
        pixels.len(),
        w * h * 3,
        "{path}: {w}x{h} RGB pixels expected"
    );
    pixels.to_vec()
}

fn scenes() -> Vec<Scene> {
    let dir = format!("{ROOT}/models/scenes");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{dir}: {e}"))
        .map(|e| e.unwrap())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert!(names.len() >= 3, "{dir}: the test scenes are missing");
    names
        .into_iter()
        .map(|name| {
            let path = format!("{dir}/{name}/scene.ppm");
            let image = ppm_pixels(&std::fs::read(&path).unwrap(), &path);
            let text = std::fs::read_to_string(format!("{dir}/{name}/instruction.txt")).unwrap();
            Scene {
                name,
                image,
                instruction: text.trim().to_string(),
            }
        })
        .collect()
}

/// The file names of `models/models.json`, without `.safetensors`, and their bytes.
fn models() -> Vec<(String, Vec<u8>)> {
    let catalog = std::fs::read_to_string(format!("{ROOT}/models/models.json")).unwrap();
    let catalog: serde_json::Value = serde_json::from_str(&catalog).unwrap();
    let files = catalog["models"].as_array().expect("models.json: models");
    assert!(!files.is_empty());
    files
        .iter()
        .map(|m| {
            let file = m["file"].as_str().expect("models.json: file");
            let bytes = std::fs::read(format!("{ROOT}/models/{file}")).unwrap();
            (file.trim_end_matches(".safetensors").to_string(), bytes)
        })
        .collect()
}

/// The checksum of every output of `model` on `scene` on instruction set `isa`.
fn outputs(model: &Model, scene: &Scene, isa: Isa) -> Vec<(&'static str, u64)> {
    let cfg = model.config();
    let (t, l) = (cfg.trajectory.as_ref(), cfg.language.as_ref());
    let mut session = Session::with_isa(model, isa).unwrap();
    let mut tokens = vec![0u32; l.map_or(0, |c| c.max_len)];
    if l.is_some() {
        model.tokenize(&scene.instruction, &mut tokens).unwrap();
    }
    let mut out = vec![0.0f32; t.map_or(0, |c| c.max_len * c.dim)];
    let mut generate = |opts: GenerateOptions, out: &mut [f32]| {
        let steps = session
            .generate(model, &scene.image, &tokens, out, &opts)
            .unwrap();
        assert!(out.iter().all(|v| v.is_finite()));
        (steps, checksum::of_f32(out))
    };
    let sampled = GenerateOptions {
        sample_seed: Some(SEED),
        ..GenerateOptions::default()
    };
    let scored = GenerateOptions {
        scored_draws: ScoredDraws::of(SCORED_DRAWS, SEED),
        ..GenerateOptions::default()
    };
    let (_, sample) = generate(sampled, &mut out);
    // Scored draws and captions need the language modality (the drawer models have none).
    let scored = l.map(|_| generate(scored, &mut out).1);
    // last, so that `out` is the point estimate the caption reads
    let (steps, point) = generate(GenerateOptions::default(), &mut out);
    let mut all = vec![("generate", point), ("generate-sample", sample)];
    if let Some(scored) = scored {
        let mut words = vec![0u32; tokens.len()];
        session
            .caption(model, &out, steps, &scene.image, &mut words)
            .unwrap();
        all.push(("generate-scored", scored));
        all.push(("caption", checksum::of_words(words)));
    }
    all
}

/// Every output of every model on every scene, on `isa`.
fn table(models: &[(String, Model)], scenes: &[Scene], isa: Isa) -> Table {
    let mut t = Table::new();
    for (name, model) in models {
        for scene in scenes {
            for (output, sum) in outputs(model, scene, isa) {
                t.insert((name.clone(), scene.name.clone(), output.to_string()), sum);
            }
        }
    }
    t
}

const FILE: &str = "models/checksums.txt";

const HEADER: &str = "\
# The output checksums of the shipped models (models/models.json) on the test scenes of
# models/scenes/ (made by models/scenes/make.sh): every reader built from this repository, on
# every CPU and instruction set, gives these bits (docs/model-format.md, \"Numerics\").
# checksum: mmvae_testkit::checksum of the output's 32-bit words (f32 bits; token ids of the
# caption), in hex. Outputs: generate (the point estimate's trajectory), generate-sample
# (sample seed 1), and for models with language generate-scored (8 scored draws, seed 1) and
# caption (the words of the point trajectory and the image).
# Checked by runtime/tests/checksums.rs; regenerate (only if every instruction set agrees):
# MMVAE_WRITE_CHECKSUMS=1 cargo test -p mmvae-runtime --test checksums
# model scene output checksum
";

fn render(t: &Table) -> String {
    let mut s = HEADER.to_string();
    for ((model, scene, output), sum) in t {
        s += &format!("{model} {scene} {output} {sum:016x}\n");
    }
    s
}

fn parse(text: &str) -> Table {
    let mut t = Table::new();
    for (i, line) in text.lines().enumerate() {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let [model, scene, output, sum] = f[..] else {
            panic!(
                "{FILE} line {}: `model scene output checksum` expected",
                i + 1
            );
        };
        let sum = u64::from_str_radix(sum, 16)
            .unwrap_or_else(|e| panic!("{FILE} line {}: checksum: {e}", i + 1));
        t.insert((model.into(), scene.into(), output.into()), sum);
    }
    t
}

/// A line per entry where `got` (on instruction set `isa`) differs from `expected`, lacks it or
/// has one more.
fn mismatches(expected: &Table, got: &Table, isa: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (key @ (model, scene, output), sum) in got {
        match expected.get(key) {
            Some(e) if e == sum => {}
            Some(e) => out.push(format!(
                "model {model}, scene {scene}, output {output}, instruction set {isa}: \
                 checksum {sum:016x}, the file holds {e:016x}"
            )),
            None => out.push(format!(
                "model {model}, scene {scene}, output {output}: not in the file"
            )),
        }
    }
    for (model, scene, output) in expected.keys().filter(|k| !got.contains_key(*k)) {
        out.push(format!(
            "model {model}, scene {scene}, output {output}: in the file, but no model or scene \
             of the repository gives it"
        ));
    }
    out
}

#[test]
fn every_shipped_model_gives_the_committed_bits_on_every_instruction_set() {
    let models: Vec<(String, Model)> = models()
        .into_iter()
        .map(|(name, bytes)| {
            let m = Model::from_safetensors(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
            (name, m)
        })
        .collect();
    let scenes = scenes();
    let isas: Vec<Isa> = Isa::available().into_iter().flatten().collect();
    let tables: Vec<(&str, Table)> = isas
        .iter()
        .map(|&isa| (isa.name(), table(&models, &scenes, isa)))
        .collect();
    eprintln!(
        "{} models x {} scenes x {} outputs on {:?}",
        models.len(),
        scenes.len(),
        tables[0].1.len() / (models.len() * scenes.len()),
        tables.iter().map(|t| t.0).collect::<Vec<_>>()
    );
    let path = format!("{ROOT}/{FILE}");
    if std::env::var_os("MMVAE_WRITE_CHECKSUMS").is_some() {
        let (first, reference) = &tables[0];
        let disagree: Vec<String> = tables[1..]
            .iter()
            .flat_map(|(isa, t)| mismatches(reference, t, isa))
            .collect();
        assert!(
            disagree.is_empty(),
            "not written: the instruction sets disagree with {first}:\n{}",
            disagree.join("\n")
        );
        std::fs::write(&path, render(reference)).unwrap();
        eprintln!("wrote {path}");
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let expected = parse(&text);
    let wrong: Vec<String> = tables
        .iter()
        .flat_map(|(isa, t)| mismatches(&expected, t, isa))
        .collect();
    assert!(
        wrong.is_empty(),
        "{FILE} disagrees ({} entries):\n{}\n(after retraining a model or remaking the scenes: \
         MMVAE_WRITE_CHECKSUMS=1 cargo test -p mmvae-runtime --test checksums)",
        wrong.len(),
        wrong.join("\n")
    );
}

/// The comparison names a changed checksum, a missing entry and an extra one.
#[test]
fn a_wrong_missing_or_extra_entry_is_named() {
    let key = |s: &str| ("m".to_string(), "s".to_string(), s.to_string());
    let file = parse(&render(&Table::from([
        (key("generate"), 1),
        (key("caption"), 2),
    ])));
    assert_eq!(file.len(), 2, "render and parse round-trip");
    assert!(mismatches(&file, &file.clone(), "scalar").is_empty());
    let got = Table::from([(key("generate"), 3), (key("generate-sample"), 4)]);
    let lines = mismatches(&file, &got, "neon");
    assert_eq!(lines.len(), 3, "{lines:?}");
    assert!(lines[0].contains("model m, scene s, output generate, instruction set neon"));
    assert!(lines[0].contains("0000000000000003, the file holds 0000000000000001"));
    assert!(lines[1].contains("output generate-sample: not in the file"));
    assert!(lines[2].contains("output caption: in the file"));
}

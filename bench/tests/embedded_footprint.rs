//! docs/embedded.md's table of what each shipped model needs is what the code gives: the file's
//! bytes, the session's buffers (`Session::workspace_bytes`) and the FLOP of one `generate`
//! (`mmvae_bench::cost::generate_flops`).
//!
//! Rewrite the table after retraining a model or changing the runtime's buffers:
//! `MMVAE_UPDATE_DOCS=1 cargo test -p mmvae-bench --test embedded_footprint`.

use mmvae_bench::cost::generate_flops;
use mmvae_runtime::{Model, Session};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
const PAGE: &str = "docs/embedded.md";
const START: &str = "<!-- footprint table: bench/tests/embedded_footprint.rs -->\n";
const END: &str = "<!-- end of the footprint table -->\n";

/// `1234567` -> `1,234,567`.
fn grouped(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

fn table() -> String {
    let catalog = std::fs::read_to_string(format!("{ROOT}/models/models.json")).unwrap();
    let catalog: serde_json::Value = serde_json::from_str(&catalog).unwrap();
    let mut s = String::from(
        "| model | file (flash) bytes | session workspace bytes | FLOP per generate |\n\
         |---|---:|---:|---:|\n",
    );
    for m in catalog["models"].as_array().expect("models.json: models") {
        let file = m["file"].as_str().expect("models.json: file");
        let bytes = std::fs::read(format!("{ROOT}/models/{file}")).unwrap();
        let model = Model::from_safetensors(&bytes).unwrap();
        let session = Session::new(&model).unwrap();
        let cfg = model.config();
        // the longest instruction the model reads
        let words = cfg.language.as_ref().map_or(0, |c| c.max_len);
        s += &format!(
            "| `{}` | {} | {} | {} |\n",
            file.trim_end_matches(".safetensors"),
            grouped(bytes.len() as u64),
            grouped(session.workspace_bytes() as u64),
            grouped(generate_flops(cfg, words)),
        );
    }
    s
}

#[test]
fn the_embedded_page_holds_each_models_footprint() {
    assert_eq!(grouped(1234567), "1,234,567");
    assert_eq!(grouped(999), "999");
    let path = format!("{ROOT}/{PAGE}");
    let page = std::fs::read_to_string(&path).unwrap();
    let (Some(a), Some(b)) = (page.find(START), page.find(END)) else {
        panic!("{PAGE}: the footprint table's markers are missing");
    };
    let (before, now) = (&page[a + START.len()..b], table());
    if std::env::var_os("MMVAE_UPDATE_DOCS").is_some() {
        let new = format!("{}{START}{now}{}", &page[..a], &page[b..]);
        std::fs::write(&path, new).unwrap();
        return;
    }
    assert_eq!(
        before, now,
        "{PAGE}'s footprint table is stale: MMVAE_UPDATE_DOCS=1 cargo test -p mmvae-bench --test embedded_footprint"
    );
}

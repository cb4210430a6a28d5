//! The committed `include/mmvae.h` is exactly what cbindgen generates from `ffi/src` now.
//!
//! Regenerate after changing the C API: `MMVAE_UPDATE_HEADER=1 cargo test -p mmvae-ffi --test header`.

use std::path::Path;

fn version_macros() -> String {
    let v = env!("CARGO_PKG_VERSION");
    let mut parts = v.split('.');
    let mut next = || parts.next().unwrap_or("0").to_string();
    let (major, minor, patch) = (next(), next(), next());
    format!(
        "#define MMVAE_VERSION_MAJOR {major}\n#define MMVAE_VERSION_MINOR {minor}\n#define MMVAE_VERSION_PATCH {patch}\n#define MMVAE_VERSION \"{v}\"\n"
    )
}

fn generate() -> String {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut config =
        cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    config.after_includes = Some(version_macros());
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header")
        .write(&mut out);
    String::from_utf8(out).expect("utf-8 header")
}

#[test]
fn committed_header_matches_cbindgen() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../include/mmvae.h");
    let fresh = generate();
    if std::env::var_os("MMVAE_UPDATE_HEADER").is_some() {
        std::fs::write(&path, &fresh).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == fresh,
        "include/mmvae.h is stale: run MMVAE_UPDATE_HEADER=1 cargo test -p mmvae-ffi --test header"
    );
}

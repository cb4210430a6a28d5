//! Tells the tests which target they were compiled for, so that they build libmmvae and the C
//! programs for it (`cargo test --target T` runs them under T's runner).
fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    let target = std::env::var("TARGET").expect("cargo sets TARGET for build scripts");
    println!("cargo::rustc-env=MMVAE_TARGET={target}");
}

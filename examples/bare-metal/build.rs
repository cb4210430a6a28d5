//! The linker script of the target's board: `aarch64.ld` on AArch64; cortex-m-rt's `link.x`,
//! which includes `memory.x`, on Arm M.

use std::path::PathBuf;

fn main() {
    let dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    match std::env::var("CARGO_CFG_TARGET_ARCH").unwrap().as_str() {
        "aarch64" => {
            println!("cargo:rustc-link-arg=-T{}", dir.join("aarch64.ld").display());
            println!("cargo:rerun-if-changed=aarch64.ld");
        }
        "arm" => {
            // link.x finds memory.x on the linker's search path
            println!("cargo:rustc-link-search={}", dir.display());
            println!("cargo:rustc-link-arg=-Tlink.x");
            println!("cargo:rerun-if-changed=memory.x");
        }
        other => panic!("no board for target arch {other}: build for aarch64-unknown-none or thumbv7em-none-eabihf"),
    }
}

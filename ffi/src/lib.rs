//! libmmvae: the C ABI over `mmvae-runtime`. The header `include/mmvae.h` is generated from
//! this crate by cbindgen (`ffi/cbindgen.toml`); `ffi/tests/header.rs` fails when it drifts.

use std::ffi::c_char;

/// Library version as "MAJOR.MINOR.PATCH", NUL-terminated, static (never free it).
pub const MMVAE_VERSION_STRING: &[u8] = concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes();

/// The library's version string, e.g. "0.1.0". Static storage: the caller must not free it.
#[no_mangle]
pub extern "C" fn mmvae_version() -> *const c_char {
    MMVAE_VERSION_STRING.as_ptr().cast()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn version_matches_the_package() {
        let v = unsafe { std::ffi::CStr::from_ptr(mmvae_version()) };
        assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    }
}

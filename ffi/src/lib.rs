//! libmmvae: the C ABI over `mmvae-runtime`.
//!
//! Conventions (as rustls-ffi): every export runs inside a panic boundary and returns a numbered
//! [`error::mmvae_result`]; constructors write through `*_out` pointers, only on success;
//! `_free(NULL)` is a no-op; a buffer is followed by its length; the message of the last failure
//! on a thread is kept in a fixed thread-local buffer (`mmvae_last_error_message`).
//! The header `include/mmvae.h` is generated from this crate by cbindgen (`ffi/cbindgen.toml`);
//! `ffi/tests/header.rs` fails when it drifts.
#![allow(non_camel_case_types)]

#[cfg(test)]
mod alloc_test;
pub mod error;
pub mod model;
mod panic;
pub mod session;

use std::ffi::c_char;

/// Library version as "MAJOR.MINOR.PATCH", NUL-terminated.
const VERSION: &[u8] = concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes();

/// The library's version string, e.g. "0.1.0". Static storage: the caller must not free it.
#[no_mangle]
pub extern "C" fn mmvae_version() -> *const c_char {
    VERSION.as_ptr().cast()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn version_matches_the_package() {
        // SAFETY: mmvae_version returns a static NUL-terminated string.
        let v = unsafe { std::ffi::CStr::from_ptr(mmvae_version()) };
        assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    }
}

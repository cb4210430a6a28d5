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

/// The ABI this header and library implement: raised whenever a struct's layout or a function's
/// signature or meaning changes. A program compiled against one header checks it at run time:
/// `mmvae_abi_version() == MMVAE_ABI_VERSION`.
pub const MMVAE_ABI_VERSION: u32 = 3;

/// Library version as "MAJOR.MINOR.PATCH", NUL-terminated.
const VERSION: &[u8] = concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes();

/// The library's version string, e.g. "0.1.0". Static storage: the caller must not free it.
#[no_mangle]
pub extern "C" fn mmvae_version() -> *const c_char {
    VERSION.as_ptr().cast()
}

/// The ABI version of the loaded library, `MMVAE_ABI_VERSION` of the header it was built with.
/// A program whose header's `MMVAE_ABI_VERSION` differs must not use the library.
#[no_mangle]
pub extern "C" fn mmvae_abi_version() -> u32 {
    MMVAE_ABI_VERSION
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

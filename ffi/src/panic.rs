//! The panic boundary every export runs inside, and argument checks that return early.

use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::error::{fail, mmvae_result};

/// Run an export's body: its `Err(code)` or a caught panic becomes the returned code.
pub(crate) fn boundary(body: impl FnOnce() -> Result<(), mmvae_result>) -> mmvae_result {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => mmvae_result::Ok,
        Ok(Err(code)) => code,
        Err(_) => fail(
            mmvae_result::Panic,
            format_args!("internal panic caught at the C boundary"),
        ),
    }
}

/// The error for a NULL `name` argument.
pub(crate) fn null(name: &str) -> mmvae_result {
    fail(
        mmvae_result::NullArgument,
        format_args!("argument `{name}` is NULL"),
    )
}

/// A shared reference from a pointer argument, or `NullArgument` naming it.
///
/// # Safety
/// `ptr` must be NULL or valid for reads as a `T` for the call's duration.
pub(crate) unsafe fn arg<'a, T>(ptr: *const T, name: &str) -> Result<&'a T, mmvae_result> {
    // SAFETY: forwarded to the caller.
    unsafe { ptr.as_ref() }.ok_or_else(|| null(name))
}

/// A mutable reference from a pointer argument, or `NullArgument` naming it.
///
/// # Safety
/// `ptr` must be NULL or valid for writes as a `T` for the call's duration, and unaliased.
pub(crate) unsafe fn arg_mut<'a, T>(ptr: *mut T, name: &str) -> Result<&'a mut T, mmvae_result> {
    // SAFETY: forwarded to the caller.
    unsafe { ptr.as_mut() }.ok_or_else(|| null(name))
}

/// A slice from a pointer and a length; NULL is allowed only with length 0.
///
/// # Safety
/// `ptr` must be NULL or valid for reads of `len` elements.
pub(crate) unsafe fn slice_arg<'a, T>(
    ptr: *const T,
    len: usize,
    name: &str,
) -> Result<&'a [T], mmvae_result> {
    match (ptr.is_null(), len) {
        (true, 0) => Ok(&[]),
        (true, _) => Err(null(name)),
        // SAFETY: forwarded to the caller.
        (false, _) => Ok(unsafe { std::slice::from_raw_parts(ptr, len) }),
    }
}

/// A mutable slice from a pointer and a length; NULL is allowed only with length 0.
///
/// # Safety
/// `ptr` must be NULL or valid for writes of `len` elements, and unaliased.
pub(crate) unsafe fn slice_arg_mut<'a, T>(
    ptr: *mut T,
    len: usize,
    name: &str,
) -> Result<&'a mut [T], mmvae_result> {
    match (ptr.is_null(), len) {
        (true, 0) => Ok(&mut []),
        (true, _) => Err(null(name)),
        // SAFETY: forwarded to the caller.
        (false, _) => Ok(unsafe { std::slice::from_raw_parts_mut(ptr, len) }),
    }
}

/// An optional slice: NULL means absent.
///
/// # Safety
/// As [`slice_arg`].
pub(crate) unsafe fn optional_slice<'a, T>(ptr: *const T, len: usize) -> Option<&'a [T]> {
    // SAFETY: forwarded to the caller; NULL is handled.
    (!ptr.is_null()).then(|| unsafe { std::slice::from_raw_parts(ptr, len) })
}

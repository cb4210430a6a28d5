//! Numbered result codes, and the thread-local last-error message.
//!
//! Codes are grouped in blocks (1xx: the call's arguments, 2xx: model files, 9xx: internal) and
//! are never reused: a retired code stays here as a comment. The message buffer is a fixed
//! thread-local array, so reporting an error never allocates.

use std::cell::RefCell;
use std::ffi::c_char;
use std::fmt::{self, Write};

use mmvae_runtime::Error;

/// Result of every libmmvae call. `MMVAE_RESULT_OK` is 0; anything else is an error whose text
/// `mmvae_last_error_message` returns on the same thread.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum mmvae_result {
    Ok = 0,
    /// A required pointer argument was NULL.
    NullArgument = 100,
    /// A string argument is not UTF-8.
    InvalidUtf8 = 101,
    /// An output buffer is smaller than the call needs.
    BufferTooSmall = 102,
    /// An input has the wrong size or holds a NaN / infinity.
    InvalidInput = 103,
    /// A word is not in the model's vocabulary.
    UnknownWord = 104,
    /// The call needs a modality the model lacks, or none was given.
    ModalityMissing = 105,
    /// The session was created for another model.
    ModelMismatch = 106,
    /// The model file could not be read.
    Io = 200,
    /// The bytes are not a well-formed safetensors container.
    Container = 201,
    /// The model config is missing, malformed or invalid.
    Config = 202,
    /// The file's major format version is not this library's.
    UnsupportedVersion = 203,
    /// A tensor is missing, unexpected, or of the wrong shape or dtype.
    Tensor = 204,
    /// A weight is NaN or infinite.
    NonFinite = 205,
    /// A bug: the library caught an internal panic. The object involved should be freed.
    Panic = 900,
}

const MESSAGE_CAPACITY: usize = 512;

thread_local! {
    static LAST_ERROR: RefCell<([u8; MESSAGE_CAPACITY], usize)> =
        const { RefCell::new(([0; MESSAGE_CAPACITY], 0)) };
}

/// Writes into a fixed array, dropping what does not fit (at a UTF-8 boundary).
struct Truncating<'a> {
    buf: &'a mut [u8; MESSAGE_CAPACITY],
    len: usize,
}

impl Write for Truncating<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let room = MESSAGE_CAPACITY - 1 - self.len;
        let mut take = s.len().min(room);
        while !s.is_char_boundary(take) {
            take -= 1;
        }
        self.buf[self.len..self.len + take].copy_from_slice(&s.as_bytes()[..take]);
        self.len += take;
        Ok(())
    }
}

/// Record `message` as this thread's last error and return `code`.
pub(crate) fn fail(code: mmvae_result, message: fmt::Arguments<'_>) -> mmvae_result {
    LAST_ERROR.with(|cell| {
        if let Ok(mut slot) = cell.try_borrow_mut() {
            let (buf, len) = &mut *slot;
            let mut w = Truncating { buf, len: 0 };
            let _ = w.write_fmt(message);
            *len = w.len;
        }
    });
    code
}

/// The code for a runtime error, with its message recorded.
pub(crate) fn runtime_error(e: &Error) -> mmvae_result {
    let code = match e {
        Error::ConfigParse { .. } | Error::ConfigInvalid { .. } | Error::MissingConfig => {
            mmvae_result::Config
        }
        Error::UnsupportedVersion { .. } => mmvae_result::UnsupportedVersion,
        Error::Container { .. } => mmvae_result::Container,
        Error::MissingTensor { .. }
        | Error::UnexpectedTensor { .. }
        | Error::ShapeMismatch { .. }
        | Error::DtypeMismatch { .. } => mmvae_result::Tensor,
        Error::NonFinite { .. } => mmvae_result::NonFinite,
        Error::BufferTooSmall { .. } => mmvae_result::BufferTooSmall,
        Error::InvalidInput { .. } | Error::NonFiniteInput { .. } => mmvae_result::InvalidInput,
        Error::UnknownWord { .. } => mmvae_result::UnknownWord,
        Error::ModalityAbsent { .. } | Error::MissingInput { .. } => mmvae_result::ModalityMissing,
        Error::ModelMismatch => mmvae_result::ModelMismatch,
    };
    fail(code, format_args!("{e}"))
}

/// Copy this thread's last error message, NUL-terminated, into `buf` of `len` bytes.
///
/// `*written_out` (when not NULL) receives the message length without the NUL. Returns
/// `MMVAE_RESULT_BUFFER_TOO_SMALL` (copying what fits) when `len` is not larger than that.
/// The message stays until the next failing call on this thread.
///
/// # Safety
/// `buf` must be NULL or point to `len` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn mmvae_last_error_message(
    buf: *mut c_char,
    len: usize,
    written_out: *mut usize,
) -> mmvae_result {
    LAST_ERROR.with(|cell| {
        let Ok(slot) = cell.try_borrow() else {
            return mmvae_result::Panic;
        };
        let (msg, n) = (&slot.0, slot.1);
        if !written_out.is_null() {
            // SAFETY: the caller passes NULL or a writable size_t.
            unsafe { *written_out = n };
        }
        if buf.is_null() || len == 0 {
            return if n == 0 && len == 0 && buf.is_null() {
                mmvae_result::Ok
            } else {
                mmvae_result::BufferTooSmall
            };
        }
        let copy = n.min(len - 1);
        // SAFETY: buf holds `len` bytes; `copy + 1 <= len`.
        unsafe {
            std::ptr::copy_nonoverlapping(msg.as_ptr(), buf.cast::<u8>(), copy);
            *buf.add(copy) = 0;
        }
        if copy < n {
            mmvae_result::BufferTooSmall
        } else {
            mmvae_result::Ok
        }
    })
}

/// A static, NUL-terminated name for a result code ("MMVAE_RESULT_OK", ...); "unknown" otherwise.
#[no_mangle]
pub extern "C" fn mmvae_result_name(code: u32) -> *const c_char {
    let name: &'static [u8] = match code {
        0 => b"MMVAE_RESULT_OK\0",
        100 => b"MMVAE_RESULT_NULL_ARGUMENT\0",
        101 => b"MMVAE_RESULT_INVALID_UTF8\0",
        102 => b"MMVAE_RESULT_BUFFER_TOO_SMALL\0",
        103 => b"MMVAE_RESULT_INVALID_INPUT\0",
        104 => b"MMVAE_RESULT_UNKNOWN_WORD\0",
        105 => b"MMVAE_RESULT_MODALITY_MISSING\0",
        106 => b"MMVAE_RESULT_MODEL_MISMATCH\0",
        200 => b"MMVAE_RESULT_IO\0",
        201 => b"MMVAE_RESULT_CONTAINER\0",
        202 => b"MMVAE_RESULT_CONFIG\0",
        203 => b"MMVAE_RESULT_UNSUPPORTED_VERSION\0",
        204 => b"MMVAE_RESULT_TENSOR\0",
        205 => b"MMVAE_RESULT_NON_FINITE\0",
        900 => b"MMVAE_RESULT_PANIC\0",
        _ => b"unknown\0",
    };
    name.as_ptr().cast()
}

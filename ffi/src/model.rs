//! `mmvae_model`: loading a model file, its sizes, and the vocabulary.

use std::ffi::{c_char, CStr};
use std::sync::Arc;

use mmvae_runtime::Model;

use crate::error::{fail, mmvae_result, runtime_error};
use crate::panic::{arg, arg_mut, boundary, slice_arg, slice_arg_mut};

/// A loaded, validated model. Opaque; created by `mmvae_model_load_*`, freed by `mmvae_model_free`.
/// Sessions keep their own reference, so a model may be freed while sessions still use it.
pub struct mmvae_model {
    pub(crate) inner: Arc<Model>,
}

/// Sizes a caller needs to allocate its buffers. Absent modalities have 0 sizes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy)]
pub struct mmvae_model_info {
    /// Side of the square input image, pixels; the image is `image_size² · image_channels`
    /// bytes, HWC.
    pub image_size: usize,
    /// Colour channels of the input image (3: RGB).
    pub image_channels: usize,
    /// Steps a generated trajectory holds.
    pub max_steps: usize,
    /// Values per step (x, y, z, gripper).
    pub step_dim: usize,
    /// Tokens per sentence, at most.
    pub max_tokens: usize,
    /// Words in the vocabulary, `<pad>` (id 0) included.
    pub vocab_size: usize,
    /// Size of the joint latent.
    pub latent_dim: usize,
}

fn publish(
    model: Result<Model, mmvae_runtime::Error>,
    model_out: &mut *mut mmvae_model,
) -> Result<(), mmvae_result> {
    let model = model.map_err(|e| runtime_error(&e))?;
    *model_out = Box::into_raw(Box::new(mmvae_model {
        inner: Arc::new(model),
    }));
    Ok(())
}

/// Load and validate a model file. On success `*model_out` receives a model to free with
/// `mmvae_model_free`; on failure it is left unchanged.
///
/// # Safety
/// `path` must be NULL or a NUL-terminated string; `model_out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mmvae_model_load_file(
    path: *const c_char,
    model_out: *mut *mut mmvae_model,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: the caller's contract.
        let out = unsafe { arg_mut(model_out, "model_out")? };
        if path.is_null() {
            return Err(crate::panic::null("path"));
        }
        // SAFETY: non-NULL and NUL-terminated by contract.
        let path = unsafe { CStr::from_ptr(path) }.to_str().map_err(|_| {
            fail(
                mmvae_result::InvalidUtf8,
                format_args!("argument `path` is not UTF-8"),
            )
        })?;
        let bytes =
            std::fs::read(path).map_err(|e| fail(mmvae_result::Io, format_args!("{path}: {e}")))?;
        publish(Model::from_safetensors(&bytes), out)
    })
}

/// Load and validate a model from `len` bytes at `data` (copied; the buffer may be freed after).
///
/// # Safety
/// `data` must be NULL or point to `len` readable bytes; `model_out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mmvae_model_load_buffer(
    data: *const u8,
    len: usize,
    model_out: *mut *mut mmvae_model,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: the caller's contract.
        let out = unsafe { arg_mut(model_out, "model_out")? };
        // SAFETY: the caller's contract.
        let bytes = unsafe { slice_arg(data, len, "data")? };
        publish(Model::from_safetensors(bytes), out)
    })
}

/// Free a model. NULL is accepted and ignored. Sessions created from it stay valid.
///
/// # Safety
/// `model` must be NULL or a pointer from `mmvae_model_load_*` not yet freed.
#[no_mangle]
pub unsafe extern "C" fn mmvae_model_free(model: *mut mmvae_model) {
    if !model.is_null() {
        // SAFETY: created by Box::into_raw in `publish`, freed once by contract.
        let _ = std::panic::catch_unwind(|| drop(unsafe { Box::from_raw(model) }));
    }
}

/// Fill `*info_out` with the model's sizes.
///
/// # Safety
/// `model` must be NULL or a live model; `info_out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mmvae_model_info_get(
    model: *const mmvae_model,
    info_out: *mut mmvae_model_info,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: the caller's contract.
        let (model, out) = unsafe { (arg(model, "model")?, arg_mut(info_out, "info_out")?) };
        let cfg = model.inner.config();
        let traj = cfg.trajectory.as_ref();
        let lang = cfg.language.as_ref();
        *out = mmvae_model_info {
            image_size: cfg.image.as_ref().map_or(0, |i| i.size),
            image_channels: cfg.image.as_ref().map_or(0, |i| i.channels),
            max_steps: traj.map_or(0, |t| t.max_len),
            step_dim: traj.map_or(0, |t| t.dim),
            max_tokens: lang.map_or(0, |l| l.max_len),
            vocab_size: lang.map_or(0, |l| l.vocab.len()),
            latent_dim: cfg.latent_dim,
        };
        Ok(())
    })
}

/// Split `text` (space-separated words) into token ids. `*n_out` receives the count.
/// More words than the model's `max_tokens` give `MMVAE_RESULT_INVALID_INPUT` (the sentence is
/// too long for the model, whatever the buffer); otherwise more words than `capacity` give
/// `MMVAE_RESULT_BUFFER_TOO_SMALL`, and an unknown word `MMVAE_RESULT_UNKNOWN_WORD` naming it
/// and its position. Outputs change only on success. Does not allocate.
///
/// # Safety
/// `text` NULL or NUL-terminated; `tokens_out` NULL or `capacity` writable u32; `n_out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mmvae_model_tokenize(
    model: *const mmvae_model,
    text: *const c_char,
    tokens_out: *mut u32,
    capacity: usize,
    n_out: *mut usize,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: the caller's contract.
        let (model, n_out) = unsafe { (arg(model, "model")?, arg_mut(n_out, "n_out")?) };
        if text.is_null() {
            return Err(crate::panic::null("text"));
        }
        // SAFETY: non-NULL and NUL-terminated by contract.
        let text = unsafe { CStr::from_ptr(text) }.to_str().map_err(|_| {
            fail(
                mmvae_result::InvalidUtf8,
                format_args!("argument `text` is not UTF-8"),
            )
        })?;
        // SAFETY: the caller's contract.
        let tokens = unsafe { slice_arg_mut(tokens_out, capacity, "tokens_out")? };
        *n_out = model
            .inner
            .tokenize(text, tokens)
            .map_err(|e| runtime_error(&e))?;
        Ok(())
    })
}

/// Copy the word of token `id`, NUL-terminated, into `buf` of `len` bytes; `*written_out`
/// (when not NULL) receives its length without the NUL.
///
/// # Safety
/// `buf` NULL or `len` writable bytes; `written_out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mmvae_model_word(
    model: *const mmvae_model,
    id: u32,
    buf: *mut c_char,
    len: usize,
    written_out: *mut usize,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: the caller's contract.
        let model = unsafe { arg(model, "model")? };
        // SAFETY: the caller's contract.
        let buf = unsafe { slice_arg_mut(buf.cast::<u8>(), len, "buf")? };
        let word = model.inner.word(id).ok_or_else(|| {
            fail(
                mmvae_result::InvalidInput,
                format_args!("token id {id} is outside the vocabulary"),
            )
        })?;
        if buf.len() <= word.len() {
            return Err(fail(
                mmvae_result::BufferTooSmall,
                format_args!(
                    "`buf` holds {} bytes; the word needs {}",
                    buf.len(),
                    word.len() + 1
                ),
            ));
        }
        buf[..word.len()].copy_from_slice(word.as_bytes());
        buf[word.len()] = 0;
        // SAFETY: the caller passes NULL or a writable size_t.
        if let Some(w) = unsafe { written_out.as_mut() } {
            *w = word.len();
        }
        Ok(())
    })
}

//! `mmvae_session`: every buffer for one caller thread; generate, caption and encode.
//!
//! Only `mmvae_session_new` allocates. The calls in the control loop (`generate`, `caption`,
//! `encode`) allocate nothing, take no lock and do not block.

use std::sync::Arc;

use mmvae_runtime::{GenerateOptions, Inputs, Model, ScoredDraws, Session};

use crate::error::{mmvae_result, runtime_error};
use crate::model::mmvae_model;
use crate::panic::{arg, arg_mut, boundary, optional_slice, slice_arg, slice_arg_mut};

/// Working memory for one thread. Opaque; created by `mmvae_session_new`, freed by
/// `mmvae_session_free`. Not thread-safe: one session per thread.
pub struct mmvae_session {
    model: Arc<Model>,
    session: Session,
}

/// Options for `mmvae_session_generate`. Pass NULL for the defaults (the joint's point estimate:
/// the posterior mean for MVAE, the most probable component mean for the mixtures).
#[repr(C)]
#[derive(Debug, Default, Clone, Copy)]
pub struct mmvae_generate_options {
    /// Non-zero: sample the latent with `seed` instead of using the point estimate.
    pub sample: u8,
    /// Seed of the sampled latent or of the scored draws; the same seed gives the same
    /// trajectory.
    pub seed: u64,
    /// Non-zero: decode the best of this many latents drawn from the image's components of the
    /// joint, each scored by the instruction's likelihood (for MMVAE models, whose image expert
    /// knows no task); takes precedence over `sample`. Needs an instruction; at most 65536
    /// (`MMVAE_RESULT_INVALID_INPUT` above).
    pub scored_draws: u32,
}

/// Create a session for `model`, reserving all its memory. On success `*session_out`
/// receives a session to free with `mmvae_session_free`; on failure it is left unchanged.
///
/// # Safety
/// `model` NULL or live; `session_out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mmvae_session_new(
    model: *const mmvae_model,
    session_out: *mut *mut mmvae_session,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: the caller's contract.
        let (model, out) = unsafe { (arg(model, "model")?, arg_mut(session_out, "session_out")?) };
        let session = Session::new(&model.inner).map_err(|e| runtime_error(&e))?;
        *out = Box::into_raw(Box::new(mmvae_session {
            model: Arc::clone(&model.inner),
            session,
        }));
        Ok(())
    })
}

/// Free a session. NULL is accepted and ignored.
///
/// # Safety
/// `session` NULL or a pointer from `mmvae_session_new` not yet freed.
#[no_mangle]
pub unsafe extern "C" fn mmvae_session_free(session: *mut mmvae_session) {
    if !session.is_null() {
        // SAFETY: created by Box::into_raw in `mmvae_session_new`, freed once by contract.
        let _ = std::panic::catch_unwind(|| drop(unsafe { Box::from_raw(session) }));
    }
}

/// Bytes of working memory the session reserved.
///
/// # Safety
/// `session` NULL or live; `bytes_out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mmvae_session_workspace_bytes(
    session: *const mmvae_session,
    bytes_out: *mut usize,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: the caller's contract.
        let (s, out) = unsafe { (arg(session, "session")?, arg_mut(bytes_out, "bytes_out")?) };
        *out = s.session.workspace_bytes();
        Ok(())
    })
}

/// Generate a trajectory from an image and an instruction.
///
/// `image`: `image_size² · 3` bytes, RGB, HWC. `tokens`: `n_tokens` ids (may be NULL with 0 for
/// models without language). `trajectory_out`: `capacity` floats, at least `max_steps · step_dim`;
/// step `t` is `trajectory_out[t·step_dim ..]` = x, y, z, gripper. `*steps_out` receives the
/// steps written. `options` may be NULL. Allocates nothing.
///
/// # Safety
/// Every pointer NULL or valid for its stated length; `session` live.
#[no_mangle]
pub unsafe extern "C" fn mmvae_session_generate(
    session: *mut mmvae_session,
    image: *const u8,
    image_len: usize,
    tokens: *const u32,
    n_tokens: usize,
    options: *const mmvae_generate_options,
    trajectory_out: *mut f32,
    capacity: usize,
    steps_out: *mut usize,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: `session` is NULL or live, as the caller's contract states.
        let s = unsafe { arg_mut(session, "session")? };
        // SAFETY: `image` is NULL or valid as the caller's contract states.
        let image = unsafe { slice_arg(image, image_len, "image")? };
        // SAFETY: `tokens` is NULL or valid as the caller's contract states.
        let tokens = unsafe { slice_arg(tokens, n_tokens, "tokens")? };
        // SAFETY: `options` is NULL or valid as the caller's contract states.
        let opts = unsafe { options.as_ref() }.copied().unwrap_or_default();
        // SAFETY: `trajectory_out` is NULL or valid as the caller's contract states.
        let out = unsafe { slice_arg_mut(trajectory_out, capacity, "trajectory_out")? };
        // SAFETY: `steps_out` is NULL or valid as the caller's contract states.
        let steps = unsafe { arg_mut(steps_out, "steps_out")? };
        let options = GenerateOptions {
            sample_seed: (opts.sample != 0).then_some(opts.seed),
            scored_draws: ScoredDraws::of(opts.scored_draws, opts.seed),
        };
        *steps = s
            .session
            .generate(&s.model, image, tokens, out, &options)
            .map_err(|e| runtime_error(&e))?;
        Ok(())
    })
}

/// Name the action: from a trajectory (`steps` steps of `step_dim` floats) and an image, write
/// the caption's token ids into `tokens_out` (`capacity` ids, at least `max_tokens`);
/// `*n_out` receives the words written (the end token excluded). Allocates nothing.
///
/// # Safety
/// Every pointer NULL or valid for its stated length; `session` live.
#[no_mangle]
pub unsafe extern "C" fn mmvae_session_caption(
    session: *mut mmvae_session,
    trajectory: *const f32,
    steps: usize,
    image: *const u8,
    image_len: usize,
    tokens_out: *mut u32,
    capacity: usize,
    n_out: *mut usize,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: `session` is NULL or live, as the caller's contract states.
        let s = unsafe { arg_mut(session, "session")? };
        let dim = s.model.config().trajectory.as_ref().map_or(0, |t| t.dim);
        // SAFETY: `trajectory` is NULL or valid as the caller's contract states.
        let traj = unsafe { slice_arg(trajectory, steps.saturating_mul(dim), "trajectory")? };
        // SAFETY: `image` is NULL or valid as the caller's contract states.
        let image = unsafe { slice_arg(image, image_len, "image")? };
        // SAFETY: `tokens_out` is NULL or valid as the caller's contract states.
        let out = unsafe { slice_arg_mut(tokens_out, capacity, "tokens_out")? };
        // SAFETY: `n_out` is NULL or valid as the caller's contract states.
        let n = unsafe { arg_mut(n_out, "n_out")? };
        *n = s
            .session
            .caption(&s.model, traj, steps, image, out)
            .map_err(|e| runtime_error(&e))?;
        Ok(())
    })
}

/// The joint posterior of any subset of modalities: pass NULL for an absent one. Writes
/// `latent_dim` means into `mu_out` and variances into `var_out` (each `capacity` floats).
///
/// # Safety
/// Every non-NULL pointer valid for its stated length; `session` live.
#[no_mangle]
pub unsafe extern "C" fn mmvae_session_encode(
    session: *mut mmvae_session,
    image: *const u8,
    image_len: usize,
    trajectory: *const f32,
    steps: usize,
    tokens: *const u32,
    n_tokens: usize,
    mu_out: *mut f32,
    var_out: *mut f32,
    capacity: usize,
) -> mmvae_result {
    boundary(|| {
        // SAFETY: `session` is NULL or live, as the caller's contract states.
        let s = unsafe { arg_mut(session, "session")? };
        let dim = s.model.config().trajectory.as_ref().map_or(0, |t| t.dim);
        let inputs = Inputs {
            // SAFETY: `image` is NULL or valid as the caller's contract states.
            image: unsafe { optional_slice(image, image_len) },
            // SAFETY: `trajectory` is NULL or valid as the caller's contract states.
            trajectory: unsafe { optional_slice(trajectory, steps.saturating_mul(dim)) }
                .map(|t| (t, steps)),
            // SAFETY: `tokens` is NULL or valid as the caller's contract states.
            tokens: unsafe { optional_slice(tokens, n_tokens) },
        };
        // SAFETY: `mu_out` is NULL or valid as the caller's contract states.
        let mu = unsafe { slice_arg_mut(mu_out, capacity, "mu_out")? };
        // SAFETY: `var_out` is NULL or valid as the caller's contract states.
        let var = unsafe { slice_arg_mut(var_out, capacity, "var_out")? };
        s.session
            .encode(&s.model, &inputs, mu, var)
            .map_err(|e| runtime_error(&e))
    })
}

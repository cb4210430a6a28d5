//! The C calls of a control loop allocate nothing after `mmvae_session_new`, on success and on
//! failure (a counting global allocator around each call, from the very first one).

use std::ptr;

use crate::error::mmvae_result;
use crate::model::{
    mmvae_model, mmvae_model_free, mmvae_model_load_buffer, mmvae_model_tokenize, mmvae_model_word,
};
use crate::session::{
    mmvae_session, mmvae_session_caption, mmvae_session_encode, mmvae_session_free,
    mmvae_session_generate, mmvae_session_new,
};

#[global_allocator]
static GLOBAL: mmvae_testkit::Counting<std::alloc::System> =
    mmvae_testkit::Counting(std::alloc::System);

fn allocations_in(f: impl FnOnce() -> mmvae_result, want: mmvae_result) -> u64 {
    let (got, n) = mmvae_testkit::allocations_in(f);
    assert_eq!(got, want);
    n
}

const CONFIG: &str = include_str!("../tests/fixture_config.json");

#[test]
fn control_loop_calls_allocate_nothing() {
    let cfg = mmvae_runtime::ModelConfig::from_json(CONFIG).unwrap();
    let bytes = mmvae_runtime::synth::random_model_bytes(&cfg, 3);
    let (mut model, mut session): (*mut mmvae_model, *mut mmvae_session) =
        (ptr::null_mut(), ptr::null_mut());
    // SAFETY: valid pointers and lengths throughout.
    unsafe {
        assert_eq!(
            mmvae_model_load_buffer(bytes.as_ptr(), bytes.len(), &mut model),
            mmvae_result::Ok
        );
        // The counter sees the allocations of creating a session, so zero below means zero.
        assert!(allocations_in(|| mmvae_session_new(model, &mut session), mmvae_result::Ok) > 0);
        let image = vec![90u8; 16 * 16 * 3];
        let mut traj = vec![0f32; 10 * 4];
        let (mut tokens, mut n, mut steps) = ([0u32; 8], 0usize, 0usize);
        let text = c"move right the apple";
        let counts = [
            allocations_in(
                || mmvae_model_tokenize(model, text.as_ptr(), tokens.as_mut_ptr(), 8, &mut n),
                mmvae_result::Ok,
            ),
            allocations_in(
                || {
                    mmvae_session_generate(
                        session,
                        image.as_ptr(),
                        image.len(),
                        tokens.as_ptr(),
                        n,
                        ptr::null(),
                        traj.as_mut_ptr(),
                        traj.len(),
                        &mut steps,
                    )
                },
                mmvae_result::Ok,
            ),
            allocations_in(
                || {
                    mmvae_session_caption(
                        session,
                        traj.as_ptr(),
                        steps,
                        image.as_ptr(),
                        image.len(),
                        tokens.as_mut_ptr(),
                        8,
                        &mut n,
                    )
                },
                mmvae_result::Ok,
            ),
            allocations_in(
                || {
                    let (mut mu, mut var) = ([0f32; 8], [0f32; 8]);
                    mmvae_session_encode(
                        session,
                        image.as_ptr(),
                        image.len(),
                        ptr::null(),
                        0,
                        ptr::null(),
                        0,
                        mu.as_mut_ptr(),
                        var.as_mut_ptr(),
                        8,
                    )
                },
                mmvae_result::Ok,
            ),
            allocations_in(
                || mmvae_model_word(model, 1, ptr::null_mut(), 0, ptr::null_mut()),
                mmvae_result::BufferTooSmall,
            ),
            // Failures record their message in the fixed thread-local buffer, without allocating.
            allocations_in(
                || {
                    mmvae_session_generate(
                        session,
                        image.as_ptr(),
                        5,
                        tokens.as_ptr(),
                        n,
                        ptr::null(),
                        traj.as_mut_ptr(),
                        traj.len(),
                        &mut steps,
                    )
                },
                mmvae_result::InvalidInput,
            ),
            allocations_in(
                || {
                    mmvae_model_tokenize(
                        model,
                        c"lift the pear".as_ptr(),
                        tokens.as_mut_ptr(),
                        8,
                        &mut n,
                    )
                },
                mmvae_result::UnknownWord,
            ),
        ];
        assert_eq!(counts, [0; 7], "allocations per call");
        mmvae_session_free(session);
        mmvae_model_free(model);
    }
}

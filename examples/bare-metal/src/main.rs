//! Firmware: the shipped `reach-fixed` model on bare metal. It loads the model from flash
//! (`include_bytes!`) into a fixed heap, builds a session, generates the trajectory of the
//! committed test scene `models/scenes/reach-fixed`, and prints its checksum over semihosting
//! in the line format of `models/checksums.txt`, with the heap and stack it used; then it
//! exits QEMU with status 0, or 1 after a runtime error (101 after a panic).
//!
//! `run.sh` builds it for each board, runs it under QEMU and checks the checksum against the
//! file (docs/embedded.md).
#![no_std]
#![no_main]

extern crate alloc;

use core::mem::MaybeUninit;

use linked_list_allocator::LockedHeap;
use mmvae_runtime::kernels::Isa;
use mmvae_runtime::{Error, GenerateOptions, Model, Session};
use semihosting::println;

#[cfg(target_arch = "aarch64")]
mod aarch64;
#[cfg(target_arch = "arm")]
mod cortex_m;
#[cfg(target_arch = "aarch64")]
use aarch64 as board;
#[cfg(target_arch = "arm")]
use cortex_m as board;

const MODEL_NAME: &str = "reach-fixed";
const MODEL: &[u8] = include_bytes!("../../../models/reach-fixed.safetensors");
const SCENE_NAME: &str = "reach-fixed";
const SCENE_PPM: &[u8] = include_bytes!("../../../models/scenes/reach-fixed/scene.ppm");
const INSTRUCTION: &str = include_str!("../../../models/scenes/reach-fixed/instruction.txt");

/// Bytes of the heap: the model's weights, the session's buffers and what loading needs
/// meanwhile (docs/embedded.md has the measured high-water marks).
const HEAP_BYTES: usize = board::HEAP_BYTES;

#[global_allocator]
static HEAP: LockedHeap = LockedHeap::empty();

static mut HEAP_MEMORY: [MaybeUninit<u8>; HEAP_BYTES] = [MaybeUninit::uninit(); HEAP_BYTES];

/// The pixels of a binary PPM (P6, 8-bit): its four header fields, each ended by one
/// whitespace byte, then the pixels.
fn ppm_pixels(ppm: &[u8]) -> Option<&[u8]> {
    let mut rest = ppm.strip_prefix(b"P6")?;
    for _ in 0..3 {
        let skip = rest.iter().position(|b| !b.is_ascii_whitespace())?;
        let end = skip + rest[skip..].iter().position(u8::is_ascii_whitespace)?;
        rest = &rest[end..];
    }
    rest.get(1..)
}

/// What the run measured.
struct Report {
    isa: Isa,
    after_load: usize,
    after_session: usize,
    after_generate: usize,
    workspace: usize,
    checksum: u64,
}

fn run() -> Result<Report, Error> {
    let model = Model::from_safetensors(MODEL)?;
    let after_load = HEAP.lock().used();
    let session_isa = Isa::detect();
    let mut session = Session::with_isa(&model, session_isa)?;
    let after_session = HEAP.lock().used();
    let cfg = model.config();
    let image = ppm_pixels(SCENE_PPM).ok_or(Error::InvalidInput {
        arg: "image",
        reason: "the embedded scene is not a binary PPM",
    })?;
    let mut tokens = [0u32; 16];
    let words = cfg.language.as_ref().map_or(0, |c| c.max_len);
    model.tokenize(INSTRUCTION.trim(), &mut tokens[..words])?;
    let mut out = alloc::vec![0.0f32; cfg.trajectory.as_ref().map_or(0, |c| c.max_len * c.dim)];
    session.generate(
        &model,
        image,
        &tokens[..words],
        &mut out,
        &GenerateOptions::default(),
    )?;
    // a statement of its own: the lock's guard must be gone before the locals are freed
    let after_generate = HEAP.lock().used();
    Ok(Report {
        isa: session_isa,
        after_load,
        after_session,
        after_generate,
        workspace: session.workspace_bytes(),
        checksum: mmvae_testkit::checksum::of_f32(&out),
    })
}

/// The firmware's body, after the board's start-up code: returns the exit status.
fn firmware() -> i32 {
    let heap = &raw mut HEAP_MEMORY;
    // SAFETY: called once, before the first allocation; `HEAP_MEMORY` is a static of
    // `HEAP_BYTES` bytes that nothing else names, so the heap owns it for the whole run.
    unsafe { HEAP.lock().init(heap.cast::<u8>(), HEAP_BYTES) };
    println!(
        "mmvae bare-metal on {}: model {MODEL_NAME} ({} B), scene {SCENE_NAME} (\"{}\")",
        board::NAME,
        MODEL.len(),
        INSTRUCTION.trim()
    );
    match run() {
        Ok(r) => {
            println!("instruction set: {}", r.isa.name());
            println!(
                "heap used: {} B after loading the model, {} B after Session::with_isa \
                 (workspace_bytes {} B), {} B after generate, of {HEAP_BYTES} B",
                r.after_load, r.after_session, r.workspace, r.after_generate
            );
            let (used, size) = board::stack_used();
            println!("stack used: {used} B of {size} B");
            // the line format of models/checksums.txt
            println!(
                "checksum: {MODEL_NAME} {SCENE_NAME} generate {:016x}",
                r.checksum
            );
            0
        }
        Err(e) => {
            println!("error: {e}");
            1
        }
    }
}

//! `generate`, `caption` and `encode` make no heap allocation at all, from the first call after
//! `Session::new` on, for every mixing and on error paths too (with and without `std`: CI runs
//! this file under `--no-default-features` as well).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use mmvae_runtime::{GenerateOptions, Inputs, Mixing, Session};

/// Counts allocations made by the thread that armed it.
struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ARMED.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made while running `f` on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    COUNT.with(Cell::get)
}

#[test]
fn generate_caption_and_encode_allocate_nothing() {
    let (img, traj) = (common::image(), common::trajectory());
    let words = [1u32, 2, 6, 9];
    for mixing in [Mixing::Mvae, Mixing::Mmvae, Mixing::Mopoe] {
        let model = common::model(mixing, 21);
        let mut s = Session::new(&model).unwrap();
        let mut out = vec![0.0f32; 12 * 4];
        let mut ids = [0u32; 4];
        let (mut mu, mut var) = (vec![0.0f32; 8], vec![0.0f32; 8]);
        let all = Inputs {
            image: Some(&img),
            trajectory: Some((&traj, 12)),
            tokens: Some(&words),
        };
        let n = allocations(|| {
            let mean = GenerateOptions::default();
            let sample = GenerateOptions {
                sample_seed: Some(3),
            };
            assert_eq!(s.generate(&model, &img, &words, &mut out, &mean), Ok(12));
            assert_eq!(s.generate(&model, &img, &words, &mut out, &sample), Ok(12));
            assert!(s.caption(&model, &traj, 7, &img, &mut ids).is_ok());
            assert!(s.encode(&model, &all, &mut mu, &mut var).is_ok());
            // Error paths build their errors without allocating too.
            assert!(s
                .generate(&model, &img[1..], &words, &mut out, &mean)
                .is_err());
            assert!(s.caption(&model, &traj, 0, &img, &mut ids).is_err());
            assert!(model.tokenize("move left the banana", &mut ids).is_err());
            assert_eq!(model.tokenize("move left the soap", &mut ids), Ok(4));
        });
        assert_eq!(n, 0, "{mixing:?}: {n} allocations");
    }
}

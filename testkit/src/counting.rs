//! The counting global allocator: it forwards every call to the allocator it wraps and counts
//! allocations (calls to `alloc`, `alloc_zeroed` and `realloc`) and the bytes they ask for, per
//! process and per thread.

use std::alloc::{GlobalAlloc, Layout};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

/// Wraps the allocator `A` and counts what passes through it.
pub struct Counting<A>(pub A);

/// A share of the process's counters, on cache lines of its own. Threads take slots in turn, so
/// that two cores allocating at once do not pass one counter's cache line back and forth at
/// every allocation, which would slow the two-worker training steps that `train_speed` times.
#[repr(align(128))]
struct Slot {
    calls: AtomicU64,
    bytes: AtomicU64,
}

const SLOTS: usize = 16;
static COUNTS: [Slot; SLOTS] = [const {
    Slot {
        calls: AtomicU64::new(0),
        bytes: AtomicU64::new(0),
    }
}; SLOTS];
static NEXT_SLOT: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static THREAD_CALLS: Cell<u64> = const { Cell::new(0) };
    static THREAD_SLOT: Cell<usize> = const { Cell::new(usize::MAX) };
}

fn count(bytes: usize) {
    // `try_with`: the thread's locals may already be gone while the thread exits.
    let slot = THREAD_SLOT
        .try_with(|s| {
            if s.get() == usize::MAX {
                s.set(NEXT_SLOT.fetch_add(1, Ordering::Relaxed) % SLOTS);
            }
            s.get()
        })
        .unwrap_or(0);
    COUNTS[slot].calls.fetch_add(1, Ordering::Relaxed);
    COUNTS[slot]
        .bytes
        .fetch_add(bytes as u64, Ordering::Relaxed);
    let _ = THREAD_CALLS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is forwarded unchanged to `A`; the counters only observe sizes.
unsafe impl<A: GlobalAlloc> GlobalAlloc for Counting<A> {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { self.0.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { self.0.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(new_size);
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { self.0.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { self.0.dealloc(ptr, layout) }
    }
}

/// Allocations and bytes requested by the whole process so far.
pub fn totals() -> (u64, u64) {
    COUNTS.iter().fold((0, 0), |(c, b), s| {
        (
            c + s.calls.load(Ordering::Relaxed),
            b + s.bytes.load(Ordering::Relaxed),
        )
    })
}

/// What `f` returns, and the allocations this thread made while running it.
pub fn allocations_in<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = THREAD_CALLS.with(Cell::get);
    let r = f();
    (r, THREAD_CALLS.with(Cell::get) - before)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static ALLOC: Counting<std::alloc::System> = Counting(std::alloc::System);

    #[test]
    fn counts_this_threads_allocations_and_every_threads_bytes() {
        let (v, n) = allocations_in(|| vec![0u8; 1000]);
        assert_eq!((v.len(), n), (1000, 1));
        let ((), none) = allocations_in(|| ());
        assert_eq!(none, 0);
        let (_, bytes) = totals();
        std::thread::spawn(|| {
            let (_, n) = allocations_in(|| vec![0u8; 1 << 20]);
            assert_eq!(n, 1);
        })
        .join()
        .unwrap();
        let ((), here) = allocations_in(|| ());
        assert_eq!(here, 0, "another thread's allocation is not this thread's");
        assert!(totals().1 - bytes >= 1 << 20);
    }
}

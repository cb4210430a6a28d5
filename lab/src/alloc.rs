//! The process allocator's settings for the binaries that train: `mmvae` and the training
//! benches. Each binary makes mimalloc its `#[global_allocator]`; a library never sets it.
//!
//! candle returns every op's buffer to the allocator when the tensor drops, and mimalloc hands
//! freed pages back to the kernel after a delay (1 s in the bundled v3), so every training step
//! would fault the same memory back in as fresh zeroed pages. With purging off, freed pages stay
//! in the process for reuse (`train_speed` counts the page faults a step: docs/performance.md).

use libmimalloc_sys::{mi_option_get, mi_option_set, mi_option_t};

/// `mi_option_purge_delay`: its place in `mi_option_e` of the mimalloc v3 header that
/// libmimalloc-sys builds (the crate names no constant for it). Default 1000 (ms, `options.c`;
/// the header's comment says 10); -1: never.
const PURGE_DELAY: mi_option_t = 15;

/// Keep freed memory in the process instead of returning it to the kernel. Call first thing in
/// `main`: the option applies to pages freed after it is set.
pub fn keep_freed_pages() {
    // SAFETY: setting a mimalloc option is a plain store into its option table.
    unsafe { mi_option_set(PURGE_DELAY, -1) }
}

/// mimalloc's current purge delay in ms (-1: never purged).
pub fn purge_delay() -> i64 {
    // SAFETY: reading a mimalloc option.
    unsafe { mi_option_get(PURGE_DELAY) as i64 }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_option_index_is_mimallocs_purge_delay() {
        // v3's `options.c` default: a wrong index reads another option's value.
        assert_eq!(super::purge_delay(), 1000);
        super::keep_freed_pages();
        assert_eq!(super::purge_delay(), -1);
    }
}

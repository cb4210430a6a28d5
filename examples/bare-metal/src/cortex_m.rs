//! The Cortex-M7 board: QEMU's `mps2-an500` (memory.x). cortex-m-rt provides the vector table
//! and the reset handler, which enables the FPU (the target is `-eabihf`), initialises `.data`
//! and `.bss` and, with its `paint-stack` feature, paints the stack before calling `main`.

pub const NAME: &str = "thumbv7em (qemu mps2-an500, cortex-m7)";
/// In ZBT SSRAM 2&3 (4 MiB, memory.x), below the stack.
pub const HEAP_BYTES: usize = 3 << 20;

#[cortex_m_rt::entry]
fn main() -> ! {
    semihosting::process::exit(crate::firmware())
}

extern "C" {
    // cortex-m-rt's link.x: the stack's top (initial SP) and its lowest address (the end of
    // `.bss` / `.uninit`); the reset handler paints [_stack_end, _stack_start).
    static _stack_start: u32;
    static _stack_end: u32;
}

/// Bytes of the stack written so far (from its top down to the lowest word that lost its
/// paint), and its size.
pub fn stack_used() -> (usize, usize) {
    let (bottom, top) = (&raw const _stack_end, &raw const _stack_start);
    let words = (top as usize - bottom as usize) / 4;
    let untouched = (0..words)
        .take_while(|&i| {
            // SAFETY: every word of [_stack_end, _stack_start) is RAM that link.x leaves to
            // the stack, 4-byte aligned and painted by the reset handler; one core runs and no
            // interrupt is enabled, so nothing writes below the live stack while it is read.
            let word = unsafe { core::ptr::read_volatile(bottom.add(i)) };
            word == cortex_m_rt::STACK_PAINT_VALUE
        })
        .count();
    ((words - untouched) * 4, words * 4)
}

//! The AArch64 board: QEMU's `virt` machine (RAM from 0x4000_0000), entered at EL1 with the
//! MMU off. The start-up code below enables FP/SIMD, zeroes `.bss`, paints the stack and calls
//! [`crate::firmware`]; semihosting carries its output and its exit status.

pub const NAME: &str = "aarch64 (qemu virt, cortex-a72)";
pub const HEAP_BYTES: usize = 8 << 20;

/// The value every stack word holds before the program runs (what `stack_used` looks for).
const PAINT: u64 = 0xaaaa_aaaa_aaaa_aaaa;

// The entry point (`ENTRY(_start)` in aarch64.ld). QEMU starts only the first core here; the
// others stay off until PSCI starts them, which nothing does.
// - CPACR_EL1.FPEN = 0b11 first: every Rust function may use FP/SIMD registers (the target
//   enables NEON), and at reset they trap to EL1, where no handler is installed.
// - `.bss` is zeroed: the allocator's and the semihosting crate's statics start at zero.
// - The stack, [__stack_bottom, __stack_top) from aarch64.ld, is painted with PAINT, then
//   `sp` is set to its top (16-byte aligned by the linker script).
core::arch::global_asm!(
    ".section .text.boot, \"ax\"",
    ".global _start",
    "_start:",
    "    mov x0, #(3 << 20)",
    "    msr cpacr_el1, x0",
    "    isb",
    "    ldr x0, =__bss_start",
    "    ldr x1, =__bss_end",
    "0:  cmp x0, x1",
    "    b.hs 1f",
    "    str xzr, [x0], #8",
    "    b 0b",
    "1:  ldr x0, =__stack_bottom",
    "    ldr x1, =__stack_top",
    "    ldr x2, ={paint}",
    "2:  cmp x0, x1",
    "    b.hs 3f",
    "    str x2, [x0], #8",
    "    b 2b",
    "3:  mov sp, x1",
    "    bl mmvae_bare_metal_main",
    "4:  wfe",
    "    b 4b",
    paint = const PAINT,
);

#[no_mangle]
extern "C" fn mmvae_bare_metal_main() -> ! {
    semihosting::process::exit(crate::firmware())
}

extern "C" {
    static __stack_bottom: u64;
    static __stack_top: u64;
}

/// Bytes of the stack written so far (from its top down to the lowest word that lost its
/// paint), and its size.
pub fn stack_used() -> (usize, usize) {
    let (bottom, top) = (&raw const __stack_bottom, &raw const __stack_top);
    let words = (top as usize - bottom as usize) / 8;
    let untouched = (0..words)
        // SAFETY: every word of [bottom, top) is stack memory the linker script reserves,
        // 8-byte aligned and initialised by the start-up code; one core runs and no interrupt
        // is enabled, so nothing writes below the live stack while it is read.
        .take_while(|&i| unsafe { core::ptr::read_volatile(bottom.add(i)) } == PAINT)
        .count();
    ((words - untouched) * 8, words * 8)
}

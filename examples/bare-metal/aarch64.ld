/* QEMU virt: RAM from 0x40000000; the device tree QEMU passes sits at its start, so the image
   is linked 1 MiB above it. */
ENTRY(_start)

MEMORY
{
  RAM : ORIGIN = 0x40100000, LENGTH = 120M
}

SECTIONS
{
  .text : { KEEP(*(.text.boot)) *(.text .text.*) } > RAM
  .rodata : ALIGN(16) { *(.rodata .rodata.*) *(.got .got.*) } > RAM
  .data : ALIGN(16) { *(.data .data.*) } > RAM
  .bss (NOLOAD) : ALIGN(16)
  {
    __bss_start = .;
    *(.bss .bss.*) *(COMMON)
    . = ALIGN(16);
    __bss_end = .;
  } > RAM
  .stack (NOLOAD) : ALIGN(16)
  {
    __stack_bottom = .;
    . += 1M;
    __stack_top = .;
  } > RAM
  /DISCARD/ : { *(.eh_frame .eh_frame_hdr) }
}

/* QEMU mps2-an500 (hw/arm/mps2.c): ZBT SSRAM1 at 0 holds the vector table QEMU reads at reset,
   the code and the embedded model; ZBT SSRAM 2&3 the data, the heap and the stack. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

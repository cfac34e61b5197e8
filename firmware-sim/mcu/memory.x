/* QEMU mps2-an500 (Cortex-M7): SSRAM1 4 MiB at 0 (code), SSRAM2/3 4 MiB at 0x20000000 (data),
   PSRAM 16 MiB at 0x60000000 (the model, as external flash; see src/board.rs).
   The code region is limited to 1 MiB: the upper 3 MiB of SSRAM1 take the golden-case blob. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 1M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

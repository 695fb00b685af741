/* QEMU mps2-an386 (Cortex-M4F): 4 MiB of SSRAM at 0 used as flash, 4 MiB at 0x2000_0000 as RAM
   (the map checked in shared/QEMU.md). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

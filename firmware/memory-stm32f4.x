/* STM32F405/407-class: 1 MiB flash at 0x0800_0000; 128 KiB of contiguous SRAM (SRAM1 112 KiB +
   SRAM2 16 KiB) at 0x2000_0000. The 64 KiB CCM RAM at 0x1000_0000 is left unused. The weights
   stay in flash (a `static` built by build.rs), so RAM holds only the stack and a few KB. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}

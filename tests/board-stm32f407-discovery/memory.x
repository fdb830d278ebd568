/* STM32F407VG (STM32F4-Discovery): 1 MiB flash; SRAM1 + SRAM2 are contiguous, 128 KiB (the
   64 KiB CCM RAM at 0x10000000 is not used). */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}

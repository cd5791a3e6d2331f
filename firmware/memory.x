/* nRF52840 limits (1 MB flash, 256 KB RAM). The QEMU mps2-an386 board has more
   memory at these addresses; linking against these limits keeps the emulated build
   honest about what fits the wearable. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 1024K
  RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}

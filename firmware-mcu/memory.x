/* QEMU mps2-an386 (Cortex-M4F): ZBT SSRAM1 at 0x00000000 plays the flash.
 * Code and constants take the first 1 MiB; the weight blob is written
 * separately at MODEL_ADDR (0x00100000, up to 3 MiB) by the flashing step
 * (qemu -device loader) and is not part of this image. RAM is limited to
 * 192 KiB, the SRAM of an STM32F407-class part. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 1M
  RAM   : ORIGIN = 0x20000000, LENGTH = 192K
}

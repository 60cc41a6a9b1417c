/* QEMU mps2-an386 (Cortex-M4F): ZBT SSRAM1 at 0x00000000 plays the flash.
 * Code and constants take the first 1 MiB; the weight blob is written
 * separately at MODEL_ADDR (0x00100000, up to 3 MiB) by the flashing step
 * (qemu -device loader) and is not part of this image. RAM is limited to
 * 192 KiB, the SRAM of an STM32F407-class part.
 *
 * The thread stack (the process stack, PSP, on which `main` and the loop
 * run) takes the bottom of RAM and grows down towards its start, below
 * which the MPU maps a 1 MiB no-access guard (src/thread_stack.rs): an
 * overflow faults on its first access instead of writing over static
 * data. Static data (.data, .bss) follows it; the handler stack (the main
 * stack, MSP, for the fault and NMI handlers) is the rest of RAM, above
 * static data. */
MEMORY
{
  FLASH        : ORIGIN = 0x00000000, LENGTH = 1M
  THREAD_STACK : ORIGIN = 0x20000000, LENGTH = 91K
  RAM          : ORIGIN = 0x20016C00, LENGTH = 101K
}

_thread_stack_bottom = ORIGIN(THREAD_STACK);
_thread_stack_top = ORIGIN(THREAD_STACK) + LENGTH(THREAD_STACK);

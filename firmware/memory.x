/* QEMU's mps2-an386 (Arm MPS2 board, AN386 FPGA image: Cortex-M4 with FPU), from QEMU's
   hw/arm/mps2.c: ZBT SSRAM1, 4 MiB at 0x0000_0000, holds the image (QEMU loads the ELF there
   and boots from the vector table at 0); ZBT SSRAM2&3, 4 MiB at 0x2000_0000, is data RAM.
   cortex-m-rt places the stack at the top of RAM, growing down towards the statics. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

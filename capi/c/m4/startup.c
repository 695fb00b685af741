/*
 * Start-up of the C images of eddy-capi on QEMU mps2-an386 (Cortex-M4F): the vector table,
 * a reset handler that turns the FPU on (the library and the images use hard float) and
 * copies .data, then either newlib's crt0 (`_start`, with -DEDDY_NEWLIB_CRT0: rdimon
 * semihosting, argv, stdio, exit) or a bare `main` whose return value ends QEMU through
 * semihosting. A fault ends QEMU with a failure instead of hanging.
 */
#include <stdint.h>

extern uint32_t __StackTop, __data_start__, __data_end__, __data_load__, __bss_start__, __bss_end__;
int main(int argc, char **argv);
void Reset_Handler(void);

/* Semihosting SYS_EXIT: ADP_Stopped_ApplicationExit (0x20026) ends QEMU with status 0,
   ADP_Stopped_RunTimeErrorUnknown (0x20023) with status 1. */
__attribute__((noreturn)) void eddy_semihosting_exit(int failed) {
    register uint32_t r0 __asm__("r0") = 0x18;
    register uint32_t r1 __asm__("r1") = failed ? 0x20023u : 0x20026u;
    __asm__ volatile("bkpt 0xAB" : : "r"(r0), "r"(r1) : "memory");
    for (;;) {
    }
}

static void Fault_Handler(void) { eddy_semihosting_exit(1); }

__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(&__StackTop), Reset_Handler, Fault_Handler, Fault_Handler, Fault_Handler, Fault_Handler,
    Fault_Handler, 0, 0, 0, 0, Fault_Handler, Fault_Handler, 0, Fault_Handler, Fault_Handler,
};

#ifdef EDDY_NEWLIB_CRT0
extern void _start(void);
#endif

/* Plain loops: no call to a C library's memcpy / memset (the minimal image has none). */
__attribute__((optimize("no-tree-loop-distribute-patterns"))) void Reset_Handler(void) {
    /* CPACR: full access to CP10 and CP11 (the FPU), before any floating-point instruction. */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm__ volatile("dsb\n isb" ::: "memory");
    for (uint32_t *src = &__data_load__, *dst = &__data_start__; dst < &__data_end__;) *dst++ = *src++;
#ifdef EDDY_NEWLIB_CRT0
    _start(); /* zeroes .bss, sets up stdio and argv, calls main, exits */
#else
    for (uint32_t *dst = &__bss_start__; dst < &__bss_end__;) *dst++ = 0;
    eddy_semihosting_exit(main(0, 0) != 0);
#endif
    for (;;) {
    }
}

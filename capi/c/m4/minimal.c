/*
 * A minimal C firmware image for QEMU mps2-an386, to measure what eddy-capi adds to a C
 * firmware's flash and RAM (capi/tests/c_programs.rs, `arm-none-eabi-size`, both images
 * linked with -ffunction-sections -fdata-sections --gc-sections, no C library).
 *
 * Without -DEDDY_WITH_LIBRARY: the start-up code and a loop over an observation. With it:
 * the weight file in flash (.incbin of EDDY_WEIGHTS_FILE), the planner's state in .bss,
 * init, load, configure (adaptive CVaR, the paper's taus) and one decision in open water and
 * one near an obstacle, between the markers eddy_decide_begin / eddy_decide_end of the
 * cycle model (`eddy-sim cycles minimal-eddy.elf`, firmware/README.md "Counting cycles").
 * With -DEDDY_FLASH_IMAGE=\"iqn_image.c\" as well: the weights in flash as the C source that
 * capi/c/eddy_image.c generated on the host (the planner's layout), checked in place by
 * eddy_iqn_flash_init, and the small eddy_iqn_flash_state in .bss.
 * Returns 0 (QEMU exits 0) only if every call answered EDDY_OK.
 */
#include <stdint.h>

/* Observations: open water (goal ahead, no sonar return) and an obstacle 2.2 m ahead. */
static volatile float observations[2][26] = {
    {1.0f, 0.0f, 30.0f, 4.0f},
    {1.0f, 0.1f, 30.0f, 4.0f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 2.2f, -0.3f, 2.1f, 0.0f, 2.2f, 0.4f},
};
static volatile uint32_t sink;

#ifdef EDDY_WITH_LIBRARY
#include "eddy.h"

#ifdef EDDY_FLASH_IMAGE
#include EDDY_FLASH_IMAGE /* eddy_iqn_prefix, eddy_iqn_prefix_len, eddy_iqn_weights_image */
static eddy_iqn_flash_state state;
#define CONFIGURE eddy_iqn_flash_configure
#define DECIDE eddy_iqn_flash_decide
#else
__asm__(".section .rodata.eddy_weights, \"a\"\n"
        ".balign 4\n"
        ".global eddy_weights\n"
        "eddy_weights:\n"
        ".incbin \"" EDDY_WEIGHTS_FILE "\"\n"
        ".global eddy_weights_end\n"
        "eddy_weights_end:\n"
        ".text\n");
extern const uint8_t eddy_weights[], eddy_weights_end[];

static eddy_iqn_state state;
#define CONFIGURE eddy_iqn_configure
#define DECIDE eddy_iqn_decide
#endif

/* The cycle model's markers: everything executed between them is one decision. */
__attribute__((noinline)) void eddy_decide_begin(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void eddy_decide_end(void) { __asm__ volatile("" ::: "memory"); }

int main(int argc, char **argv) {
    (void)argc;
    (void)argv;
#ifdef EDDY_FLASH_IMAGE
    int bad = eddy_iqn_flash_init(&state, &eddy_iqn_weights_image, eddy_iqn_prefix, eddy_iqn_prefix_len, 0) != EDDY_OK;
#else
    int bad = eddy_iqn_init(&state) != EDDY_OK;
    bad |= eddy_iqn_load(&state, eddy_weights, (size_t)(eddy_weights_end - eddy_weights), 0) != EDDY_OK;
#endif
    eddy_iqn_config config = eddy_iqn_config_paper();
    bad |= CONFIGURE(&state, &config) != EDDY_OK;
    for (int k = 0; k < 2; k++) {
        float obs[26];
        for (int i = 0; i < 26; i++) obs[i] = observations[k][i];
        eddy_decision d;
        eddy_decide_begin();
        eddy_status s = DECIDE(&state, obs, &d);
        eddy_decide_end();
        bad |= s != EDDY_OK;
        sink = d.action;
    }
    return bad;
}
#else
int main(int argc, char **argv) {
    (void)argc;
    (void)argv;
    float sum = 0.0f;
    for (int k = 0; k < 2; k++)
        for (int i = 0; i < 26; i++) sum += observations[k][i];
    sink = (uint32_t)sum;
    return 0;
}
#endif

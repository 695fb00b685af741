//! The Cortex-M4's register tile in inline assembly (feature `m4-asm`).
//!
//! [`tile4x4`] computes what `dense::accumulate_scalar` computes for a block of 4 input
//! vectors and 4 outputs: `acc[b][k]` = the sum over the inputs `i`, in input order from
//! +0.0, of `x[i][b] * w[i][o0 + k]`, each product rounded to f32 and then added (`VMLA.F32`
//! is the chained, not the fused, multiply-accumulate: the same two roundings as the
//! compiler's `vmul` + `vadd`). So the bits are those of the portable kernel, and of the
//! host's; the firmware parity tests check it.
//!
//! Per input the loop is one `VLDM` of the 4 input values, one `VLDM` of the 4 weights, one
//! `ADD` to the next weight row and 16 `VMUL` + 16 `VADD` (or, with the feature `m4-vmla`,
//! 16 `VMLA`s: fewer instructions, more cycles if the TRM's 3 cycles per VMLA hold), four
//! inputs per iteration with one `SUBS` + `BNE` (BENCHMARKS.md and firmware/README.md have
//! the instruction and cycle counts).

use core::arch::asm;

/// The loads of one input of the tile: its 4 values (`x`, post-incremented) into s16-s19,
/// the 4 weights of the row (`w`, then moved to the next row by `stride` bytes) into s20-s23.
macro_rules! load_input {
    () => {
        concat!("vldmia {x}!, {{s16-s19}}\n", "vldm {w}, {{s20-s23}}\n", "add {w}, {w}, {stride}\n")
    };
}

/// One input of the tile: its loads, and the 16 multiply-accumulates
/// `s(4 b + k) += s(16 + b) * s(20 + k)`, as `VMLA` (feature `m4-vmla`).
#[cfg(feature = "m4-vmla")]
macro_rules! one_input {
    () => {
        concat!(
            load_input!(),
            "vmla.f32 s0, s16, s20\n",
            "vmla.f32 s1, s16, s21\n",
            "vmla.f32 s2, s16, s22\n",
            "vmla.f32 s3, s16, s23\n",
            "vmla.f32 s4, s17, s20\n",
            "vmla.f32 s5, s17, s21\n",
            "vmla.f32 s6, s17, s22\n",
            "vmla.f32 s7, s17, s23\n",
            "vmla.f32 s8, s18, s20\n",
            "vmla.f32 s9, s18, s21\n",
            "vmla.f32 s10, s18, s22\n",
            "vmla.f32 s11, s18, s23\n",
            "vmla.f32 s12, s19, s20\n",
            "vmla.f32 s13, s19, s21\n",
            "vmla.f32 s14, s19, s22\n",
            "vmla.f32 s15, s19, s23",
        )
    };
}

/// The same input as `VMUL` into s24-s31 and `VADD` to the accumulators, 8 products at a
/// time (the default): the M4's `VMLA.F32` rounds the product and then the sum, exactly as
/// `VMUL` + `VADD` do, so the bits are the same; the TRM gives VMLA 3 cycles against 1 + 1
/// (firmware/README.md, "Counting cycles"). The `ADD` between the weight load and the first
/// multiply keeps the loaded registers out of the very next instruction (load/use).
#[cfg(not(feature = "m4-vmla"))]
macro_rules! one_input {
    () => {
        concat!(
            load_input!(),
            "vmul.f32 s24, s16, s20\n",
            "vmul.f32 s25, s16, s21\n",
            "vmul.f32 s26, s16, s22\n",
            "vmul.f32 s27, s16, s23\n",
            "vmul.f32 s28, s17, s20\n",
            "vmul.f32 s29, s17, s21\n",
            "vmul.f32 s30, s17, s22\n",
            "vmul.f32 s31, s17, s23\n",
            "vadd.f32 s0, s0, s24\n",
            "vadd.f32 s1, s1, s25\n",
            "vadd.f32 s2, s2, s26\n",
            "vadd.f32 s3, s3, s27\n",
            "vadd.f32 s4, s4, s28\n",
            "vadd.f32 s5, s5, s29\n",
            "vadd.f32 s6, s6, s30\n",
            "vadd.f32 s7, s7, s31\n",
            "vmul.f32 s24, s18, s20\n",
            "vmul.f32 s25, s18, s21\n",
            "vmul.f32 s26, s18, s22\n",
            "vmul.f32 s27, s18, s23\n",
            "vmul.f32 s28, s19, s20\n",
            "vmul.f32 s29, s19, s21\n",
            "vmul.f32 s30, s19, s22\n",
            "vmul.f32 s31, s19, s23\n",
            "vadd.f32 s8, s8, s24\n",
            "vadd.f32 s9, s9, s25\n",
            "vadd.f32 s10, s10, s26\n",
            "vadd.f32 s11, s11, s27\n",
            "vadd.f32 s12, s12, s28\n",
            "vadd.f32 s13, s13, s29\n",
            "vadd.f32 s14, s14, s30\n",
            "vadd.f32 s15, s15, s31",
        )
    };
}

/// `acc[b][k] = sum_i x[4 i + b] * w[i * out + o0 + k]` for `i` in `0..n` (input order, from
/// +0.0): `w` is a `[n][out]` weight (transposed, flattened), `x` the `[n][4]` inputs of a
/// block of 4 vectors. All zero if the shapes do not hold the tile (`n == 0`, `o0 + 4 >
/// out`, or a slice too short), which callers never ask.
#[inline(always)]
pub(crate) fn tile4x4(w: &[f32], out: usize, x: &[f32], n: usize, o0: usize) -> [[f32; 4]; 4] {
    let mut acc = [[0.0f32; 4]; 4];
    let fits = n > 0
        && o0 + 4 <= out
        && x.len() >= n * 4
        && (n - 1).checked_mul(out).and_then(|v| v.checked_add(o0 + 4)).is_some_and(|end| end <= w.len());
    if !fits {
        return acc;
    }
    let Some(w0) = w.get(o0..) else { return acc };
    let stride = out * 4;
    // SAFETY: the loop runs n >= 1 times. Iteration i reads the 16 bytes `x[4 i .. 4 i + 4]`
    // (in bounds: x.len() >= 4 n) and the 16 bytes `w[i * out + o0 .. i * out + o0 + 4]` (in
    // bounds: (n - 1) * out + o0 + 4 <= w.len(), checked above), so every read is inside a
    // borrowed slice; the only write is the 64 bytes of `acc`, a local [[f32; 4]; 4]. The
    // FPU registers it uses (s0-s31) are saved on the stack first and restored last (128
    // bytes of stack), so the compiler's FPU state is untouched; stable Rust cannot name
    // them as operands on this target (they need the unstable `vfp2` feature). The flags
    // are clobbered (no `preserves_flags`).
    unsafe {
        asm!(
            "vpush {{s0-s31}}",
            "vldm {acc}, {{s0-s15}}",
            // The first n mod 4 inputs one at a time, then four per iteration (in input order).
            "ands {r}, {n}, #3",
            "beq 3f",
            "5:",
            one_input!(),
            "subs {r}, {r}, #1",
            "bne 5b",
            "3:",
            "lsrs {n}, {n}, #2",
            "beq 4f",
            "2:",
            one_input!(),
            one_input!(),
            one_input!(),
            one_input!(),
            "subs {n}, {n}, #1",
            "bne 2b",
            "4:",
            "vstm {acc}, {{s0-s15}}",
            "vpop {{s0-s31}}",
            acc = in(reg) acc.as_mut_ptr(),
            x = inout(reg) x.as_ptr() => _,
            w = inout(reg) w0.as_ptr() => _,
            n = inout(reg) n => _,
            r = out(reg) _,
            stride = in(reg) stride,
        );
    }
    acc
}

/// `acc[k] = sum_i x[i] * w(k, i)` for one group of 4 outputs of a quantised layer
/// (`crate::quant::QDense`'s interleaved layout: per 4 inputs, 16 consecutive weights, 4
/// per output), by `SMLAD` (two 16 x 16-bit products added to a 32-bit sum per
/// instruction). Exact: the same integer as the portable loop. All zero if `x.len()` is not
/// a positive multiple of 4, `w` is shorter than `4 x.len()`, or either does not start
/// 8-byte aligned (`crate::quant` keeps both in 8-aligned storage).
#[cfg(feature = "quant")]
#[inline(always)]
pub(crate) fn dot4_i16(x: &[i16], w: &[i16]) -> [i32; 4] {
    let mut acc = [0i32; 4];
    let n = x.len() / 4;
    let aligned = (x.as_ptr() as usize).is_multiple_of(8) && (w.as_ptr() as usize).is_multiple_of(8);
    if n == 0 || !x.len().is_multiple_of(4) || w.len() < 4 * x.len() || !aligned {
        return acc;
    }
    let [a0, a1, a2, a3] = &mut acc;
    // SAFETY: the loop runs n >= 1 times; iteration j reads the 8 bytes `x[4 j .. 4 j + 4]`
    // (in bounds: x.len() = 4 n) and the 32 bytes `w[16 j .. 16 j + 16]` (in bounds:
    // w.len() >= 4 x.len() = 16 n). LDRD needs word-aligned addresses: both slices start
    // 8-byte aligned (checked above) and every offset is a multiple of 8. Nothing is written
    // but the operand registers.
    unsafe {
        asm!(
            "2:",
            "ldrd {x0}, {x1}, [{xp}], #8",
            "ldrd {w0}, {w1}, [{wp}], #8",
            "smlad {a0}, {x0}, {w0}, {a0}",
            "smlad {a0}, {x1}, {w1}, {a0}",
            "ldrd {w0}, {w1}, [{wp}], #8",
            "smlad {a1}, {x0}, {w0}, {a1}",
            "smlad {a1}, {x1}, {w1}, {a1}",
            "ldrd {w0}, {w1}, [{wp}], #8",
            "smlad {a2}, {x0}, {w0}, {a2}",
            "smlad {a2}, {x1}, {w1}, {a2}",
            "ldrd {w0}, {w1}, [{wp}], #8",
            "smlad {a3}, {x0}, {w0}, {a3}",
            "smlad {a3}, {x1}, {w1}, {a3}",
            "subs {n}, {n}, #1",
            "bne 2b",
            a0 = inout(reg) *a0,
            a1 = inout(reg) *a1,
            a2 = inout(reg) *a2,
            a3 = inout(reg) *a3,
            xp = inout(reg) x.as_ptr() => _,
            wp = inout(reg) w.as_ptr() => _,
            n = inout(reg) n => _,
            x0 = out(reg) _,
            x1 = out(reg) _,
            w0 = out(reg) _,
            w1 = out(reg) _,
            options(nostack, readonly),
        );
    }
    acc
}

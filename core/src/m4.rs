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
//! `ADD` to the next weight row and 16 `VMLA`s, two inputs per iteration with one `SUBS` +
//! `BNE`: 20 instructions for 16 multiply-adds, where the compiler's code needs 8 single
//! loads and more loop arithmetic (BENCHMARKS.md has the counts).

use core::arch::asm;

/// One input of the tile: its 4 values (`x`, post-incremented), the 4 weights of the row
/// (`w`, then moved to the next row by `stride` bytes), and the 16 multiply-accumulates
/// `s(4 b + k) += s(16 + b) * s(20 + k)`.
macro_rules! one_input {
    () => {
        concat!(
            "vldmia {x}!, {{s16-s19}}\n",
            "vldm {w}, {{s20-s23}}\n",
            "add {w}, {w}, {stride}\n",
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
    // FPU registers it uses (s0-s23) are saved on the stack first and restored last (96
    // bytes of stack), so the compiler's FPU state is untouched; stable Rust cannot name
    // them as operands on this target (they need the unstable `vfp2` feature). The flags
    // are clobbered (no `preserves_flags`).
    unsafe {
        asm!(
            "vpush {{s0-s23}}",
            "vldm {acc}, {{s0-s15}}",
            // An odd input count: the first input alone, then pairs (still in input order).
            "tst {n}, #1",
            "beq 3f",
            one_input!(),
            "3:",
            "lsrs {n}, {n}, #1",
            "beq 4f",
            "2:",
            one_input!(),
            one_input!(),
            "subs {n}, {n}, #1",
            "bne 2b",
            "4:",
            "vstm {acc}, {{s0-s15}}",
            "vpop {{s0-s23}}",
            acc = in(reg) acc.as_mut_ptr(),
            x = inout(reg) x.as_ptr() => _,
            w = inout(reg) w0.as_ptr() => _,
            n = inout(reg) n => _,
            stride = in(reg) stride,
        );
    }
    acc
}

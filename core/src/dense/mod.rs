//! A fully connected layer `y = W x + b` with compile-time sizes.

/// A dense layer with `IN` inputs and `OUT` outputs.
///
/// The weight is kept transposed (`weight_t[i][o]` = PyTorch's `weight[o][i]`) so that the
/// forward pass is a sequence of `acc += x[i] * row_i` updates: they vectorise across
/// outputs without reordering any sum, so every target (x86 without FMA, the Cortex-M4)
/// computes the same bits.
///
/// Summation order, chosen by measurement against the authors' PyTorch outputs
/// (`core/tests/golden.rs`): each output accumulates `x[i] * w[o][i]` in input order from
/// zero and adds the bias last, as a GEMM kernel does (`C = A B`, then `+ bias`). The other
/// orders tried (bias first, 8 and 16 partial sums, f64 accumulation) were further from
/// torch's IQN outputs (figures in ARCHITECTURE.md, Numerics).
///
/// Aligned to 64 bytes (so to 16 as well): on the board the weights are in flash, read through the STM32F4's
/// 128-bit flash lines, and a 4-weight group of a register tile (`o0` a multiple of 4, rows
/// of 64 or 208 outputs) then falls in one line instead of straddling two three times in
/// four (firmware/README.md, "Counting cycles").
#[derive(Clone, Debug, PartialEq)]
// 64 bytes on every target: x86-64 reads a 512-bit register at a time, and one layout on every
// target keeps a host-made flash image (eddy-capi's `eddy_iqn_weights`) valid on the board.
#[repr(C, align(64))]
pub struct Dense<const IN: usize, const OUT: usize> {
    /// Transposed weight, `[IN][OUT]`.
    pub weight_t: [[f32; OUT]; IN],
    /// Bias, `[OUT]`.
    pub bias: [f32; OUT],
}

impl<const IN: usize, const OUT: usize> Dense<IN, OUT> {
    /// A layer with every weight and bias zero.
    pub const fn zeroed() -> Self {
        Dense { weight_t: [[0.0; OUT]; IN], bias: [0.0; OUT] }
    }

    /// Number of parameters (weights and biases).
    pub const PARAMS: usize = IN * OUT + OUT;

    /// `out = W x + b` in f32 (summation order in the type's docs).
    #[inline]
    pub fn forward(&self, x: &[f32; IN], out: &mut [f32; OUT]) {
        *out = [0.0; OUT];
        for (&xi, row) in x.iter().zip(self.weight_t.iter()) {
            for (y, &w) in out.iter_mut().zip(row.iter()) {
                *y += xi * w;
            }
        }
        for (y, &b) in out.iter_mut().zip(self.bias.iter()) {
            *y += b;
        }
    }

    /// `out[b] = W x[b] + bias` for `B` inputs at once, bit-identical to `B` calls of
    /// [`Dense::forward`] (same summation order per output): the inputs are laid out as
    /// [`Lanes`] and pushed through [`Dense::forward_lanes`].
    #[inline]
    pub fn forward_block<const B: usize>(&self, x: &[[f32; IN]; B], out: &mut [[f32; OUT]; B]) {
        let mut lanes = Lanes::<IN, B>::new();
        for (b, xb) in x.iter().enumerate() {
            for (i, &v) in xb.iter().enumerate() {
                lanes.set(i, b, v);
            }
        }
        self.forward_lanes(&lanes, &mut Store(out));
    }

    /// `W x[b] + bias` for the `B` input vectors held in `x`, handed to `out` a register tile
    /// at a time. Each value is the products `x[b][i] * w[o][i]` summed in input order from
    /// zero, then the bias: the same bits as [`Dense::forward`], for any tile shape.
    ///
    /// A tile is [`TILE`] outputs x `B` inputs of accumulators that stay in registers while
    /// the inputs stream past: each weight is loaded once per block of `B` input vectors,
    /// and each input once per tile. The [`Epilogue`] is where the caller fuses the
    /// activation and the layout of the next layer's input.
    // Not inlined: with the activations behind a pointer argument, the M4's loads take
    // small immediate offsets (an inlined copy addressed them from the scratch struct's
    // base: one more instruction per load).
    #[inline(never)]
    pub fn forward_lanes<const B: usize>(&self, x: &Lanes<IN, B>, out: &mut impl Epilogue<B>) {
        self.forward_rows(x, None, out);
    }

    /// [`Dense::forward_lanes`] reading only the inputs listed in `active`: the others must
    /// be zero in every vector of the block. Bit-identical to the dense pass for finite
    /// weights (`0 * w` is a zero, and adding a zero to a sum that started at +0 changes no
    /// bit); with an infinite weight the dense pass would make a NaN of `0 * inf`.
    #[inline(never)]
    pub fn forward_lanes_active<const B: usize>(
        &self,
        x: &Lanes<IN, B>,
        active: &ActiveInputs<IN>,
        out: &mut impl Epilogue<B>,
    ) {
        self.forward_rows(x, Some(active.indices()), out);
    }

    #[inline(always)]
    fn forward_rows<const B: usize>(&self, x: &Lanes<IN, B>, active: Option<&[u8]>, out: &mut impl Epilogue<B>) {
        let mut o0 = 0;
        while o0 + TILE <= OUT {
            self.tile::<B, TILE>(x, active, o0, out);
            o0 += TILE;
        }
        // The outputs past the last full tile (the 9 of the last layer; 208 = 6 x 32 + 16 with
        // AVX-512), in narrower tiles.
        if TILE > 16 {
            while o0 + 16 <= OUT {
                self.tile::<B, 16>(x, active, o0, out);
                o0 += 16;
            }
        }
        if TILE > 8 {
            while o0 + 8 <= OUT {
                self.tile::<B, 8>(x, active, o0, out);
                o0 += 8;
            }
        }
        if TILE > 4 {
            while o0 + 4 <= OUT {
                self.tile::<B, 4>(x, active, o0, out);
                o0 += 4;
            }
        }
        while o0 < OUT {
            self.tile::<B, 1>(x, active, o0, out);
            o0 += 1;
        }
    }

    /// Outputs `o0 .. o0 + T` for all `B` inputs: the products in input order, then the bias.
    #[inline(always)]
    fn tile<const B: usize, const T: usize>(
        &self,
        x: &Lanes<IN, B>,
        active: Option<&[u8]>,
        o0: usize,
        out: &mut impl Epilogue<B>,
    ) {
        let Some(bias) = self.bias.get(o0..).and_then(|b| b.first_chunk::<T>()) else { return };
        let mut acc = accumulate::<IN, OUT, B, T>(&self.weight_t, x, active, o0);
        for row in acc.iter_mut() {
            for (a, &bias_k) in row.iter_mut().zip(bias.iter()) {
                *a += bias_k;
            }
        }
        out.tile(o0, &acc);
    }

    /// `out = W x + b` with compensated (Kahan) f32 summation in input order, bias added
    /// last. Used by the DQN: it matches the authors' batch-1 PyTorch outputs about as
    /// closely as f64 accumulation (max |dQ| 1.37e-4 against 1.26e-4; plain f32 gives
    /// 4.3e-4) with f32 operations only, which the Cortex-M4's FPU has (f64 is software
    /// there: 5.4 M instructions per DQN decision instead of about 0.2 M).
    #[inline]
    pub fn forward_compensated(&self, x: &[f32; IN], out: &mut [f32; OUT]) {
        let mut sum = [0.0f32; OUT];
        let mut carry = [0.0f32; OUT];
        for (&xi, row) in x.iter().zip(self.weight_t.iter()) {
            for ((s, c), &w) in sum.iter_mut().zip(carry.iter_mut()).zip(row.iter()) {
                let y = xi * w - *c;
                let t = *s + y;
                *c = (t - *s) - y;
                *s = t;
            }
        }
        for ((y, s), &b) in out.iter_mut().zip(sum.iter()).zip(self.bias.iter()) {
            *y = *s + b;
        }
    }

    /// `out = ReLU(W x + b)`.
    #[inline]
    pub fn forward_relu(&self, x: &[f32; IN], out: &mut [f32; OUT]) {
        self.forward(x, out);
        relu_in_place(out);
    }

    /// The weight element PyTorch calls `weight[o][i]`, 0.0 outside the shape.
    pub fn weight_at(&self, o: usize, i: usize) -> f32 {
        self.weight_t.get(i).and_then(|row| row.get(o)).copied().unwrap_or(0.0)
    }

    /// Sets every parameter from a generator, in PyTorch order (weight `[OUT][IN]`
    /// row-major, then bias).
    pub fn fill_with(&mut self, mut next: impl FnMut() -> f32) {
        for o in 0..OUT {
            for row in self.weight_t.iter_mut() {
                if let Some(w) = row.get_mut(o) {
                    *w = next();
                }
            }
        }
        for b in self.bias.iter_mut() {
            *b = next();
        }
    }
}

/// Outputs per register tile of [`Dense::forward_lanes`]. The tile only changes the loop
/// order, never a sum's order, so every value is the same bits for any tile.
/// x86-64 with SSE2 only (16 vector registers of 4): 4 inputs x 8 outputs = 8 accumulators.
#[cfg(all(not(target_arch = "arm"), not(target_feature = "avx")))]
pub const TILE: usize = 8;
/// x86-64 with AVX (16 registers of 8): 4 inputs x 16 outputs = 8 accumulators.
#[cfg(all(target_feature = "avx", not(target_feature = "avx512f")))]
pub const TILE: usize = 16;
/// x86-64 with AVX-512 (32 registers of 16): 4 inputs x 32 outputs = 8 accumulators.
#[cfg(target_feature = "avx512f")]
pub const TILE: usize = 32;
/// Cortex-M4 (32 single-precision registers): 4 inputs x 4 outputs = 16 accumulators. Wider
/// tiles (4 x 5, 4 x 6) measured more instructions: LLVM spills them.
#[cfg(target_arch = "arm")]
pub const TILE: usize = 4;

/// Copies of each input value in [`Lanes`]: 4 with SSE2 only (a multiply then reads a
/// broadcast input with one load instead of a load and a shuffle), 1 elsewhere (AVX
/// broadcasts from memory; the M4 has no vector unit).
#[cfg(all(target_arch = "x86_64", not(target_feature = "avx")))]
pub const SPLAT: usize = 4;
/// Copies of each input value in [`Lanes`] (see the SSE2 case).
#[cfg(not(all(target_arch = "x86_64", not(target_feature = "avx"))))]
pub const SPLAT: usize = 1;

/// `B` input vectors of width `N` in the layout the kernels read: input-major, then the
/// `B` vectors, each value repeated [`SPLAT`] times (`[N][B][SPLAT]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Lanes<const N: usize, const B: usize> {
    values: [[[f32; SPLAT]; B]; N],
}

impl<const N: usize, const B: usize> Default for Lanes<N, B> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize, const B: usize> Lanes<N, B> {
    /// All zero.
    pub const fn new() -> Self {
        Lanes { values: [[[0.0; SPLAT]; B]; N] }
    }

    /// Sets input `i` of vector `b` (ignored outside the shape).
    #[inline(always)]
    pub fn set(&mut self, i: usize, b: usize, value: f32) {
        if let Some(slot) = self.values.get_mut(i).and_then(|v| v.get_mut(b)) {
            *slot = [value; SPLAT];
        }
    }

    /// Input `i` of vector `b` (0.0 outside the shape).
    #[inline(always)]
    pub fn get(&self, i: usize, b: usize) -> f32 {
        self.values.get(i).and_then(|v| v.get(b)).and_then(|s| s.first()).copied().unwrap_or(0.0)
    }

    /// All values in memory order (`[N][B][SPLAT]` flattened).
    #[inline(always)]
    pub fn as_flat_mut(&mut self) -> &mut [f32] {
        self.values.as_flattened_mut().as_flattened_mut()
    }

    /// Sets inputs `i0 .. i0 + T` of every vector: input `i0 + k` of vector `b` = `values[b][k]`.
    #[inline(always)]
    pub fn set_tile<const T: usize>(&mut self, i0: usize, values: &[[f32; T]; B]) {
        let Some(rows) = self.values.get_mut(i0..).and_then(|r| r.first_chunk_mut::<T>()) else { return };
        for (k, row) in rows.iter_mut().enumerate() {
            for (slot, vb) in row.iter_mut().zip(values.iter()) {
                *slot = [vb.get(k).copied().unwrap_or(0.0); SPLAT];
            }
        }
    }

    /// The inputs that are not +0.0 in every vector (anything else, -0.0 and NaN included,
    /// counts as active).
    #[inline]
    pub fn active(&self, out: &mut ActiveInputs<N>) {
        let mut len = 0;
        for (i, row) in self.values.iter().enumerate() {
            // Bitwise, without a compare per value: +0.0 is the only f32 with no bit set.
            let zero = row.iter().fold(0u32, |bits, v| bits | v.first().map_or(0, |x| x.to_bits())) == 0;
            if let Some(slot) = out.index.get_mut(len) {
                // Written every time, kept only when the input is active: no branch.
                *slot = i as u8;
            }
            len += usize::from(!zero);
        }
        out.len = len;
    }
}

/// The inputs of a block of [`Lanes`] that are not zero in all its vectors, in input order
/// (`N` <= 256).
#[derive(Clone, Debug, PartialEq)]
pub struct ActiveInputs<const N: usize> {
    len: usize,
    index: [u8; N],
}

impl<const N: usize> Default for ActiveInputs<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> ActiveInputs<N> {
    const FITS: () = assert!(N <= 256, "input indices are u8");

    /// No active input.
    pub const fn new() -> Self {
        let () = Self::FITS;
        ActiveInputs { len: 0, index: [0; N] }
    }

    /// The active inputs, ascending.
    pub fn indices(&self) -> &[u8] {
        self.index.get(..self.len).unwrap_or(&[])
    }
}

/// What a layer does with its outputs, one register tile at a time ([`Dense::forward_lanes`]):
/// the activation, and the layout the next layer reads.
pub trait Epilogue<const B: usize> {
    /// `values[b][k]` = output `o0 + k` for input vector `b`, bias included.
    fn tile<const T: usize>(&mut self, o0: usize, values: &[[f32; T]; B]);
}

/// Stores the outputs as they are, in `[B][OUT]`.
pub struct Store<'a, const OUT: usize, const B: usize>(pub &'a mut [[f32; OUT]; B]);

impl<const OUT: usize, const B: usize> Epilogue<B> for Store<'_, OUT, B> {
    #[inline(always)]
    fn tile<const T: usize>(&mut self, o0: usize, values: &[[f32; T]; B]) {
        for (row, vb) in self.0.iter_mut().zip(values.iter()) {
            if let Some(dst) = row.get_mut(o0..).and_then(|r| r.first_chunk_mut::<T>()) {
                *dst = *vb;
            }
        }
    }
}

/// ReLU of the outputs, as the next layer's input.
pub struct ReluLanes<'a, const N: usize, const B: usize>(pub &'a mut Lanes<N, B>);

impl<const N: usize, const B: usize> Epilogue<B> for ReluLanes<'_, N, B> {
    #[inline(always)]
    fn tile<const T: usize>(&mut self, o0: usize, values: &[[f32; T]; B]) {
        let mut v = *values;
        v.iter_mut().for_each(|row| relu_times(row, None));
        self.0.set_tile(o0, &v);
    }
}

/// The register tile: `acc[b][k]` = sum over the inputs i (all of them, or those listed in
/// `active`, ascending), in order, of `x[b][i] * w[o0 + k][i]`.
#[inline(always)]
fn accumulate<const IN: usize, const OUT: usize, const B: usize, const T: usize>(
    weight_t: &[[f32; OUT]; IN],
    x: &Lanes<IN, B>,
    active: Option<&[u8]>,
    o0: usize,
) -> [[f32; T]; B] {
    #[cfg(target_arch = "x86_64")]
    {
        use simd::{Lane, f32x4, f32x8, f32x16};
        // Constant conditions: one arm survives per tile width.
        if T.is_multiple_of(16) && T <= 32 && f32x16::NATIVE {
            return simd::accumulate::<f32x16, IN, OUT, B, T>(weight_t, x, active, o0);
        }
        if T.is_multiple_of(8) && T <= 16 && f32x8::NATIVE {
            return simd::accumulate::<f32x8, IN, OUT, B, T>(weight_t, x, active, o0);
        }
        if T.is_multiple_of(4) && T <= 8 {
            return simd::accumulate::<f32x4, IN, OUT, B, T>(weight_t, x, active, o0);
        }
    }
    #[cfg(all(target_arch = "arm", feature = "m4-asm"))]
    if B == 4 && T == 4 && SPLAT == 1 && active.is_none() {
        let tile = crate::m4::tile4x4(weight_t.as_flattened(), OUT, x.values.as_flattened().as_flattened(), IN, o0);
        let mut acc = [[0.0f32; T]; B];
        for (row, tile_row) in acc.iter_mut().zip(tile.iter()) {
            for (a, &v) in row.iter_mut().zip(tile_row.iter()) {
                *a = v;
            }
        }
        return acc;
    }
    match active {
        None => accumulate_scalar::<IN, OUT, B, T>(weight_t, x, o0),
        Some(active) => accumulate_active_scalar::<IN, OUT, B, T>(weight_t, x, active, o0),
    }
}

/// [`accumulate`] in scalar code (vectorised by LLVM where it can): the Cortex-M4's kernel.
#[inline(always)]
fn accumulate_scalar<const IN: usize, const OUT: usize, const B: usize, const T: usize>(
    weight_t: &[[f32; OUT]; IN],
    x: &Lanes<IN, B>,
    o0: usize,
) -> [[f32; T]; B] {
    let mut acc = [[0.0f32; T]; B];
    // Two inputs per iteration (still in input order): the loop overhead is a tenth of the
    // M4's tile; LLVM does not unroll it itself (and unrolled 4 or wider tiles, it spills).
    let (row_pairs, row_rest) = weight_t.as_chunks::<2>();
    let (x_pairs, x_rest) = x.values.as_chunks::<2>();
    for (rows, xs) in row_pairs.iter().zip(x_pairs.iter()) {
        for (row, xi) in rows.iter().zip(xs.iter()) {
            accumulate_row(&mut acc, row, xi, o0);
        }
    }
    for (row, xi) in row_rest.iter().zip(x_rest.iter()) {
        accumulate_row(&mut acc, row, xi, o0);
    }
    acc
}

/// [`accumulate_scalar`] over the listed inputs only.
#[inline(always)]
fn accumulate_active_scalar<const IN: usize, const OUT: usize, const B: usize, const T: usize>(
    weight_t: &[[f32; OUT]; IN],
    x: &Lanes<IN, B>,
    active: &[u8],
    o0: usize,
) -> [[f32; T]; B] {
    let mut acc = [[0.0f32; T]; B];
    for &i in active {
        // Clamped rather than checked: no branch in the loop (indices are < IN anyway).
        let i = usize::from(i).min(IN.saturating_sub(1));
        if let (Some(row), Some(xi)) = (weight_t.get(i), x.values.get(i)) {
            accumulate_row(&mut acc, row, xi, o0);
        }
    }
    acc
}

/// `acc[b][k] += x[b] * row[o0 + k]`: one input of the tile.
#[inline(always)]
fn accumulate_row<const OUT: usize, const B: usize, const T: usize>(
    acc: &mut [[f32; T]; B],
    row: &[f32; OUT],
    xi: &[[f32; SPLAT]; B],
    o0: usize,
) {
    let Some(w) = row.get(o0..).and_then(|r| r.first_chunk::<T>()) else { return };
    for (a, xb) in acc.iter_mut().zip(xi.iter()) {
        for (k, (ak, &wk)) in a.iter_mut().zip(w.iter()).enumerate() {
            // `k % SPLAT`, spelled so that it is no lint where SPLAT is 1.
            *ak += xb.get(k.checked_rem(SPLAT).unwrap_or(0)).copied().unwrap_or(0.0) * wk;
        }
    }
}

/// ReLU as a compare and select (on the Cortex-M4 `f32::max` is a library call).
/// NaN maps to 0.
#[inline(always)]
pub fn relu(v: f32) -> f32 {
    // `v > 0` is false for NaN, so NaN becomes 0 as well.
    if v > 0.0 { v } else { 0.0 }
}

/// `row[k] = relu(row[k]) * f[k]` (or only the ReLU), exactly as the scalar expression. On
/// x86-64 in SSE registers: left to itself LLVM turned the compare-and-select into a
/// branch per value there.
#[inline(always)]
pub fn relu_times<const T: usize>(row: &mut [f32; T], f: Option<&[f32; T]>) {
    #[cfg(target_arch = "x86_64")]
    if T.is_multiple_of(4) {
        use wide::f32x4;
        let (chunks, _) = row.as_chunks_mut::<4>();
        for (n, chunk) in chunks.iter_mut().enumerate() {
            let v = f32x4::new(*chunk);
            // `v > 0` is false for NaN: NaN becomes 0, as in `relu`.
            let mut r = v & v.simd_gt(f32x4::splat(0.0));
            if let Some(fc) = f.and_then(|f| f.as_chunks::<4>().0.get(n)) {
                r *= f32x4::new(*fc);
            }
            *chunk = r.to_array();
        }
        return;
    }
    match f {
        Some(f) => {
            for (v, &fk) in row.iter_mut().zip(f.iter()) {
                *v = relu(*v) * fk;
            }
        }
        None => relu_in_place(row),
    }
}

/// [`relu`] on every value.
#[inline]
pub fn relu_in_place(values: &mut [f32]) {
    for v in values.iter_mut() {
        // `v > 0` is false for NaN, so NaN becomes 0 as well.
        *v = if *v > 0.0 { *v } else { 0.0 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    impl<const IN: usize, const OUT: usize> Dense<IN, OUT> {
        /// A layer of arbitrary values in [-0.5, 0.5], the same every time.
        fn scrambled() -> Self {
            let mut layer = Dense::zeroed();
            let mut k = 0u32;
            layer.fill_with(|| {
                k += 1;
                ((k * 2_654_435_761) % 1000) as f32 / 997.0 - 0.5
            });
            layer
        }
    }

    #[test]
    fn forward_matches_pytorch_convention() {
        // weight [[1, 2, 3], [4, 5, 6]] in PyTorch layout, bias [0.5, -0.5]
        let mut layer = Dense::<3, 2>::zeroed();
        let mut values = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0, 0.5, -0.5].into_iter();
        layer.fill_with(|| values.next().unwrap());
        assert_eq!(layer.weight_at(1, 0), 4.0);
        let mut out = [0.0; 2];
        layer.forward(&[1.0, -1.0, 2.0], &mut out);
        assert_eq!(out, [1.0 - 2.0 + 6.0 + 0.5, 4.0 - 5.0 + 12.0 - 0.5]);
        let mut compensated = [0.0; 2];
        layer.forward_compensated(&[1.0, -1.0, 2.0], &mut compensated);
        assert_eq!(out, compensated);
        layer.forward_relu(&[-1.0, 0.0, 0.0], &mut out);
        assert_eq!(out, [0.0, 0.0]);
    }

    #[test]
    fn block_forward_is_bit_identical() {
        let layer = Dense::<13, 19>::scrambled();
        let x: [[f32; 13]; 3] = core::array::from_fn(|b| core::array::from_fn(|i| (b * 13 + i) as f32 * 0.37 - 3.0));
        let mut block = [[0.0f32; 19]; 3];
        layer.forward_block(&x, &mut block);
        for (xb, yb) in x.iter().zip(block.iter()) {
            let mut single = [0.0f32; 19];
            layer.forward(xb, &mut single);
            assert_eq!(single.map(f32::to_bits), yb.map(f32::to_bits));
        }
    }

    #[test]
    fn skipping_zero_inputs_is_bit_identical() {
        let layer = Dense::<37, 21>::scrambled();
        let mut x = Lanes::<37, 4>::new();
        for i in 0..37 {
            for b in 0..4 {
                // Rows 0, 5, 10, ... are zero in all four vectors; others partly zero.
                let v = if i % 5 == 0 || (i + b) % 3 == 0 { 0.0 } else { (i * 7 + b) as f32 * 0.13 - 2.0 };
                x.set(i, b, v);
            }
        }
        let mut active = ActiveInputs::new();
        x.active(&mut active);
        assert_eq!(active.indices().len(), 37 - 8);
        assert!(active.indices().iter().all(|&i| i % 5 != 0));
        let (mut dense, mut sparse) = ([[0.0f32; 21]; 4], [[0.0f32; 21]; 4]);
        layer.forward_lanes(&x, &mut Store(&mut dense));
        layer.forward_lanes_active(&x, &active, &mut Store(&mut sparse));
        assert_eq!(dense.map(|r| r.map(f32::to_bits)), sparse.map(|r| r.map(f32::to_bits)));
        for (b, row) in dense.iter().enumerate() {
            let xb: [f32; 37] = core::array::from_fn(|i| x.get(i, b));
            let mut single = [0.0f32; 21];
            layer.forward(&xb, &mut single);
            assert_eq!(single.map(f32::to_bits), row.map(f32::to_bits));
        }
        // -0.0 and NaN count as active; only +0.0 is skipped.
        let mut y = Lanes::<3, 2>::new();
        y.set(1, 1, -0.0);
        y.set(2, 0, f32::NAN);
        let mut active3 = ActiveInputs::new();
        y.active(&mut active3);
        assert_eq!(active3.indices(), &[1, 2]);
    }

    #[test]
    fn relu_times_is_the_scalar_expression() {
        let mut row = [-1.0, 0.0, -0.0, 2.5, f32::NAN, f32::INFINITY, -f32::INFINITY, 1e-45];
        let f = [3.0, -1.0, 2.0, -2.0, 1.0, 0.5, 1.0, 2.0];
        let want: [f32; 8] = core::array::from_fn(|k| relu(row[k]) * f[k]);
        relu_times(&mut row, Some(&f));
        assert_eq!(row.map(f32::to_bits), want.map(f32::to_bits));
    }

    #[test]
    fn compensated_sum_keeps_what_plain_f32_loses() {
        // 1 + 1e-8 * 8 in f32: each small term alone vanishes against 1, their sum does not.
        let mut layer = Dense::<9, 1>::zeroed();
        layer.weight_t = [[1.0]; 9];
        let x = [1.0, 1e-8, 1e-8, 1e-8, 1e-8, 1e-8, 1e-8, 1e-8, 1e-8];
        let (mut plain, mut compensated) = ([0.0], [0.0]);
        layer.forward(&x, &mut plain);
        layer.forward_compensated(&x, &mut compensated);
        assert_eq!(plain, [1.0]);
        assert_eq!(compensated, [1.0 + 8e-8]);
    }

    #[test]
    fn bias_is_added_after_the_products() {
        // (1e8 + 1) - 1e8 in f32: adding the bias first would lose the 1.
        let mut layer = Dense::<2, 1>::zeroed();
        layer.weight_t = [[1.0], [-1.0]];
        layer.bias = [1.0];
        let mut out = [0.0];
        layer.forward(&[1e8, 1e8], &mut out);
        assert_eq!(out, [1.0]);
    }
}

// The explicit x86-64 SIMD tiles (`wide`): `simd.rs`.
#[cfg(target_arch = "x86_64")]
mod simd;

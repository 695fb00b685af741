//! The IQN forward pass on the run-time selected x86-64 kernels (AVX2, AVX-512;
//! `crate::kernels`), written once over [`Simd`] and compiled inside the CPU token's
//! `vectorize` (everything here is inlined into it). Same bits as the baseline pass
//! (`IqnWeights::forward_with`): each output is its products summed in input order from
//! zero, then the bias; no FMA.
//!
//! What differs is the work, not the arithmetic:
//! - the cosine embedding (dense: no cosine is ever zero) runs in tiles of 4 fractions x
//!   2 registers of outputs, each weight loaded once per block of 4 fractions;
//! - the three layers after it read, per fraction, only its inputs that are not +-0 (the
//!   ReLU's zeros: about 21-28 % of `hidden_layer`'s inputs, 36 % and 54-62 % of the next
//!   two with the authors' weights, where the baseline can skip only the inputs that are zero
//!   in all 4 fractions of a block: 6-8 % of `hidden_layer`'s). A skipped product is
//!   `+-0 * w = +-0`, and adding +-0 to a sum that started at +0 changes no bit (such a sum
//!   is never -0), so the skipping is exact for finite weights; with a non-finite weight
//!   (`0 * inf` is NaN) every input is read, as in the baseline;
//! - the lists of inputs of the fractions that run together are padded to the same length
//!   with an index whose input is +0 (exact for the same reason), so that their sums
//!   interleave without a tail loop.

use super::{CosEmbedding, EmbeddingTable, IqnWeights, K, N_COS, N_FEAT, N_HIDDEN, PIS, TAU_BLOCK};
use crate::action::N_ACTIONS;
use crate::dense::Dense;
use crate::kernels::avx::{Simd, cos};
use crate::observation::Observation;

/// Fractions per block (the baseline's block).
const B: usize = TAU_BLOCK;
/// Activation slots per fraction: any `u8` index is in range, and slot [`PAD`] is never
/// written, so it stays +0.
const SLOTS: usize = 256;
/// The index of the padding entries of a [`List`]: an input that is always +0.
const PAD: u8 = (SLOTS - 1) as u8;
/// Padded width of the output layer's rows (9 outputs in one AVX-512 or two AVX2 registers).
const OUT_W: usize = 16;

/// One fraction's activations, `[SLOTS]` per fraction of a block.
type Acts = [[f32; SLOTS]; B];

/// `POSITIONS[m]`: the positions of the bits set in `m`, ascending, one per byte.
// Evaluated at compile time: an out-of-range index would be a build error, not a panic.
#[allow(clippy::indexing_slicing)]
const POSITIONS: [u64; 256] = {
    let mut table = [0u64; 256];
    let mut m = 0;
    while m < 256 {
        let (mut packed, mut n, mut k) = (0u64, 0, 0);
        while k < 8 {
            if (m >> k) & 1 == 1 {
                packed |= (k as u64) << (8 * n);
                n += 1;
            }
            k += 1;
        }
        table[m] = packed;
        m += 1;
    }
    table
};

/// `PIS4[n] = PIS[n / 4]`: the cosine arguments of a block in `[input][fraction]` order are
/// `t[n % 4] * PIS4[n]`.
#[allow(clippy::indexing_slicing)]
const PIS4: [f32; 4 * N_COS] = {
    let mut out = [0.0f32; 4 * N_COS];
    let mut n = 0;
    while n < 4 * N_COS {
        out[n] = PIS[n / 4];
        n += 1;
    }
    out
};
const _: () = assert!(B == 4, "PIS4 and the cosine layout assume blocks of 4 fractions");

/// The inputs one fraction's next layer reads, ascending.
#[derive(Clone, Copy)]
struct List {
    len: usize,
    /// 8 spare bytes: `push8` writes 8 at a time.
    idx: [u8; SLOTS + 8],
}

impl List {
    const EMPTY: List = List { len: 0, idx: [PAD; SLOTS + 8] };

    /// Appends `base + k` for every bit k set in the 8-bit `mask` (`base + 7` < 256).
    #[inline(always)]
    fn push8(&mut self, mask: u8, base: usize) {
        let positions = POSITIONS.get(usize::from(mask)).copied().unwrap_or(0);
        // Bytewise sums, none above 255 (no carry into the next byte).
        let bytes = (positions + (base as u64 & 0xff) * 0x0101_0101_0101_0101).to_le_bytes();
        if let Some(dst) = self.idx.get_mut(self.len..).and_then(|d| d.first_chunk_mut::<8>()) {
            *dst = bytes;
        }
        self.len = (self.len + mask.count_ones() as usize).min(SLOTS);
    }

    /// Appends the lanes of a register at inputs `base ..`: those not +-0, or all of them.
    #[inline(always)]
    fn push<S: Simd>(&mut self, s: S, v: S::V, base: usize, skip: bool) {
        let mask = if skip { s.nonzero(v) } else { u32::MAX };
        for byte in 0..S::LANES / 8 {
            self.push8((mask >> (8 * byte)) as u8, base + 8 * byte);
        }
    }
}

/// Pads every list to the longest one with [`PAD`]; returns that length.
#[inline(always)]
fn pad(lists: &mut [List; B]) -> usize {
    let len = lists.iter().map(|l| l.len).max().unwrap_or(0);
    for list in lists.iter_mut() {
        for slot in list.idx.iter_mut().take(len).skip(list.len) {
            *slot = PAD;
        }
        list.len = len;
    }
    len
}

/// The forward pass of [`IqnWeights::forward_with`] on `s`'s kernels. Tiles: the cosine
/// embedding `EMB_NV` registers of outputs x 4 fractions; the hidden layers `HID_NV`
/// registers x `HID_G` fractions at a time; the output layer `OUT_NV` registers x `OUT_G`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn forward<
    S: Simd,
    const EMB_NV: usize,
    const HID_G: usize,
    const HID_NV: usize,
    const OUT_G: usize,
    const OUT_NV: usize,
>(
    s: S,
    w: &IqnWeights,
    obs: &Observation,
    taus: &[f32; K],
    phi: f32,
    table: Option<&EmbeddingTable>,
    skip: bool,
    quantiles: &mut [[f32; N_ACTIONS]; K],
    q: &mut [f32; N_ACTIONS],
) {
    let mut features = [0.0f32; N_FEAT];
    w.encoders.features(obs, &mut features);
    let table = table.filter(|t| t.matches(taus, phi));
    let mut cosines = [[0.0f32; B]; N_COS];
    let (mut h, mut h1, mut h2): (Acts, Acts, Acts) = ([[0.0; SLOTS]; B], [[0.0; SLOTS]; B], [[0.0; SLOTS]; B]);
    let (mut l0, mut l1, mut l2) = ([List::EMPTY; B], [List::EMPTY; B], [List::EMPTY; B]);
    // The output layer with its rows padded to 16 (zeros): one register load per row.
    let out_w: [[f32; OUT_W]; N_HIDDEN] = core::array::from_fn(|i| {
        let row = w.output_layer.weight_t.get(i);
        core::array::from_fn(|o| row.and_then(|r| r.get(o)).copied().unwrap_or(0.0))
    });
    let out_b: [f32; OUT_W] = core::array::from_fn(|o| w.output_layer.bias.get(o).copied().unwrap_or(0.0));

    let (tau_blocks, _) = taus.as_chunks::<B>();
    let (z_blocks, _) = quantiles.as_chunks_mut::<B>();
    for (block, (tau_block, z_block)) in tau_blocks.iter().zip(z_blocks.iter_mut()).enumerate() {
        match table.and_then(|t| t.rows.as_chunks::<B>().0.get(block)) {
            Some(rows) => table_features(s, rows, &features, skip, &mut h, &mut l0),
            None => {
                // The authors multiply in f32: float32(tau) * float32(phi).
                let t: [f32; B] = core::array::from_fn(|b| tau_block.get(b).copied().unwrap_or(0.0) * phi);
                fill_cosines(s, &t, &mut cosines);
                embed::<S, EMB_NV>(s, &w.cos_embedding, &cosines, &features, skip, &mut h, &mut l0);
            }
        }
        let n = pad(&mut l0);
        hidden::<S, N_FEAT, HID_G, HID_NV>(s, &w.hidden_layer, &h, &l0, n, skip, &mut h1, &mut l1);
        let n = pad(&mut l1);
        hidden::<S, N_HIDDEN, HID_G, HID_NV>(s, &w.hidden_layer_2, &h1, &l1, n, skip, &mut h2, &mut l2);
        let n = pad(&mut l2);
        output::<S, OUT_G, OUT_NV>(s, &out_w, &out_b, &h2, &l2, n, z_block);
    }
    *q = [0.0; N_ACTIONS];
    for z in quantiles.iter() {
        for (qa, za) in q.iter_mut().zip(z.iter()) {
            *qa += *za;
        }
    }
    for qa in q.iter_mut() {
        *qa /= K as f32;
    }
}

/// `out[i][b] = cos(t[b] * float32(pi * i))`, a register at a time.
#[inline(always)]
fn fill_cosines<S: Simd>(s: S, t: &[f32; B], out: &mut [[f32; B]; N_COS]) {
    let pattern: [f32; 16] = core::array::from_fn(|k| t.get(k % B).copied().unwrap_or(0.0));
    let tv = s.load(&pattern, 0);
    let flat = out.as_flattened_mut();
    let mut n = 0;
    while n < 4 * N_COS {
        let v = cos(s, s.mul(tv, s.load(&PIS4, n)));
        s.store(v, flat, n);
        n += S::LANES;
    }
}

/// The hidden layer's input from cached embedding rows: `rows[b][o] * features[o]`.
#[inline(always)]
fn table_features<S: Simd>(
    s: S,
    rows: &[[f32; N_FEAT]; B],
    features: &[f32; N_FEAT],
    skip: bool,
    h: &mut Acts,
    lists: &mut [List; B],
) {
    for ((row, hb), list) in rows.iter().zip(h.iter_mut()).zip(lists.iter_mut()) {
        list.len = 0;
        let mut o = 0;
        while o < N_FEAT {
            let v = s.mul(s.load(row, o), s.load(features, o));
            s.store(v, hb, o);
            list.push(s, v, o, skip);
            o += S::LANES;
        }
    }
}

/// The cosine embedding of a block, `ReLU(W cos + b) * features`, into `h` and its lists.
#[inline(always)]
fn embed<S: Simd, const NV: usize>(
    s: S,
    layer: &CosEmbedding,
    cosines: &[[f32; B]; N_COS],
    features: &[f32; N_FEAT],
    skip: bool,
    h: &mut Acts,
    lists: &mut [List; B],
) {
    lists.iter_mut().for_each(|l| l.len = 0);
    let mut o0 = 0;
    while o0 + NV * S::LANES <= N_FEAT {
        embed_tile::<S, NV>(s, layer, cosines, features, skip, o0, h, lists);
        o0 += NV * S::LANES;
    }
    while o0 + S::LANES <= N_FEAT {
        embed_tile::<S, 1>(s, layer, cosines, features, skip, o0, h, lists);
        o0 += S::LANES;
    }
}

/// Outputs `o0 .. o0 + NV * LANES` of the cosine embedding for the 4 fractions.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn embed_tile<S: Simd, const NV: usize>(
    s: S,
    layer: &CosEmbedding,
    cosines: &[[f32; B]; N_COS],
    features: &[f32; N_FEAT],
    skip: bool,
    o0: usize,
    h: &mut Acts,
    lists: &mut [List; B],
) {
    let mut acc = [[s.zero(); NV]; B];
    for (row, c) in layer.weight_t.iter().zip(cosines.iter()) {
        let wv: [S::V; NV] = core::array::from_fn(|v| s.load(row, o0 + v * S::LANES));
        for (a, &cb) in acc.iter_mut().zip(c.iter()) {
            let x = s.splat(cb);
            for (av, &wk) in a.iter_mut().zip(wv.iter()) {
                *av = s.add(*av, s.mul(x, wk));
            }
        }
    }
    for ((a, hb), list) in acc.iter().zip(h.iter_mut()).zip(lists.iter_mut()) {
        for (v, &av) in a.iter().enumerate() {
            let o = o0 + v * S::LANES;
            let y = s.mul(s.relu(s.add(av, s.load(&layer.bias, o))), s.load(features, o));
            s.store(y, hb, o);
            list.push(s, y, o, skip);
        }
    }
}

/// `ReLU(W x + b)` of a 64-output layer over the listed inputs of each fraction, into `out`
/// and its lists; `G` fractions at a time, `NV` registers of outputs at a time.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn hidden<S: Simd, const IN: usize, const G: usize, const NV: usize>(
    s: S,
    layer: &Dense<IN, N_HIDDEN>,
    x: &Acts,
    lists: &[List; B],
    len: usize,
    skip: bool,
    out: &mut Acts,
    out_lists: &mut [List; B],
) {
    out_lists.iter_mut().for_each(|l| l.len = 0);
    let mut c0 = 0;
    while c0 + NV * S::LANES <= N_HIDDEN {
        let mut g0 = 0;
        while g0 + G <= B {
            let acc = accumulate::<S, IN, N_HIDDEN, G, NV>(s, &layer.weight_t, x, lists, g0, c0, len);
            let dst = out.iter_mut().zip(out_lists.iter_mut()).skip(g0);
            for (a, (ob, list)) in acc.iter().zip(dst) {
                for (v, &av) in a.iter().enumerate() {
                    let o = c0 + v * S::LANES;
                    let y = s.relu(s.add(av, s.load(&layer.bias, o)));
                    s.store(y, ob, o);
                    list.push(s, y, o, skip);
                }
            }
            g0 += G;
        }
        c0 += NV * S::LANES;
    }
}

/// The 9 quantile values of each fraction: `W x + b` over the listed inputs.
#[inline(always)]
fn output<S: Simd, const G: usize, const NV: usize>(
    s: S,
    weight_t: &[[f32; OUT_W]; N_HIDDEN],
    bias: &[f32; OUT_W],
    x: &Acts,
    lists: &[List; B],
    len: usize,
    z: &mut [[f32; N_ACTIONS]; B],
) {
    let mut g0 = 0;
    while g0 + G <= B {
        let acc = accumulate::<S, N_HIDDEN, OUT_W, G, NV>(s, weight_t, x, lists, g0, 0, len);
        for (a, zb) in acc.iter().zip(z.iter_mut().skip(g0)) {
            for (v, &av) in a.iter().enumerate() {
                let o = v * S::LANES;
                s.store(s.add(av, s.load(bias, o)), zb, o);
            }
        }
        g0 += G;
    }
}

/// `acc[g][v]` = outputs `c0 + v * LANES ..` of fraction `g0 + g`: the products of its listed
/// inputs (the first `len` of its list) with their weight rows, summed in list order.
#[inline(always)]
fn accumulate<S: Simd, const IN: usize, const OUT: usize, const G: usize, const NV: usize>(
    s: S,
    weight_t: &[[f32; OUT]; IN],
    x: &Acts,
    lists: &[List; B],
    g0: usize,
    c0: usize,
    len: usize,
) -> [[S::V; NV]; G] {
    const NONE: [f32; SLOTS] = [0.0; SLOTS];
    let mut acc = [[s.zero(); NV]; G];
    let xs: [&[f32; SLOTS]; G] = core::array::from_fn(|g| x.get(g0 + g).unwrap_or(&NONE));
    let idx: [&[u8]; G] =
        core::array::from_fn(|g| lists.get(g0 + g).and_then(|l| l.idx.get(..len)).unwrap_or(&[]));
    for k in 0..len {
        for ((a, xg), ig) in acc.iter_mut().zip(xs.iter()).zip(idx.iter()) {
            let i = ig.get(k).copied().unwrap_or(PAD);
            let xv = s.splat(xg.get(usize::from(i)).copied().unwrap_or(0.0));
            // PAD (input +0) reads the last row: a finite weight times +0 adds nothing.
            let Some(row) = weight_t.get(usize::from(i).min(IN - 1)) else { continue };
            for (v, av) in a.iter_mut().enumerate() {
                *av = s.add(*av, s.mul(xv, s.load(row, c0 + v * S::LANES)));
            }
        }
    }
    acc
}

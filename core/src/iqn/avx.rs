//! The IQN forward pass on the run-time selected x86-64 kernels (AVX2, AVX-512;
//! `crate::kernels`), written once over [`Simd`] and compiled inside the CPU token's
//! `vectorize` (everything here is inlined into it). Same bits as the baseline pass
//! (`IqnWeights::forward_with`): each output is its products summed in input order from
//! zero, then the bias; no FMA.
//!
//! The same blocks of 4 fractions as the baseline, in register tiles of 4 fractions x
//! several registers of outputs, each weight loaded once per block. What differs:
//! - wider tiles (AVX-512: up to 20 accumulators of 16 lanes), with no narrow tail tile;
//! - the activations of a block are kept one fraction after the other (`[4][256]`), so
//!   that a tile's epilogue stores whole registers, and each input's 4 values are 4
//!   broadcasts, as in the baseline;
//! - all three layers after the cosine embedding read only the inputs that are not +-0 in
//!   some fraction of the block (the baseline skips them in the last two; `hidden_layer`
//!   has 6-8 % of them with the authors' weights, the next two about 35 % and 50-60 %). A
//!   skipped product is `+-0 * w = +-0`, and adding +-0 to a sum that started at +0 changes
//!   no bit (such a sum is never -0), so the skipping is exact for finite weights; with a
//!   non-finite weight (`0 * inf` is NaN) every input is read, as in the baseline.
//!
//! Measured alternatives (BENCHMARKS.md): per-fraction lists of inputs (21-28 % of
//! `hidden_layer`'s inputs are zero per fraction, but each weight is then loaded once per
//! fraction) ran at 73 % of the multiply-add peak against 95 % for the shared tile: slower
//! overall.

use super::{CosEmbedding, EmbeddingTable, IqnWeights, K, N_COS, PIS, TAU_BLOCK};
use crate::action::N_ACTIONS;
use crate::dense::Dense;
use crate::kernels::Kernels;
use crate::kernels::avx::{Avx2, Avx512, Simd, cos, v3, v4};
use crate::net::{N_FEAT, N_GOAL_FEAT, N_GOAL_IN, N_HIDDEN, N_SONAR_FEAT, N_SONAR_IN, N_VEL_FEAT, N_VEL_IN};
use crate::observation::Observation;

/// The arguments of one IQN forward pass ([`IqnWeights::forward_with`]).
pub(crate) struct IqnPass<'a> {
    pub w: &'a IqnWeights,
    pub obs: &'a Observation,
    pub taus: &'a [f32; K],
    pub phi: f32,
    pub table: Option<&'a EmbeddingTable>,
    pub skip_zeros: bool,
    pub quantiles: &'a mut [[f32; N_ACTIONS]; K],
    pub q: &'a mut [f32; N_ACTIONS],
}

/// The pass on `S` in tiles of the given widths ([`forward`]), as the function `vectorize`
/// compiles with the token's features: `call` is `inline(always)`, so that the whole pass is
/// inlined into it (a closure would be compiled on its own, without them, each intrinsic a
/// call).
struct Pass<'a, S, const EMB0: usize, const EMB: usize, const HID: usize, const OUT: usize, const ENC: usize>(
    S,
    IqnPass<'a>,
);

impl<S: Simd, const EMB0: usize, const EMB: usize, const HID: usize, const OUT: usize, const ENC: usize>
    pulp::NullaryFnOnce for Pass<'_, S, EMB0, EMB, HID, OUT, ENC>
{
    type Output = ();
    #[inline(always)]
    fn call(self) {
        let Pass(s, p) = self;
        forward::<S, EMB0, EMB, HID, OUT, ENC>(s, p);
    }
}

/// Runs `pass` on `kernels` if this CPU has them and gives `None`; gives the pass back for
/// [`Kernels::Baseline`] or kernels the CPU lacks: those are never run.
pub(crate) fn iqn_forward(kernels: Kernels, pass: IqnPass<'_>) -> Option<IqnPass<'_>> {
    match kernels {
        Kernels::Avx512 => match v4() {
            Some(t) => {
                // Tiles (x 4 fractions): embedding 208 = 5 + 4 + 4 registers of 16 (20 and 16
                // accumulators), hidden layers 4 (16), output 1; sonar encoder 11 (176 outputs).
                t.vectorize(Pass::<_, 5, 4, 4, 1, 11>(Avx512(t), pass));
                None
            }
            None => Some(pass),
        },
        Kernels::Avx2 => match v3() {
            Some(t) => {
                // 16 registers: tiles of 2 registers of 8 x 4 fractions (8 accumulators) for the
                // embedding, the hidden layers and the output layer; sonar encoder 11 (88 outputs).
                t.vectorize(Pass::<_, 2, 2, 2, 2, 11>(Avx2(t), pass));
                None
            }
            None => Some(pass),
        },
        Kernels::Baseline => Some(pass),
    }
}

/// Fractions per block (the baseline's block).
const B: usize = TAU_BLOCK;
/// Activation slots per fraction: any `u8` index is in range (no bounds check).
const SLOTS: usize = 256;

/// The activations of a block, one fraction after the other.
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

/// The inputs of a layer that are not +-0 in some fraction of the block (or all of them),
/// ascending.
struct List {
    len: usize,
    /// 8 spare bytes: `push8` writes 8 at a time.
    idx: [u8; SLOTS + 8],
}

impl List {
    const fn new() -> Self {
        List { len: 0, idx: [0; SLOTS + 8] }
    }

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

    /// Appends the inputs `base .. base + LANES` whose bit is set in `mask` (or all).
    #[inline(always)]
    fn push<S: Simd>(&mut self, mask: u32, base: usize, skip: bool) {
        let mask = if skip { mask } else { u32::MAX };
        for byte in 0..S::LANES / 8 {
            self.push8((mask >> (8 * byte)) as u8, base + 8 * byte);
        }
    }

    #[inline(always)]
    fn indices(&self) -> &[u8] {
        self.idx.get(..self.len).unwrap_or(&[])
    }
}

/// The forward pass of [`IqnWeights::forward_with`] on `s`'s kernels. Register tiles: the
/// cosine embedding a first tile of `EMB0` registers of outputs, then tiles of `EMB`; the
/// hidden layers `HID`; the output layer `OUT` (16 lanes for its 9 outputs); all x 4
/// fractions; the sonar encoder (one input vector) `ENC`.
#[inline(always)]
fn forward<S: Simd, const EMB0: usize, const EMB: usize, const HID: usize, const OUT: usize, const ENC: usize>(
    s: S,
    pass: IqnPass<'_>,
) {
    let IqnPass { w, obs, taus, phi, table, skip_zeros: skip, quantiles, q } = pass;
    let mut features = [0.0f32; N_FEAT];
    encode::<S, ENC>(s, w, obs, &mut features);
    let table = table.filter(|t| t.matches(taus, phi));
    let mut cosines = [[0.0f32; B]; N_COS];
    let (mut h, mut h1, mut h2): (Acts, Acts, Acts) = ([[0.0; SLOTS]; B], [[0.0; SLOTS]; B], [[0.0; SLOTS]; B]);
    let (mut l0, mut l1, mut l2) = (List::new(), List::new(), List::new());
    let (tau_blocks, _) = taus.as_chunks::<B>();
    let (z_blocks, _) = quantiles.as_chunks_mut::<B>();
    for (block, (tau_block, z_block)) in tau_blocks.iter().zip(z_blocks.iter_mut()).enumerate() {
        match table.and_then(|t| t.rows.as_chunks::<B>().0.get(block)) {
            Some(rows) => table_features(s, rows, &features, skip, &mut h, &mut l0),
            None => {
                // The authors multiply in f32: float32(tau) * float32(phi).
                let t: [f32; B] = core::array::from_fn(|b| tau_block.get(b).copied().unwrap_or(0.0) * phi);
                fill_cosines(s, &t, &mut cosines);
                embed::<S, EMB0, EMB>(s, &w.cos_embedding, &cosines, &features, skip, &mut h, &mut l0);
            }
        }
        hidden::<S, N_FEAT, HID>(s, &w.hidden_layer, &h, &l0, skip, &mut h1, &mut l1);
        hidden::<S, N_HIDDEN, HID>(s, &w.hidden_layer_2, &h1, &l1, skip, &mut h2, &mut l2);
        output::<S, OUT>(s, &w.output_layer, &h2, &l2, z_block);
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

/// The 208 state features ([`crate::net::Encoders::features`]): each encoder's outputs
/// summed in input order from zero, bias last, `NV` registers of the sonar encoder at once.
#[inline(always)]
fn encode<S: Simd, const NV: usize>(s: S, w: &IqnWeights, obs: &Observation, out: &mut [f32; N_FEAT]) {
    let e = &w.encoders;
    let mut sonar_in = [0.0f32; N_SONAR_IN];
    for (dst, src) in sonar_in.iter_mut().zip(obs.sonar.iter().flatten()) {
        *dst = *src;
    }
    let (velocity, rest) = out.split_at_mut(N_VEL_FEAT);
    let (goal, sonar) = rest.split_at_mut(N_GOAL_FEAT);
    single::<S, N_VEL_IN, N_VEL_FEAT, 2>(s, &e.velocity_encoder, &obs.velocity, velocity);
    single::<S, N_GOAL_IN, N_GOAL_FEAT, 2>(s, &e.goal_encoder, &obs.goal, goal);
    single::<S, N_SONAR_IN, N_SONAR_FEAT, NV>(s, &e.sensor_encoder, &sonar_in, sonar);
}

/// `out = W x + b` for one input vector, `NV` registers of outputs at a time (the last
/// registers of a layer narrower than that are masked at the loads and the store).
#[inline(always)]
fn single<S: Simd, const IN: usize, const OUT: usize, const NV: usize>(
    s: S,
    layer: &Dense<IN, OUT>,
    x: &[f32; IN],
    out: &mut [f32],
) {
    let mut o0 = 0;
    while o0 < OUT {
        let end = OUT.min(o0 + NV * S::LANES);
        let mut acc = [s.zero(); NV];
        for (row, &xi) in layer.weight_t.iter().zip(x.iter()) {
            let xv = s.splat(xi);
            let row = row.get(..end).unwrap_or(&[]);
            for (v, a) in acc.iter_mut().enumerate() {
                *a = s.add(*a, s.mul(xv, s.load(row, o0 + v * S::LANES)));
            }
        }
        let bias = layer.bias.get(..end).unwrap_or(&[]);
        let dst = out.get_mut(..end).unwrap_or(&mut []);
        for (v, &a) in acc.iter().enumerate() {
            let o = o0 + v * S::LANES;
            if o < end {
                s.store(s.add(a, s.load(bias, o)), dst, o);
            }
        }
        o0 = end;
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

/// The hidden layer's input from cached embedding rows, `rows[b][o] * features[o]`, and
/// its list.
#[inline(always)]
fn table_features<S: Simd>(
    s: S,
    rows: &[[f32; N_FEAT]; B],
    features: &[f32; N_FEAT],
    skip: bool,
    h: &mut Acts,
    list: &mut List,
) {
    list.len = 0;
    let mut o = 0;
    while o < N_FEAT {
        let f = s.load(features, o);
        let mut mask = 0;
        for (row, hb) in rows.iter().zip(h.iter_mut()) {
            let v = s.mul(s.load(row, o), f);
            s.store(v, hb, o);
            mask |= s.nonzero(v);
        }
        list.push::<S>(mask, o, skip);
        o += S::LANES;
    }
}

/// The cosine embedding of a block, `ReLU(W cos + b) * features`, into `h` and its list:
/// one tile of `NV0` registers of outputs, then tiles of `NV`.
#[inline(always)]
fn embed<S: Simd, const NV0: usize, const NV: usize>(
    s: S,
    layer: &CosEmbedding,
    cosines: &[[f32; B]; N_COS],
    features: &[f32; N_FEAT],
    skip: bool,
    h: &mut Acts,
    list: &mut List,
) {
    list.len = 0;
    let mut o0 = 0;
    if o0 + NV0 * S::LANES <= N_FEAT {
        embed_tile::<S, NV0>(s, layer, cosines, features, skip, o0, h, list);
        o0 += NV0 * S::LANES;
    }
    while o0 + NV * S::LANES <= N_FEAT {
        embed_tile::<S, NV>(s, layer, cosines, features, skip, o0, h, list);
        o0 += NV * S::LANES;
    }
    while o0 + S::LANES <= N_FEAT {
        embed_tile::<S, 1>(s, layer, cosines, features, skip, o0, h, list);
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
    list: &mut List,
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
    for v in 0..NV {
        let o = o0 + v * S::LANES;
        let (bias, f) = (s.load(&layer.bias, o), s.load(features, o));
        let mut mask = 0;
        for (a, hb) in acc.iter().zip(h.iter_mut()) {
            let av = a.get(v).copied().unwrap_or(s.zero());
            let y = s.mul(s.relu(s.add(av, bias)), f);
            s.store(y, hb, o);
            mask |= s.nonzero(y);
        }
        list.push::<S>(mask, o, skip);
    }
}

/// `ReLU(W x + b)` of a 64-output layer over the listed inputs, into `out` and its list,
/// `NV` registers of outputs x 4 fractions at a time.
#[inline(always)]
fn hidden<S: Simd, const IN: usize, const NV: usize>(
    s: S,
    layer: &Dense<IN, N_HIDDEN>,
    x: &Acts,
    list: &List,
    skip: bool,
    out: &mut Acts,
    out_list: &mut List,
) {
    out_list.len = 0;
    let mut o0 = 0;
    while o0 + NV * S::LANES <= N_HIDDEN {
        let acc = accumulate::<S, IN, N_HIDDEN, NV>(s, &layer.weight_t, x, list.indices(), o0);
        for v in 0..NV {
            let o = o0 + v * S::LANES;
            let bias = s.load(&layer.bias, o);
            let mut mask = 0;
            for (a, ob) in acc.iter().zip(out.iter_mut()) {
                let y = s.relu(s.add(a.get(v).copied().unwrap_or(s.zero()), bias));
                s.store(y, ob, o);
                mask |= s.nonzero(y);
            }
            out_list.push::<S>(mask, o, skip);
        }
        o0 += NV * S::LANES;
    }
}

/// The 9 quantile values of each fraction: `W x + b` over the listed inputs (`NV`
/// registers for the 9 outputs; the lanes past them are loaded and stored masked).
#[inline(always)]
fn output<S: Simd, const NV: usize>(
    s: S,
    layer: &Dense<N_HIDDEN, N_ACTIONS>,
    x: &Acts,
    list: &List,
    z: &mut [[f32; N_ACTIONS]; B],
) {
    let acc = accumulate::<S, N_HIDDEN, N_ACTIONS, NV>(s, &layer.weight_t, x, list.indices(), 0);
    for (a, zb) in acc.iter().zip(z.iter_mut()) {
        for (v, &av) in a.iter().enumerate() {
            let o = v * S::LANES;
            s.store(s.add(av, s.load(&layer.bias, o)), zb, o);
        }
    }
}

/// `acc[b][v]` = outputs `o0 + v * LANES ..` of fraction b: the products of the listed
/// inputs with their weights, summed in list (= input) order from zero.
#[inline(always)]
fn accumulate<S: Simd, const IN: usize, const OUT: usize, const NV: usize>(
    s: S,
    weight_t: &[[f32; OUT]; IN],
    x: &Acts,
    list: &[u8],
    o0: usize,
) -> [[S::V; NV]; B] {
    let mut acc = [[s.zero(); NV]; B];
    for &i in list {
        let Some(row) = weight_t.get(usize::from(i)) else { continue };
        let wv: [S::V; NV] = core::array::from_fn(|v| s.load(row, o0 + v * S::LANES));
        for (a, xg) in acc.iter_mut().zip(x.iter()) {
            let xv = s.splat(xg.get(usize::from(i)).copied().unwrap_or(0.0));
            for (av, &wk) in a.iter_mut().zip(wv.iter()) {
                *av = s.add(*av, s.mul(xv, wk));
            }
        }
    }
    acc
}

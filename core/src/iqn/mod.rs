//! The IQN network (the authors' `ObsEncoder`) and the risk-aware planner around it, one
//! file per part:
//!
//! - this file: the network (its own widths and layer, `IqnWeights` and its tensor table,
//!   its forward pass and scratch buffers; the parts it shares with the DQN are in
//!   [`crate::net`]);
//! - `avx`: the same forward pass on the run-time selected x86-64 kernels
//!   ([`crate::kernels`]);
//! - [`embedding`]: the cached cosine embedding of fixed fractions (`EmbeddingTable`);
//! - [`risk`]: the risk rule (`Risk`: the distortion measure, `Distortion`, fixed or
//!   adaptive, `AdaptiveRule`; the paper's `adaptive_phi`);
//! - [`taus`]: the quantile fractions (`TauSource`, the paper's and the grid set);
//! - [`planner`]: `IqnPlanner`, its configuration checks and the decision.

use crate::action::N_ACTIONS;
use crate::dense::{ActiveInputs, Dense, Epilogue, Lanes, ReluLanes, Store, relu_times};
use crate::kernels::{Kernels, KernelsUnavailable};
use crate::observation::Observation;

#[cfg(target_arch = "x86_64")]
mod avx;
mod embedding;
mod planner;
mod risk;
mod taus;

pub use embedding::EmbeddingTable;
#[cfg(feature = "quant")]
pub(crate) use embedding::same_fractions;
pub use planner::{ConfigError, IqnPlanner};
pub(crate) use planner::{check_config, finish_decision, reported_phi};
pub use risk::{AdaptiveRule, Distortion, Risk, adaptive_phi, nearest_return};
pub(crate) use taus::draw_taus;
pub use taus::{GRID_TAUS, PAPER_TAUS, TauSource};

// Their paths before `net.rs` existed, kept so that no user of eddy-core has to change
// (`firmware/build.rs` writes `eddy_core::iqn::Encoders` into generated code).
pub use crate::dqn::Head0;
pub use crate::net::{
    Encoders, GoalEncoder, Hidden, Hidden2, N_FEAT, N_GOAL_FEAT, N_GOAL_IN, N_HIDDEN, N_SONAR_FEAT, N_SONAR_IN,
    N_VEL_FEAT, N_VEL_IN, Output, SensorEncoder, VelocityEncoder,
};

/// Cosine features per quantile fraction.
pub const N_COS: usize = 64;
/// Quantile fractions per decision.
pub const K: usize = 32;

/// `cos_embedding`, the IQN's own layer (the others are in [`crate::net`]).
pub type CosEmbedding = Dense<N_COS, N_FEAT>;

/// `float32(pi * i)` for i = 0..63, computed in f64 then rounded, as the authors' `pis`.
// Evaluated at compile time: an out-of-range index would be a build error, not a panic.
#[allow(clippy::indexing_slicing)]
pub const PIS: [f32; N_COS] = {
    let mut out = [0.0f32; N_COS];
    let mut i = 0;
    while i < N_COS {
        out[i] = (core::f64::consts::PI * i as f64) as f32;
        i += 1;
    }
    out
};

/// `cosines[i][b] = cos(t[b] * float32(pi * i))` with [`crate::cosine::cosf`].
#[inline(always)]
fn fill_cosines<const B: usize>(t: &[f32; B], cosines: &mut Lanes<N_COS, B>) {
    #[cfg(target_arch = "x86_64")]
    {
        use crate::cosine::lanes::{cos_x4, cos_x8, cos_x16};
        use crate::dense::SPLAT;
        use wide::{f32x4, f32x8, f32x16};
        if SPLAT == 1 && B == 4 {
            // Lanes hold [i][b]: arguments t[b] * pi[i] in that order, 16 (or 8) at a time.
            let t_pattern: [f32; 16] = core::array::from_fn(|k| t.get(k % 4).copied().unwrap_or(0.0));
            let flat = cosines.as_flat_mut();
            if cfg!(target_feature = "avx512f") {
                let tv = f32x16::new(t_pattern);
                for (n, chunk) in flat.chunks_exact_mut(16).enumerate() {
                    let pis = f32x16::new(core::array::from_fn(|k| PIS.get((n * 16 + k) / 4).copied().unwrap_or(0.0)));
                    chunk.copy_from_slice(&cos_x16(tv * pis).to_array());
                }
            } else {
                let tv = f32x8::new(core::array::from_fn(|k| t_pattern.get(k).copied().unwrap_or(0.0)));
                for (n, chunk) in flat.chunks_exact_mut(8).enumerate() {
                    let pis = f32x8::new(core::array::from_fn(|k| PIS.get((n * 8 + k) / 4).copied().unwrap_or(0.0)));
                    chunk.copy_from_slice(&cos_x8(tv * pis).to_array());
                }
            }
            return;
        }
        if B == 4 {
            // SSE2: the 4 fractions of one input at a time, then each splatted into Lanes.
            let tv = f32x4::new(core::array::from_fn(|b| t.get(b).copied().unwrap_or(0.0)));
            for (i, &pi_i) in PIS.iter().enumerate() {
                let c = cos_x4(tv * f32x4::splat(pi_i)).to_array();
                for (b, &cb) in c.iter().enumerate() {
                    cosines.set(i, b, cb);
                }
            }
            return;
        }
    }
    for (b, &tb) in t.iter().enumerate() {
        for (i, &pi_i) in PIS.iter().enumerate() {
            cosines.set(i, b, crate::cosine::cosf(tb * pi_i));
        }
    }
}

/// The IQN network's parameters (35,785 f32), in PyTorch's tensor order.
#[derive(Clone, Debug, PartialEq)]
pub struct IqnWeights {
    /// Observation encoders.
    pub encoders: Encoders,
    /// `cos_embedding`, 64 -> 208, followed by ReLU.
    pub cos_embedding: CosEmbedding,
    /// `hidden_layer`, 208 -> 64, ReLU.
    pub hidden_layer: Hidden,
    /// `hidden_layer_2`, 64 -> 64, ReLU.
    pub hidden_layer_2: Hidden2,
    /// `output_layer`, 64 -> 9: one quantile value per action.
    pub output_layer: Output,
}

// The tensor table: the weight file's tensors in PyTorch's order (`crate::weights`).
crate::weights::network_weights! { IqnWeights, Iqn, [
    0 "velocity_encoder": VelocityEncoder = encoders.velocity_encoder,
    1 "goal_encoder": GoalEncoder = encoders.goal_encoder,
    2 "sensor_encoder": SensorEncoder = encoders.sensor_encoder,
    3 "cos_embedding": CosEmbedding = cos_embedding,
    4 "hidden_layer": Hidden = hidden_layer,
    5 "hidden_layer_2": Hidden2 = hidden_layer_2,
    6 "output_layer": Output = output_layer,
]}

impl IqnWeights {
    /// Every parameter zero; `const` so that a firmware can keep the weights in a `static`.
    pub const fn zeroed() -> Self {
        IqnWeights {
            encoders: Encoders::zeroed(),
            cos_embedding: Dense::zeroed(),
            hidden_layer: Dense::zeroed(),
            hidden_layer_2: Dense::zeroed(),
            output_layer: Dense::zeroed(),
        }
    }

    /// The cosine features of one (already risk-scaled) fraction `t = tau * phi`:
    /// `cos(t * float32(pi * i))`, i = 0..63, with the crate's f32 cosine
    /// ([`crate::cosine::cosf`], within 1 ulp of libm's).
    pub fn cosines(t: f32, out: &mut [f32; N_COS]) {
        for (c, &pi_i) in out.iter_mut().zip(PIS.iter()) {
            *c = crate::cosine::cosf(t * pi_i);
        }
    }

    /// The 9 quantile values at state features `features` for a block of `B` risk-scaled
    /// fractions: `ReLU(cos_embedding(cos))` times the features, then the three layers.
    /// Bit-identical to one fraction at a time; the block only keeps weights in cache.
    pub fn quantiles_block<const B: usize>(
        &self,
        features: &[f32; N_FEAT],
        t: &[f32; B],
        out: &mut [[f32; N_ACTIONS]; B],
    ) {
        let mut cosines = Lanes::<N_COS, B>::new();
        let mut h = Lanes::<N_FEAT, B>::new();
        let (mut h1, mut h2) = (Lanes::<N_HIDDEN, B>::new(), Lanes::<N_HIDDEN, B>::new());
        self.embed_block(t, &mut cosines, &mut Embedded { h: &mut h, features });
        self.head_block(&h, &mut h1, &mut h2, None, out);
    }

    /// The layers after the encoders, as the generic head both IQNs share.
    #[inline(always)]
    pub(crate) fn head(&self) -> QuantileHead<'_, N_FEAT, N_HIDDEN> {
        QuantileHead {
            cos_embedding: &self.cos_embedding,
            hidden_layer: &self.hidden_layer,
            hidden_layer_2: &self.hidden_layer_2,
            output_layer: &self.output_layer,
        }
    }

    /// `cos_embedding(cos(t[b] * float32(pi * i)))` into `out` (which applies the ReLU).
    #[inline(always)]
    fn embed_block<const B: usize>(&self, t: &[f32; B], cosines: &mut Lanes<N_COS, B>, out: &mut impl Epilogue<B>) {
        self.head().embed_block(t, cosines, out);
    }

    /// The three layers after the embedding ([`QuantileHead::head_block`]).
    #[inline(always)]
    fn head_block<const B: usize>(
        &self,
        h: &Lanes<N_FEAT, B>,
        h1: &mut Lanes<N_HIDDEN, B>,
        h2: &mut Lanes<N_HIDDEN, B>,
        active: Option<&mut ActiveInputs<N_HIDDEN>>,
        out: &mut [[f32; N_ACTIONS]; B],
    ) {
        self.head().head_block(h, h1, h2, active, out);
    }

    /// True if every parameter is finite (always so for weights from
    /// [`crate::decode_into`]): then a zero input contributes exactly nothing to a sum.
    pub fn is_finite(&self) -> bool {
        crate::weights::NetworkWeights::all_finite(self)
    }

    /// The full forward pass for K fractions: `quantiles[j]` = Z(tau_j * phi) and
    /// Q = the mean over the K quantile values (in f32, summed in fraction order).
    pub fn forward(
        &self,
        obs: &Observation,
        taus: &[f32; K],
        phi: f32,
        quantiles: &mut [[f32; N_ACTIONS]; K],
        q: &mut [f32; N_ACTIONS],
    ) {
        self.forward_with(obs, taus, phi, None, &mut IqnScratch::new(), quantiles, q);
    }

    /// [`IqnWeights::forward`], reading the embedding from `table` when it holds exactly
    /// these fractions and this phi (same bits either way: the table holds the values the
    /// embedding would compute), in caller-owned scratch space, on the scratch's kernels
    /// ([`IqnScratch::kernels`]: on x86-64 AVX-512 or AVX2 where the CPU has them; the same
    /// bits on every kernel set).
    /// The caller vouches that `table` was computed from these weights
    /// ([`IqnPlanner::with_embedding`] checks it).
    #[allow(clippy::too_many_arguments)]
    pub fn forward_with(
        &self,
        obs: &Observation,
        taus: &[f32; K],
        phi: f32,
        table: Option<&EmbeddingTable>,
        scratch: &mut IqnScratch,
        quantiles: &mut [[f32; N_ACTIONS]; K],
        q: &mut [f32; N_ACTIONS],
    ) {
        // AVX2 / AVX-512 where the CPU has them (`crate::kernels`; the same bits).
        #[cfg(target_arch = "x86_64")]
        let (quantiles, q) = {
            use avx::{IqnPass, iqn_forward};
            let skip_zeros = scratch.skip_zeros;
            let pass = IqnPass { w: self, obs, taus, phi, table, skip_zeros, quantiles, q };
            match iqn_forward(scratch.kernels(), pass) {
                None => return,
                Some(pass) => (pass.quantiles, pass.q),
            }
        };
        let mut features = [0.0f32; N_FEAT];
        self.encoders.features(obs, &mut features);
        let table = table.filter(|t| t.matches(taus, phi));
        #[cfg(target_arch = "x86_64")]
        let (Activations { cosines, h, h1, h2, active }, skip_zeros) =
            (scratch.activations.get_or_insert_with(Activations::new), scratch.skip_zeros);
        #[cfg(not(target_arch = "x86_64"))]
        let IqnScratch { cosines, h, h1, h2, active, skip_zeros } = scratch;
        let (tau_blocks, _) = taus.as_chunks::<TAU_BLOCK>();
        let (z_blocks, _) = quantiles.as_chunks_mut::<TAU_BLOCK>();
        for (block, (tau_block, z_block)) in tau_blocks.iter().zip(z_blocks.iter_mut()).enumerate() {
            match table.and_then(|t| t.rows.as_chunks::<TAU_BLOCK>().0.get(block)) {
                Some(rows) => {
                    for (b, row) in rows.iter().enumerate() {
                        for (o, (&e, &f)) in row.iter().zip(features.iter()).enumerate() {
                            h.set(o, b, e * f);
                        }
                    }
                }
                None => {
                    // The authors multiply in f32: float32(tau) * float32(phi).
                    let t: [f32; TAU_BLOCK] = core::array::from_fn(|b| tau_block.get(b).copied().unwrap_or(0.0) * phi);
                    self.embed_block(&t, cosines, &mut Embedded { h, features: &features });
                }
            }
            self.head_block(h, h1, h2, skip_zeros.then_some(&mut *active), z_block);
        }
        mean_of(quantiles, q);
    }
}

/// The IQN's layers after its encoders, for any feature width `F` and hidden width `H`:
/// the single vessel's (208, 64) and the multi-vessel one's (312, 156) run this one code.
/// `ReLU(cos_embedding(cos(t pi i)))` times the state features, then `hidden_layer`,
/// `hidden_layer_2` (both ReLU) and `output_layer`, a block of fractions at a time.
pub(crate) struct QuantileHead<'a, const F: usize, const H: usize> {
    pub(crate) cos_embedding: &'a Dense<N_COS, F>,
    pub(crate) hidden_layer: &'a Dense<F, H>,
    pub(crate) hidden_layer_2: &'a Dense<H, H>,
    pub(crate) output_layer: &'a Dense<H, N_ACTIONS>,
}

impl<const F: usize, const H: usize> QuantileHead<'_, F, H> {
    /// `cos_embedding(cos(t[b] * float32(pi * i)))` into `out` (which applies the ReLU).
    #[inline(always)]
    pub(crate) fn embed_block<const B: usize>(
        &self,
        t: &[f32; B],
        cosines: &mut Lanes<N_COS, B>,
        out: &mut impl Epilogue<B>,
    ) {
        fill_cosines(t, cosines);
        self.cos_embedding.forward_lanes(cosines, out);
    }

    /// The three layers after the embedding, on a block of embedded features. With
    /// `active` (finite weights only), the last two layers skip the inputs that the ReLU
    /// zeroed in the whole block (about 40 % and 50 % of them with the authors' weights).
    #[inline(always)]
    pub(crate) fn head_block<const B: usize>(
        &self,
        h: &Lanes<F, B>,
        h1: &mut Lanes<H, B>,
        h2: &mut Lanes<H, B>,
        active: Option<&mut ActiveInputs<H>>,
        out: &mut [[f32; N_ACTIONS]; B],
    ) {
        self.hidden_layer.forward_lanes(h, &mut ReluLanes(h1));
        match active {
            Some(active) => {
                // With the M4's assembly tile the dense pass of hidden_layer_2 is cheaper
                // than listing and skipping its zero inputs (24.6 k against 25.7 k
                // instructions per block: BENCHMARKS.md); the bits are the same either way.
                if cfg!(all(target_arch = "arm", feature = "m4-asm")) {
                    self.hidden_layer_2.forward_lanes(h1, &mut ReluLanes(h2));
                } else {
                    h1.active(active);
                    self.hidden_layer_2.forward_lanes_active(h1, active, &mut ReluLanes(h2));
                }
                h2.active(active);
                self.output_layer.forward_lanes_active(h2, active, &mut Store(out));
            }
            None => {
                self.hidden_layer_2.forward_lanes(h1, &mut ReluLanes(h2));
                self.output_layer.forward_lanes(h2, &mut Store(out));
            }
        }
    }

    /// The K quantile rows at state features `features` and network input fractions
    /// `fractions` times `phi` (the authors' f32 product), and Q = their mean (f32, summed in
    /// fraction order), on the portable kernels, in `scratch`.
    pub(crate) fn forward_features(
        &self,
        features: &[f32; F],
        fractions: &[f32; K],
        phi: f32,
        scratch: &mut HeadScratch<F, H>,
        quantiles: &mut [[f32; N_ACTIONS]; K],
        q: &mut [f32; N_ACTIONS],
    ) {
        let HeadScratch { cosines, h, h1, h2, active, skip_zeros } = scratch;
        let (tau_blocks, _) = fractions.as_chunks::<TAU_BLOCK>();
        let (z_blocks, _) = quantiles.as_chunks_mut::<TAU_BLOCK>();
        for (tau_block, z_block) in tau_blocks.iter().zip(z_blocks.iter_mut()) {
            let t: [f32; TAU_BLOCK] = core::array::from_fn(|b| tau_block.get(b).copied().unwrap_or(0.0) * phi);
            self.embed_block(&t, cosines, &mut Embedded { h, features });
            self.head_block(h, h1, h2, skip_zeros.then_some(&mut *active), z_block);
        }
        mean_of(quantiles, q);
    }
}

/// Q = the mean of the K quantile rows (f32, summed in fraction order, then / K).
#[inline(always)]
pub(crate) fn mean_of(quantiles: &[[f32; N_ACTIONS]; K], q: &mut [f32; N_ACTIONS]) {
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

/// The activations of an IQN head of feature width `F` and hidden width `H`, one block of
/// [`TAU_BLOCK`] fractions at a time (the multi-vessel IQN's:
/// [`crate::multi::MultiIqnScratch`]).
#[derive(Clone)]
pub struct HeadScratch<const F: usize, const H: usize> {
    cosines: Lanes<N_COS, TAU_BLOCK>,
    h: Lanes<F, TAU_BLOCK>,
    h1: Lanes<H, TAU_BLOCK>,
    h2: Lanes<H, TAU_BLOCK>,
    active: ActiveInputs<H>,
    /// Skip the inputs the ReLU zeroed: set only for weights known to be finite.
    pub(crate) skip_zeros: bool,
}

impl<const F: usize, const H: usize> core::fmt::Debug for HeadScratch<F, H> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("HeadScratch { .. }")
    }
}

impl<const F: usize, const H: usize> HeadScratch<F, H> {
    /// Zeroed activations; `skip_zeros` only for finite weights.
    pub(crate) const fn new(skip_zeros: bool) -> Self {
        HeadScratch {
            cosines: Lanes::new(),
            h: Lanes::new(),
            h1: Lanes::new(),
            h2: Lanes::new(),
            active: ActiveInputs::new(),
            skip_zeros,
        }
    }
}

/// The activations of one block of [`TAU_BLOCK`] fractions between the layers, in the
/// kernels' layout ([`Lanes`]): about 6.4 KB on the Cortex-M4, 26 KB on x86-64 with SSE2
/// only (inputs repeated 4 times there), 6.4 KB with AVX. Every value is written before it
/// is read, so a scratch can be reused without zeroing it again.
///
/// On x86-64 the baseline pass's activations are zeroed at its first use only: the
/// run-time selected kernels keep their own on the stack, and a planner's scratch (one per
/// decision) then costs no 26 KB memset.
#[derive(Clone)]
pub struct IqnScratch {
    #[cfg(target_arch = "x86_64")]
    activations: Option<Activations>,
    // Elsewhere the fields as they always were (the Cortex-M4's code is unchanged).
    #[cfg(not(target_arch = "x86_64"))]
    cosines: Lanes<N_COS, TAU_BLOCK>,
    #[cfg(not(target_arch = "x86_64"))]
    h: Lanes<N_FEAT, TAU_BLOCK>,
    #[cfg(not(target_arch = "x86_64"))]
    h1: Lanes<N_HIDDEN, TAU_BLOCK>,
    #[cfg(not(target_arch = "x86_64"))]
    h2: Lanes<N_HIDDEN, TAU_BLOCK>,
    #[cfg(not(target_arch = "x86_64"))]
    active: ActiveInputs<N_HIDDEN>,
    /// Skip the inputs the ReLU zeroed: set only for weights known to be finite.
    skip_zeros: bool,
    /// The kernels of this scratch's passes; `None`: `kernels::active()`.
    #[cfg(target_arch = "x86_64")]
    kernels: Option<Kernels>,
}

/// The baseline pass's activations on x86-64.
#[cfg(target_arch = "x86_64")]
#[derive(Clone)]
struct Activations {
    cosines: Lanes<N_COS, TAU_BLOCK>,
    h: Lanes<N_FEAT, TAU_BLOCK>,
    h1: Lanes<N_HIDDEN, TAU_BLOCK>,
    h2: Lanes<N_HIDDEN, TAU_BLOCK>,
    active: ActiveInputs<N_HIDDEN>,
}

#[cfg(target_arch = "x86_64")]
impl Activations {
    const fn new() -> Self {
        Activations {
            cosines: Lanes::new(),
            h: Lanes::new(),
            h1: Lanes::new(),
            h2: Lanes::new(),
            active: ActiveInputs::new(),
        }
    }
}

impl Default for IqnScratch {
    fn default() -> Self {
        Self::new()
    }
}

impl IqnScratch {
    /// Zeroed scratch space, for weights that may hold infinities (every sum reads every
    /// input, as [`IqnWeights::forward`] does).
    pub const fn new() -> Self {
        IqnScratch {
            #[cfg(target_arch = "x86_64")]
            activations: None,
            #[cfg(not(target_arch = "x86_64"))]
            cosines: Lanes::new(),
            #[cfg(not(target_arch = "x86_64"))]
            h: Lanes::new(),
            #[cfg(not(target_arch = "x86_64"))]
            h1: Lanes::new(),
            #[cfg(not(target_arch = "x86_64"))]
            h2: Lanes::new(),
            #[cfg(not(target_arch = "x86_64"))]
            active: ActiveInputs::new(),
            skip_zeros: false,
            #[cfg(target_arch = "x86_64")]
            kernels: None,
        }
    }

    /// The same scratch, whose forward passes run on `kernels` instead of the process-wide
    /// choice ([`crate::kernels::active`]); refused if the CPU lacks them.
    pub fn with_kernels(self, kernels: Kernels) -> Result<Self, KernelsUnavailable> {
        let checked = kernels.checked()?;
        #[cfg(target_arch = "x86_64")]
        let scratch = IqnScratch { kernels: Some(checked), ..self };
        #[cfg(not(target_arch = "x86_64"))]
        let (scratch, _) = (self, checked);
        Ok(scratch)
    }

    /// The kernels this scratch's forward passes run on.
    pub fn kernels(&self) -> Kernels {
        #[cfg(target_arch = "x86_64")]
        return self.kernels.unwrap_or_else(crate::kernels::active);
        #[cfg(not(target_arch = "x86_64"))]
        return Kernels::Baseline;
    }

    /// Scratch space for `weights`: the layers after the ReLUs skip the inputs that are
    /// zero in a whole block when every weight is finite (then bit-identical; checked here).
    pub fn for_weights(weights: &IqnWeights) -> Self {
        IqnScratch { skip_zeros: weights.is_finite(), ..Self::new() }
    }
}

/// Epilogue of the cosine embedding: `ReLU(e) * features`, as the hidden layer's input.
struct Embedded<'a, const F: usize, const B: usize> {
    h: &'a mut Lanes<F, B>,
    features: &'a [f32; F],
}

impl<const F: usize, const B: usize> Epilogue<B> for Embedded<'_, F, B> {
    #[inline(always)]
    fn tile<const T: usize>(&mut self, o0: usize, values: &[[f32; T]; B]) {
        let Some(f) = self.features.get(o0..).and_then(|f| f.first_chunk::<T>()) else { return };
        let mut v = *values;
        v.iter_mut().for_each(|row| relu_times(row, Some(f)));
        self.h.set_tile(o0, &v);
    }
}

/// Epilogue of the cosine embedding into table rows: `ReLU(e)`.
struct TableRows<'a, const B: usize>(&'a mut [[f32; N_FEAT]; B]);

impl<const B: usize> Epilogue<B> for TableRows<'_, B> {
    #[inline(always)]
    fn tile<const T: usize>(&mut self, o0: usize, values: &[[f32; T]; B]) {
        for (row, vb) in self.0.iter_mut().zip(values.iter()) {
            if let Some(dst) = row.get_mut(o0..).and_then(|r| r.first_chunk_mut::<T>()) {
                *dst = *vb;
                relu_times(dst, None);
            }
        }
    }
}

/// Epilogue that compares `ReLU(e)` with table rows, bit for bit.
struct SameRows<'a, const B: usize> {
    rows: &'a [[f32; N_FEAT]; B],
    same: bool,
}

impl<const B: usize> Epilogue<B> for SameRows<'_, B> {
    #[inline(always)]
    fn tile<const T: usize>(&mut self, o0: usize, values: &[[f32; T]; B]) {
        for (row, vb) in self.rows.iter().zip(values.iter()) {
            let mut v = *vb;
            relu_times(&mut v, None);
            match row.get(o0..).and_then(|r| r.first_chunk::<T>()) {
                // One OR of XORs, no compare per value.
                Some(stored) => {
                    let diff = stored.iter().zip(v.iter()).fold(0u32, |d, (s, e)| d | (s.to_bits() ^ e.to_bits()));
                    self.same &= diff == 0;
                }
                None => self.same = false,
            }
        }
    }
}

impl core::fmt::Debug for IqnScratch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("IqnScratch { .. }")
    }
}

/// Fractions pushed through the layers together (K is a multiple of it).
pub const TAU_BLOCK: usize = 4;
const _: () = assert!(K.is_multiple_of(TAU_BLOCK));

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameter_count() {
        use crate::weights::NetworkWeights;
        assert_eq!(IqnWeights::PARAMS, 35_785);
    }

    #[test]
    fn tau_sets() {
        assert_eq!(PAPER_TAUS[0], 0.05f32);
        assert_eq!(PAPER_TAUS[31], (0.05f64 + 31.0 * 0.03) as f32);
        assert!((PAPER_TAUS[31] - 0.98).abs() < 1e-6);
        assert_eq!(GRID_TAUS[0], 0.015625);
        assert_eq!(GRID_TAUS[31], 0.984375);
        assert_eq!(PIS[0], 0.0);
        assert_eq!(PIS[1], core::f32::consts::PI);
    }

    #[test]
    fn adaptive_phi_rules() {
        let mut obs = Observation::ZERO;
        assert_eq!(adaptive_phi(&obs), 1.0);
        obs.sonar[2] = [3.0, 4.0];
        assert_eq!(adaptive_phi(&obs), 0.5);
        obs.sonar[5] = [0.0009, 0.0];
        assert_eq!(adaptive_phi(&obs), 0.5, "a point inside the null box is ignored");
        obs.sonar[6] = [9.0, 6.0];
        assert_eq!(adaptive_phi(&obs), 0.5);
        obs.sonar[2] = [0.0; 2];
        assert_eq!(adaptive_phi(&obs), 1.0, "nearest at sqrt(117) > 10 m");
        obs.sonar[7] = [0.0, 0.001];
        assert_eq!(adaptive_phi(&obs), (f64::from(0.001f32) / 10.0) as f32);
    }

    #[test]
    fn config_is_validated() {
        let w = IqnWeights::zeroed();
        assert_eq!(IqnPlanner::new(&w, Risk::Fixed(0.0), TauSource::Grid).err(), Some(ConfigError::PhiOutOfRange));
        assert_eq!(IqnPlanner::new(&w, Risk::Fixed(f32::NAN), TauSource::Grid).err(), Some(ConfigError::PhiOutOfRange));
        assert!(IqnPlanner::new(&w, Risk::Fixed(1.0), TauSource::Grid).is_ok());
        let mut taus = GRID_TAUS;
        taus[3] = 1.5;
        assert_eq!(
            IqnPlanner::new(&w, Risk::Adaptive, TauSource::Custom(taus)).err(),
            Some(ConfigError::TauOutOfRange)
        );
    }
}

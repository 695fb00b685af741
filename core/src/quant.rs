//! A quantised IQN path (feature `quant`): the three big layers (`cos_embedding`,
//! `hidden_layer`, `hidden_layer_2`, 97 % of the multiply-adds) in integers.
//!
//! - Weights: 12-bit integers (|q| <= [`Q_MAX`] = 2047) with one f32 scale per output
//!   channel, `scale[o] = max_i |w[o][i]| / 2047`, stored as `i16`.
//! - Activations: each layer's input vector (one per fraction) quantised on the fly to the
//!   same 12-bit range with one scale per vector, `max_i |x[i]| / 2047`.
//! - Products summed exactly in `i32` (|sum| <= 2047 x 2047 x 208 < 2^30), then
//!   `y[o] = sum as f32 * (x_scale * scale[o]) + bias[o]`.
//!
//! Encoders, cosines and the output layer stay f32 as in [`crate::IqnPlanner`]. The integer
//! sums are exact and the f32 steps are IEEE operations in a fixed order, so the host and
//! the Cortex-M4 compute the same bits. The answers are not those of the f32 network: on the
//! authors' golden observations max |dQ| is about 0.25 (Q values up to about 110) and every
//! greedy action agrees; BENCHMARKS.md and RESULTS.md have its instruction count and its
//! success rate on the paper's protocol. 12 bits rather than 16 so that the `i32` sums cannot
//! overflow (the M4's `SMLAD` accumulates in 32 bits).

use crate::action::N_ACTIONS;
use crate::dense::{Dense, relu};
use crate::iqn::{
    ConfigError, Encoders, IqnWeights, K, N_COS, N_FEAT, N_HIDDEN, Risk, TauSource, check_config, draw_taus,
    finish_decision, reported_phi,
};
use crate::observation::Observation;
use crate::planner::{Decision, Fallback, Planner};

/// The largest magnitude of a quantised weight or activation.
pub const Q_MAX: i32 = 2047;

/// Rounds half away from zero and converts (saturating; NaN gives 0, but inputs are finite).
#[inline(always)]
fn round_to_i16(v: f32) -> i16 {
    (v + 0.5f32.copysign(v)) as i16
}

/// 8-byte aligned storage (the M4 kernel's `LDRD` loads need word alignment).
#[derive(Clone, Debug, PartialEq)]
#[repr(C, align(8))]
pub struct Aligned<T>(pub T);

/// A dense layer with 12-bit weights and per-output scales: `y = W x + b` approximately.
/// `IN` and `OUT` must be multiples of 4 (a compile-time check).
///
/// The weights of each group of 4 outputs (`w[4 t .. 4 t + 4]`, 4 `IN` values) are stored
/// interleaved by blocks of 4 inputs: weight (o = 4 t + k, i = 4 j + m) at flat index
/// `16 j + 4 k + m` of the group, so that the kernel reads 16 consecutive values per 4
/// inputs ([`QDense::weight`] reads one).
#[derive(Clone, Debug, PartialEq)]
pub struct QDense<const IN: usize, const OUT: usize> {
    /// The quantised weights (|w| <= [`Q_MAX`]) in the interleaved layout above.
    pub w: Aligned<[[i16; IN]; OUT]>,
    /// Per output: the f32 value of one weight step.
    pub scale: [f32; OUT],
    /// Bias, f32.
    pub bias: [f32; OUT],
}

impl<const IN: usize, const OUT: usize> QDense<IN, OUT> {
    const SHAPE: () = assert!(IN.is_multiple_of(4) && OUT.is_multiple_of(4) && IN > 0, "QDense needs multiples of 4");

    /// All zero.
    pub const fn zeroed() -> Self {
        let () = Self::SHAPE;
        QDense { w: Aligned([[0; IN]; OUT]), scale: [0.0; OUT], bias: [0.0; OUT] }
    }

    /// The position of weight (o, i) in the interleaved layout: (group row, column).
    fn slot(o: usize, i: usize) -> (usize, usize) {
        let flat = 16 * (i / 4) + 4 * (o % 4) + i % 4;
        (4 * (o / 4) + flat / IN, flat % IN)
    }

    /// The quantised weight of output `o`, input `i` (0 outside the shape).
    pub fn weight(&self, o: usize, i: usize) -> i16 {
        let (r, c) = Self::slot(o, i);
        self.w.0.get(r).and_then(|row| row.get(c)).copied().unwrap_or(0)
    }

    /// Quantises `layer` (finite weights; a non-finite weight gives a non-finite scale, so
    /// non-finite outputs, which the planner answers with the safe action).
    pub fn quantize_from(&mut self, layer: &Dense<IN, OUT>) {
        for (o, scale) in self.scale.iter_mut().enumerate() {
            let mut max = 0.0f32;
            for i in 0..IN {
                let a = layer.weight_at(o, i).abs();
                if a > max || a.is_nan() {
                    max = a;
                }
            }
            *scale = if max > 0.0 { max / Q_MAX as f32 } else { 1.0 };
            let inv = if max > 0.0 { Q_MAX as f32 / max } else { 0.0 };
            for i in 0..IN {
                let (r, c) = Self::slot(o, i);
                if let Some(q) = self.w.0.get_mut(r).and_then(|row| row.get_mut(c)) {
                    *q = round_to_i16(layer.weight_at(o, i) * inv);
                }
            }
        }
        self.bias = layer.bias;
    }

    /// `out ~= W x + b`. Returns false (and leaves `out` unspecified) if `x` is not finite.
    #[inline(never)]
    pub fn forward(&self, x: &[f32; IN], out: &mut [f32; OUT]) -> bool {
        let mut max = 0.0f32;
        for &v in x {
            let a = v.abs();
            if a > max || a.is_nan() {
                max = a;
            }
        }
        if !max.is_finite() {
            return false;
        }
        if max == 0.0 {
            *out = self.bias;
            return true;
        }
        let x_scale = max / Q_MAX as f32;
        let inv = Q_MAX as f32 / max;
        let mut xq = Aligned([0i16; IN]);
        for (q, &v) in xq.0.iter_mut().zip(x.iter()) {
            *q = round_to_i16(v * inv);
        }
        let (groups, _) = self.w.0.as_chunks::<4>();
        let (outs4, _) = out.as_chunks_mut::<4>();
        let (scales4, _) = self.scale.as_chunks::<4>();
        let (bias4, _) = self.bias.as_chunks::<4>();
        for (((group, outs), scales), biases) in groups.iter().zip(outs4.iter_mut()).zip(scales4).zip(bias4) {
            let acc = dot4(&xq.0, group.as_flattened());
            for (((o, a), &s), &b) in outs.iter_mut().zip(acc).zip(scales).zip(biases) {
                *o = a as f32 * (x_scale * s) + b;
            }
        }
        true
    }
}

/// The exact integer dot products of `x` with the 4 weight rows of one group (interleaved
/// layout, [`QDense`]): `acc[k] = sum_i x[i] * w(k, i)`.
#[inline(always)]
fn dot4(x: &[i16], group: &[i16]) -> [i32; 4] {
    #[cfg(all(target_arch = "arm", feature = "m4-asm"))]
    {
        crate::m4::dot4_i16(x, group)
    }
    #[cfg(not(all(target_arch = "arm", feature = "m4-asm")))]
    {
        let mut acc = [0i32; 4];
        let (xs, _) = x.as_chunks::<4>();
        let (ws, _) = group.as_chunks::<16>();
        for (x4, w16) in xs.iter().zip(ws) {
            let (rows, _) = w16.as_chunks::<4>();
            for (a, w4) in acc.iter_mut().zip(rows) {
                for (&xm, &wm) in x4.iter().zip(w4) {
                    *a += i32::from(xm) * i32::from(wm);
                }
            }
        }
        acc
    }
}

/// The IQN weights with the three big layers quantised ([`QDense`]); about 61 KB of `i16`.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantIqnWeights {
    /// Observation encoders (f32, as in [`IqnWeights`]).
    pub encoders: Encoders,
    /// `cos_embedding`, 64 -> 208, quantised.
    pub cos_embedding: QDense<N_COS, N_FEAT>,
    /// `hidden_layer`, 208 -> 64, quantised.
    pub hidden_layer: QDense<N_FEAT, N_HIDDEN>,
    /// `hidden_layer_2`, 64 -> 64, quantised.
    pub hidden_layer_2: QDense<N_HIDDEN, N_HIDDEN>,
    /// `output_layer`, 64 -> 9, f32.
    pub output_layer: Dense<N_HIDDEN, N_ACTIONS>,
}

impl QuantIqnWeights {
    /// All zero.
    pub const fn zeroed() -> Self {
        QuantIqnWeights {
            encoders: Encoders::zeroed(),
            cos_embedding: QDense::zeroed(),
            hidden_layer: QDense::zeroed(),
            hidden_layer_2: QDense::zeroed(),
            output_layer: Dense::zeroed(),
        }
    }

    /// Quantises `weights` into `self` (no allocation: `self` may be a static or a box).
    pub fn quantize_from(&mut self, weights: &IqnWeights) {
        self.encoders = weights.encoders.clone();
        self.cos_embedding.quantize_from(&weights.cos_embedding);
        self.hidden_layer.quantize_from(&weights.hidden_layer);
        self.hidden_layer_2.quantize_from(&weights.hidden_layer_2);
        self.output_layer = weights.output_layer.clone();
    }

    /// The 9 quantile values of one risk-scaled fraction `t`. False if a value went
    /// non-finite.
    fn quantile(&self, features: &[f32; N_FEAT], t: f32, z: &mut [f32; N_ACTIONS]) -> bool {
        let mut c = [0.0f32; N_COS];
        IqnWeights::cosines(t, &mut c);
        let mut h = [0.0f32; N_FEAT];
        let mut ok = self.cos_embedding.forward(&c, &mut h);
        for (v, &f) in h.iter_mut().zip(features.iter()) {
            *v = relu(*v) * f;
        }
        let mut h1 = [0.0f32; N_HIDDEN];
        ok &= self.hidden_layer.forward(&h, &mut h1);
        h1.iter_mut().for_each(|v| *v = relu(*v));
        let mut h2 = [0.0f32; N_HIDDEN];
        ok &= self.hidden_layer_2.forward(&h1, &mut h2);
        h2.iter_mut().for_each(|v| *v = relu(*v));
        self.output_layer.forward(&h2, z);
        ok
    }
}

/// [`crate::IqnPlanner`] on [`QuantIqnWeights`]: the same risk rules, fractions, Q = mean of
/// the quantiles, first maximum, and the same fallbacks.
#[derive(Clone, Debug)]
pub struct QuantIqnPlanner<'w> {
    weights: &'w QuantIqnWeights,
    risk: Risk,
    tau_source: TauSource,
    taus: [f32; K],
    quantiles: [[f32; N_ACTIONS]; K],
}

impl<'w> QuantIqnPlanner<'w> {
    /// A planner over `weights`; the same checks as [`crate::IqnPlanner::new`].
    pub fn new(weights: &'w QuantIqnWeights, risk: Risk, tau_source: TauSource) -> Result<Self, ConfigError> {
        check_config(risk, &tau_source)?;
        Ok(QuantIqnPlanner { weights, risk, tau_source, taus: [0.0; K], quantiles: [[0.0; N_ACTIONS]; K] })
    }

    /// The quantile values of the last decision.
    pub fn quantiles(&self) -> &[[f32; N_ACTIONS]; K] {
        &self.quantiles
    }
}

impl Planner for QuantIqnPlanner<'_> {
    fn decide(&mut self, obs: &Observation) -> Decision {
        self.taus = draw_taus(&mut self.tau_source);
        if !obs.is_finite() {
            self.quantiles = [[0.0; N_ACTIONS]; K];
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        let eta = self.risk.level(obs);
        let mut fractions = [0.0f32; K];
        let phi = self.risk.network_input(eta, &self.taus, &mut fractions);
        let mut features = [0.0f32; N_FEAT];
        self.weights.encoders.features(obs, &mut features);
        let mut ok = true;
        for (z, &tau) in self.quantiles.iter_mut().zip(fractions.iter()) {
            ok &= self.weights.quantile(&features, tau * phi, z);
        }
        let mut q = [0.0f32; N_ACTIONS];
        for z in self.quantiles.iter() {
            for (qa, za) in q.iter_mut().zip(z.iter()) {
                *qa += *za;
            }
        }
        for qa in q.iter_mut() {
            *qa /= K as f32;
        }
        finish_decision(&mut self.quantiles, &q, reported_phi(self.risk, phi), ok)
    }
}

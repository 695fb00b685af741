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
    ConfigError, Encoders, IqnWeights, K, N_COS, N_FEAT, N_HIDDEN, Risk, TauSource, adaptive_phi, check_config,
    draw_taus, finish_decision,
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

/// A dense layer with 12-bit weights and per-output scales: `y = W x + b` approximately.
#[derive(Clone, Debug, PartialEq)]
pub struct QDense<const IN: usize, const OUT: usize> {
    /// `w[o][i]`, |w| <= [`Q_MAX`].
    pub w: [[i16; IN]; OUT],
    /// Per output: the f32 value of one weight step.
    pub scale: [f32; OUT],
    /// Bias, f32.
    pub bias: [f32; OUT],
}

impl<const IN: usize, const OUT: usize> QDense<IN, OUT> {
    /// All zero.
    pub const fn zeroed() -> Self {
        QDense { w: [[0; IN]; OUT], scale: [0.0; OUT], bias: [0.0; OUT] }
    }

    /// Quantises `layer` (finite weights; a non-finite weight gives a non-finite scale, so
    /// non-finite outputs, which the planner answers with the safe action).
    pub fn quantize_from(&mut self, layer: &Dense<IN, OUT>) {
        for (o, (row, scale)) in self.w.iter_mut().zip(self.scale.iter_mut()).enumerate() {
            let mut max = 0.0f32;
            for i in 0..IN {
                let a = layer.weight_at(o, i).abs();
                if a > max || a.is_nan() {
                    max = a;
                }
            }
            *scale = if max > 0.0 { max / Q_MAX as f32 } else { 1.0 };
            let inv = if max > 0.0 { Q_MAX as f32 / max } else { 0.0 };
            for (i, q) in row.iter_mut().enumerate() {
                *q = round_to_i16(layer.weight_at(o, i) * inv);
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
        let mut xq = [0i16; IN];
        for (q, &v) in xq.iter_mut().zip(x.iter()) {
            *q = round_to_i16(v * inv);
        }
        let (rows4, rows_rest) = self.w.as_chunks::<4>();
        let (outs4, outs_rest) = out.as_chunks_mut::<4>();
        let (scales4, scales_rest) = self.scale.as_chunks::<4>();
        let (bias4, bias_rest) = self.bias.as_chunks::<4>();
        for (((rows, outs), scales), biases) in rows4.iter().zip(outs4.iter_mut()).zip(scales4).zip(bias4) {
            let acc = dot4(&xq, rows);
            for (((o, a), &s), &b) in outs.iter_mut().zip(acc).zip(scales).zip(biases) {
                *o = a as f32 * (x_scale * s) + b;
            }
        }
        for (((row, o), &s), &b) in rows_rest.iter().zip(outs_rest.iter_mut()).zip(scales_rest).zip(bias_rest) {
            let acc = dot4(&xq, &[*row, *row, *row, *row]);
            *o = acc[0] as f32 * (x_scale * s) + b;
        }
        true
    }
}

/// The exact integer dot products of `x` with 4 weight rows, two inputs at a time (the
/// pattern the Cortex-M4's `SMLAD` computes).
#[inline(always)]
fn dot4<const IN: usize>(x: &[i16; IN], rows: &[[i16; IN]; 4]) -> [i32; 4] {
    let mut acc = [0i32; 4];
    let (xp, xr) = x.as_chunks::<2>();
    let [r0, r1, r2, r3] = rows;
    let (p0, _) = r0.as_chunks::<2>();
    let (p1, _) = r1.as_chunks::<2>();
    let (p2, _) = r2.as_chunks::<2>();
    let (p3, _) = r3.as_chunks::<2>();
    for ((((x2, w0), w1), w2), w3) in xp.iter().zip(p0).zip(p1).zip(p2).zip(p3) {
        let (a, b) = (i32::from(x2[0]), i32::from(x2[1]));
        acc[0] += a * i32::from(w0[0]) + b * i32::from(w0[1]);
        acc[1] += a * i32::from(w1[0]) + b * i32::from(w1[1]);
        acc[2] += a * i32::from(w2[0]) + b * i32::from(w2[1]);
        acc[3] += a * i32::from(w3[0]) + b * i32::from(w3[1]);
    }
    if let Some(&last) = xr.first() {
        let a = i32::from(last);
        for (acc_k, row) in acc.iter_mut().zip(rows.iter()) {
            *acc_k += a * row.last().map_or(0, |&w| i32::from(w));
        }
    }
    acc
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
        let phi = match self.risk {
            Risk::Fixed(phi) => phi,
            Risk::Adaptive => adaptive_phi(obs),
        };
        let mut features = [0.0f32; N_FEAT];
        self.weights.encoders.features(obs, &mut features);
        let mut ok = true;
        for (z, &tau) in self.quantiles.iter_mut().zip(self.taus.iter()) {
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
        finish_decision(&mut self.quantiles, &q, phi, ok)
    }
}

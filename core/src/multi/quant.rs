//! The int16 path of the multi-vessel IQN (feature `quant`): the single vessel's integer
//! cosines, 13-bit weights and per-decision activation scales ([`crate::quant`], the same
//! code, generic in its widths) over the multi-vessel network's three big layers, which
//! hold 96 % of a decision's multiply-adds. The kernel needs inputs in multiples of 16, so
//! the widths are padded with zeros: 312 features to [`N_QFEAT`] = 320 and 156 hidden units
//! to [`N_QHIDDEN`] = 160 (padded features and units are 0 in every decision; 4 % more
//! multiply-adds). The encoders and the output layer stay f32, as in
//! [`super::MultiIqnPlanner`].

use super::{DecisionState, MultiEncoders, MultiIqnWeights, MultiObservation, N_MULTI_FEAT};
use crate::action::N_ACTIONS;
use crate::iqn::{ConfigError, K, N_COS, Risk, TauSource, check_config};
use crate::planner::{Decision, Planner};
use crate::quant::{BOUND_GROUP, QLayer, QuantCore, QuantHeadOf, quantize_padded};

/// The features padded to the kernel's multiple of 16.
pub const N_QFEAT: usize = 320;
/// The hidden units padded to the kernel's multiple of 16.
pub const N_QHIDDEN: usize = 160;
const N_QGROUPS: usize = N_QFEAT / BOUND_GROUP;
const _: () = assert!(N_QFEAT >= N_MULTI_FEAT && N_QHIDDEN >= super::N_MULTI_HIDDEN);

/// The multi-vessel int16 head.
pub type MultiQuantHead = QuantHeadOf<N_QFEAT, N_QHIDDEN, N_QGROUPS>;

/// The multi-vessel IQN with its three big layers quantised (about 210 KB: a host boxes it;
/// a board keeps it in flash).
#[derive(Clone, Debug, PartialEq)]
pub struct MultiQuantIqnWeights {
    /// `cos_embedding`, 64 -> 312 (padded to 320).
    pub cos_embedding: QLayer<N_COS, N_QFEAT>,
    /// `hidden_layer`, 312 -> 156 (padded to 320 -> 160).
    pub hidden_layer: QLayer<N_QFEAT, N_QHIDDEN>,
    /// The rest.
    pub head: MultiQuantHead,
}

impl MultiQuantIqnWeights {
    /// All zero.
    pub const fn zeroed() -> Self {
        MultiQuantIqnWeights {
            cos_embedding: QLayer::zeroed(),
            hidden_layer: QLayer::zeroed(),
            head: MultiQuantHead::zeroed(),
        }
    }

    /// Quantises `weights` into `self` (no allocation).
    pub fn quantize_from(&mut self, weights: &MultiIqnWeights) {
        let layers = (&weights.cos_embedding, &weights.hidden_layer, &weights.hidden_layer_2, &weights.output_layer);
        quantize_padded(layers, &mut self.cos_embedding, &mut self.hidden_layer, &mut self.head);
    }

    /// The network: these parts with the f32 encoders of `weights` (the network `self` was
    /// quantised from).
    pub fn net<'w>(&'w self, weights: &'w MultiIqnWeights) -> MultiQuantNet<'w> {
        MultiQuantNet {
            encoders: &weights.encoders,
            core: QuantCore { cos_embedding: &self.cos_embedding, hidden_layer: &self.hidden_layer, head: &self.head },
        }
    }
}

/// The multi-vessel int16 network as the planner reads it.
#[derive(Clone, Copy, Debug)]
pub struct MultiQuantNet<'w> {
    /// The f32 encoders.
    pub encoders: &'w MultiEncoders,
    /// The quantised layers.
    pub core: QuantCore<'w, N_QFEAT, N_QHIDDEN, N_QGROUPS>,
}

impl MultiQuantNet<'_> {
    /// The quantiles of `K` fractions at `phi` and their mean; false if a value went
    /// non-finite (the outputs are then unspecified).
    pub fn forward(
        &self,
        obs: &MultiObservation,
        taus: &[f32; K],
        phi: f32,
        quantiles: &mut [[f32; N_ACTIONS]; K],
        q: &mut [f32; N_ACTIONS],
    ) -> bool {
        let mut features = [0.0f32; N_MULTI_FEAT];
        self.encoders.features(obs, &mut features);
        let mut padded = [0.0f32; N_QFEAT];
        for (p, f) in padded.iter_mut().zip(features.iter()) {
            *p = *f;
        }
        self.core.forward_features(&padded, taus, phi, None, quantiles, q)
    }
}

/// [`super::MultiIqnPlanner`] on the int16 network: the same risk rule, fractions, Q = mean
/// of the quantiles, first maximum, and fallbacks.
#[derive(Clone, Debug)]
pub struct MultiQuantIqnPlanner<'w> {
    net: MultiQuantNet<'w>,
    risk: Risk,
    tau_source: TauSource,
    taus: [f32; K],
    level: f32,
    quantiles: [[f32; N_ACTIONS]; K],
}

impl<'w> MultiQuantIqnPlanner<'w> {
    /// A planner over `net`; the same checks as [`crate::IqnPlanner::new`].
    pub fn new(net: MultiQuantNet<'w>, risk: Risk, tau_source: TauSource) -> Result<Self, ConfigError> {
        check_config(risk, &tau_source)?;
        Ok(MultiQuantIqnPlanner {
            net,
            risk,
            tau_source,
            taus: [0.0; K],
            level: risk.open_water_level(),
            quantiles: [[0.0; N_ACTIONS]; K],
        })
    }

    /// The quantile values of the last decision.
    pub fn quantiles(&self) -> &[[f32; N_ACTIONS]; K] {
        &self.quantiles
    }

    /// The risk parameter of the last decision.
    pub fn level(&self) -> f32 {
        self.level
    }
}

impl Planner<MultiObservation> for MultiQuantIqnPlanner<'_> {
    fn decide(&mut self, obs: &MultiObservation) -> Decision {
        let net = self.net;
        let mut state = DecisionState {
            risk: self.risk,
            tau_source: &mut self.tau_source,
            taus: &mut self.taus,
            level: &mut self.level,
            quantiles: &mut self.quantiles,
        };
        state.decide(obs, |fractions, phi, quantiles, q| net.forward(obs, fractions, phi, quantiles, q))
    }
}

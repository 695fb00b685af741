//! The DQN network (the authors' Stable-Baselines3 `ObsEncoderPolicy`) and its planner.

use crate::action::{N_ACTIONS, argmax_first};
use crate::dense::{Dense, relu_in_place};
use crate::iqn::{Encoders, N_FEAT, N_HIDDEN};
use crate::observation::Observation;
use crate::planner::{Decision, Fallback, Planner};

/// The DQN's parameters in SB3's tensor order: the feature extractor
/// (encoders -> 208 -> ReLU 64 -> ReLU 64 -> 9, no activation), then SB3's default Q head
/// (ReLU 9 -> 64 -> ReLU 64 -> 9).
#[derive(Clone, Debug, PartialEq)]
pub struct DqnWeights {
    /// `q_net.features_extractor.{velocity,goal,sensor}_encoder`.
    pub encoders: Encoders,
    /// `q_net.features_extractor.hidden_layer`, 208 -> 64, ReLU.
    pub hidden_layer: crate::iqn::Hidden,
    /// `q_net.features_extractor.hidden_layer_2`, 64 -> 64, ReLU.
    pub hidden_layer_2: crate::iqn::Hidden2,
    /// `q_net.features_extractor.output_layer`, 64 -> 9, no activation.
    pub output_layer: crate::iqn::Output,
    /// `q_net.q_net.0`, 9 -> 64, ReLU.
    pub head_0: crate::iqn::Head0,
    /// `q_net.q_net.2`, 64 -> 64, ReLU.
    pub head_2: crate::iqn::Hidden2,
    /// `q_net.q_net.4`, 64 -> 9: the Q values.
    pub head_4: crate::iqn::Output,
}

impl DqnWeights {
    /// Every parameter zero; `const` so that the weights can live in a `static`.
    pub const fn zeroed() -> Self {
        DqnWeights {
            encoders: Encoders::zeroed(),
            hidden_layer: Dense::zeroed(),
            hidden_layer_2: Dense::zeroed(),
            output_layer: Dense::zeroed(),
            head_0: Dense::zeroed(),
            head_2: Dense::zeroed(),
            head_4: Dense::zeroed(),
        }
    }

    /// The 9 Q values of one observation.
    pub fn forward(&self, obs: &Observation, q: &mut [f32; N_ACTIONS]) {
        // Compensated f32 sums throughout: see `Dense::forward_compensated` for why.
        let mut features = [0.0f32; N_FEAT];
        self.encoders.features_compensated(obs, &mut features);
        let mut h1 = [0.0f32; N_HIDDEN];
        let mut h2 = [0.0f32; N_HIDDEN];
        let mut extracted = [0.0f32; N_ACTIONS];
        self.hidden_layer.forward_compensated(&features, &mut h1);
        relu_in_place(&mut h1);
        self.hidden_layer_2.forward_compensated(&h1, &mut h2);
        relu_in_place(&mut h2);
        self.output_layer.forward_compensated(&h2, &mut extracted);
        self.head_0.forward_compensated(&extracted, &mut h1);
        relu_in_place(&mut h1);
        self.head_2.forward_compensated(&h1, &mut h2);
        relu_in_place(&mut h2);
        self.head_4.forward_compensated(&h2, q);
    }
}

/// Greedy DQN: action = argmax Q (first maximum wins). Non-finite input or output gives
/// [`crate::Action::SAFE`] with the reason.
#[derive(Clone, Debug)]
pub struct DqnPlanner<'w> {
    weights: &'w DqnWeights,
}

impl<'w> DqnPlanner<'w> {
    /// A planner over these weights.
    pub const fn new(weights: &'w DqnWeights) -> Self {
        DqnPlanner { weights }
    }
}

impl Planner for DqnPlanner<'_> {
    fn decide(&mut self, obs: &Observation) -> Decision {
        if !obs.is_finite() {
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        let mut q = [0.0f32; N_ACTIONS];
        self.weights.forward(obs, &mut q);
        match argmax_first(&q) {
            Some(action) if q.iter().all(|v| v.is_finite()) => {
                Decision { action, q_values: Some(q), phi: None, fallback: None }
            }
            _ => Decision::fallback(Fallback::NonFiniteOutput),
        }
    }
}

//! The DQN network (the authors' Stable-Baselines3 `ObsEncoderPolicy`) and its planner.

use crate::action::{N_ACTIONS, argmax_first};
use crate::dense::{Dense, relu_in_place};
use crate::net::{Encoders, GoalEncoder, Hidden, Hidden2, N_FEAT, N_HIDDEN, Output, SensorEncoder, VelocityEncoder};
use crate::observation::Observation;
use crate::planner::{Decision, Fallback, Planner};

/// The DQN head's first layer, `q_net.q_net.0`.
pub type Head0 = Dense<N_ACTIONS, N_HIDDEN>;

/// The DQN's parameters in SB3's tensor order: the feature extractor
/// (encoders -> 208 -> ReLU 64 -> ReLU 64 -> 9, no activation), then SB3's default Q head
/// (ReLU 9 -> 64 -> ReLU 64 -> 9).
#[derive(Clone, Debug, PartialEq)]
pub struct DqnWeights {
    /// `q_net.features_extractor.{velocity,goal,sensor}_encoder`.
    pub encoders: Encoders,
    /// `q_net.features_extractor.hidden_layer`, 208 -> 64, ReLU.
    pub hidden_layer: Hidden,
    /// `q_net.features_extractor.hidden_layer_2`, 64 -> 64, ReLU.
    pub hidden_layer_2: Hidden2,
    /// `q_net.features_extractor.output_layer`, 64 -> 9, no activation.
    pub output_layer: Output,
    /// `q_net.q_net.0`, 9 -> 64, ReLU.
    pub head_0: Head0,
    /// `q_net.q_net.2`, 64 -> 64, ReLU.
    pub head_2: Hidden2,
    /// `q_net.q_net.4`, 64 -> 9: the Q values.
    pub head_4: Output,
}

// The tensor table: the weight file's tensors in SB3's order (`crate::weights`).
crate::weights::network_weights! { DqnWeights, Dqn, [
    0 "q_net.features_extractor.velocity_encoder": VelocityEncoder = encoders.velocity_encoder,
    1 "q_net.features_extractor.goal_encoder": GoalEncoder = encoders.goal_encoder,
    2 "q_net.features_extractor.sensor_encoder": SensorEncoder = encoders.sensor_encoder,
    3 "q_net.features_extractor.hidden_layer": Hidden = hidden_layer,
    4 "q_net.features_extractor.hidden_layer_2": Hidden2 = hidden_layer_2,
    5 "q_net.features_extractor.output_layer": Output = output_layer,
    6 "q_net.q_net.0": Head0 = head_0,
    7 "q_net.q_net.2": Hidden2 = head_2,
    8 "q_net.q_net.4": Output = head_4,
]}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::weights::NetworkWeights;

    #[test]
    fn parameter_count() {
        assert_eq!(
            DqnWeights::PARAMS,
            16 * 3 + 16 * 3 + 176 * 23 + 64 * 209 + 64 * 65 + 9 * 65 + 64 * 10 + 64 * 65 + 9 * 65
        );
    }
}

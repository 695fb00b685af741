//! What the IQN and the DQN share: the observation encoders (the authors' `ObsEncoder`
//! front, velocity 2->16, goal 2->16, sonar 22->176) and the two hidden layers and the
//! output layer after them, with their widths.
//!
//! The layer types are named once, here and in each network's own module (`CosEmbedding` in
//! [`crate::iqn`], `Head0` in [`crate::dqn`]): the network structs, their tensor tables (the
//! weight file's shapes, [`crate::weights::NetworkWeights`]) and the trainer's burn mirror
//! all take their shapes from these, so a shape change is a compile error where they
//! disagree, not a decode error at run time.

use crate::action::N_ACTIONS;
use crate::dense::Dense;
use crate::observation::{N_BEAMS, Observation};

/// Features per encoder output: velocity 16 + goal 16 + sonar 176.
pub const N_FEAT: usize = 208;
/// Hidden layer width.
pub const N_HIDDEN: usize = 64;
/// Velocity inputs (the observation's first two values).
pub const N_VEL_IN: usize = 2;
/// Goal inputs (the observation's next two values).
pub const N_GOAL_IN: usize = 2;
/// Sonar inputs (two per beam, the rest of the observation).
pub const N_SONAR_IN: usize = 2 * N_BEAMS;
/// Velocity encoder width.
pub const N_VEL_FEAT: usize = 16;
/// Goal encoder width.
pub const N_GOAL_FEAT: usize = 16;
/// Sonar encoder width.
pub const N_SONAR_FEAT: usize = 176;

/// `velocity_encoder`.
pub type VelocityEncoder = Dense<N_VEL_IN, N_VEL_FEAT>;
/// `goal_encoder`.
pub type GoalEncoder = Dense<N_GOAL_IN, N_GOAL_FEAT>;
/// `sensor_encoder`.
pub type SensorEncoder = Dense<N_SONAR_IN, N_SONAR_FEAT>;
/// `hidden_layer` (IQN and DQN).
pub type Hidden = Dense<N_FEAT, N_HIDDEN>;
/// `hidden_layer_2` (IQN and DQN), and the DQN head's middle layer.
pub type Hidden2 = Dense<N_HIDDEN, N_HIDDEN>;
/// `output_layer` (IQN and DQN), and the DQN head's last layer.
pub type Output = Dense<N_HIDDEN, N_ACTIONS>;

/// The three observation encoders shared by IQN and DQN: velocity 2->16, goal 2->16,
/// sonar 22->176, no activation, concatenated in that order into 208 features.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoders {
    /// `velocity_encoder`, 2 -> 16.
    pub velocity_encoder: VelocityEncoder,
    /// `goal_encoder`, 2 -> 16.
    pub goal_encoder: GoalEncoder,
    /// `sensor_encoder`, 22 -> 176.
    pub sensor_encoder: SensorEncoder,
}

impl Encoders {
    /// All parameters zero.
    pub const fn zeroed() -> Self {
        Encoders { velocity_encoder: Dense::zeroed(), goal_encoder: Dense::zeroed(), sensor_encoder: Dense::zeroed() }
    }

    /// The 208 state features of one observation.
    pub fn features(&self, obs: &Observation, out: &mut [f32; N_FEAT]) {
        self.features_with(obs, out, false);
    }

    /// The features with compensated sums ([`Dense::forward_compensated`]), for the DQN.
    pub fn features_compensated(&self, obs: &Observation, out: &mut [f32; N_FEAT]) {
        self.features_with(obs, out, true);
    }

    fn features_with(&self, obs: &Observation, out: &mut [f32; N_FEAT], wide: bool) {
        let mut velocity = [0.0f32; N_VEL_FEAT];
        let mut goal = [0.0f32; N_GOAL_FEAT];
        let mut sonar = [0.0f32; N_SONAR_FEAT];
        let mut sonar_in = [0.0f32; 2 * N_BEAMS];
        for (dst, src) in sonar_in.iter_mut().zip(obs.sonar.iter().flatten()) {
            *dst = *src;
        }
        if wide {
            self.velocity_encoder.forward_compensated(&obs.velocity, &mut velocity);
            self.goal_encoder.forward_compensated(&obs.goal, &mut goal);
            self.sensor_encoder.forward_compensated(&sonar_in, &mut sonar);
        } else {
            self.velocity_encoder.forward(&obs.velocity, &mut velocity);
            self.goal_encoder.forward(&obs.goal, &mut goal);
            self.sensor_encoder.forward(&sonar_in, &mut sonar);
        }
        for (dst, src) in out.iter_mut().zip(velocity.iter().chain(goal.iter()).chain(sonar.iter())) {
            *dst = *src;
        }
    }
}

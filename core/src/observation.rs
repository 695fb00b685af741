//! The 26-float observation a planner sees (SPEC section 4), in the robot frame.

/// Number of values in an observation.
pub const N_OBS: usize = 26;
/// Number of sonar beams.
pub const N_BEAMS: usize = 11;
/// Sonar range in metres.
pub const SONAR_RANGE: f32 = 10.0;

/// Everything a planner knows about the world: `[velocity (2), goal (2), 11 sonar points (22)]`,
/// all in the robot frame (x forward, y to the left), in metres and m/s.
///
/// A beam without a reflection is `(0, 0)`. Two null tests exist because the authors used two:
/// the IQN risk level ignores points with `|x| < 1e-3 and |y| < 1e-3`
/// ([`Observation::is_null_for_risk`]), APF and Bug ignore exactly `(0, 0)`
/// ([`Observation::is_null_exact`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Velocity over ground (steering + current) in the robot frame.
    pub velocity: [f32; 2],
    /// Goal position relative to the robot, in the robot frame.
    pub goal: [f32; 2],
    /// Beam reflection points relative to the robot, rightmost beam first; `(0, 0)` = none.
    pub sonar: [[f32; 2]; N_BEAMS],
}

impl Observation {
    /// An observation with zero velocity, zero goal vector and no sonar returns.
    pub const ZERO: Observation = Observation { velocity: [0.0; 2], goal: [0.0; 2], sonar: [[0.0; 2]; N_BEAMS] };

    /// The observation every cost measurement decides on (the benches, the firmware's
    /// profiling examples, the trainer's comparison with burn): under way, the goal ahead to
    /// the left, three sonar returns ahead, the nearest at 4.1 m (the adaptive IQN runs at
    /// phi = 0.41).
    pub const NEAR_OBSTACLE: Observation = Observation {
        velocity: [1.2, -0.3],
        goal: [28.0, 9.5],
        sonar: [
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [4.0, -0.9],
            [4.3, 0.0],
            [4.9, 1.1],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
        ],
    };

    /// From the flat layout `[vx, vy, gx, gy, s0x, s0y, ..., s10x, s10y]`.
    pub fn from_array(values: &[f32; N_OBS]) -> Observation {
        let mut obs = Observation::ZERO;
        for (dst, src) in obs.iter_mut_flat().zip(values.iter()) {
            *dst = *src;
        }
        obs
    }

    /// From the environment's f64 observation, each value rounded to the nearest f32
    /// (what the authors' `torch.from_numpy(o).float()` does).
    pub fn from_f64(values: &[f64; N_OBS]) -> Observation {
        let mut obs = Observation::ZERO;
        for (dst, src) in obs.iter_mut_flat().zip(values.iter()) {
            *dst = *src as f32;
        }
        obs
    }

    /// The flat layout, the inverse of [`Observation::from_array`].
    pub fn to_array(&self) -> [f32; N_OBS] {
        let mut out = [0.0f32; N_OBS];
        for (dst, src) in out.iter_mut().zip(self.iter_flat()) {
            *dst = src;
        }
        out
    }

    /// The 26 values in flat order.
    pub fn iter_flat(&self) -> impl Iterator<Item = f32> + '_ {
        self.velocity.iter().chain(self.goal.iter()).chain(self.sonar.iter().flatten()).copied()
    }

    fn iter_mut_flat(&mut self) -> impl Iterator<Item = &mut f32> {
        self.velocity.iter_mut().chain(self.goal.iter_mut()).chain(self.sonar.iter_mut().flatten())
    }

    /// True when every value is finite (no NaN, no infinity).
    pub fn is_finite(&self) -> bool {
        self.iter_flat().all(f32::is_finite)
    }

    /// The null test of the IQN risk level: `|x| < 1e-3 and |y| < 1e-3`.
    pub fn is_null_for_risk(point: [f32; 2]) -> bool {
        libm::fabsf(point[0]) < 1e-3 && libm::fabsf(point[1]) < 1e-3
    }

    /// The null test of APF and Bug: exactly `(0, 0)`.
    pub fn is_null_exact(point: [f32; 2]) -> bool {
        point[0] == 0.0 && point[1] == 0.0
    }

    /// Number of beams with a reflection (exact null test).
    pub fn reflection_count(&self) -> usize {
        self.sonar.iter().filter(|p| !Observation::is_null_exact(**p)).count()
    }
}

impl Default for Observation {
    fn default() -> Self {
        Observation::ZERO
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_layout_round_trip() {
        let mut flat = [0.0f32; N_OBS];
        for (i, v) in flat.iter_mut().enumerate() {
            *v = i as f32;
        }
        let obs = Observation::from_array(&flat);
        assert_eq!(obs.velocity, [0.0, 1.0]);
        assert_eq!(obs.goal, [2.0, 3.0]);
        assert_eq!(obs.sonar[0], [4.0, 5.0]);
        assert_eq!(obs.sonar[10], [24.0, 25.0]);
        assert_eq!(obs.to_array(), flat);
    }

    #[test]
    fn null_tests() {
        assert!(Observation::is_null_for_risk([0.0009, -0.0009]));
        assert!(!Observation::is_null_for_risk([0.0009, 0.001]));
        assert!(Observation::is_null_exact([0.0, -0.0]));
        assert!(!Observation::is_null_exact([1e-30, 0.0]));
        let mut obs = Observation::ZERO;
        assert!(obs.is_finite());
        obs.sonar[3] = [f32::NAN, 0.0];
        assert!(!obs.is_finite());
    }
}

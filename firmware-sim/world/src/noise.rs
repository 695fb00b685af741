//! Sensor noise: what the planner sees, made worse (issue 28, items 2 and 3).
//!
//! Three independent faults of the vessel's sensors, applied to the f64 observation in
//! [`crate::harness::run_episode_at`] after the world computes it and before it becomes the
//! board's f32 [`eddy_core::Observation`]. The physics never sees them: the world steps the
//! true state, the reward, collisions and the goal test are the true ones.
//!
//! - **Sonar range noise** (`range_sigma`, metres): every beam with a return has its range
//!   `|p|` moved by a Gaussian draw of standard deviation `range_sigma` along the beam (the
//!   point keeps its direction), then clamped to `[MIN_RETURN_RANGE, sonar range]` (SPEC
//!   section 3: 10 m). The lower clamp keeps a return a return: the world encodes "no return"
//!   as the point (0, 0) (SPEC section 3), and the planners' null tests are `x == 0 && y == 0`
//!   (APF, BA) and `|x|, |y| < 1e-3` (adaptive phi), so a return is never closer than
//!   [`MIN_RETURN_RANGE`] = 0.01 m, where at least one coordinate is above 7e-3.
//! - **Beam dropout** (`dropout`, a probability): each beam independently reads "no return",
//!   the world's encoding (0, 0), with this probability, whether or not it had a return.
//! - **Velocity noise** (`velocity_sigma`, m/s): a Gaussian draw of this standard deviation is
//!   added to each of the two observed velocity components (robot frame).
//!
//! The draws come from one [`Rng`] per episode, [`Rng::for_episode`]`(seed, episode)`: the
//! caller chooses the seed (a grid derives one per cell, [`crate::grid::cell_noise_seed`]),
//! the episode is the episode's number in its scenario set, so results do not depend on the
//! thread count or the shard. Per observation, in this order: velocity x then y (only if
//! `velocity_sigma > 0`); then beam by beam, left to right, one uniform draw for dropout (only
//! if `dropout > 0`) and, for a beam that kept a return, one Gaussian draw for its range (only
//! if `range_sigma > 0`). Gaussians are Box-Muller, one per two uniforms ([`Rng::normal`]).
//!
//! **With every noise 0 no draw is made and the observation is not touched**: the episode is
//! bit for bit the noiseless one (tested against `eddy-sim eval`, `tests/grid.rs`).

use core::fmt;

use crate::rng::Rng;
use crate::world::{N_OBS, Observation};

/// The closest a noisy sonar return may read, metres (see the module docs).
pub const MIN_RETURN_RANGE: f64 = 0.01;

/// How the sensors are made worse, and the seed of the draws.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation of the sonar range noise, metres (0: none).
    pub range_sigma: f64,
    /// Probability that a beam reads "no return" (0: none).
    pub dropout: f64,
    /// Standard deviation of the noise on each observed velocity component, m/s (0: none).
    pub velocity_sigma: f64,
    /// Seed of the per-episode streams ([`Rng::for_episode`]`(seed, episode)`).
    pub seed: u64,
}

/// A noise setting that cannot be used.
#[derive(Clone, Debug, PartialEq)]
pub struct InvalidNoise(pub String);

impl fmt::Display for InvalidNoise {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InvalidNoise {}

/// The largest standard deviation accepted, metres or m/s (the map is 50 m, the vessel's
/// speed at most 2 m/s plus the current's).
pub const MAX_SIGMA: f64 = 1000.0;

impl SensorNoise {
    /// No noise.
    pub const NONE: SensorNoise = SensorNoise { range_sigma: 0.0, dropout: 0.0, velocity_sigma: 0.0, seed: 0 };

    /// Checks the setting: sigmas finite in `[0, MAX_SIGMA]`, dropout in `[0, 1]`.
    pub fn validate(&self) -> Result<(), InvalidNoise> {
        for (name, sigma) in [("range noise", self.range_sigma), ("velocity noise", self.velocity_sigma)] {
            if !(sigma.is_finite() && (0.0..=MAX_SIGMA).contains(&sigma)) {
                return Err(InvalidNoise(format!("{name} sigma must be finite, in [0, {MAX_SIGMA}], is {sigma}")));
            }
        }
        if !(0.0..=1.0).contains(&self.dropout) {
            return Err(InvalidNoise(format!("the dropout probability must be in [0, 1], is {}", self.dropout)));
        }
        Ok(())
    }

    /// Whether every noise is 0 (then nothing is drawn and the observation is untouched).
    pub fn is_none(&self) -> bool {
        self.range_sigma == 0.0 && self.dropout == 0.0 && self.velocity_sigma == 0.0
    }

    /// The sensors of episode `episode`: this noise with its own stream.
    pub fn sensors(&self, episode: u64) -> Sensors {
        Sensors { noise: *self, rng: (!self.is_none()).then(|| Rng::for_episode(self.seed, episode)) }
    }
}

/// One episode's sensors: the noise and its stream ([`SensorNoise::sensors`]).
#[derive(Clone, Debug)]
pub struct Sensors {
    noise: SensorNoise,
    /// `None` when there is no noise: nothing is drawn.
    rng: Option<Rng>,
}

impl Sensors {
    /// What the planner is shown of `truth`; `sonar_range` is the scenario's beam range
    /// (the upper clamp of noisy ranges). Without noise, `truth` itself.
    pub fn sense(&mut self, truth: &Observation, sonar_range: f64) -> Observation {
        let mut seen = *truth;
        let Some(rng) = &mut self.rng else { return seen };
        let n = self.noise;
        if n.velocity_sigma > 0.0 {
            seen[0] += n.velocity_sigma * rng.normal();
            seen[1] += n.velocity_sigma * rng.normal();
        }
        for beam in (4..N_OBS).step_by(2) {
            let (x, y) = (seen[beam], seen[beam + 1]);
            if n.dropout > 0.0 && rng.next_f64() < n.dropout {
                seen[beam] = 0.0;
                seen[beam + 1] = 0.0;
                continue;
            }
            let is_return = !(x == 0.0 && y == 0.0);
            if is_return && n.range_sigma > 0.0 {
                let range = x.hypot(y);
                let noisy = (range + n.range_sigma * rng.normal()).clamp(MIN_RETURN_RANGE, sonar_range);
                let scale = noisy / range;
                seen[beam] = x * scale;
                seen[beam + 1] = y * scale;
            }
        }
        seen
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn observation() -> Observation {
        let mut obs = [0.0; N_OBS];
        obs[0] = 1.25;
        obs[1] = -0.5;
        obs[2] = 30.0;
        obs[3] = 28.0;
        // Returns on beams 0, 3 and 10, the others "no return".
        obs[4] = 3.0;
        obs[5] = -4.0;
        obs[10] = 0.5;
        obs[11] = 0.25;
        obs[24] = 9.9;
        obs[25] = 0.0;
        obs
    }

    #[test]
    fn no_noise_no_draw_no_change() {
        let mut s = SensorNoise { seed: 7, ..SensorNoise::NONE }.sensors(3);
        assert!(s.rng.is_none());
        let truth = observation();
        let seen = s.sense(&truth, 10.0);
        assert_eq!(seen.map(f64::to_bits), truth.map(f64::to_bits));
    }

    #[test]
    fn each_noise_changes_only_its_part_and_repeats_with_its_seed() {
        let truth = observation();
        let noise =
            |range_sigma, dropout, velocity_sigma| SensorNoise { range_sigma, dropout, velocity_sigma, seed: 11 };
        let ticks = |n: SensorNoise, episode| {
            let mut s = n.sensors(episode);
            (0..50).map(|_| s.sense(&truth, 10.0)).collect::<Vec<_>>()
        };
        // Velocity only: the goal and sonar untouched, the velocity moved.
        let v = ticks(noise(0.0, 0.0, 0.3), 0);
        assert!(v.iter().all(|o| o[2..] == truth[2..]));
        assert!(v.iter().all(|o| o[0] != truth[0] && o[1] != truth[1]));
        // Range only: returns keep their direction and stay in [0.01, 10], no return stays none.
        let r = ticks(noise(0.5, 0.0, 0.0), 0);
        for o in &r {
            assert_eq!(o[..4], truth[..4]);
            for b in (4..N_OBS).step_by(2) {
                let (x, y, tx, ty) = (o[b], o[b + 1], truth[b], truth[b + 1]);
                if tx == 0.0 && ty == 0.0 {
                    assert_eq!((x, y), (0.0, 0.0));
                } else {
                    let d = x.hypot(y);
                    assert!((MIN_RETURN_RANGE - 1e-12..=10.0 + 1e-12).contains(&d), "{d}");
                    assert!((x * ty - y * tx).abs() < 1e-9, "direction kept");
                }
            }
        }
        assert!(r.iter().any(|o| o[4] != truth[4]));
        assert!(r.iter().any(|o| (o[24].hypot(o[25]) - 10.0).abs() < 1e-12), "clamped at the sonar's range");
        // Dropout 1: every beam reads none; 0.5: some do, some keep the truth.
        let d = ticks(noise(0.0, 1.0, 0.0), 0);
        assert!(d.iter().all(|o| o[4..].iter().all(|&v| v == 0.0) && o[..4] == truth[..4]));
        let half = ticks(noise(0.0, 0.5, 0.0), 0);
        assert!(half.iter().any(|o| o[4] == 0.0) && half.iter().any(|o| o[4] == truth[4]));
        // Reproducible per (seed, episode), different across episodes and seeds.
        let all = noise(0.2, 0.1, 0.1);
        let bits = |v: Vec<Observation>| v.into_iter().map(|o| o.map(f64::to_bits)).collect::<Vec<_>>();
        assert_eq!(bits(ticks(all, 4)), bits(ticks(all, 4)));
        assert_ne!(bits(ticks(all, 4)), bits(ticks(all, 5)));
        assert_ne!(bits(ticks(all, 4)), bits(ticks(SensorNoise { seed: 12, ..all }, 4)));
    }

    #[test]
    fn settings_are_checked() {
        assert!(SensorNoise::NONE.validate().is_ok());
        let bad = [
            SensorNoise { range_sigma: -0.1, ..SensorNoise::NONE },
            SensorNoise { velocity_sigma: f64::NAN, ..SensorNoise::NONE },
            SensorNoise { dropout: 1.5, ..SensorNoise::NONE },
            SensorNoise { dropout: f64::NAN, ..SensorNoise::NONE },
        ];
        for n in bad {
            assert!(n.validate().is_err(), "{n:?}");
        }
    }
}

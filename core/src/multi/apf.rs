//! The authors' multi-vessel Artificial Potential Field (`APF.py`, ICRA 2024 repository):
//! k_att 50, k_rep 500, k_v 1, mass 500, d0 15, n 2, min_vel 1; obstacle distances
//! `norm - r - 0.8`, and for another vessel moving closer (`v_ao >= 0`) its position force
//! (radius 0.8) plus a velocity force. In f64 on [`MultiObservation::wide`], in the authors'
//! order of operations (`a op b op c` left to right, each numpy vector op per component).

use crate::classic::{nearest_acceleration, nearest_turn, wrap_to_pi};
use crate::planner::{Decision, Fallback, Planner};

use super::{MultiObservation, N_DYNAMIC_IN, N_SELF_IN, N_STATIC_IN, VESSEL_RADIUS};

type Vec2 = [f64; 2];

/// `np.linalg.norm` of a pair, as the multi-vessel reference data rounds it.
pub(crate) fn norm(v: Vec2) -> f64 {
    libm::sqrt(v[0] * v[0] + v[1] * v[1])
}

/// `np.dot` of two pairs (plain).
pub(crate) fn dot(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn add(a: Vec2, b: Vec2) -> Vec2 {
    [a[0] + b[0], a[1] + b[1]]
}

fn scale(k: f64, v: Vec2) -> Vec2 {
    [k * v[0], k * v[1]]
}

/// The authors' padding test of a slot.
pub(crate) fn is_padding(x: f64, y: f64) -> bool {
    x.abs() < 1e-3 && y.abs() < 1e-3
}

/// The multi-vessel APF (stateless).
#[derive(Clone, Copy, Debug, Default)]
pub struct MultiApfPlanner;

impl MultiApfPlanner {
    const K_ATT: f64 = 50.0;
    const K_REP: f64 = 500.0;
    const K_V: f64 = 1.0;
    const MASS: f64 = 500.0;
    const D0: f64 = 15.0;
    const MIN_VEL: f64 = 1.0;

    /// The planner.
    pub const fn new() -> Self {
        MultiApfPlanner
    }

    /// `position_force`: away from the object, plus towards the goal.
    fn position_force(position: Vec2, radius: f64, goal: Vec2) -> Vec2 {
        let n = norm(position);
        let d_obs = n - radius - VESSEL_RADIUS;
        let d_goal = norm(goal);
        let inv = (1.0 / d_obs) - (1.0 / Self::D0);
        // n = 2: d_goal ** 2 = d_goal * d_goal, d_obs ** 2, (n / 2) = 1.0, d_goal ** (n - 1).
        let mag_1 = Self::K_REP * inv * (d_goal * d_goal) / (d_obs * d_obs);
        let dir_1 = [-position[0] / n, -position[1] / n];
        let mag_2 = 1.0 * Self::K_REP * (inv * inv) * d_goal;
        let dir_2 = [-goal[0] / d_goal, -goal[1] / d_goal];
        add(scale(mag_1, dir_1), scale(mag_2, dir_2))
    }

    /// `velocity_force`: pushed back in proportion to the closing speed.
    fn velocity_force(v_ao: f64, position: Vec2, radius: f64) -> Vec2 {
        let n = norm(position);
        let d_obs = n - radius - VESSEL_RADIUS;
        let mag = -Self::K_V * v_ao / d_obs;
        scale(mag, [position[0] / n, position[1] / n])
    }

    /// The total force (attractive + repulsive), robot frame.
    pub fn force(obs: &MultiObservation) -> Vec2 {
        let w = &obs.wide;
        let at = |i: usize| w.get(i).copied().unwrap_or(0.0);
        let goal = [at(0), at(1)];
        let velocity = [at(2), at(3)];
        let f_att = scale(Self::K_ATT, goal);
        let mut f_rep = [0.0, 0.0];
        for k in (N_SELF_IN..N_SELF_IN + N_STATIC_IN).step_by(3) {
            let (x, y, r) = (at(k), at(k + 1), at(k + 2));
            if !is_padding(x, y) {
                f_rep = add(f_rep, Self::position_force([x, y], r, goal));
            }
        }
        let first = N_SELF_IN + N_STATIC_IN;
        for k in (first..first + N_DYNAMIC_IN).step_by(4) {
            let (p, v) = ([at(k), at(k + 1)], [at(k + 2), at(k + 3)]);
            if is_padding(p[0], p[1]) {
                continue;
            }
            let n = norm(p);
            let e_ao = [p[0] / n, p[1] / n];
            let v_ao = dot([velocity[0] - v[0], velocity[1] - v[1]], e_ao);
            if v_ao >= 0.0 {
                f_rep = add(f_rep, Self::position_force(p, VESSEL_RADIUS, goal));
                f_rep = add(f_rep, Self::velocity_force(v_ao, p, VESSEL_RADIUS));
            }
        }
        add(f_att, f_rep)
    }
}

impl Planner<MultiObservation> for MultiApfPlanner {
    fn decide(&mut self, obs: &MultiObservation) -> Decision {
        if !obs.is_finite() {
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        let at = |i: usize| obs.wide.get(i).copied().unwrap_or(0.0);
        let velocity = [at(2), at(3)];
        let force = Self::force(obs);
        if !(force[0].is_finite() && force[1].is_finite()) {
            return Decision::fallback(Fallback::NonFiniteOutput);
        }
        let speed = norm(velocity);
        let v_angle = if speed > 1e-3 { libm::atan2(velocity[1], velocity[0]) } else { 0.0 };
        let f_angle = libm::atan2(force[1], force[0]);
        let w_index = nearest_turn(wrap_to_pi(f_angle - v_angle));
        let a_total = [force[0] / Self::MASS, force[1] / Self::MASS];
        let v_dir = if speed > 1e-3 { [velocity[0] / speed, velocity[1] / speed] } else { [1.0, 0.0] };
        let a_index = nearest_acceleration(dot(a_total, v_dir), speed < Self::MIN_VEL);
        crate::classic::finish(a_index, w_index)
    }
}

//! The two classical baselines of the paper, exactly as the authors published them
//! (SPEC section 5), quirks included: Artificial Potential Field and a VisBug-like Bug
//! algorithm. Both compute in f64 from the f32 observation (the authors' code is f64 numpy).

use core::f64::consts::PI;

use crate::action::{ACCELERATIONS, Action, TURN_RATES};
use crate::observation::Observation;
use crate::planner::{Decision, Fallback, Planner};

type Vec2 = [f64; 2];

fn norm(v: Vec2) -> f64 {
    libm::sqrt(v[0] * v[0] + v[1] * v[1])
}

fn angle(v: Vec2) -> f64 {
    libm::atan2(v[1], v[0])
}

fn widen(p: [f32; 2]) -> Vec2 {
    [f64::from(p[0]), f64::from(p[1])]
}

/// The authors' angle wrap into [-pi, pi): add 2 pi while below -pi, subtract while >= pi.
/// Bounded: angles here are differences of two `atan2` results (so one step at most); any
/// other finite value is reduced by a remainder first, and a non-finite one maps to 0.
pub fn wrap_to_pi(mut x: f64) -> f64 {
    if !x.is_finite() {
        return 0.0;
    }
    if !(-4.0 * PI..4.0 * PI).contains(&x) {
        x = libm::fmod(x, 2.0 * PI);
    }
    for _ in 0..4 {
        if x < -PI {
            x += 2.0 * PI;
        } else if x >= PI {
            x -= 2.0 * PI;
        } else {
            break;
        }
    }
    x
}

/// Index of the turn rate nearest to `diff` (first minimum wins, like `numpy.argmin`).
pub(crate) fn nearest_turn(diff: f64) -> usize {
    let mut best = 0;
    let mut best_err = f64::INFINITY;
    for (i, &w) in TURN_RATES.iter().enumerate() {
        let err = libm::fabs(w - diff);
        if err < best_err {
            best = i;
            best_err = err;
        }
    }
    best
}

/// Index of the acceleration nearest to `a_proj` (first minimum wins); with `mandate`
/// (slower than the planner's minimum speed) only the positive ones compete, as the
/// authors' `a[a <= 0] = -inf` makes the others infinitely far.
pub(crate) fn nearest_acceleration(a_proj: f64, mandate: bool) -> usize {
    let mut a_index = 0;
    let mut best_err = f64::INFINITY;
    for (i, &a) in ACCELERATIONS.iter().enumerate() {
        if mandate && a <= 0.0 {
            continue;
        }
        let err = libm::fabs(a - a_proj);
        if err < best_err {
            a_index = i;
            best_err = err;
        }
    }
    a_index
}

/// The decision of a classical planner's two indices.
pub(crate) fn finish(a_index: usize, w_index: usize) -> Decision {
    match Action::from_parts(a_index, w_index) {
        Some(action) => Decision::action_only(action),
        None => Decision::fallback(Fallback::NonFiniteOutput),
    }
}

/// Artificial Potential Field (k_att 50, k_rep 500, mass 500, d0 10, n 2, min_vel 1.0).
#[derive(Clone, Copy, Debug, Default)]
pub struct ApfPlanner;

impl ApfPlanner {
    const K_ATT: f64 = 50.0;
    const K_REP: f64 = 500.0;
    const MASS: f64 = 500.0;
    const D0: f64 = 10.0;
    const MIN_VEL: f64 = 1.0;

    /// The APF planner (it has no state).
    pub const fn new() -> Self {
        ApfPlanner
    }

    /// The total force at this observation (attractive + repulsive), robot frame.
    pub fn force(obs: &Observation) -> Vec2 {
        let g = widen(obs.goal);
        let dg = norm(g);
        let mut force = [Self::K_ATT * g[0], Self::K_ATT * g[1]];
        for &point in obs.sonar.iter() {
            if Observation::is_null_exact(point) {
                continue;
            }
            let p = widen(point);
            let d = norm(p);
            let inv = 1.0 / d - 1.0 / Self::D0;
            // n = 2: dg^n = dg * dg, dg^(n-1) = dg, n/2 = 1.
            let rep_obstacle = Self::K_REP * inv * (dg * dg) / (d * d);
            let rep_goal = Self::K_REP * inv * inv * dg;
            for axis in 0..2 {
                let (p_axis, g_axis, f_axis) = match axis {
                    0 => (p[0], g[0], &mut force[0]),
                    _ => (p[1], g[1], &mut force[1]),
                };
                *f_axis += rep_obstacle * (-p_axis / d) + rep_goal * (-g_axis / dg);
            }
        }
        force
    }
}

impl Planner for ApfPlanner {
    fn decide(&mut self, obs: &Observation) -> Decision {
        if !obs.is_finite() {
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        let v = widen(obs.velocity);
        let speed = norm(v);
        let force = Self::force(obs);
        if !(force[0].is_finite() && force[1].is_finite()) {
            return Decision::fallback(Fallback::NonFiniteOutput);
        }
        let heading = if speed > 1e-3 { angle(v) } else { 0.0 };
        let w_index = nearest_turn(wrap_to_pi(angle(force) - heading));

        let unit = if speed > 1e-3 { [v[0] / speed, v[1] / speed] } else { [1.0, 0.0] };
        let a_proj = (force[0] / Self::MASS) * unit[0] + (force[1] / Self::MASS) * unit[1];
        finish(nearest_acceleration(a_proj, speed < Self::MIN_VEL), w_index)
    }
}

/// Bug algorithm, VisBug-like (follow_dist 5, detect angle 2 pi / 3, margin 10 deg,
/// min_vel 1.0), with the authors' line-fit quirks (SPEC section 5).
#[derive(Clone, Copy, Debug, Default)]
pub struct BugPlanner;

impl BugPlanner {
    const FOLLOW_DIST: f64 = 5.0;
    const HALF_DETECT: f64 = PI / 3.0;
    const MARGIN: f64 = 10.0 * PI / 180.0;
    const MIN_VEL: f64 = 1.0;

    /// The Bug planner (it has no state).
    pub const fn new() -> Self {
        BugPlanner
    }

    fn go_to_goal(v: Vec2, g: Vec2) -> Decision {
        let reference = if norm(v) < 1e-3 { [1.0, 0.0] } else { v };
        finish(2, nearest_turn(wrap_to_pi(angle(g) - angle(reference))))
    }

    /// Direction of the wall and the distance to it, from the sonar points (robot frame).
    /// `None` distance means the authors' code divides 0 by 0 there (NaN), which compares
    /// false with the follow distance.
    fn wall(points: &[Vec2], count: usize) -> (Vec2, Option<f64>) {
        let first = points.first().copied().unwrap_or([0.0, 0.0]);
        match count {
            1 => ([-1.0, first[0]], Some(libm::sqrt(first[0] * first[0] + 1.0))),
            2 => {
                let second = points.get(1).copied().unwrap_or(first);
                // Rows are [x, 1]: the constant column, not y (the authors' quirk).
                let dir = [second[0] - first[0], 0.0];
                let len = norm(dir);
                let cross = first[0] * dir[1] - 1.0 * dir[0];
                let distance = if len > 0.0 { Some(libm::fabs(cross) / len) } else { None };
                (dir, distance)
            }
            _ => {
                let (mut sxx, mut sx, mut sxy, mut sy) = (0.0, 0.0, 0.0, 0.0);
                for p in points.iter().take(count) {
                    sxx += p[0] * p[0];
                    sx += p[0];
                    sxy += p[0] * p[1];
                    sy += p[1];
                }
                let n = count as f64;
                // M = A^T A = [[sxx, sx], [sx, n]], symmetric PSD: singular values are eigenvalues.
                let half_trace = 0.5 * (sxx + n);
                let radius = libm::sqrt(0.25 * (sxx - n) * (sxx - n) + sx * sx);
                let (large, small) = (half_trace + radius, half_trace - radius);
                if small < 1e-3 * large {
                    ([0.0, 1.0], Some(libm::fabs(sx / n)))
                } else {
                    let det = sxx * n - sx * sx;
                    let m = (n * sxy - sx * sy) / det;
                    let c = (-sx * sxy + sxx * sy) / det;
                    let dir = [1.0, m];
                    // |cross((1, m + c), (1, m))| / |(1, m)|
                    let cross = 1.0 * m - (m + c) * 1.0;
                    (dir, Some(libm::fabs(cross) / norm(dir)))
                }
            }
        }
    }
}

impl Planner for BugPlanner {
    fn decide(&mut self, obs: &Observation) -> Decision {
        if !obs.is_finite() {
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        let v = widen(obs.velocity);
        let g = widen(obs.goal);
        let mut points = [[0.0f64; 2]; crate::observation::N_BEAMS];
        let mut count = 0;
        for &point in obs.sonar.iter() {
            if Observation::is_null_exact(point) {
                continue;
            }
            if let Some(slot) = points.get_mut(count) {
                *slot = widen(point);
                count += 1;
            }
        }
        if count == 0 {
            return Self::go_to_goal(v, g);
        }
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in points.iter().take(count) {
            let a = angle(*p);
            lo = lo.min(a);
            hi = hi.max(a);
        }
        lo = wrap_to_pi(lo - Self::MARGIN);
        hi = wrap_to_pi(hi + Self::MARGIN);
        if hi >= Self::HALF_DETECT {
            hi = PI;
        }
        if lo <= -Self::HALF_DETECT {
            lo = -PI;
        }
        let goal_angle = angle(g);
        if goal_angle < lo || goal_angle > hi {
            return Self::go_to_goal(v, g);
        }

        let (mut dir, distance) = Self::wall(&points, count);
        if dir[0] * v[0] + dir[1] * v[1] < 0.0 {
            dir = [-dir[0], -dir[1]];
        }
        let diff = wrap_to_pi(angle(dir) - angle(v));
        let w_index = match distance {
            Some(d) if d < Self::FOLLOW_DIST => {
                if diff > 0.0 {
                    2
                } else {
                    0
                }
            }
            _ => nearest_turn(diff),
        };
        let a_index = if norm(v) < Self::MIN_VEL { 2 } else { 1 };
        finish(a_index, w_index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_is_total_and_in_range() {
        for x in [-7.0, -PI - 1e-9, -PI, 0.0, PI, PI + 1e-9, 7.0, 1e300, -1e300] {
            let w = wrap_to_pi(x);
            assert!((-PI..PI).contains(&w), "{x} -> {w}");
        }
        assert_eq!(wrap_to_pi(f64::NAN), 0.0);
        assert_eq!(wrap_to_pi(PI), -PI);
    }

    #[test]
    fn bug_goes_to_goal_without_returns() {
        let mut obs = Observation::ZERO;
        obs.goal = [0.0, 10.0];
        let d = BugPlanner::new().decide(&obs);
        assert_eq!((d.action.a_index(), d.action.w_index()), (2, 2));
    }
}

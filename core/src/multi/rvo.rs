//! The authors' multi-vessel RVO baseline (`thirdparty/RVO.py`, ICRA 2024 repository): a
//! reciprocal velocity obstacle per other vessel (radius 2 x 1.6 = 3.2, apex at the mean of
//! both velocities) and a velocity obstacle per obstacle (radius 2 r 1.5 + 1.6, apex 0);
//! the desired velocity is 2 m/s towards the goal; candidates: headings `arange(0, 2 pi,
//! 0.1)` x speeds `arange(0.02, |v_d| + 0.02, |v_d| / 5)`, then the desired velocity itself;
//! the free candidate nearest the desired one, or, if none is free, the one minimising
//! `0.2 / time-to-collision + distance`. In f64 on [`MultiObservation::wide`], the authors'
//! operations in their order (numpy's `arange` fill included: `start + i * ((start + step) -
//! start)`). No allocation: the candidates are visited twice instead of kept in lists.

use core::f64::consts::PI;

use crate::classic::{finish, nearest_acceleration, nearest_turn, wrap_to_pi};
use crate::planner::{Decision, Fallback, Planner};

use super::apf::{dot, is_padding, norm};
use super::{MultiObservation, N_DYNAMIC_SLOTS, N_SELF_IN, N_STATIC_IN, N_STATIC_SLOTS, VESSEL_RADIUS};

type Vec2 = [f64; 2];

/// Velocity obstacles at most (one per slot).
const MAX_VOS: usize = N_DYNAMIC_SLOTS + N_STATIC_SLOTS;
/// Headings of the candidate grid: `len(arange(0, 2 pi, 0.1))`.
const HEADINGS: usize = 63;
/// Speeds per heading at most (the authors' arange gives 5 or 6; a longer one is refused).
const MAX_SPEEDS: usize = 16;

/// One velocity obstacle: apex, the unit vectors of its two bounds, distance, radius.
#[derive(Clone, Copy, Debug, Default)]
struct VelocityObstacle {
    apex: Vec2,
    left: Vec2,
    right: Vec2,
    dist: f64,
    rad: f64,
    /// The distance was raised to the radius (the object is within it).
    clamped: bool,
}

/// The authors' `distance`: `sqrt((a0 - b0)**2 + (a1 - b1)**2) + 0.001`.
fn distance(a: Vec2, b: Vec2) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    libm::sqrt(dx * dx + dy * dy) + 0.001
}

/// `in_between(theta_right, theta_dif, theta_left)`, with its fall-through (None: false).
fn in_between(mut right: f64, mut dif: f64, mut left: f64) -> bool {
    if libm::fabs(right - left) <= PI {
        return right <= dif && dif <= left;
    }
    if left < 0.0 && right > 0.0 {
        left += 2.0 * PI;
        if dif < 0.0 {
            dif += 2.0 * PI;
        }
        return right <= dif && dif <= left;
    }
    if left > 0.0 && right < 0.0 {
        right += 2.0 * PI;
        if dif < 0.0 {
            dif += 2.0 * PI;
        }
        return left <= dif && dif <= right;
    }
    false
}

/// numpy's `len(arange(start, stop, step))`: `ceil((stop - start) / step)`, at least 0;
/// `None` for a NaN or a length beyond `max`.
fn arange_len(start: f64, stop: f64, step: f64, max: usize) -> Option<usize> {
    let value = libm::ceil((stop - start) / step);
    if value.is_nan() || value > max as f64 {
        return None;
    }
    Some(if value > 0.0 { value as usize } else { 0 })
}

/// numpy's `arange` element `i`: `start`, `start + step`, then `start + i * ((start + step) -
/// start)` (its `DOUBLE_fill`).
fn arange_at(start: f64, step: f64, i: usize) -> f64 {
    match i {
        0 => start,
        1 => start + step,
        _ => start + i as f64 * ((start + step) - start),
    }
}

/// The multi-vessel RVO planner (stateless).
#[derive(Clone, Copy, Debug)]
pub struct MultiRvoPlanner {
    max_vel: f64,
}

impl Default for MultiRvoPlanner {
    fn default() -> Self {
        Self::new()
    }
}

impl MultiRvoPlanner {
    const MIN_VEL: f64 = 1.0;
    /// `rob_r = 2 * 0.8`.
    const ROB_R: f64 = 2.0 * VESSEL_RADIUS;
    const OVER_APPROX_C2S: f64 = 1.5;
    const WT: f64 = 0.2;

    /// The planner with the authors' desired speed (the vessels' top speed, 2 m/s).
    pub const fn new() -> Self {
        MultiRvoPlanner { max_vel: 2.0 }
    }

    /// Whether an object is within its obstacle's radius (`dist` clamped, the cone's
    /// half-angle `asin(1) = pi / 2`): the cone is a half-plane, its bounds are exactly
    /// opposite in exact arithmetic, and the authors' `in_between` then branches on
    /// `|theta_right - theta_left| <= pi` with both sides equal up to the last bit of their
    /// `atan2`, `sin` and `cos`. There, libm's functions (this crate's) and glibc's (numpy's)
    /// can choose different velocities (2 of the 36 such observations of
    /// `golden_forward_multi.json`; every other action is the authors').
    pub fn half_plane(obs: &MultiObservation) -> bool {
        let mut vos = [VelocityObstacle::default(); MAX_VOS];
        let at = |i: usize| obs.wide.get(i).copied().unwrap_or(0.0);
        let n = Self::obstacles(obs, [at(2), at(3)], &mut vos);
        vos.iter().take(n).any(|vo| vo.clamped)
    }

    fn obstacles(obs: &MultiObservation, v_a: Vec2, out: &mut [VelocityObstacle; MAX_VOS]) -> usize {
        let w = &obs.wide;
        let at = |i: usize| w.get(i).copied().unwrap_or(0.0);
        let mut n = 0;
        let mut push = |vo: VelocityObstacle| {
            if let Some(slot) = out.get_mut(n) {
                *slot = vo;
                n += 1;
            }
        };
        let bounds = |theta: f64, ort: f64| {
            let (l, r) = (theta + ort, theta - ort);
            ([libm::cos(l), libm::sin(l)], [libm::cos(r), libm::sin(r)])
        };
        let first = N_SELF_IN + N_STATIC_IN;
        for k in (first..first + 4 * N_DYNAMIC_SLOTS).step_by(4) {
            let (p_b, v_b) = ([at(k), at(k + 1)], [at(k + 2), at(k + 3)]);
            if is_padding(p_b[0], p_b[1]) {
                continue;
            }
            let apex = [0.0 + 0.5 * (v_b[0] + v_a[0]), 0.0 + 0.5 * (v_b[1] + v_a[1])];
            let mut dist = distance([0.0, 0.0], p_b);
            let theta = libm::atan2(p_b[1] - 0.0, p_b[0] - 0.0);
            let clamped = 2.0 * Self::ROB_R > dist;
            if clamped {
                dist = 2.0 * Self::ROB_R;
            }
            let (left, right) = bounds(theta, libm::asin(2.0 * Self::ROB_R / dist));
            push(VelocityObstacle { apex, left, right, dist, rad: 2.0 * Self::ROB_R, clamped });
        }
        for k in (N_SELF_IN..N_SELF_IN + 3 * N_STATIC_SLOTS).step_by(3) {
            let (p_b, r) = ([at(k), at(k + 1)], at(k + 2));
            if is_padding(p_b[0], p_b[1]) {
                continue;
            }
            let apex = [0.0 + 0.0, 0.0 + 0.0];
            let mut dist = distance([0.0, 0.0], p_b);
            let theta = libm::atan2(p_b[1] - 0.0, p_b[0] - 0.0);
            let rad = 2.0 * r * Self::OVER_APPROX_C2S;
            let clamped = (rad + Self::ROB_R) > dist;
            if clamped {
                dist = rad + Self::ROB_R;
            }
            let (left, right) = bounds(theta, libm::asin((rad + Self::ROB_R) / dist));
            push(VelocityObstacle { apex, left, right, dist, rad: rad + Self::ROB_R, clamped });
        }
        n
    }

    /// `dif` and its angle against one obstacle, and whether `v` lies inside it.
    fn inside(v: Vec2, vo: &VelocityObstacle) -> (Vec2, f64, bool) {
        let dif = [v[0] + 0.0 - vo.apex[0], v[1] + 0.0 - vo.apex[1]];
        let theta_dif = libm::atan2(dif[1], dif[0]);
        let theta_right = libm::atan2(vo.right[1], vo.right[0]);
        let theta_left = libm::atan2(vo.left[1], vo.left[0]);
        (dif, theta_dif, in_between(theta_right, theta_dif, theta_left))
    }

    /// The authors' time-to-collision penalty of an unsuitable `v`: the smallest over the
    /// obstacles it lies in, plus 0.001.
    fn time_to_collision(v: Vec2, vos: &[VelocityObstacle]) -> f64 {
        let mut tc = f64::INFINITY;
        for vo in vos {
            let (dif, theta_dif, inside) = Self::inside(v, vo);
            if !inside {
                continue;
            }
            let theta_right = libm::atan2(vo.right[1], vo.right[0]);
            let theta_left = libm::atan2(vo.left[1], vo.left[0]);
            let small_theta = libm::fabs(theta_dif - 0.5 * (theta_left + theta_right));
            let mut rad = vo.rad;
            if libm::fabs(vo.dist * libm::sin(small_theta)) >= rad {
                rad = libm::fabs(vo.dist * libm::sin(small_theta));
            }
            let big_theta = libm::asin(libm::fabs(vo.dist * libm::sin(small_theta)) / rad);
            let mut dist_tg = libm::fabs(vo.dist * libm::cos(small_theta)) - libm::fabs(rad * libm::cos(big_theta));
            if dist_tg < 0.0 {
                dist_tg = 0.0;
            }
            let tc_v = dist_tg / distance(dif, [0.0, 0.0]);
            // Python's `min` keeps the first of equal values.
            if tc_v < tc {
                tc = tc_v;
            }
        }
        tc + 0.001
    }

    /// `intersect(pA = 0, v_desire, RVO_BA_all)`: the velocity to steer for, or `None` when
    /// the candidate grid would be unbounded (a non-finite desired velocity).
    fn choose(v_desire: Vec2, vos: &[VelocityObstacle]) -> Option<Vec2> {
        let norm_v = distance(v_desire, [0.0, 0.0]);
        let speeds = arange_len(0.02, norm_v + 0.02, norm_v / 5.0, MAX_SPEEDS)?;
        let candidate = |k: usize| -> Vec2 {
            if k == HEADINGS * speeds {
                return v_desire;
            }
            let theta = arange_at(0.0, 0.1, k / speeds.max(1));
            let rad = arange_at(0.02, norm_v / 5.0, k % speeds.max(1));
            [rad * libm::cos(theta), rad * libm::sin(theta)]
        };
        let count = HEADINGS * speeds + 1;
        let suitable = |v: Vec2| vos.iter().all(|vo| !Self::inside(v, vo).2);
        // The free candidate nearest the desired velocity (first of equals), if any.
        let mut best: Option<(f64, Vec2)> = None;
        for k in 0..count {
            let v = candidate(k);
            if suitable(v) {
                let d = distance(v, v_desire);
                if best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, v));
                }
            }
        }
        if let Some((_, v)) = best {
            return Some(v);
        }
        let mut best: Option<(f64, Vec2)> = None;
        for k in 0..count {
            let v = candidate(k);
            let cost = (Self::WT / Self::time_to_collision(v, vos)) + distance(v, v_desire);
            if best.is_none_or(|(b, _)| cost < b) {
                best = Some((cost, v));
            }
        }
        best.map(|(_, v)| v)
    }
}

impl Planner<MultiObservation> for MultiRvoPlanner {
    fn decide(&mut self, obs: &MultiObservation) -> Decision {
        if !obs.is_finite() {
            return Decision::fallback(Fallback::NonFiniteObservation);
        }
        let at = |i: usize| obs.wide.get(i).copied().unwrap_or(0.0);
        let goal = [at(0), at(1)];
        let gn = norm(goal);
        let v_desire = [self.max_vel * goal[0] / gn, self.max_vel * goal[1] / gn];
        let v_a = [at(2), at(3)];
        let mut vos = [VelocityObstacle::default(); MAX_VOS];
        let n = Self::obstacles(obs, v_a, &mut vos);
        let Some(post) = Self::choose(v_desire, vos.get(..n).unwrap_or(&[])) else {
            return Decision::fallback(Fallback::NonFiniteOutput);
        };
        let speed = norm(v_a);
        let v_angle = if speed > 1e-3 { libm::atan2(v_a[1], v_a[0]) } else { 0.0 };
        let post_angle = if norm(post) > 1e-3 { libm::atan2(post[1], post[0]) } else { 0.0 };
        let w_index = nearest_turn(wrap_to_pi(post_angle - v_angle));
        let v_dir = if speed > 1e-3 { [v_a[0] / speed, v_a[1] / speed] } else { [1.0, 0.0] };
        let a_proj = (dot(v_dir, post) - speed) / 0.5;
        finish(nearest_acceleration(a_proj, speed < Self::MIN_VEL), w_index)
    }
}

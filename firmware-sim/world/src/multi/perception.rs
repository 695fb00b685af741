//! The object-list perception of one vessel (the authors' `Robot.perception_output`), with
//! their rounding: robot frame as [`RobotFrame`](crate::world::vessel::RobotFrame), detection
//! by numpy's norm, distances and sort keys by plain `sqrt(x**2 + y**2)`.

use core::cmp::Ordering;
use core::f64::consts::TAU;

use super::VesselRun;
use super::scenario::{MultiEnv, ROUNDING};
use crate::scenario::Obstacle;

/// Obstacle slots in an observation (the authors' `max_obs_num`).
pub const N_STATIC: usize = 5;
/// Other-vessel slots in an observation (`max_obj_num`).
pub const N_DYNAMIC: usize = 5;
/// Values in a multi-vessel observation: goal (2), velocity (2), 5 x (x, y, r), 5 x (x, y,
/// vx, vy).
pub const N_OBS_MULTI: usize = 4 + 3 * N_STATIC + 4 * N_DYNAMIC;

/// `[goal_r (2), velocity_r (2), 5 obstacles x (x_r, y_r, r), 5 vessels x (x_r, y_r, vx_r,
/// vy_r)]`, robot frame (x forward, y left), metres and m/s, nearest first, zero padded.
/// Goal first, then velocity: the opposite order of the single vessel's observation.
pub type MultiObservation = [f64; N_OBS_MULTI];

/// Buffers reused from one perception to the next.
#[derive(Clone, Debug, Default)]
pub(crate) struct Scratch {
    statics: Vec<(f64, [f64; 3])>,
    dynamics: Vec<(f64, [f64; 4])>,
    observed_obs: Vec<usize>,
    observed_objs: Vec<usize>,
}

/// `np.sqrt(x**2 + y**2)` and, with [`ROUNDING`], `np.linalg.norm((x, y))`.
fn plain_norm(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt()
}

/// The authors' `check_detection`: `norm(p_r) > range + r` is not detected (numpy's norm);
/// nor is a point outside the angle `[-angle/2, angle/2]` (`arctan2`; never at 2 pi).
fn detected(p: [f64; 2], r: f64, range: f64, angle: f64) -> bool {
    if ROUNDING.squared(p[0], p[1]).sqrt() > range + r {
        return false;
    }
    if angle < TAU {
        let a = p[1].atan2(p[0]);
        if a < -0.5 * angle || a > 0.5 * angle {
            return false;
        }
    }
    true
}

/// `compute_distance` in the world frame: `sqrt((x - ox)**2 + (y - oy)**2) - r - self.r`.
fn clearance(x: f64, y: f64, ox: f64, oy: f64, r: f64, own_r: f64) -> f64 {
    plain_norm(x - ox, y - oy) - r - own_r
}

/// Strict mode's per-sub-step test: does the vessel touch any obstacle?
pub(crate) fn touches_obstacle(v: &VesselRun, obstacles: &[Obstacle]) -> bool {
    obstacles.iter().any(|o| clearance(v.state.x, v.state.y, o.x, o.y, o.r, v.cfg.r) <= 0.0)
}

/// Stable ascending sort by key (Python's `heapq.nsmallest`, which equals
/// `sorted(..., key)[:n]`: ties keep list order).
fn by_key<T>(a: &(f64, T), b: &(f64, T)) -> Ordering {
    a.0.partial_cmp(&b.0).unwrap_or(Ordering::Equal)
}

/// Vessel `i`'s observation after everyone moved; sets its sticky `reach_goal` and
/// `collision` flags and its lists of detected obstacles and vessels, as the authors'
/// `perception_output` does:
///
/// 1. self: the goal, then the velocity over ground, in the robot frame;
/// 2. `reach_goal` if `norm(goal - p) <= goal_dis`;
/// 3. every obstacle in list order: detected if `norm(p_r) <= range + r`; if the vessel has
///    no collision yet, collision if `sqrt(dx**2 + dy**2) - r - own r <= 0` (world frame);
///    entry `(x_r, y_r, r)`;
/// 4. if cooperative, every other active vessel likewise, detected with its `detect_r`,
///    collision with its `r`, entry `(x_r, y_r, vx_r, vy_r)` (its velocity rotated into this
///    frame);
/// 5. the 5 nearest obstacles by `sqrt(x_r**2 + y_r**2) - r - own r`, the 5 nearest vessels
///    by `sqrt(x_r**2 + y_r**2) - own r - own r`, ties in list order, zero padded.
pub(crate) fn perceive(
    vessels: &mut [VesselRun],
    i: usize,
    env: &MultiEnv,
    scratch: &mut Scratch,
) -> [f64; N_OBS_MULTI] {
    let mut obs = [0.0; N_OBS_MULTI];
    let Some(me) = vessels.get(i) else { return obs };
    let frame = me.state.frame(ROUNDING);
    let (x, y, own_r) = (me.state.x, me.state.y, me.cfg.r);
    let (range, angle) = (me.cfg.perception_range, me.cfg.perception_angle);
    let goal = frame.point(me.cfg.goal);
    let velocity = frame.vector(me.state.velocity);
    obs[..4].copy_from_slice(&[goal[0], goal[1], velocity[0], velocity[1]]);
    let reach_goal = me.reach_goal || me.distance_to_goal() <= me.cfg.goal_dis;
    let mut collision = me.collision;

    scratch.statics.clear();
    scratch.observed_obs.clear();
    for (k, o) in env.obstacles.iter().enumerate() {
        let p = frame.point([o.x, o.y]);
        if !detected(p, o.r, range, angle) {
            continue;
        }
        scratch.observed_obs.push(k);
        if !collision && clearance(x, y, o.x, o.y, o.r, own_r) <= 0.0 {
            collision = true;
        }
        scratch.statics.push((plain_norm(p[0], p[1]) - o.r - own_r, [p[0], p[1], o.r]));
    }

    scratch.dynamics.clear();
    scratch.observed_objs.clear();
    if me.cfg.cooperative {
        for (j, other) in vessels.iter().enumerate() {
            if j == i || other.deactivated {
                continue;
            }
            let p = frame.point([other.state.x, other.state.y]);
            if !detected(p, other.cfg.detect_r, range, angle) {
                continue;
            }
            scratch.observed_objs.push(j);
            if !collision && clearance(x, y, other.state.x, other.state.y, other.cfg.r, own_r) <= 0.0 {
                collision = true;
            }
            let v = frame.vector(other.state.velocity);
            scratch.dynamics.push((plain_norm(p[0], p[1]) - own_r - own_r, [p[0], p[1], v[0], v[1]]));
        }
    }

    scratch.statics.sort_by(by_key);
    scratch.dynamics.sort_by(by_key);
    let (statics, dynamics) = obs[4..].split_at_mut(3 * N_STATIC);
    for (slot, (_, entry)) in statics.chunks_exact_mut(3).zip(&scratch.statics) {
        slot.copy_from_slice(entry);
    }
    for (slot, (_, entry)) in dynamics.chunks_exact_mut(4).zip(&scratch.dynamics) {
        slot.copy_from_slice(entry);
    }

    if let Some(me) = vessels.get_mut(i) {
        me.reach_goal = reach_goal;
        me.collision = collision;
        // Swapped, not copied: the scratch keeps the old lists' buffers for the next call.
        core::mem::swap(&mut me.observed_obs, &mut scratch.observed_obs);
        core::mem::swap(&mut me.observed_objs, &mut scratch.observed_objs);
    }
    obs
}

//! The 11-beam sonar (SPEC section 3): the authors' line-circle search (compat) and an exact
//! ray-circle search (strict).

use core::f64::consts::PI;

use super::flow::numpy_norm;
use crate::scenario::{N_BEAMS, Obstacle};

/// Half-width of the authors' vertical-beam branch, radians.
pub const VERTICAL_TOLERANCE: f64 = 1e-3;

/// Obstacles whose centre is farther than `range + r + PRESELECT_MARGIN` cannot give a return
/// (every point of the circle is beyond range), so they are skipped before any intersection
/// is computed. The margin (1 mm) is far above the rounding of the compat formulas (at most
/// ~1e-7 m off the circle near vertical beams), so skipping never changes a result: in the
/// authors' loop those obstacles hit `continue`, never the `break`.
const PRESELECT_MARGIN: f64 = 1e-3;

/// One beam's reflection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SonarHit {
    /// Reflection point in the world frame, metres.
    pub point: [f64; 2],
    /// Distance from the vessel, metres (at most the sonar range).
    pub distance: f64,
}

/// The vessel pose a scan starts from.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Beam angles relative to the heading, the authors' way: `-angle/2 + i * angle/(n - 1)`.
pub(crate) fn beam_angles(spread: f64) -> [f64; N_BEAMS] {
    let phi = spread / (N_BEAMS as f64 - 1.0);
    let first = -spread / 2.0;
    let mut angles = [0.0; N_BEAMS];
    for (i, a) in angles.iter_mut().enumerate() {
        *a = first + i as f64 * phi;
    }
    angles
}

fn norm(v: [f64; 2]) -> f64 {
    numpy_norm(v[0], v[1])
}

/// Up to this many obstacles the preselection lives on the stack.
const STACK_OBSTACLES: usize = 32;

/// Calls `scan` with the indices, in list order, of the obstacles that can reflect within
/// `range`.
fn with_candidates<R>(pose: &Pose, obstacles: &[Obstacle], range: f64, scan: impl FnOnce(&[usize]) -> R) -> R {
    let can_reflect = |o: &Obstacle| {
        let dx = o.x - pose.x;
        let dy = o.y - pose.y;
        let reach = range + o.r + PRESELECT_MARGIN;
        dx * dx + dy * dy <= reach * reach
    };
    if obstacles.len() <= STACK_OBSTACLES {
        let mut buf = [0usize; STACK_OBSTACLES];
        let mut n = 0;
        for (i, o) in obstacles.iter().enumerate() {
            if can_reflect(o) {
                buf[n] = i;
                n += 1;
            }
        }
        scan(&buf[..n])
    } else {
        let candidates: Vec<usize> = (0..obstacles.len()).filter(|&i| can_reflect(&obstacles[i])).collect();
        scan(&candidates)
    }
}

/// What every beam of one scan searches: the vessel's pose, the obstacles, the indices of
/// those that can reflect, the sonar's range.
#[derive(Clone, Copy)]
pub(crate) struct Search<'a> {
    pose: &'a Pose,
    obstacles: &'a [Obstacle],
    candidates: &'a [usize],
    range: f64,
}

/// One beam's search at `angle` (theta + the beam's relative angle, not wrapped):
/// [`compat_beam`] (the authors') or [`strict_beam`] (exact).
pub(crate) type Beam = fn(&Search<'_>, f64) -> Option<SonarHit>;

/// The sonar: every beam searched by `beam` over the obstacles that can reflect within `range`.
pub(crate) fn scan(
    beam: Beam,
    pose: &Pose,
    obstacles: &[Obstacle],
    rel_angles: &[f64; N_BEAMS],
    range: f64,
) -> [Option<SonarHit>; N_BEAMS] {
    with_candidates(pose, obstacles, range, |candidates| {
        let mut hits = [None; N_BEAMS];
        if candidates.is_empty() {
            return hits;
        }
        for (hit, rel) in hits.iter_mut().zip(rel_angles.iter()) {
            *hit = beam(&Search { pose, obstacles, candidates, range }, pose.theta + rel);
        }
        hits
    })
}

/// The authors' `sonar_reflection`, to the operation.
///
/// Per obstacle in list order:
/// intersect the beam's infinite line with the circle (`y = y0 + K (x - x0)`, K = tan(angle),
/// or the vertical line `x = x0` within [`VERTICAL_TOLERANCE`] of pi/2 or 3 pi/2); keep the
/// intersection nearer to the vessel; drop it if farther than `range` or behind the vessel.
/// Once the beam has a reflection, the first later obstacle whose hit is not closer ends the
/// beam's search (`break`).
pub(crate) fn compat_beam(search: &Search<'_>, angle: f64) -> Option<SonarHit> {
    let Search { pose, obstacles, candidates, range } = *search;
    let (x0, y0) = (pose.x, pose.y);
    let vertical = (angle - PI / 2.0).abs() < VERTICAL_TOLERANCE || (angle - 3.0 * PI / 2.0).abs() < VERTICAL_TOLERANCE;
    let (dir_x, dir_y) = (angle.cos(), angle.sin());
    let k = if vertical { 0.0 } else { angle.tan() };
    let mut best: Option<SonarHit> = None;
    for &i in candidates {
        let obs = &obstacles[i];
        let (p1, p2) = if vertical {
            let m = obs.r * obs.r - (x0 - obs.x) * (x0 - obs.x);
            if m < 0.0 {
                continue;
            }
            let s = m.sqrt();
            ([x0, obs.y - s], [x0, obs.y + s])
        } else {
            let a = 1.0 + k * k;
            let offset = y0 - k * x0 - obs.y;
            let b = 2.0 * k * offset - 2.0 * obs.x;
            let c = obs.x * obs.x + offset * offset - obs.r * obs.r;
            let delta = b * b - 4.0 * a * c;
            if delta < 0.0 {
                continue;
            }
            let s = delta.sqrt();
            let xa = (-b - s) / (2.0 * a);
            let xb = (-b + s) / (2.0 * a);
            ([xa, y0 + k * (xa - x0)], [xb, y0 + k * (xb - x0)])
        };
        let v1 = [p1[0] - x0, p1[1] - y0];
        let v2 = [p2[0] - x0, p2[1] - y0];
        let (n1, n2) = (norm(v1), norm(v2));
        let (v, dist) = if n1 < n2 { (v1, n1) } else { (v2, n2) };
        if dist > range {
            continue;
        }
        if v[0] * dir_x + v[1] * dir_y < 0.0 {
            continue;
        }
        if let Some(found) = best
            && dist >= found.distance
        {
            break;
        }
        best = Some(SonarHit { point: [v[0] + x0, v[1] + y0], distance: dist });
    }
    best
}

/// Exact sonar: the nearest point along the beam's ray (distance `t >= 0`, at most `range`)
/// where it meets any obstacle's circle; from inside a circle that is the exit point.
pub(crate) fn strict_beam(search: &Search<'_>, angle: f64) -> Option<SonarHit> {
    let Search { pose, obstacles, candidates, range } = *search;
    let (dx, dy) = (angle.cos(), angle.sin());
    let mut nearest = f64::INFINITY;
    for &i in candidates {
        let obs = &obstacles[i];
        // |f + t d|^2 = r^2 with f = pose - centre, |d| = 1: t^2 + 2 b t + c = 0.
        let fx = pose.x - obs.x;
        let fy = pose.y - obs.y;
        let b = fx * dx + fy * dy;
        let c = fx * fx + fy * fy - obs.r * obs.r;
        let disc = b * b - c;
        if disc < 0.0 {
            continue;
        }
        let s = disc.sqrt();
        let t_near = -b - s;
        let t = if t_near >= 0.0 { t_near } else { -b + s };
        if t >= 0.0 && t <= range && t < nearest {
            nearest = t;
        }
    }
    // The hit point only for a hit (a miss costs no arithmetic).
    if nearest.is_finite() {
        Some(SonarHit { point: [pose.x + nearest * dx, pose.y + nearest * dy], distance: nearest })
    } else {
        None
    }
}

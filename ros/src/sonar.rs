//! The 11 sonar beams from `sensor_msgs/LaserScan` or `sensor_msgs/Range`.
//!
//! Beam k (0..11) looks at `theta_k = -60 + 12 k` degrees from the bow, counter-clockwise
//! positive: REP 103's body frame (x forward, y to port, z up) is the paper's vessel frame,
//! so beam 0 is 60 degrees to starboard, beam 5 dead ahead, beam 10 60 degrees to port. A
//! beam is a point in that frame, or (0, 0) for "no reflection within 10 m" (the
//! observation's encoding), exactly as the MAVLink mode's OBSTACLE_DISTANCE mapping
//! (`eddy_mav::sonar`):
//!
//! - **LaserScan** (any `angle_min`, `angle_increment` of either sign, any ray count, any
//!   coverage up to a full turn): beam k takes the ray nearest `theta_k`, angles compared
//!   modulo a full turn; a tie (the beam exactly between two rays) takes the lower index. The
//!   ray must lie within half an increment of `theta_k`, else the beam is *uncovered* (the
//!   scan does not look there). The point is `r * (cos, sin)(theta_k)` (the beam's own
//!   direction, not the ray's, as for OBSTACLE_DISTANCE's sectors). No reflection (0, 0)
//!   when: the beam is uncovered, `r` is NaN or infinite (REP 117's +Inf "nothing in
//!   range", -Inf "too close" and NaN "invalid" alike), `r < range_min`, `r > range_max`, or
//!   `r > 10` m (the paper's sonar range). A scan whose `angle_min` or `angle_increment` is
//!   not finite, or whose increment is 0, covers no beam. The scan's frame is taken as the
//!   body frame (no TF: mount the sensor at the hull's origin facing forward, or give the
//!   node a scan already in the body frame).
//! - **Range**, one reading per beam: the beam is named by the reading's `frame_id`,
//!   `<prefix>K` with K in 0..=10 (prefix the `range_frame_prefix` parameter, default
//!   `sonar_beam_`): `sonar_beam_0` ... `sonar_beam_10`; the same validity rules with
//!   `min_range` / `max_range`, and the beam's own direction (the ranger's orientation is not
//!   read). Other frame ids are refused (counted on the diagnostics).
//!
//! Readings are f32 like the messages; the point's product `r * cos` is done in f32 with the
//! MAVLink mode's direction table ([`eddy_mav::sonar::BEAM_DIRECTIONS`]).

use eddy_core::N_BEAMS;
use eddy_core::observation::SONAR_RANGE;
use eddy_mav::sonar::BEAM_DIRECTIONS;

use crate::msg::{LaserScan, Range};

/// Beam k's angle, rad (counter-clockwise from the bow), in f64.
pub fn beam_angle(beam: usize) -> f64 {
    (-60.0 + 12.0 * beam as f64).to_radians()
}

/// The point of a range `r` on `beam` with the valid interval `[min, max]`.
pub fn point(beam: usize, r: f32, min: f32, max: f32) -> [f32; 2] {
    // NaN fails every comparison: a NaN `min` or `max` refuses every reading too.
    let valid = r.is_finite() && r >= min && r <= max && r <= SONAR_RANGE;
    if !valid {
        return [0.0, 0.0];
    }
    let Some([c, s]) = BEAM_DIRECTIONS.get(beam).copied() else { return [0.0, 0.0] };
    [r * c, r * s]
}

/// The index of the ray nearest `theta` (rad), or None if no ray lies within half an
/// increment of it (modulo a full turn).
pub fn nearest_ray(theta: f64, angle_min: f32, increment: f32, count: usize) -> Option<usize> {
    let (a0, inc) = (f64::from(angle_min), f64::from(increment));
    if !a0.is_finite() || !inc.is_finite() || inc == 0.0 || count == 0 {
        return None;
    }
    let turn = std::f64::consts::TAU;
    // The angular distance from ray i to theta, wrapped into [-pi, pi].
    let distance = |i: usize| {
        let d = (a0 + i as f64 * inc - theta).rem_euclid(turn);
        if d > std::f64::consts::PI { turn - d } else { d }
    };
    // Rays per turn, and theta's position in rays from ray 0, in [0, per_turn).
    let per_turn = turn / inc.abs();
    let n = ((theta - a0) / inc).rem_euclid(per_turn);
    let below = n.floor();
    let mut best: Option<(usize, f64)> = None;
    // The two rays around theta, and ray 0 (theta just below a full turn from it).
    for candidate in [below, below + 1.0, 0.0] {
        if !(candidate >= 0.0 && candidate < count as f64) {
            continue;
        }
        let i = candidate as usize;
        let d = distance(i);
        if best.is_none_or(|(j, bd)| d < bd || (d == bd && i < j)) {
            best = Some((i, d));
        }
    }
    // Half an increment, with a little room for the rounding of the angles above.
    let (i, d) = best?;
    (d <= inc.abs() * 0.5 * (1.0 + 1e-9) + 1e-12).then_some(i)
}

/// The 11 points of a scan, and which beams it does not cover (bit k set: beam k).
pub fn from_scan(scan: &LaserScan) -> ([[f32; 2]; N_BEAMS], u16) {
    let mut out = [[0.0; 2]; N_BEAMS];
    let mut uncovered = 0u16;
    for (beam, slot) in out.iter_mut().enumerate() {
        match nearest_ray(beam_angle(beam), scan.angle_min, scan.angle_increment, scan.ranges.len()) {
            Some(i) => {
                let r = scan.ranges.get(i).copied().unwrap_or(f32::NAN);
                *slot = point(beam, r, scan.range_min, scan.range_max);
            }
            None => uncovered |= 1 << beam,
        }
    }
    (out, uncovered)
}

/// The beam a Range reading is for (its `frame_id` is `prefix` + K, K in 0..=10).
pub fn range_beam(range: &Range, prefix: &str) -> Option<usize> {
    let k = range.header.frame_id.trim_start_matches('/').strip_prefix(prefix)?;
    // Digits only ("+5", " 5", "05" refused: one spelling per beam).
    if k.is_empty() || !k.bytes().all(|b| b.is_ascii_digit()) || (k.len() > 1 && k.starts_with('0')) {
        return None;
    }
    k.parse::<usize>().ok().filter(|&b| b < N_BEAMS)
}

/// The point of a Range reading on its beam.
pub fn from_range(range: &Range, beam: usize) -> [f32; 2] {
    point(beam, range.range, range.min_range, range.max_range)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(angle_min: f32, increment: f32, ranges: Vec<f32>) -> LaserScan {
        LaserScan {
            angle_min,
            angle_increment: increment,
            range_min: 0.1,
            range_max: 30.0,
            ranges,
            ..LaserScan::default()
        }
    }

    #[test]
    fn a_360_ray_scan_from_minus_pi() {
        // 1 degree per ray from -180: beam k's ray is 180 - 60 + 12 k = 120 + 12 k.
        let mut ranges = vec![f32::INFINITY; 360];
        for k in 0..N_BEAMS {
            ranges[120 + 12 * k] = 1.0 + k as f32 * 0.5;
        }
        let s = scan(-std::f32::consts::PI, std::f32::consts::PI / 180.0, ranges);
        let (points, uncovered) = from_scan(&s);
        assert_eq!(uncovered, 0);
        for (k, p) in points.iter().enumerate() {
            let r = 1.0 + k as f32 * 0.5;
            let [c, s] = BEAM_DIRECTIONS[k];
            assert_eq!(*p, [r * c, r * s], "beam {k}");
        }
    }

    #[test]
    fn wraps_clockwise_and_partial_scans() {
        // From 0 counter-clockwise over a full turn, 4 degrees per ray: beam 0 (-60 = 300
        // degrees) is ray 75, beam 10 (+60) ray 15.
        let mut ranges = vec![f32::NAN; 90];
        ranges[75] = 2.0;
        ranges[15] = 3.0;
        let (points, uncovered) = from_scan(&scan(0.0, 4f32.to_radians(), ranges));
        assert_eq!(uncovered, 0);
        assert_eq!(points[0], point(0, 2.0, 0.1, 30.0));
        assert_eq!(points[10], point(10, 3.0, 0.1, 30.0));
        assert_eq!(points[5], [0.0, 0.0], "NaN: no reflection");
        // Clockwise from +90 degrees, 6 per ray, 31 rays (to -90): beam 5 (0) is ray 15.
        let mut ranges = vec![f32::INFINITY; 31];
        ranges[15] = 4.0;
        let (points, uncovered) = from_scan(&scan(90f32.to_radians(), -6f32.to_radians(), ranges));
        assert_eq!((uncovered, points[5]), (0, [4.0, 0.0]));
        // A forward 40-degree scan (-20..+20) covers only beams 4, 5, 6 (-12, 0, +12).
        let s = scan(-20f32.to_radians(), 1f32.to_radians(), vec![5.0; 41]);
        let (points, uncovered) = from_scan(&s);
        assert_eq!(uncovered, 0b111_1000_1111);
        assert_eq!(points[5], [5.0, 0.0]);
        assert_eq!(points[0], [0.0, 0.0]);
    }

    #[test]
    fn validity_rules() {
        let s = LaserScan { range_min: 0.5, range_max: 8.0, ..scan(0.0, 0.0, vec![]) };
        for (r, valid) in [(0.4, false), (0.5, true), (8.0, true), (8.1, false), (f32::NEG_INFINITY, false)] {
            assert_eq!(point(5, r, s.range_min, s.range_max) != [0.0, 0.0], valid, "{r}");
        }
        assert_eq!(point(5, 10.5, 0.0, 100.0), [0.0, 0.0], "beyond the paper's 10 m");
        assert_eq!(point(5, 10.0, 0.0, 100.0), [10.0, 0.0]);
        // Degenerate geometry covers nothing and never panics.
        for (a, inc, n) in [(f32::NAN, 0.1, 10), (0.0, 0.0, 10), (0.0, f32::INFINITY, 10), (f32::NEG_INFINITY, 1.0, 3)]
        {
            let (points, uncovered) = from_scan(&scan(a, inc, vec![1.0; n]));
            assert_eq!((points, uncovered), ([[0.0; 2]; N_BEAMS], 0x7FF), "{a} {inc} {n}");
        }
        for (a, inc, n) in [(0.0, 1e-30, 5), (1e30, 1.0, 3), (0.0, -1e-38, usize::from(u16::MAX))] {
            let _ = from_scan(&scan(a, inc, vec![1.0; n]));
        }
        // A ray exactly between two beams' worth: the tie takes the lower index.
        assert_eq!(nearest_ray(0.5, 0.0, 1.0, 4), Some(0));
    }

    #[test]
    fn range_frames() {
        let r = |id: &str| Range {
            header: crate::msg::Header { frame_id: id.into(), ..Default::default() },
            ..Range::default()
        };
        assert_eq!(range_beam(&r("sonar_beam_0"), "sonar_beam_"), Some(0));
        assert_eq!(range_beam(&r("/sonar_beam_10"), "sonar_beam_"), Some(10));
        for bad in ["sonar_beam_11", "sonar_beam_", "sonar_beam_05", "sonar_beam_+5", "sonar_5", "base_link"] {
            assert_eq!(range_beam(&r(bad), "sonar_beam_"), None, "{bad}");
        }
    }
}

//! The 11 sonar beams from what an autopilot or a proximity sensor sends.
//!
//! Beam k (0..11) looks at `-60 + 12 k` degrees from the bow, counter-clockwise positive
//! (SPEC section 3: beam 0 is 60 degrees to starboard, beam 5 dead ahead, beam 10 60 degrees
//! to port); in MAVLink's FRD body frame (clockwise positive) that is a bearing of
//! `60 - 12 k` degrees. Each beam is a point in the vessel frame (x forward, y to port), or
//! (0, 0) for "no reflection within 10 m", the observation's own encoding.
//!
//! - **OBSTACLE_DISTANCE_3D** (what eddy-sim sends; exact): `obstacle_id` = beam, `frame` =
//!   MAV_FRAME_BODY_FRD, the point is `(x, -y)` bit for bit; `x = y = 0` is "no reflection".
//!   `min_distance` / `max_distance` are not applied (a float distance check could move a
//!   point on the range limit across it).
//! - **OBSTACLE_DISTANCE** (72 sectors, cm; a real rangefinder through the autopilot): beam k
//!   takes the sector whose centre is nearest its FRD bearing, `i = round(((60 - 12 k) -
//!   angle_offset) mod 360 / increment)` (`increment_f` if set, else `increment`); the
//!   point is `d * (cos, sin)(-60 + 12 k deg)` with `d = distances[i] / 100` m. No reflection
//!   (0, 0) when: `i >= 72`, `distances[i] == UINT16_MAX` (unknown / unused), `distances[i] >
//!   max_distance` (the message's "no obstacle"), `distances[i] < min_distance`, or `d > 10`
//!   m (the paper's sonar range). Not bit-exact to eddy-sim's world (centimetres).
//! - **DISTANCE_SENSOR**, one per beam: `id` = beam, `current_distance` in cm, the same
//!   validity rules and the beam's own direction (`orientation` is not used).

use eddy_core::N_BEAMS;
use eddy_core::observation::SONAR_RANGE;
use mavlink::dialects::ardupilotmega::{
    DISTANCE_SENSOR_DATA, MavFrame, OBSTACLE_DISTANCE_3D_DATA, OBSTACLE_DISTANCE_DATA,
};

/// cos and sin of beam k's angle `-60 + 12 k` degrees (counter-clockwise from the bow),
/// rounded from the f64 values once (pinned by a test against `f64::cos`/`sin`).
pub const BEAM_DIRECTIONS: [[f32; 2]; N_BEAMS] = to_f32(BEAM_DIRECTIONS_F64);

// Evaluated at compile time only (a `const` initialiser): an index out of range is a build error.
#[allow(clippy::indexing_slicing)]
const fn to_f32(table: [[f64; 2]; N_BEAMS]) -> [[f32; 2]; N_BEAMS] {
    let mut out = [[0.0; 2]; N_BEAMS];
    let mut k = 0;
    while k < N_BEAMS {
        out[k] = [table[k][0] as f32, table[k][1] as f32];
        k += 1;
    }
    out
}

const BEAM_DIRECTIONS_F64: [[f64; 2]; N_BEAMS] = [
    [0.5000000000000001, -0.8660254037844386],
    [0.6691306063588582, -0.7431448254773942],
    [0.8090169943749475, -0.5877852522924731],
    [0.9135454576426009, -0.4067366430758002],
    [0.9781476007338057, -0.20791169081775934],
    [1.0, 0.0],
    [0.9781476007338057, 0.20791169081775934],
    [0.9135454576426009, 0.4067366430758002],
    [0.8090169943749475, 0.5877852522924731],
    [0.6691306063588582, 0.7431448254773942],
    [0.5000000000000001, 0.8660254037844386],
];

/// Beam k's bearing in MAVLink's FRD body frame, degrees clockwise from the bow.
pub fn frd_bearing(beam: usize) -> f32 {
    60.0 - 12.0 * beam as f32
}

/// The point of an OBSTACLE_DISTANCE_3D reading (None: not in MAV_FRAME_BODY_FRD).
pub fn from_3d(m: &OBSTACLE_DISTANCE_3D_DATA) -> Option<[f32; 2]> {
    if m.frame != MavFrame::MAV_FRAME_BODY_FRD {
        return None;
    }
    Some(if m.x == 0.0 && m.y == 0.0 { [0.0, 0.0] } else { [m.x, -m.y] })
}

fn point(beam: usize, cm: u16, min_cm: u16, max_cm: u16) -> [f32; 2] {
    if cm == u16::MAX || cm > max_cm || cm < min_cm {
        return [0.0, 0.0];
    }
    let d = f32::from(cm) / 100.0;
    let Some([c, s]) = BEAM_DIRECTIONS.get(beam).copied() else { return [0.0, 0.0] };
    if d > SONAR_RANGE { [0.0, 0.0] } else { [d * c, d * s] }
}

/// OBSTACLE_DISTANCE's extension fields `increment_f` and `angle_offset` (MAVLink 2
/// extensions, bytes 158..166 of the payload; absent = 0), read from the received payload.
pub fn sector_geometry(payload: &[u8]) -> (f32, f32) {
    let field = |at: usize| {
        let mut bytes = [0u8; 4];
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = payload.get(at + i).copied().unwrap_or(0);
        }
        f32::from_le_bytes(bytes)
    };
    (field(158), field(162))
}

/// The 11 points of an OBSTACLE_DISTANCE message (see the module's mapping); `payload` is
/// the received payload (for the extension fields).
pub fn from_sectors(m: &OBSTACLE_DISTANCE_DATA, payload: &[u8]) -> [[f32; 2]; N_BEAMS] {
    let (increment_f, angle_offset) = sector_geometry(payload);
    let increment = if increment_f > 0.0 { increment_f } else { f32::from(m.increment) };
    let mut out = [[0.0; 2]; N_BEAMS];
    if increment.is_nan() || increment <= 0.0 || !angle_offset.is_finite() {
        return out;
    }
    for (beam, slot) in out.iter_mut().enumerate() {
        let delta = libm::fmodf(libm::fmodf(frd_bearing(beam) - angle_offset, 360.0) + 360.0, 360.0);
        let sector = libm::roundf(delta / increment) as usize;
        if let Some(&cm) = m.distances.get(sector) {
            *slot = point(beam, cm, m.min_distance, m.max_distance);
        }
    }
    out
}

/// The point of one DISTANCE_SENSOR reading, for beam `m.id`.
pub fn from_distance_sensor(m: &DISTANCE_SENSOR_DATA) -> [f32; 2] {
    point(usize::from(m.id), m.current_distance, m.min_distance, m.max_distance)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directions_are_the_beams() {
        for (k, [c, s]) in BEAM_DIRECTIONS.iter().enumerate() {
            let a = (-60.0 + 12.0 * k as f64).to_radians();
            assert_eq!((*c, *s), (a.cos() as f32, a.sin() as f32), "beam {k}");
        }
    }

    #[test]
    fn sectors_map_to_beams() {
        // 72 sectors of 5 degrees from 90 degrees to port (-90) clockwise: beam 5 (ahead,
        // bearing 0) is sector 18, beam 0 (bearing 60) sector 30, beam 10 (bearing -60) sector 6.
        let mut m = OBSTACLE_DISTANCE_DATA {
            distances: [u16::MAX; 72],
            min_distance: 20,
            max_distance: 2000,
            increment: 5,
            ..OBSTACLE_DISTANCE_DATA::default()
        };
        let mut payload = [0u8; 167];
        payload[162..166].copy_from_slice(&(-90.0f32).to_le_bytes()); // angle_offset
        m.distances[18] = 500;
        m.distances[30] = 250;
        m.distances[6] = 2001; // beyond max_distance: no obstacle
        m.distances[7] = 10; // below min_distance, and not a beam's sector anyway
        let points = from_sectors(&m, &payload);
        assert_eq!(points[5], [5.0, 0.0]);
        assert_eq!(points[0], [2.5 * 0.5, 2.5 * -0.8660254]);
        assert_eq!(points[10], [0.0, 0.0]);
        assert_eq!(points[3], [0.0, 0.0], "unknown (UINT16_MAX)");
        m.distances[18] = 1500; // 15 m: beyond the paper's 10 m sonar
        assert_eq!(from_sectors(&m, &payload)[5], [0.0, 0.0]);
        assert_eq!(from_sectors(&m, &[])[0], [0.0, 0.0], "no offset: sector 12 (60 deg) is unknown");
    }
}

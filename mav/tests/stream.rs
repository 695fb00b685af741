//! The fuzz target's property (`tests/common/stream_check.rs`) on stable, in the normal test run:
//! pseudo-random bytes, valid streams from eddy-mav's encoder, and those streams with bytes
//! flipped, cut and spliced. `cargo fuzz run mav_stream` (in `mav/fuzz`, nightly) searches
//! further.

include!("common/stream_check.rs");

use eddy_core::Observation;
use eddy_mav::dialect::MavMessage;
use eddy_mav::mavlink::MavHeader;
use eddy_mav::{Companion, CompanionConfig, Encoded};

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

/// A valid stream: the messages eddy-sim's autopilot sends for one period, and the board's.
pub fn valid_stream() -> Vec<u8> {
    let mut obs = Observation::ZERO;
    obs.velocity = [0.5, -0.25];
    obs.goal = [20.0, 7.5];
    obs.sonar[3] = [2.0, -1.5];
    let mut messages: Vec<MavMessage> = Vec::new();
    messages.push(eddy_mav::encode_config(
        &eddy_link::PlannerConfig {
            planner: eddy_link::PlannerKind::Apf,
            risk: eddy_link::RiskConfig::Adaptive,
            taus: eddy_link::TauConfig::Paper,
        },
        1,
        191,
    ));
    let c = Companion::new(CompanionConfig::default());
    messages.push(c.setpoint(eddy_core::Action::SAFE, &obs));
    messages.push(Companion::heartbeat());
    messages.push(Companion::safe_text(eddy_mav::SafeReason::SonarStale(3)));
    let mut out = Vec::new();
    for (i, m) in messages.iter().enumerate() {
        let header = MavHeader { system_id: 1, component_id: 1, sequence: i as u8 };
        out.extend_from_slice(Encoded::new(header, m).bytes());
    }
    out
}

#[test]
fn random_and_damaged_streams_never_fault() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let valid = valid_stream();
    check_stream(&valid);
    for round in 0..3000 {
        let mut data = if round % 3 == 0 {
            (0..(rng.next() % 600) as usize).map(|_| rng.next() as u8).collect::<Vec<u8>>()
        } else {
            valid.clone()
        };
        if round % 3 != 0 {
            for _ in 0..1 + rng.next() % 4 {
                let i = (rng.next() as usize) % data.len();
                match rng.next() % 3 {
                    0 => data[i] ^= 1 << (rng.next() % 8),
                    1 => data.truncate(i),
                    _ => data.insert(i, 0xFD),
                }
                if data.is_empty() {
                    break;
                }
            }
        }
        check_stream(&data);
    }
}

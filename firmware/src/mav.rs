//! MAVLink mode (feature `mavlink`): the board is a companion computer on an autopilot's
//! bus instead of eddy-link's request/response peer. The protocol logic is eddy-mav's
//! [`Companion`] (shared with eddy-sim's autopilot); this loop only moves bytes, runs the
//! planner and sends what the companion says.
//!
//! At boot: one HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) and a STATUSTEXT
//! `eddy boot iqn=CRC dqn=CRC reset=N` (the CRC-32 of each embedded weight file as HELLO
//! reports it, 0 if absent or refused; the reset cause's number). The planner is the first
//! usable of IQN (adaptive phi, the paper's taus), DQN, APF until a configure command
//! (MAV_CMD_USER_1, [`eddy_mav::encode_config`]) selects another; the board answers it
//! with COMMAND_ACK. Ids and a goal are build-time settings: `EDDY_MAV_SYSTEM_ID` (1),
//! `EDDY_MAV_COMPONENT_ID` (191), `EDDY_MAV_AUTOPILOT_SYSTEM_ID` (1),
//! `EDDY_MAV_AUTOPILOT_COMPONENT_ID` (1), `EDDY_MAV_GOAL_NED` (`north,east` in m; none).

use eddy_core::Action;
use eddy_link::{
    FallbackReason, PlannerConfig, PlannerKind, ResetCause, ResetInfo, RiskConfig, TauConfig, WeightsState,
};
use eddy_mav::companion::Writer;
use eddy_mav::dialect::{MavMessage, MavSeverity};
use eddy_mav::{Companion, CompanionConfig, Encoded, FrameParser, SafeReason, Tick};

use crate::boot;
use crate::hw::board;
use crate::service::{Active, Service};

fn setting<T: core::str::FromStr>(value: Option<&str>, default: T) -> T {
    value.and_then(|v| v.trim().parse().ok()).unwrap_or(default)
}

fn companion_config() -> CompanionConfig {
    let defaults = CompanionConfig::default();
    let goal_ned = option_env!("EDDY_MAV_GOAL_NED").and_then(|text| {
        let (north, east) = text.split_once(',')?;
        Some([north.trim().parse().ok()?, east.trim().parse().ok()?])
    });
    CompanionConfig {
        system_id: setting(option_env!("EDDY_MAV_SYSTEM_ID"), defaults.system_id),
        component_id: setting(option_env!("EDDY_MAV_COMPONENT_ID"), defaults.component_id),
        autopilot_system: setting(option_env!("EDDY_MAV_AUTOPILOT_SYSTEM_ID"), defaults.autopilot_system),
        autopilot_component: setting(option_env!("EDDY_MAV_AUTOPILOT_COMPONENT_ID"), defaults.autopilot_component),
        goal_ned,
    }
}

struct Link {
    companion: Companion,
}

impl Link {
    fn send(&mut self, message: &MavMessage) {
        if let Some(frame) = Encoded::sent(self.companion.next_header(), message) {
            board::write_bytes(frame.bytes());
        }
    }

    fn safe(&mut self, reason: SafeReason) {
        self.send(&Companion::safe_text(reason));
        let setpoint = self.companion.safe_setpoint();
        self.send(&setpoint);
    }
}

fn boot_text(reset: ResetInfo) -> MavMessage {
    let crc = |status: eddy_link::WeightsStatus| if status.state == WeightsState::Valid { status.crc32 } else { 0 };
    let mut buf = [0u8; 50];
    let mut w = Writer { buf: &mut buf, len: 0 };
    w.put("eddy boot iqn=");
    w.hex(crc(boot::check_iqn()));
    w.put(" dqn=");
    w.hex(crc(boot::check_dqn()));
    w.put(" reset=");
    w.num(reset.cause as u32);
    let n = w.len;
    Companion::status_text(MavSeverity::MAV_SEVERITY_INFO, buf.get(..n).unwrap_or(&[]))
}

/// The MAVLink service loop; never returns. It alone feeds the watchdog.
pub fn run(service: &Service<'_>, reset: ResetInfo) -> ! {
    let mut link = Link { companion: Companion::new(companion_config()) };
    // After a watchdog, panic or fault reset the board holds the safe setpoint until a
    // configure command (as eddy-link's mode holds until CONFIG); after power-on it starts
    // the first usable default.
    let defaults = [PlannerKind::Iqn, PlannerKind::Dqn, PlannerKind::Apf];
    let mut planner = if reset.cause == ResetCause::PowerOn {
        defaults
            .iter()
            .find_map(|&planner| {
                service.build(&PlannerConfig { planner, risk: RiskConfig::Adaptive, taus: TauConfig::Paper }).ok()
            })
            .unwrap_or(Active::Hold(FallbackReason::NotConfigured))
    } else {
        Active::Hold(FallbackReason::AfterReset)
    };
    let mut parser = FrameParser::new();
    if link.companion.heartbeat_due() {
        link.send(&Companion::heartbeat());
    }
    link.send(&boot_text(reset));
    loop {
        board::watchdog_feed();
        let Some(byte) = board::try_read_byte() else { continue };
        // Refused frames (bad CRC, unknown id, signed, undecodable) are counted and dropped.
        let Some(Ok(received)) = parser.push_used(byte) else { continue };
        let tick = link.companion.receive(&received.header, &received.message, parser.last_payload());
        if link.companion.heartbeat_due() {
            link.send(&Companion::heartbeat());
        }
        match tick {
            None => {}
            Some(Tick::Safe(reason)) => link.safe(reason),
            Some(Tick::Decide(obs)) => {
                let report = planner.decide(&obs);
                match (report.fallback, Action::from_index(usize::from(report.action))) {
                    (None, Some(action)) => {
                        let setpoint = link.companion.setpoint(action, &obs);
                        link.send(&setpoint);
                    }
                    (reason, _) => link.safe(SafeReason::Planner(reason.unwrap_or(FallbackReason::NonFiniteOutput))),
                }
            }
            Some(Tick::Configure(config)) => {
                let built = config.map(|c| service.build(&c));
                let accepted = matches!(built, Some(Ok(_)));
                if let Some(Ok(p)) = built {
                    planner = p;
                }
                link.send(&Companion::command_ack(accepted));
            }
        }
    }
}

//! The firmware's MAVLink mode in QEMU (feature `mavlink`), with eddy-sim as the autopilot.
//!
//! - whole paper-protocol episodes over MAVLink equal the same episodes over eddy-link
//!   (`mav:SPEC` against `fw:SPEC`: every action, outcome, step count, energy and return);
//! - each stale input (sonar, heartbeat, odometry), a missing goal and a planner fallback give
//!   the declared safe setpoint and a STATUSTEXT saying why, and the board recovers;
//! - bad input (bad CRC, unknown id, truncated, signed, wrong system id) is refused without a
//!   fault;
//! - pymavlink (an independent implementation, `tests/pymav_peer.py`) decodes everything the
//!   board sends and the board accepts what pymavlink encodes.
//!
//! Needs `qemu-system-arm`, the `thumbv7em-none-eabihf` target and, for the last test,
//! `python3` with pymavlink (`scripts/test.sh` installs it). The authors' weights are
//! converted from `../shared/reference` (`EDDY_REFERENCE`) at run time; `EDDY_MAV_EPISODES`
//! sets the number of IQN episodes compared (default 10).

use std::path::{Path, PathBuf};
use std::process::Command;

use eddy_core::{Action, ApfPlanner, Architecture, Observation, Planner};
use eddy_hil::mav::MavBoard;
use eddy_hil::{FwEvaluation, Link, QemuOptions, build_mav_image, evaluate_fw, firmware_target_dir};
use eddy_link::{PlannerConfig, PlannerKind, RiskConfig, TauConfig};
use eddy_mav::dialect::{MavMessage, SET_POSITION_TARGET_LOCAL_NED_DATA};
use eddy_mav::mavlink::MavHeader;
use eddy_mav::{Encoded, SETPOINT_TYPE_MASK, setpoint_action};
use eddy_sim::harness::LoopConfig;
use eddy_sim::planner_spec::PlannerSpec;
use eddy_sim::scenario::Scenario;
use eddy_sim::scenario_file::load_scenario_list;
use eddy_sim::weights_io;
use eddy_sim::world::Mode;

fn reference() -> PathBuf {
    std::env::var_os("EDDY_REFERENCE")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference"))
}

fn weight_file(json: &str, arch: Architecture, name: &str) -> PathBuf {
    let dir = firmware_target_dir().join("test-weights");
    std::fs::create_dir_all(&dir).expect("weights directory");
    let bytes = weights_io::import_json(&reference().join(json), arch).unwrap_or_else(|e| panic!("{e}"));
    let path = dir.join(name);
    if std::fs::read(&path).ok().as_deref() != Some(bytes.as_slice()) {
        weights_io::write_atomic(&path, &bytes).unwrap_or_else(|e| panic!("{e}"));
    }
    path
}

fn scenarios(n: usize) -> Vec<Scenario> {
    let path = reference().join("paper_protocol/scenarios_tc1.json");
    let set = load_scenario_list(&path).unwrap_or_else(|e| panic!("{e}"));
    set.scenarios.into_iter().take(n).collect()
}

fn same_episodes(what: &str, fw: &FwEvaluation, mav: &FwEvaluation) -> usize {
    assert_eq!(fw.episodes.len(), mav.episodes.len(), "{what}");
    let mut actions = 0;
    for (a, b) in fw.episodes.iter().zip(&mav.episodes) {
        let (x, y) = (&a.record, &b.record);
        let at = format!("{what}, scenario {}", a.scenario);
        assert_eq!(a.scenario, b.scenario, "{at}");
        assert_eq!(x.actions, y.actions, "{at}: actions");
        assert_eq!((x.outcome, x.steps, x.fallbacks), (y.outcome, y.steps, y.fallbacks), "{at}");
        assert_eq!(x.energy.to_bits(), y.energy.to_bits(), "{at}: energy");
        assert_eq!(x.total_reward.to_bits(), y.total_reward.to_bits(), "{at}: return");
        assert_eq!(x.time.to_bits(), y.time.to_bits(), "{at}: time");
        actions += x.actions.len();
    }
    actions
}

fn compare(spec: &str, scenarios: &[Scenario]) {
    let spec: PlannerSpec = spec.parse().unwrap_or_else(|e| panic!("{e}"));
    let config = LoopConfig::default();
    let options = QemuOptions::default();
    let (fw, mav) = std::thread::scope(|s| {
        let fw = s.spawn(|| evaluate_fw(&spec, Link::Uart, scenarios, Mode::Compat, &config, 1, &options, &|_| {}));
        let mav = evaluate_fw(&spec, Link::Mavlink, scenarios, Mode::Compat, &config, 1, &options, &|_| {});
        (fw.join().expect("fw thread").unwrap_or_else(|e| panic!("fw:{}: {e}", spec.text)), mav)
    });
    let mav = mav.unwrap_or_else(|e| panic!("mav:{}: {e}", spec.text));
    let n = same_episodes(&spec.text, &fw, &mav);
    let outcomes: Vec<_> = mav.episodes.iter().map(|e| format!("{:?}", e.record.outcome)).collect();
    eprintln!(
        "{}: {} episodes, {n} actions equal over MAVLink and eddy-link; outcomes {outcomes:?}",
        spec.text,
        scenarios.len()
    );
    assert!(n > 20 * scenarios.len(), "too few decisions to mean anything");
}

#[test]
fn episodes_over_mavlink_equal_episodes_over_eddy_link() {
    let iqn = weight_file("iqn_seed3/iqn_seed3_weights.json", Architecture::Iqn, "iqn_seed3.eddy");
    let dqn = weight_file("dqn_seed3/dqn_seed3_weights.json", Architecture::Dqn, "dqn_seed3.eddy");
    let n = std::env::var("EDDY_MAV_EPISODES").ok().and_then(|v| v.parse().ok()).unwrap_or(10);
    let set = scenarios(n);
    compare(&format!("iqn:{}", iqn.display()), &set);
    compare(&format!("iqn:{},phi=0.5,taus=random:7", iqn.display()), &set[..set.len().min(3)]);
    compare(&format!("dqn:{}", dqn.display()), &set[..set.len().min(3)]);
    compare("apf", &set[..set.len().min(3)]);
    compare("ba", &set[..set.len().min(3)]);
}

fn sample_observation() -> Observation {
    let mut obs = Observation::ZERO;
    obs.velocity = [0.8, -0.15];
    obs.goal = [31.5, 12.25];
    obs.sonar[4] = [3.5, -0.75];
    obs.sonar[5] = [4.0, 0.0];
    obs
}

const ALL: [usize; 11] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10];
const APF: PlannerConfig =
    PlannerConfig { planner: PlannerKind::Apf, risk: RiskConfig::Adaptive, taus: TauConfig::Paper };

fn apf_board() -> MavBoard {
    let image = build_mav_image(None, None).unwrap_or_else(|e| panic!("{e}"));
    let mut board = MavBoard::spawn_qemu(&image, &QemuOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    assert!(board.boot.text.starts_with("eddy boot iqn=00000000 dqn=00000000"), "{}", board.boot.text);
    assert!(board.configure(&APF).expect("configure"), "APF refused");
    board
}

fn texts(board: &mut MavBoard) -> Vec<String> {
    board
        .take_messages()
        .into_iter()
        .filter_map(|r| match r.message {
            MavMessage::STATUSTEXT(s) => {
                let bytes: [u8; 50] = s.text.into();
                let end = bytes.iter().position(|&b| b == 0).unwrap_or(50);
                Some(String::from_utf8_lossy(&bytes[..end]).into_owned())
            }
            _ => None,
        })
        .collect()
}

fn assert_safe(setpoint: &SET_POSITION_TARGET_LOCAL_NED_DATA, texts: &[String], why: &str) {
    assert_eq!((setpoint.vx, setpoint.vy, setpoint.yaw_rate), (0.0, 0.0, 0.0), "{why}: not the safe setpoint");
    assert_eq!(setpoint_action(setpoint), Some(Action::SAFE), "{why}");
    assert!(texts.iter().any(|t| t == &format!("eddy safe: {why}")), "{why}: texts {texts:?}");
}

fn assert_normal(board: &mut MavBoard, obs: &Observation) {
    let want = ApfPlanner::new().decide(obs).action;
    let setpoint = board.period(obs, &ALL, true, true).expect("period").expect("setpoint");
    let t = texts(board);
    assert!(t.iter().all(|t| !t.starts_with("eddy safe")), "{t:?}");
    assert_eq!(setpoint_action(&setpoint), Some(want));
    assert_eq!(setpoint.type_mask.bits(), SETPOINT_TYPE_MASK);
    assert_eq!(setpoint.yaw_rate.to_bits(), (-(want.turn_rate() as f32)).to_bits());
    let target = (obs.velocity[0] + want.acceleration() as f32 * 0.5).clamp(0.0, 2.0);
    assert_eq!(setpoint.vx.to_bits(), target.to_bits());
}

#[test]
fn each_stale_input_gives_the_safe_setpoint_and_says_why() {
    let mut board = apf_board();
    let obs = sample_observation();
    assert_normal(&mut board, &obs);
    assert_normal(&mut board, &obs);

    // Sonar: beam 3 stops; stale once its last reading is more than 1 s old (the third period).
    let without_3: Vec<usize> = ALL.iter().copied().filter(|&b| b != 3).collect();
    for _ in 0..2 {
        let sp = board.period(&obs, &without_3, true, true).expect("period").expect("setpoint");
        assert!(setpoint_action(&sp).is_some() && texts(&mut board).is_empty(), "stale too early");
    }
    let sp = board.period(&obs, &without_3, true, true).expect("period").expect("setpoint");
    assert_safe(&sp, &texts(&mut board), "sonar stale, beam 3");
    assert_normal(&mut board, &obs);

    // Heartbeat: lost once the last one is more than 3 s old.
    let mut lost = None;
    for period in 0..10 {
        let sp = board.period(&obs, &ALL, false, true).expect("period").expect("setpoint");
        let t = texts(&mut board);
        if t.iter().any(|t| t.contains("heartbeat lost")) {
            assert_safe(&sp, &t, "autopilot heartbeat lost");
            lost = Some(period);
            break;
        }
    }
    // The last heartbeat was at most 1 s before the first silent period: lost in period 4..=7.
    assert!(matches!(lost, Some(4..=7)), "{lost:?}");
    assert_normal(&mut board, &obs);

    // Odometry: SYSTEM_TIME keeps the clock going without vessel state; stale after 1 s.
    let start = board.time_ms;
    for _ in 0..2 {
        assert!(board.period(&obs, &ALL, true, false).expect("period").is_none());
    }
    let t = board.time_ms;
    assert!(board.period(&obs, &ALL, true, false).expect("period").is_none());
    let sp = board.setpoint_at(t).expect("the odometry-stale setpoint");
    let log = board.take_messages();
    let early = log.iter().any(|r| {
        matches!(&r.message, MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) if u64::from(m.time_boot_ms) >= start && u64::from(m.time_boot_ms) < t)
    });
    assert!(!early, "a setpoint before the odometry timeout");
    board.log = log;
    assert_safe(&sp, &texts(&mut board), "odometry stale");
    assert_normal(&mut board, &obs);

    // The planner's own fallback: a non-finite observation.
    let mut nan = obs;
    nan.velocity[1] = f32::NAN;
    let sp = board.period(&nan, &ALL, true, true).expect("period").expect("setpoint");
    assert_safe(&sp, &texts(&mut board), "planner fallback non-finite observation");
    assert_normal(&mut board, &obs);

    // No goal: a new configuration forgets the old one; the stream without a goal.
    assert!(board.configure(&APF).expect("configure"));
    let t = board.time_ms;
    for beam in ALL {
        board.send(&MavBoard::sonar_message(&obs, beam, t)).expect("send");
    }
    board.send(&MavBoard::autopilot_heartbeat()).expect("send");
    board.send(&MavBoard::odometry_message(&obs, t)).expect("send");
    board.time_ms += 500;
    let sp = board.setpoint_at(t).expect("setpoint");
    assert_safe(&sp, &texts(&mut board), "no goal");
    assert_normal(&mut board, &obs);
    board.shutdown();
}

#[test]
fn bad_input_is_refused_without_a_fault() {
    let mut board = apf_board();
    let obs = sample_observation();
    assert_normal(&mut board, &obs);
    let t = board.time_ms;
    let odometry = Encoded::new(
        MavHeader { system_id: 1, component_id: 1, sequence: 200 },
        &MavBoard::odometry_message(&obs, t + 100_000),
    );
    let good = odometry.bytes().to_vec();
    // Bad CRC (one payload bit), unknown message id, signed, truncated (completed by
    // garbage), pure garbage, and a valid frame from another system id: all far in the
    // future, so any of them taken would move the board's clock and show.
    let mut bad_crc = good.clone();
    bad_crc[14] ^= 0x04;
    let mut unknown = good.clone();
    unknown[7..10].copy_from_slice(&[0x21, 0x43, 0x00]);
    let mut signed = good.clone();
    signed[2] = 0x01;
    let mut truncated = good[..good.len() - 7].to_vec();
    truncated.extend_from_slice(&[0u8; 7]);
    for bytes in [&bad_crc, &unknown, &signed, &truncated, &vec![0xFD; 3], &vec![0x55; 300]] {
        board.write(bytes).expect("write");
    }
    board.send_from((7, 1), &MavBoard::odometry_message(&obs, t + 200_000)).expect("send");
    board.send_from((1, 191), &MavBoard::odometry_message(&obs, t + 300_000)).expect("send");
    // A clean tail (enough to end any frame the garbage opened), then a normal period.
    board.write(&[0u8; 280]).expect("write");
    assert_normal(&mut board, &obs);
    assert_normal(&mut board, &obs);
    let log = board.take_messages();
    assert!(
        log.iter().all(|r| !matches!(&r.message, MavMessage::STATUSTEXT(s) if s.text.to_str().is_ok_and(|t| t.starts_with("eddy boot")))),
        "the board restarted"
    );
    let late = log
        .iter()
        .any(|r| matches!(&r.message, MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) if u64::from(m.time_boot_ms) > t + 10_000));
    assert!(!late, "a refused frame moved the board's clock");
    board.shutdown();
}

fn python() -> String {
    std::env::var("EDDY_PYTHON").unwrap_or_else(|_| "python3".to_owned())
}

fn peer() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pymav_peer.py")
}

#[test]
fn pymavlink_decodes_the_board_and_the_board_accepts_pymavlink() {
    let check = Command::new(python()).args(["-c", "import pymavlink"]).status();
    assert!(
        check.is_ok_and(|s| s.success()),
        "pymavlink is missing: `pip install pymavlink` (scripts/test.sh installs it; EDDY_PYTHON names the interpreter)"
    );
    let mut board = apf_board();
    let obs = sample_observation();
    for _ in 0..3 {
        assert_normal(&mut board, &obs);
    }
    for _ in 0..2 {
        board.period(&obs, &ALL, true, true).expect("period").expect("setpoint");
    }
    // Board -> pymavlink: every frame, with its id, sequence, CRC and fields.
    let dump = firmware_target_dir().join(format!("mav-board-bytes-{}.bin", std::process::id()));
    std::fs::write(&dump, &board.received_bytes).expect("write dump");
    let out = Command::new(python()).arg(peer()).arg("decode").arg(&dump).output().expect("python");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let decoded: Vec<serde_json::Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).expect("json")).collect();
    let ours = board.take_messages();
    assert!(decoded.iter().all(|d| d.get("bad").is_none()), "pymavlink refused bytes: {decoded:?}");
    assert_eq!(decoded.len() as u64, board.frames, "frames pymavlink and eddy-mav found");
    let mut names = std::collections::BTreeMap::new();
    for (i, d) in decoded.iter().enumerate() {
        assert_eq!((d["sys"].as_u64(), d["comp"].as_u64()), (Some(1), Some(191)), "{d}");
        assert_eq!(d["seq"].as_u64(), Some(i as u64 % 256), "the board's sequence numbers count up: {d}");
        *names.entry(d["name"].as_str().unwrap_or("?").to_owned()).or_insert(0) += 1;
    }
    // pymavlink's view of the messages eddy-mav decoded (the last frames of the dump).
    for (r, d) in ours.iter().rev().zip(decoded.iter().rev()) {
        use eddy_mav::mavlink::Message as _;
        assert_eq!(d["id"].as_u64(), Some(u64::from(r.message.message_id())), "{d}");
        assert_eq!(d["seq"].as_u64(), Some(u64::from(r.header.sequence)));
        match &r.message {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                let f = &d["fields"];
                assert_eq!(f["type_mask"].as_u64(), Some(u64::from(SETPOINT_TYPE_MASK)));
                assert_eq!(f["coordinate_frame"].as_u64(), Some(8), "MAV_FRAME_BODY_NED");
                assert_eq!((f["target_system"].as_u64(), f["target_component"].as_u64()), (Some(1), Some(1)));
                for (name, value) in [("vx", m.vx), ("yaw_rate", m.yaw_rate), ("afx", m.afx)] {
                    assert_eq!(f[name].as_f64(), Some(f64::from(value)), "{name}: {d}");
                }
                assert_eq!(f["time_boot_ms"].as_u64(), Some(u64::from(m.time_boot_ms)));
            }
            MavMessage::HEARTBEAT(_) => {
                let f = &d["fields"];
                assert_eq!((f["type"].as_u64(), f["autopilot"].as_u64()), (Some(18), Some(8)), "{d}");
            }
            MavMessage::COMMAND_ACK(_) => {
                assert_eq!((d["fields"]["command"].as_u64(), d["fields"]["result"].as_u64()), (Some(31010), Some(0)));
            }
            _ => {}
        }
    }
    eprintln!(
        "pymavlink decoded {} frames from the board, all CRCs good, sequence 0..: {names:?}; {} checked field by field",
        decoded.len(),
        ours.len()
    );
    assert!(names.get("SET_POSITION_TARGET_LOCAL_NED").copied().unwrap_or(0) >= 4, "{names:?}");
    assert!(names.get("HEARTBEAT").copied().unwrap_or(0) >= 2, "{names:?}");
    assert!(names.contains_key("STATUSTEXT") && names.contains_key("COMMAND_ACK"), "{names:?}");
    let _ = std::fs::remove_file(&dump);

    // pymavlink -> board: one action period encoded by pymavlink; the board decides on it
    // exactly as on eddy-mav's own encoding.
    for obs in [obs, {
        let mut o = obs;
        o.velocity = [1.25, 0.5];
        o.sonar[4] = [0.0; 2];
        o
    }] {
        let t = board.time_ms;
        let request = serde_json::json!({
            "t": t,
            "obs": obs.to_array().iter().map(|&v| f64::from(v)).collect::<Vec<_>>(),
            "seq0": 17,
        });
        let mut child = Command::new(python())
            .arg(peer())
            .arg("encode")
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("python");
        std::io::Write::write_all(&mut child.stdin.take().expect("stdin"), request.to_string().as_bytes())
            .expect("request");
        let out = child.wait_with_output().expect("python");
        assert!(out.status.success());
        board.write(&out.stdout).expect("write");
        board.time_ms += 500;
        let sp = board.setpoint_at(t).expect("the setpoint for pymavlink's stream");
        assert!(texts(&mut board).is_empty());
        assert_eq!(setpoint_action(&sp), Some(ApfPlanner::new().decide(&obs).action));
        assert_normal(&mut board, &obs);
    }
    board.shutdown();
}

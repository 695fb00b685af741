//! eddy-ros's decode path (issue 31 part 5): a sequence of serialized samples, each on one of
//! the node's input topics, through `sample::feed` into a node (scan mode or Range mode) with
//! the APF planner, the way the DDS loop gives them.
//!
//! Input: byte 0 picks the sonar mode (even: LaserScan, odd: Range); then records of
//! `[topic byte][length u16 LE][that many bytes]` (topic byte mod 5: odometry, goal, scan,
//! range, clock). Seeds are well-formed samples of every type from the crate's encoder.
//!
//! Checked beyond "no panic" (and no hang, no abort):
//! - a sample either decodes, or is refused and counted (`refused_samples` grows by one);
//! - a sample that decodes re-encodes to bytes that decode to the same message (checked on
//!   the message, for every type);
//! - every decision the clock gives: the action is one of the 9; the command is finite; with
//!   a safe reason, the command is the safe command (all zeros) and the diagnostics are at
//!   ERROR level and name the reason; without one, the command is `command(action, obs)`.
#![no_main]

use eddy_core::ApfPlanner;
use eddy_ros::msg::{self, Clock, LaserScan, Odometry, PoseStamped, Range, level};
use eddy_ros::node::{SAFE_COMMAND, command};
use eddy_ros::sample::feed;
use eddy_ros::{Node, NodeConfig, SonarSource, Topic};
use libfuzzer_sys::fuzz_target;

const INPUTS: [Topic; 5] = [Topic::Odometry, Topic::Goal, Topic::Scan, Topic::Range, Topic::Clock];

fn round_trip<T: serde::Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug>(bytes: &[u8]) {
    if let Ok(m) = msg::decode::<T>(bytes) {
        let again = msg::encode(&m).expect("a decoded message encodes");
        let back = msg::decode::<T>(&again).expect("an encoded message decodes");
        // NaN fields compare unequal: compare the bits through Debug.
        assert_eq!(format!("{m:?}"), format!("{back:?}"), "decode -> encode -> decode changed the message");
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, mut rest)) = data.split_first() else { return };
    let sonar = if mode % 2 == 0 { SonarSource::Scan } else { SonarSource::Range { prefix: "sonar_beam_".into() } };
    let config = NodeConfig { name: "fuzz".into(), planner: "apf".into(), weights_crc32: None, sonar };
    let mut node = Node::new(config, ApfPlanner);
    while let [t, l0, l1, tail @ ..] = rest {
        let len = usize::from(u16::from_le_bytes([*l0, *l1])).min(tail.len());
        let (bytes, next) = tail.split_at(len);
        rest = next;
        let topic = INPUTS[usize::from(*t) % INPUTS.len()];
        match topic {
            Topic::Odometry => round_trip::<Odometry>(bytes),
            Topic::Goal => round_trip::<PoseStamped>(bytes),
            Topic::Scan => round_trip::<LaserScan>(bytes),
            Topic::Range => round_trip::<Range>(bytes),
            _ => round_trip::<Clock>(bytes),
        }
        let refused_before = node.stats.refused_samples;
        match feed(&mut node, topic, bytes) {
            Err(_) => assert_eq!(node.stats.refused_samples, refused_before + 1, "a refusal is counted"),
            Ok(None) => {}
            Ok(Some(out)) => {
                assert!(out.action.index() < 9);
                let c = &out.cmd_vel;
                for v in [c.linear.x, c.linear.y, c.linear.z, c.angular.x, c.angular.y, c.angular.z] {
                    assert!(v.is_finite(), "a command is not finite: {c:?}");
                }
                let status = out.diagnostics.status.first().expect("one status");
                if out.reasons.is_empty() {
                    let obs = out.observation.expect("a decision has its observation");
                    assert_eq!(format!("{c:?}"), format!("{:?}", command(out.action, &obs)));
                    assert_eq!(status.level, level::OK);
                } else {
                    assert_eq!(format!("{c:?}"), format!("{SAFE_COMMAND:?}"), "safe reasons, other command");
                    assert_eq!(status.level, level::ERROR);
                    let named = status.values.iter().filter(|kv| kv.key == "safe_reason").count();
                    assert_eq!(named, out.reasons.len(), "every reason on the diagnostics");
                }
            }
        }
    }
});

//! The seeds of the decode-path fuzz target (`ros/fuzz`, `decode_samples`) are exactly what
//! this file builds with the crate's encoder, and each, fed to a node the way the target
//! feeds it, decodes every sample and ends in a decision without a safe reason.
//!
//! Regenerate with `EDDY_WRITE_FUZZ_SEEDS=1 cargo test -p eddy-ros --test fuzz_seeds`.

use std::path::PathBuf;

use eddy_core::{ApfPlanner, N_BEAMS};
use eddy_ros::msg::{Clock, Header, LaserScan, Odometry, PoseStamped, Quaternion, Range, Time, encode};
use eddy_ros::sample::feed;
use eddy_ros::{Node, NodeConfig, SonarSource, Topic};

const S: i64 = 1_000_000_000;
/// The target's topic byte of each input (its `INPUTS` order).
const CODES: [(Topic, u8); 5] =
    [(Topic::Odometry, 0), (Topic::Goal, 1), (Topic::Scan, 2), (Topic::Range, 3), (Topic::Clock, 4)];

fn header(t: i64, frame: &str) -> Header {
    Header { stamp: Time::from_nanos(t), frame_id: frame.into() }
}

fn record(out: &mut Vec<u8>, topic: Topic, bytes: &[u8]) {
    let code = CODES.iter().find(|(t, _)| *t == topic).map(|c| c.1).unwrap();
    out.push(code);
    out.extend_from_slice(&u16::try_from(bytes.len()).unwrap().to_le_bytes());
    out.extend_from_slice(bytes);
}

fn odom(t: i64) -> Vec<u8> {
    let mut m = Odometry { header: header(t, "odom"), child_frame_id: "base_link".into(), ..Odometry::default() };
    m.pose.pose.position.x = 3.0;
    m.pose.pose.position.y = -2.0;
    m.pose.pose.orientation = Quaternion { x: 0.0, y: 0.0, z: 0.3f64.sin(), w: 0.3f64.cos() };
    m.twist.twist.linear.x = 1.2;
    encode(&m).unwrap()
}

fn goal() -> Vec<u8> {
    let mut g = PoseStamped { header: header(0, "odom"), ..PoseStamped::default() };
    g.pose.position.x = 40.0;
    g.pose.position.y = 25.0;
    encode(&g).unwrap()
}

fn clock(t: i64) -> Vec<u8> {
    encode(&Clock { clock: Time::from_nanos(t) }).unwrap()
}

fn seeds() -> Vec<(&'static str, Vec<u8>)> {
    let t = 2 * S;
    // Scan mode: 11 rays on the beams, and a denser 360-ray scan.
    let scan = |n: usize| {
        let inc = if n == N_BEAMS { 12f32.to_radians() } else { std::f32::consts::TAU / n as f32 };
        let start = if n == N_BEAMS { (-60f32).to_radians() } else { -std::f32::consts::PI };
        let m = LaserScan {
            header: header(t, "base_link"),
            angle_min: start,
            angle_increment: inc,
            range_min: 0.1,
            range_max: 20.0,
            ranges: (0..n).map(|k| if k % 3 == 0 { 4.0 + k as f32 * 0.01 } else { f32::INFINITY }).collect(),
            ..LaserScan::default()
        };
        encode(&m).unwrap()
    };
    let mut out = Vec::new();
    for (name, n) in [("scan_11.bin", N_BEAMS), ("scan_360.bin", 360)] {
        let mut s = vec![0u8];
        record(&mut s, Topic::Odometry, &odom(t));
        record(&mut s, Topic::Goal, &goal());
        record(&mut s, Topic::Scan, &scan(n));
        record(&mut s, Topic::Clock, &clock(t));
        out.push((name, s));
    }
    // Range mode: one Range per beam.
    let mut s = vec![1u8];
    record(&mut s, Topic::Odometry, &odom(t));
    record(&mut s, Topic::Goal, &goal());
    for k in 0..N_BEAMS {
        let m = Range {
            header: header(t, &format!("sonar_beam_{k}")),
            min_range: 0.1,
            max_range: 10.0,
            range: if k == 5 { 3.5 } else { f32::INFINITY },
            ..Range::default()
        };
        record(&mut s, Topic::Range, &encode(&m).unwrap());
    }
    record(&mut s, Topic::Clock, &clock(t));
    out.push(("range_11.bin", s));
    out
}

#[test]
fn committed_fuzz_seeds_are_current_and_decide() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/decode_samples");
    let write = std::env::var_os("EDDY_WRITE_FUZZ_SEEDS").is_some();
    for (name, bytes) in seeds() {
        let path = dir.join(name);
        if write {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &bytes).unwrap();
        }
        let committed = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(committed == bytes, "{name} is stale: regenerate (module docs)");
        // Fed as the target feeds it.
        let sonar =
            if bytes[0] % 2 == 0 { SonarSource::Scan } else { SonarSource::Range { prefix: "sonar_beam_".into() } };
        let config = NodeConfig { name: "seed".into(), planner: "apf".into(), weights_crc32: None, sonar };
        let mut node = Node::new(config, ApfPlanner);
        let mut rest = &bytes[1..];
        let mut last = None;
        while let [t, l0, l1, tail @ ..] = rest {
            let len = usize::from(u16::from_le_bytes([*l0, *l1]));
            let (sample, next) = tail.split_at(len);
            rest = next;
            let topic = CODES[usize::from(*t) % CODES.len()].0;
            if let Some(out) = feed(&mut node, topic, sample).unwrap_or_else(|e| panic!("{name}: {e}")) {
                last = Some(out);
            }
        }
        let out = last.unwrap_or_else(|| panic!("{name}: no decision"));
        assert!(out.reasons.is_empty(), "{name}: {:?}", out.reasons);
    }
}

//! Bad input on the bus (issue 31 part 5), through the decode path the DDS loop takes
//! (`sample::feed`): samples of the wrong type or size, truncated and huge LaserScans, NaN
//! fields, a goal in another frame, the node's own outputs (a Twist, a DiagnosticArray) fed
//! back on its inputs, and a remapping that would make it read its own commands. Each is
//! refused and counted, or answered with the safe command and its reason on the diagnostics;
//! the node recovers when good input returns; nothing panics.

use eddy_core::{Action, Decision, N_BEAMS, Observation, Planner};
use eddy_ros::msg::{
    Clock, DiagnosticArray, DiagnosticStatus, Header, KeyValue, LaserScan, Odometry, PoseStamped, Quaternion, Range,
    Time, Twist, encode, level,
};
use eddy_ros::node::{DECISION_PERIOD_NS, SAFE_COMMAND};
use eddy_ros::sample::feed;
use eddy_ros::{Node, NodeConfig, Output, SafeReason, SonarSource, Topic};

/// Answers a fixed action and counts the observations it was asked on.
struct Fixed(u32);

impl Planner for Fixed {
    fn decide(&mut self, _: &Observation) -> Decision {
        self.0 += 1;
        Decision::action_only(Action::ALL[7])
    }
}

const S: i64 = 1_000_000_000;
const INPUTS: [Topic; 5] = [Topic::Odometry, Topic::Goal, Topic::Scan, Topic::Range, Topic::Clock];

fn node(sonar: SonarSource) -> Node<Fixed> {
    Node::new(NodeConfig { name: "eddy_ros".into(), planner: "test".into(), weights_crc32: None, sonar }, Fixed(0))
}

fn header(t: i64, frame: &str) -> Header {
    Header { stamp: Time::from_nanos(t), frame_id: frame.into() }
}

fn odom(t: i64) -> Vec<u8> {
    let mut m = Odometry { header: header(t, "odom"), child_frame_id: "base_link".into(), ..Odometry::default() };
    m.pose.pose.orientation = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };
    m.twist.twist.linear.x = 1.0;
    encode(&m).unwrap()
}

fn goal(frame: &str) -> Vec<u8> {
    let mut g = PoseStamped { header: header(0, frame), ..PoseStamped::default() };
    g.pose.position.x = 30.0;
    encode(&g).unwrap()
}

fn scan(t: i64, rays: usize) -> LaserScan {
    LaserScan {
        header: header(t, "base_link"),
        angle_min: -std::f32::consts::PI,
        angle_increment: std::f32::consts::TAU / rays as f32,
        range_min: 0.1,
        range_max: 30.0,
        ranges: (0..rays).map(|k| 2.0 + (k % 7) as f32).collect(),
        ..LaserScan::default()
    }
}

fn clock(t: i64) -> Vec<u8> {
    encode(&Clock { clock: Time::from_nanos(t) }).unwrap()
}

/// Good odometry, goal and scan at `t`, then the clock: the decision.
fn good_period(n: &mut Node<Fixed>, t: i64) -> Output {
    feed(n, Topic::Odometry, &odom(t)).unwrap();
    feed(n, Topic::Goal, &goal("odom")).unwrap();
    feed(n, Topic::Scan, &encode(&scan(t, 360)).unwrap()).unwrap();
    feed(n, Topic::Clock, &clock(t)).unwrap().expect("a decision is due")
}

fn assert_safe(out: &Output, reasons: &[SafeReason]) {
    assert_eq!(out.reasons, reasons);
    assert_eq!((out.cmd_vel, out.action), (SAFE_COMMAND, Action::SAFE));
    let status = &out.diagnostics.status[0];
    assert_eq!(status.level, level::ERROR);
    for r in reasons {
        assert!(status.values.iter().any(|kv| kv.key == "safe_reason" && kv.value == r.text()), "{r:?}");
    }
}

fn refused(out: &Output) -> u64 {
    let status = &out.diagnostics.status[0];
    let kv = status.values.iter().find(|kv| kv.key == "refused_samples").expect("refused_samples on diagnostics");
    kv.value.parse().unwrap()
}

/// Samples of the other types (and the node's own outputs), on each input topic: a refusal,
/// counted, or a message of that topic whose content the node judges like any other.
#[test]
fn wrong_types_and_own_outputs_on_every_input_are_refused_or_judged() {
    let own_twist = encode(&Twist { linear: eddy_ros::msg::Vector3 { x: 1.2, y: 0.0, z: 0.0 }, ..Twist::default() });
    let own_diag = encode(&DiagnosticArray {
        header: header(S, ""),
        status: vec![DiagnosticStatus {
            level: level::OK,
            name: "eddy_ros: planner".into(),
            message: "deciding".into(),
            hardware_id: String::new(),
            values: vec![KeyValue { key: "action".into(), value: "4".into() }],
        }],
    });
    let others: Vec<(&str, Vec<u8>)> = vec![
        ("odometry", odom(S)),
        ("goal", goal("odom")),
        ("scan", encode(&scan(S, 11)).unwrap()),
        ("range", encode(&Range { header: header(S, "sonar_beam_3"), range: 2.0, ..Range::default() }).unwrap()),
        ("clock", clock(S)),
        ("the node's own cmd_vel", own_twist.unwrap()),
        ("the node's own diagnostics", own_diag.unwrap()),
    ];
    for topic in INPUTS {
        for (what, bytes) in &others {
            let mut n = node(SonarSource::Scan);
            let before = n.stats.refused_samples;
            match feed(&mut n, topic, bytes) {
                Err(_) => assert_eq!(n.stats.refused_samples, before + 1, "{what} on {topic:?}: refused, counted"),
                Ok(_) => assert_eq!(n.stats.refused_samples, before, "{what} on {topic:?}: taken"),
            }
            // Whatever was taken, the next period is a defined answer: with the other
            // inputs missing, the safe command with its reasons.
            let out = n.on_time(10 * S).expect("a decision is due");
            assert!(out.action.index() < 9);
            if !out.reasons.is_empty() {
                assert_safe(&out, &out.reasons.clone());
            }
        }
    }
}

#[test]
fn truncated_samples_are_refused_counted_then_the_input_goes_stale_and_recovers() {
    let mut n = node(SonarSource::Scan);
    let t = 2 * S;
    let out = good_period(&mut n, t);
    assert!(out.reasons.is_empty(), "{:?}", out.reasons);
    assert_eq!(refused(&out), 0);
    // Every strict prefix of a good scan (and of a good odometry), on their topics.
    let whole = encode(&scan(t, 360)).unwrap();
    let mut cut = 0;
    for len in 0..whole.len() {
        if feed(&mut n, Topic::Scan, &whole[..len]).is_err() {
            cut += 1;
        }
    }
    assert_eq!(cut, whole.len(), "every truncated scan is refused");
    let whole = encode(&Odometry::default()).unwrap();
    for len in 0..whole.len() {
        assert!(feed(&mut n, Topic::Odometry, &whole[..len]).is_err(), "odometry cut at {len}");
    }
    // Truncated clock samples: refused and counted as well (the fuzzer's first find).
    let whole = clock(t);
    for len in 0..whole.len() {
        let before = n.stats.refused_samples;
        assert!(feed(&mut n, Topic::Clock, &whole[..len]).is_err(), "clock cut at {len}");
        assert_eq!(n.stats.refused_samples, before + 1, "clock cut at {len}: counted");
    }
    // The clock goes on; fresh odometry, but no valid scan since t: stale after 1 s.
    feed(&mut n, Topic::Odometry, &odom(t + S + DECISION_PERIOD_NS)).unwrap();
    let out = feed(&mut n, Topic::Clock, &clock(t + S + DECISION_PERIOD_NS)).unwrap().unwrap();
    assert_safe(&out, &[SafeReason::ScanStale]);
    assert_eq!(refused(&out), n.stats.refused_samples);
    assert!(n.stats.refused_samples >= 2 * 100, "{}", n.stats.refused_samples);
    // Recovery.
    let out = good_period(&mut n, t + 2 * S);
    assert!(out.reasons.is_empty() && out.action == Action::ALL[7]);
}

#[test]
fn huge_and_degenerate_scans_give_a_defined_answer() {
    let mut n = node(SonarSource::Scan);
    let t = 2 * S;
    // One million rays (4 MB): decoded and mapped.
    feed(&mut n, Topic::Odometry, &odom(t)).unwrap();
    feed(&mut n, Topic::Goal, &goal("odom")).unwrap();
    feed(&mut n, Topic::Scan, &encode(&scan(t, 1_000_000)).unwrap()).unwrap();
    let out = feed(&mut n, Topic::Clock, &clock(t)).unwrap().unwrap();
    assert!(out.reasons.is_empty(), "{:?}", out.reasons);
    let obs = out.observation.unwrap();
    assert!(obs.sonar.iter().all(|p| p[0].is_finite() && p[1].is_finite()));
    // NaN and infinite geometry, empty and one-ray scans: no reflection where a beam is not
    // covered, never a NaN in the observation.
    let t = t + DECISION_PERIOD_NS;
    for (angle_min, inc, rays) in [
        (f32::NAN, 0.01, 100),
        (0.0, f32::NAN, 100),
        (0.0, f32::INFINITY, 100),
        (f32::INFINITY, 0.1, 10),
        (0.0, 0.0, 10),
        (0.0, 0.1, 0),
        (0.0, 0.1, 1),
    ] {
        let m = LaserScan { angle_min, angle_increment: inc, ..scan(t, rays) };
        feed(&mut n, Topic::Odometry, &odom(t)).unwrap();
        feed(&mut n, Topic::Scan, &encode(&m).unwrap()).unwrap();
        let out = n.on_time(t).or_else(|| n.on_time(t + DECISION_PERIOD_NS));
        if let Some(obs) = out.and_then(|o| o.observation) {
            assert!(obs.sonar.iter().flatten().all(|x| x.is_finite()), "{angle_min} {inc} {rays}");
        }
    }
    // NaN ranges on the beams: no reflection anywhere.
    let t = 10 * S;
    let mut m = LaserScan { angle_min: (-60f32).to_radians(), angle_increment: 12f32.to_radians(), ..scan(t, N_BEAMS) };
    m.ranges = vec![f32::NAN; N_BEAMS];
    // (The loop above gave the clock back in time: the node forgot its inputs.)
    feed(&mut n, Topic::Goal, &goal("odom")).unwrap();
    feed(&mut n, Topic::Odometry, &odom(t)).unwrap();
    feed(&mut n, Topic::Scan, &encode(&m).unwrap()).unwrap();
    let out = feed(&mut n, Topic::Clock, &clock(t)).unwrap().expect("a decision is due");
    assert!(out.reasons.is_empty(), "{:?}", out.reasons);
    assert_eq!(out.observation.unwrap().sonar, [[0.0; 2]; N_BEAMS]);
}

#[test]
fn nan_fields_and_a_goal_in_another_frame_give_the_safe_command() {
    let mut n = node(SonarSource::Scan);
    let t = 2 * S;
    assert!(good_period(&mut n, t).reasons.is_empty());
    // NaN in the odometry's position: the goal vector is NaN.
    let mut m = Odometry { header: header(t + S, "odom"), child_frame_id: "base_link".into(), ..Odometry::default() };
    m.pose.pose.orientation.w = 1.0;
    m.pose.pose.position.x = f64::NAN;
    feed(&mut n, Topic::Odometry, &encode(&m).unwrap()).unwrap();
    feed(&mut n, Topic::Scan, &encode(&scan(t + S, 360)).unwrap()).unwrap();
    let out = feed(&mut n, Topic::Clock, &clock(t + S)).unwrap().unwrap();
    assert_safe(&out, &[SafeReason::NonFiniteObservation]);
    // A NaN goal.
    feed(&mut n, Topic::Odometry, &odom(t + 2 * S)).unwrap();
    let mut g = PoseStamped { header: header(0, "odom"), ..PoseStamped::default() };
    g.pose.position.y = f64::NAN;
    feed(&mut n, Topic::Goal, &encode(&g).unwrap()).unwrap();
    feed(&mut n, Topic::Scan, &encode(&scan(t + 2 * S, 360)).unwrap()).unwrap();
    let out = feed(&mut n, Topic::Clock, &clock(t + 2 * S)).unwrap().unwrap();
    assert_safe(&out, &[SafeReason::NonFiniteObservation]);
    // A goal in the map frame.
    feed(&mut n, Topic::Goal, &goal("map")).unwrap();
    feed(&mut n, Topic::Odometry, &odom(t + 3 * S)).unwrap();
    feed(&mut n, Topic::Scan, &encode(&scan(t + 3 * S, 360)).unwrap()).unwrap();
    let out = feed(&mut n, Topic::Clock, &clock(t + 3 * S)).unwrap().unwrap();
    assert_safe(&out, &[SafeReason::GoalFrame { goal: "map".into(), odometry: "odom".into() }]);
    // Recovery, and the planner was asked only on good observations.
    assert!(good_period(&mut n, t + 4 * S).reasons.is_empty());
    assert_eq!(n.planner().0, 2);
}

#[test]
fn a_remapping_onto_another_topic_of_the_node_is_refused() {
    let args = |s: &str| s.split_whitespace().map(str::to_owned).collect::<Vec<_>>();
    for (remap, names) in [
        ("-r cmd_vel:=odom", ["odom", "cmd_vel"]),
        ("-r /diagnostics:=/usv/scan -r __ns:=/usv", ["scan", "/diagnostics"]),
        ("-r scan:=goal_pose", ["goal_pose", "scan"]),
        ("-r range:=/clock", ["range", "/clock"]),
    ] {
        let e = eddy_ros::args::parse(&args(&format!("--ros-args -p planner:=apf {remap}")), |_| None).unwrap_err();
        assert!(e.contains(&format!("`{}` and `{}`", names[0], names[1])), "{remap}: {e}");
    }
    // Distinct names are fine.
    eddy_ros::args::parse(&args("--ros-args -p planner:=apf -r cmd_vel:=/boat/cmd -r odom:=/boat/odom"), |_| None)
        .unwrap();
}

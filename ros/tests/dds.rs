//! eddy-ros on DDS against an independent ROS 2 participant: Eclipse Cyclone DDS (the
//! `cyclonedds` Python package, scripts/test.sh installs it) running ros/tests/peer.py, with
//! its own definitions of the ROS 2 messages, ROS 2's type names, topic prefix and QoS.
//!
//! **Only this machine**: each test runs the peer and the node in a network namespace it
//! creates (`unshare -n` as root, else `unshare --net --map-root-user`) with only `lo` up,
//! multicast on and the multicast route on it: nothing can leave the machine. If the
//! namespace cannot be made the test fails when CI=true, and skips with a loud message
//! otherwise.
//!
//! The expected commands are computed here, independently of the node's code: the
//! observation straight from the scenario's numbers (pose, velocity, goal, the distance on
//! each beam), the action from the host planner (`iqn:weights/iqn.eddy`), the setpoint from
//! the MAVLink mode's rule; the expected safe reasons from the documented timeouts.

use std::path::{Path, PathBuf};
use std::process::Command;

use eddy_core::{N_BEAMS, Observation, Planner};
use eddy_mav::sonar::BEAM_DIRECTIONS;
use eddy_ros::msg::{Header, LaserScan, Odometry, Point, Pose, PoseStamped, Quaternion, Range, Time, Twist, Vector3};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use serde_json::{Value, json};

const T0: i64 = 1_000_000_000;
const STEP: i64 = 500_000_000;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn python() -> String {
    std::env::var("EDDY_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// The namespace prefix that works here, or None (after failing in CI or skipping loudly).
fn namespace() -> Option<Vec<&'static str>> {
    match eddy_ros::netns::namespace_prefix() {
        Ok(prefix) => Some(prefix),
        Err(why) => {
            let msg = format!("eddy-ros DDS test: {why}");
            if std::env::var("CI").is_ok_and(|v| v == "true") {
                panic!("{msg}");
            }
            eprintln!("\n!!!!!!!! SKIPPED (CI is not set): {msg}\n");
            None
        }
    }
}

fn cyclonedds_available() -> bool {
    let ok = Command::new(python()).args(["-c", "import cyclonedds"]).output().is_ok_and(|o| o.status.success());
    if !ok {
        let msg = format!(
            "eddy-ros DDS test: `{} -c 'import cyclonedds'` fails; scripts/test.sh installs it (pip install cyclonedds)",
            python()
        );
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("{msg}");
        }
        eprintln!("\n!!!!!!!! SKIPPED (CI is not set): {msg}\n");
    }
    ok
}

/// Runs the peer (which runs the node) in a fresh namespace; its JSON result.
fn run_peer(tag: &str, scenario: &Value, node_args: &[String]) -> Option<Value> {
    if !cyclonedds_available() {
        return None;
    }
    let prefix = namespace()?;
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("eddy-ros-{tag}"));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario_path = dir.join("scenario.json");
    let out = dir.join("result.json");
    let _ = std::fs::remove_file(&out);
    std::fs::write(&scenario_path, serde_json::to_string(scenario).unwrap()).unwrap();
    let mut node = vec![env!("CARGO_BIN_EXE_eddy-ros").to_owned()];
    node.extend_from_slice(node_args);
    let cyclone = "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\" multicast=\"true\"/>\
                   </Interfaces></General></Domain></CycloneDDS>";
    let script = eddy_ros::netns::NETNS_SETUP;
    let t = std::time::Instant::now();
    let status = Command::new(prefix[0])
        .args(&prefix[1..])
        .args(["sh", "-c", script, "sh"])
        .arg(python())
        .arg(repo().join("ros/tests/peer.py"))
        .arg("--node")
        .arg(serde_json::to_string(&node).unwrap())
        .arg("--scenario")
        .arg(&scenario_path)
        .arg("--out")
        .arg(&out)
        .env("CYCLONEDDS_URI", cyclone)
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .status()
        .expect("the peer");
    eprintln!("{tag}: peer and node ran {:.1} s", t.elapsed().as_secs_f64());
    assert!(status.success(), "the peer failed: {status}");
    let result: Value = serde_json::from_str(&std::fs::read_to_string(&out).expect("the peer's result")).unwrap();
    assert_eq!(result["errors"], json!([]), "the peer's errors");
    Some(result)
}

fn stamp(t: i64) -> Time {
    Time::from_nanos(t)
}

fn header(t: i64, frame: &str) -> Header {
    Header { stamp: stamp(t), frame_id: frame.into() }
}

/// A vessel state of the scenario.
#[derive(Clone, Copy)]
struct Vessel {
    x: f64,
    y: f64,
    yaw: f64,
    u: f64,
    v: f64,
}

fn odometry(t: i64, s: &Vessel) -> Odometry {
    let mut m = Odometry { header: header(t, "odom"), child_frame_id: "base_link".into(), ..Odometry::default() };
    m.pose.pose.position = Point { x: s.x, y: s.y, z: 0.0 };
    m.pose.pose.orientation = Quaternion { x: 0.0, y: 0.0, z: (s.yaw / 2.0).sin(), w: (s.yaw / 2.0).cos() };
    m.twist.twist.linear = Vector3 { x: s.u, y: s.v, z: 0.0 };
    m
}

fn goal(t: i64, frame: &str, x: f64, y: f64) -> PoseStamped {
    PoseStamped { header: header(t, frame), pose: Pose { position: Point { x, y, z: 0.0 }, ..Pose::default() } }
}

/// A number that JSON can carry: non-finite as the strings Python's float() reads.
fn number(x: f32) -> Value {
    if x.is_finite() { json!(x) } else { json!(x.to_string().to_lowercase()) }
}

/// A 360-ray scan from -180 degrees, beam k's ray at 120 + 12 k holding `d[k]`, every other
/// ray 0.3 m (a beam that took a neighbour would see an obstacle).
fn scan(t: i64, d: &[f32; N_BEAMS]) -> Value {
    let mut ranges = vec![0.3f32; 360];
    for (k, r) in d.iter().enumerate() {
        ranges[120 + 12 * k] = *r;
    }
    let m = LaserScan {
        header: header(t, "sonar"),
        angle_min: -std::f32::consts::PI,
        angle_max: std::f32::consts::PI * (359.0 / 180.0 - 1.0),
        angle_increment: std::f32::consts::PI / 180.0,
        range_min: 0.05,
        range_max: 30.0,
        ranges: vec![],
        intensities: vec![],
        ..LaserScan::default()
    };
    let mut v = serde_json::to_value(m).unwrap();
    v["ranges"] = Value::Array(ranges.into_iter().map(number).collect());
    v
}

fn range(t: i64, frame: &str, r: f32) -> Value {
    let m = Range {
        header: header(t, frame),
        radiation_type: 0,
        field_of_view: 0.2,
        min_range: 0.05,
        max_range: 12.0,
        range: r,
    };
    let mut v = serde_json::to_value(m).unwrap();
    v["range"] = number(r);
    v["variance"] = json!(0.0); // Jazzy's layout
    v
}

/// The expected sonar point of a reading `r` valid in `[min, max]` (the documented rule).
fn point(k: usize, r: f32, min: f32, max: f32) -> [f32; 2] {
    if r.is_finite() && r >= min && r <= max && r <= 10.0 {
        [r * BEAM_DIRECTIONS[k][0], r * BEAM_DIRECTIONS[k][1]]
    } else {
        [0.0; 2]
    }
}

/// One step of a scenario and what it must produce.
struct Step {
    t: i64,
    inputs: Value,
    twist: Twist,
    reasons: Vec<String>,
}

/// The expectations: the host planner over the same observations, with the documented
/// staleness rule (older than 1 s: stale) applied to the scenario's own stamps.
struct Expect {
    planner: LoadedPlanner,
}

impl Expect {
    fn new() -> Self {
        let spec: PlannerSpec = format!("iqn:{}", repo().join("weights/iqn.eddy").display()).parse().unwrap();
        Expect { planner: LoadedPlanner::load(&spec).unwrap() }
    }

    fn command(planner: &mut dyn Planner, obs: &Observation) -> (Twist, Vec<String>) {
        if !obs.is_finite() {
            return (Twist::default(), vec!["non-finite observation".into()]);
        }
        let d = planner.decide(obs);
        let speed = (obs.velocity[0] + d.action.acceleration() as f32 * 0.5).clamp(0.0, 2.0);
        let twist = Twist {
            linear: Vector3 { x: f64::from(speed), y: 0.0, z: 0.0 },
            angular: Vector3 { x: 0.0, y: 0.0, z: d.action.turn_rate() },
        };
        (twist, vec![])
    }
}

fn body_goal(s: &Vessel, g: (f64, f64)) -> [f32; 2] {
    let (dx, dy) = (g.0 - s.x, g.1 - s.y);
    let (sn, c) = s.yaw.sin_cos();
    [(c * dx + sn * dy) as f32, (-sn * dx + c * dy) as f32]
}

/// A deterministic pseudo-random stream for the scenario.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn vessel(rng: &mut Lcg) -> Vessel {
    Vessel {
        x: rng.range(-20.0, 20.0),
        y: rng.range(-20.0, 20.0),
        yaw: rng.range(-3.1, 3.1),
        u: rng.range(0.0, 2.0),
        v: rng.range(-0.5, 0.5),
    }
}

fn distances(rng: &mut Lcg) -> [f32; N_BEAMS] {
    let mut d = [0.0f32; N_BEAMS];
    for r in d.iter_mut() {
        *r = match (rng.next() * 6.0) as u32 {
            0 => f32::INFINITY,
            1 => f32::NAN,
            2 => 12.5, // beyond the 10 m sonar
            _ => rng.range(0.5, 9.5) as f32,
        };
    }
    d
}

fn check(result: &Value, steps: &[Step], topics: &Value, sonar_type: &str, crc: u32) {
    // The node's endpoints, as Cyclone DDS discovered them: type names and QoS of a ROS 2 node.
    let endpoints = result["endpoints"].as_array().unwrap();
    let want = [
        ("writer", "cmd_vel", "geometry_msgs::msg::dds_::Twist_", "Reliable"),
        ("writer", "diagnostics", "diagnostic_msgs::msg::dds_::DiagnosticArray_", "Reliable"),
        ("reader", "odom", "nav_msgs::msg::dds_::Odometry_", "BestEffort"),
        ("reader", "sonar", sonar_type, "BestEffort"),
        ("reader", "goal", "geometry_msgs::msg::dds_::PoseStamped_", "Reliable"),
        ("reader", "clock", "rosgraph_msgs::msg::dds_::Clock_", "BestEffort"),
    ];
    for (kind, role, type_name, reliability) in want {
        let topic = topics[role].as_str().unwrap();
        let found: Vec<&Value> = endpoints.iter().filter(|e| e["kind"] == kind && e["topic"] == topic).collect();
        assert_eq!(found.len(), 1, "the node's {kind} on {topic}: {endpoints:?}");
        assert_eq!(found[0]["type"], type_name, "{topic}");
        assert_eq!(found[0]["reliability"], reliability, "{topic}");
        assert_eq!(found[0]["durability"], "Volatile", "{topic}");
    }
    assert_eq!(result["latched_reader_matches"], 0, "a transient-local reader must not match the volatile cmd_vel");

    let got = result["steps"].as_array().unwrap();
    assert_eq!(got.len(), steps.len());
    let (mut safe, mut deciding) = (0, 0);
    for (i, (step, got)) in steps.iter().zip(got).enumerate() {
        let twists = got["twist"].as_array().unwrap();
        let diags = got["diagnostics"].as_array().unwrap();
        assert_eq!((twists.len(), diags.len()), (1, 1), "step {i}: exactly one command and one diagnostics");
        let twist: Twist = serde_json::from_value(twists[0].clone()).unwrap();
        assert_eq!(twist, step.twist, "step {i} at {} ns: the command", step.t);
        let diag: eddy_ros::msg::DiagnosticArray = serde_json::from_value(diags[0].clone()).unwrap();
        assert_eq!(diag.header.stamp, stamp(step.t), "step {i}");
        let status = &diag.status[0];
        let value =
            |key: &str| status.values.iter().filter(|kv| kv.key == key).map(|kv| kv.value.clone()).collect::<Vec<_>>();
        let mut reasons = value("safe_reason");
        reasons.sort();
        let mut want = step.reasons.clone();
        want.sort();
        assert_eq!(reasons, want, "step {i}: the reasons ({})", status.message);
        assert_eq!(status.level, if want.is_empty() { 0 } else { 2 }, "step {i}");
        assert_eq!(value("planner").len(), 1);
        assert_eq!(value("weights_crc32"), vec![format!("{crc:08x}")]);
        if want.is_empty() { deciding += 1 } else { safe += 1 }
    }
    assert!(safe >= 4 && deciding >= 8, "{safe} safe, {deciding} deciding");
}

fn weights_crc() -> u32 {
    eddy_core::crc32::crc32(&std::fs::read(repo().join("weights/iqn.eddy")).unwrap())
}

fn node_args(extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = ["--ros-args", "-p", "planner:=iqn", "-p"].iter().map(|s| s.to_string()).collect();
    v.push(format!("weights:={}", repo().join("weights/iqn.eddy").display()));
    v.extend(["-p", "use_sim_time:=true"].iter().map(|s| s.to_string()));
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

#[test]
fn laser_scan_node_against_cyclone_dds() {
    let expect = Expect::new();
    let mut planner = expect.planner.instantiate(0).unwrap();
    let mut rng = Lcg(2026);
    let g = (30.0, -10.0);
    let mut last_odom: Option<(i64, Vessel, bool)> = None;
    let mut last_scan: Option<(i64, [f32; N_BEAMS])> = None;
    let mut goal_frame: Option<&str> = None;
    let mut steps = Vec::new();
    for i in 0..26i64 {
        let t = T0 + i * STEP;
        let mut inputs = json!({"clock": stamp(t)});
        // What this step sends: nothing at 0; odometry pauses at 9..=11 and is NaN at 23;
        // the scan pauses at 15..=17; the goal comes at 1, in the wrong frame at 20, back at 22.
        let frame = match i {
            1 => Some("odom"),
            20 => Some("map"),
            22 => Some("/odom"),
            _ => None,
        };
        if let Some(f) = frame {
            inputs["goal"] = json!([goal(t, f, g.0, g.1)]);
            goal_frame = Some(f.trim_start_matches('/'));
        }
        if i >= 1 && !(9..=11).contains(&i) {
            let s = vessel(&mut rng);
            let nan = i == 23;
            let mut m = odometry(t, &s);
            if nan {
                m.twist.twist.linear.x = f64::NAN;
            }
            inputs["odom"] = serde_json::to_value(&m).unwrap();
            last_odom = Some((t, s, nan));
        }
        if i >= 1 && !(15..=17).contains(&i) {
            let d = distances(&mut rng);
            inputs["sonar"] = json!([scan(t, &d)]);
            last_scan = Some((t, d));
        }
        // Expected.
        let mut reasons = Vec::new();
        match last_odom {
            None => reasons.push("odometry missing".to_string()),
            Some((at, _, _)) if t - at > 1_000_000_000 => reasons.push("odometry stale".into()),
            _ => {}
        }
        match goal_frame {
            None => reasons.push("no goal".into()),
            Some(f) if f != "odom" => reasons.push(format!("goal frame `{f}` is not the odometry frame `odom`")),
            _ => {}
        }
        match last_scan {
            None => reasons.push("scan missing".into()),
            Some((at, _)) if t - at > 1_000_000_000 => reasons.push("scan stale".into()),
            _ => {}
        }
        let twist = if reasons.is_empty() {
            let ((_, s, nan), (_, d)) = (last_odom.unwrap(), last_scan.unwrap());
            let mut obs =
                Observation { velocity: [s.u as f32, s.v as f32], goal: body_goal(&s, g), sonar: [[0.0; 2]; N_BEAMS] };
            if nan {
                obs.velocity[0] = f32::NAN;
            }
            for (k, p) in obs.sonar.iter_mut().enumerate() {
                *p = point(k, d[k], 0.05, 30.0);
            }
            let (twist, r) = Expect::command(&mut *planner, &obs);
            reasons = r;
            twist
        } else {
            Twist::default()
        };
        steps.push(Step { t, inputs, twist, reasons });
    }
    assert!(steps.iter().any(|s| s.twist.angular.z != 0.0) && steps.iter().any(|s| s.twist.linear.x > 0.0));
    let topics = json!({"odom": "rt/odom", "goal": "rt/goal_pose", "sonar": "rt/scan", "clock": "rt/clock",
                        "cmd_vel": "rt/cmd_vel", "diagnostics": "rt/diagnostics"});
    let scenario =
        json!({"sonar": "scan", "topics": topics, "steps": steps.iter().map(|s| s.inputs.clone()).collect::<Vec<_>>()});
    let Some(result) = run_peer("scan", &scenario, &node_args(&[])) else { return };
    check(&result, &steps, &topics, "sensor_msgs::msg::dds_::LaserScan_", weights_crc());
}

#[test]
fn range_node_remapped_against_cyclone_dds() {
    let expect = Expect::new();
    let mut planner = expect.planner.instantiate(0).unwrap();
    let mut rng = Lcg(7);
    let g = (-15.0, 25.0);
    let mut beams: [Option<(i64, f32)>; N_BEAMS] = [None; N_BEAMS];
    let mut steps = Vec::new();
    for i in 0..14i64 {
        let t = T0 + i * STEP;
        let s = vessel(&mut rng);
        let mut inputs = json!({"clock": stamp(t), "odom": odometry(t, &s)});
        if i == 0 {
            inputs["goal"] = json!([goal(t, "odom", g.0, g.1)]);
        }
        // Beam 10 first comes at step 1; beam 3 pauses at 6..=10; a reading for no beam each step.
        let mut readings = vec![range(t, "sonar_beam_11", 1.0)];
        let d = distances(&mut rng);
        for k in 0..N_BEAMS {
            if (k == 10 && i == 0) || (k == 3 && (6..=10).contains(&i)) {
                continue;
            }
            readings.push(range(t, &format!("sonar_beam_{k}"), d[k]));
            beams[k] = Some((t, d[k]));
        }
        inputs["sonar"] = Value::Array(readings);
        let mut reasons = Vec::new();
        let mut obs =
            Observation { velocity: [s.u as f32, s.v as f32], goal: body_goal(&s, g), sonar: [[0.0; 2]; N_BEAMS] };
        for (k, b) in beams.iter().enumerate() {
            match b {
                None => reasons.push(format!("sonar beam {k} missing")),
                Some((at, _)) if t - at > 1_000_000_000 => reasons.push(format!("sonar beam {k} stale")),
                Some((_, r)) => obs.sonar[k] = point(k, *r, 0.05, 12.0),
            }
        }
        let twist = if reasons.is_empty() {
            let (twist, r) = Expect::command(&mut *planner, &obs);
            reasons = r;
            twist
        } else {
            Twist::default()
        };
        steps.push(Step { t, inputs, twist, reasons });
    }
    let topics = json!({"odom": "rt/boat/odom", "goal": "rt/boat/goal_pose", "sonar": "rt/sonar/range",
                        "clock": "rt/clock", "cmd_vel": "rt/usv/cmd_vel", "diagnostics": "rt/diagnostics"});
    let scenario = json!({"sonar": "range", "topics": topics, "steps": steps.iter().map(|s| s.inputs.clone()).collect::<Vec<_>>()});
    let args = node_args(&[
        "-p",
        "sonar:=range",
        "-r",
        "__ns:=/boat",
        "-r",
        "range:=/sonar/range",
        "-r",
        "cmd_vel:=/usv/cmd_vel",
    ]);
    let Some(result) = run_peer("range", &scenario, &args) else { return };
    check(&result, &steps, &topics, "sensor_msgs::msg::dds_::Range_", weights_crc());
}

#[test]
fn system_clock_node_publishes_the_safe_command_at_2_hz() {
    // Without use_sim_time the clock is the system's: with no input at all the node sends the
    // safe command and its reasons every 0.5 s.
    let topics = json!({"odom": "rt/odom", "goal": "rt/goal_pose", "sonar": "rt/scan", "clock": "rt/clock",
                        "cmd_vel": "rt/cmd_vel", "diagnostics": "rt/diagnostics"});
    let scenario = json!({"sonar": "scan", "topics": topics, "steps": [], "listen_s": 2.6});
    let args: Vec<String> = ["--ros-args", "-p", "planner:=apf"].iter().map(|s| s.to_string()).collect();
    let Some(result) = run_peer("wall", &scenario, &args) else { return };
    let twists = result["listen"]["twist"].as_array().unwrap();
    let diags: Vec<eddy_ros::msg::DiagnosticArray> =
        serde_json::from_value(result["listen"]["diagnostics"].clone()).unwrap();
    assert!((4..=7).contains(&twists.len()), "{} commands in 2.6 s", twists.len());
    assert!((4..=7).contains(&diags.len()), "{} diagnostics in 2.6 s", diags.len());
    for t in twists {
        assert_eq!(serde_json::from_value::<Twist>(t.clone()).unwrap(), Twist::default());
    }
    // On the 0.5 s grid of the first decision, one decision per period (a loaded machine
    // may run a decision late, by less than a quarter period here).
    let first = diags[0].header.stamp.nanos();
    for (i, d) in diags.iter().enumerate() {
        let late = d.header.stamp.nanos() - first - i as i64 * 500_000_000;
        assert!(late.abs() < 250_000_000, "decision {i} is {late} ns off the 0.5 s grid");
    }
    for d in &diags {
        let status = &d.status[0];
        assert_eq!(status.level, 2);
        assert_eq!(status.message, "safe: odometry missing; no goal; scan missing");
        assert!(status.values.iter().any(|kv| kv.key == "weights_crc32" && kv.value == "none"));
        assert!(status.values.iter().any(|kv| kv.key == "planner" && kv.value == "apf"));
    }
}

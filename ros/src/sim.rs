//! eddy-sim's side of `eddy-sim eval --planner ros:SPEC` (issue 31): the episodes run
//! through an `eddy-ros` node over DDS. eddy-sim plays the vessel and its simulator: for each
//! decision it publishes `/clock`, `odom`, `goal_pose` and `scan`, and the node answers
//! `cmd_vel` and `/diagnostics`; the vessel takes the action the node reports.
//!
//! **What eddy-sim publishes** for a decision on the observation `obs` at ROS time `t`:
//!
//! | topic | message |
//! |---|---|
//! | `goal_pose` | frame `odom`, position (0, 0, 0), identity orientation (reliable; every decision, the same) |
//! | `odom` | stamp `t`, frame `odom`, child `base_link`; pose position `(-obs.goal x, -obs.goal y, 0)`, identity orientation; `twist.linear` = `obs.velocity` (f32 -> f64) |
//! | `scan` | stamp `t`, frame `base_link`; 11 rays at `-60 + 12 k` degrees (`angle_min` = -60, `angle_increment` = 12 degrees, in f32); `range_min` 0, `range_max` 10 m; ray k = [`beam_range`] of beam k's point, `+inf` for "no reflection" |
//! | `/clock` | `t` (best effort, as rclcpp's clock) |
//!
//! **Why a goal-centred, heading-aligned odom frame** and not the world pose: the episode
//! loop (`eddy_sim::harness`) gives a planner nothing but the observation (its architecture
//! invariant: the world stays on the simulator's side), so eddy-sim has the body-frame goal,
//! not the vessel's world pose. The odom frame is therefore the goal's position with the
//! vessel's heading at this decision: the vessel at `-goal`, yaw 0. With yaw 0 the node's
//! rotation is `cos 0 = 1`, `sin 0 = 0` and `0 - (-g) = g`, so the node's goal and velocity
//! are the host's bit for bit, and the goal message never changes (a late goal sample
//! cannot give the node a stale goal).
//!
//! **The sonar is not bit-exact** (measured: `eddy-sim eval` prints the count): the node
//! rebuilds beam k's point as `r * BEAM_DIRECTIONS[k]` in f32 (the beam's own direction,
//! [`crate::sonar`]), while the host's point is the world's reflection point rotated into the
//! body frame, which lies off that direction by the rounding of the rotation (beam 5's `y` is
//! about 1e-16, not 0) and of the f32 cast. [`beam_range`] picks the f32 range whose point is
//! nearest the host's, exact where one exists; where none does the two observations differ in
//! the last bits, and an action can differ only at a near tie of the Q values.
//!
//! **Ordering.** The node decides on the latest samples when `/clock` crosses a decision time.
//! eddy-sim publishes each topic with the node's QoS: the goal reliable; `odom`, `scan` and
//! `/clock` best effort, because the node's subscriptions are (a reliable writer would still
//! deliver best effort to them). A best-effort sample can come late or not at all, so each
//! answer is checked instead of waiting a while before `/clock`: the
//! diagnostics' `odom_stamp_ns` and `scan_stamp_ns` must be `t` (the node decided on this
//! step's inputs); if they are not, the step is published again at the next period (ROS time
//! moves on by 0.5 s, counted as a retry), at most [`MAX_ATTEMPTS`] times. A `/clock` sample
//! lost on the way is sent again (same `t`: the node decides once per period) every
//! [`RESEND`]. No answer within the deadline is an error, never a hang. Measured on the
//! public TC1 and TC2 files (22,398 decisions a run, BENCHMARKS.md): 0 and 1 retries, 19 and
//! 24 clock resends in two runs.
//! The retry path is tested with inputs withheld on purpose (ros/tests/sim.rs).
//!
//! **ROS time** starts at [`start_time_ns`] (1 s plus 1000 s per unit of eddy-sim's process id
//! modulo 10^6: two runs never share stamps) and moves by 0.5 s per decision (and per retry)
//! across the worker's episodes: it never goes back, because a clock that goes back restarts
//! the node's schedule and forgets its inputs. Two eddy-sim runs on one domain (outside a
//! network namespace, with the same `ROS_DOMAIN_ID`) would hear each other; the other run's
//! stamps then fail the checks above, which is an error, never a silently wrong action: give
//! concurrent runs their own `ROS_DOMAIN_ID` range (worker k uses `ROS_DOMAIN_ID + k`).
//!
//! **The action applied** is the node's diagnostics key `action`. The `cmd_vel` received
//! must equal [`crate::node::command`]`(action, seen)` bit for bit, `seen` the observation the
//! node must have built from these messages (eddy-sim runs them through the node's own decode
//! path, [`node_observation`]); a mismatch is an error. The Twist alone could not give the
//! action back: its speed target `v + a * 0.5` is clamped to 0..2 m/s, so at either limit
//! the accelerations that clamp are indistinguishable.
//!
//! **The node process**: [`NodeProcess`] spawns `eddy-ros --ros-args -p planner:=SPEC -p
//! use_sim_time:=true` with `ROS_DOMAIN_ID` set to the worker's domain and
//! `ROS_AUTOMATIC_DISCOVERY_RANGE` as eddy-sim's participant uses it; it is killed when the
//! planner is dropped (end of the run, an error, a panic's unwinding). Its stdin is a pipe and
//! it runs with `--exit-with-stdin`: if eddy-sim dies without dropping it (a signal,
//! `SIGKILL`), the pipe closes and the node ends by itself within its 20 ms poll.
//!
//! The node makes one planner for its whole life, so specifications whose planner depends on
//! the episode (`taus=random:SEED`) are refused ([`RosSpec::parse`]).

use std::collections::VecDeque;
use std::io::Read;
use std::net::IpAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use eddy_core::{Action, Decision, Fallback, N_BEAMS, Observation, Planner};
use eddy_mav::sonar::BEAM_DIRECTIONS;
use eddy_sim::harness::{EpisodeRecord, LoopConfig, run_episode_at};
use eddy_sim::planner_spec::{PlannerKind, PlannerSpec, TauSpec};
use eddy_sim::pool::{self, Worker};
use eddy_sim::scenario::Scenario;
use eddy_sim::world::{Mode, World};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{Context, MessageTypeName, Name, NodeName, NodeOptions, Publisher, QosProfile, Subscription};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::args::Topic;
use crate::msg::{
    self, Clock, DiagnosticArray, Header, LaserScan, Odometry, Point, Pose, PoseStamped, Quaternion, RosType, Time,
    Twist, Vector3,
};
use crate::node::{self, DECISION_PERIOD_NS, Node, NodeConfig, SafeReason, SonarSource};
use crate::sample;

/// The prefix of a planner run through the node: `ros:SPEC`.
pub const ROS_PREFIX: &str = "ros:";
/// The first ROS time of a run whose process id is 0, ns.
pub const T0_NS: i64 = 1_000_000_000;

/// The first ROS time this process sends, ns: [`T0_NS`] plus 1000 s per unit of the process
/// id modulo 10^6 (at most about 10^9 s: within `builtin_interfaces/Time`'s i32 seconds).
pub fn start_time_ns() -> i64 {
    T0_NS + i64::from(std::process::id() % 1_000_000) * 1_000 * 1_000_000_000
}
/// A step published this many times without the node deciding on it is an error.
pub const MAX_ATTEMPTS: u32 = 5;
/// `/clock` (and the step's inputs) are sent again after this long without an answer.
pub const RESEND: Duration = Duration::from_millis(100);
/// The odom frame and the body frame eddy-sim publishes.
pub const ODOM_FRAME: &str = "odom";
/// The body frame (the odometry's child, the scan's frame).
pub const BODY_FRAME: &str = "base_link";

/// A planner run through an eddy-ros node: `ros:SPEC`.
#[derive(Clone, Debug, PartialEq)]
pub struct RosSpec {
    /// The text as given, prefix included (the label in tables and JSON).
    pub text: String,
    /// The planner the node runs (the SPEC after `ros:`).
    pub planner: PlannerSpec,
}

impl RosSpec {
    /// Parses `ros:SPEC`; `None` without the prefix. `taus=random:SEED` is refused: the node
    /// makes one planner for its life, the host one per episode (from the episode's seed).
    pub fn parse(text: &str) -> Option<Result<RosSpec, String>> {
        let inner = text.strip_prefix(ROS_PREFIX)?;
        Some(inner.parse::<PlannerSpec>().map_err(|e| e.to_string()).and_then(|planner| {
            if let PlannerKind::Iqn { taus: TauSpec::Random(_), .. } = planner.kind {
                return Err(format!(
                    "planner `{text}`: the node makes one planner for its whole run, so taus=random (a draw per \
                     episode) cannot match the host's; use taus=paper or taus=grid"
                ));
            }
            Ok(RosSpec { text: text.to_owned(), planner })
        }))
    }
}

// ---------------------------------------------------------------------------------------
// The messages of a decision

fn header(t: i64, frame: &str) -> Header {
    Header { stamp: Time::from_nanos(t), frame_id: frame.to_owned() }
}

/// The goal eddy-sim publishes: the odom frame's origin.
pub fn goal_message() -> PoseStamped {
    PoseStamped { header: header(0, ODOM_FRAME), pose: Pose::default() }
}

/// The odometry of `obs` at `t`: the vessel at `-goal` in the goal-centred, heading-aligned
/// odom frame, its body-frame velocity as the twist.
pub fn odometry_message(obs: &Observation, t: i64) -> Odometry {
    let mut m = Odometry { header: header(t, ODOM_FRAME), child_frame_id: BODY_FRAME.into(), ..Odometry::default() };
    m.pose.pose = Pose {
        position: Point { x: -f64::from(obs.goal[0]), y: -f64::from(obs.goal[1]), z: 0.0 },
        orientation: Quaternion::default(),
    };
    m.twist.twist.linear = Vector3 { x: f64::from(obs.velocity[0]), y: f64::from(obs.velocity[1]), z: 0.0 };
    m
}

/// The f32 range of beam `beam` whose point `r * BEAM_DIRECTIONS[beam]` (f32, as the node
/// computes it) is nearest `point`: exact where such a range exists. `+inf` for (0, 0) (no
/// reflection); at most the sonar's 10 m (a point on the range limit stays a reflection).
pub fn beam_range(beam: usize, point: [f32; 2]) -> f32 {
    let range = eddy_core::observation::SONAR_RANGE;
    if point == [0.0, 0.0] || !point[0].is_finite() || !point[1].is_finite() {
        return f32::INFINITY;
    }
    let Some([c, s]) = BEAM_DIRECTIONS.get(beam).copied() else { return f32::INFINITY };
    let error = |r: f32| {
        let (x, y) = (r * c, r * s);
        (f64::from(x) - f64::from(point[0])).abs() + (f64::from(y) - f64::from(point[1])).abs()
    };
    let norm = (f64::from(point[0]).hypot(f64::from(point[1])) as f32).min(range);
    let mut seeds = vec![norm];
    if c.abs() > 0.1 {
        seeds.push(point[0] / c);
    }
    if s.abs() > 0.1 {
        seeds.push(point[1] / s);
    }
    let mut best = (error(norm), norm);
    for seed in seeds {
        if !(seed.is_finite() && seed > 0.0) {
            continue;
        }
        // The seed and 8 neighbours on each side, in units in the last place.
        let bits = seed.to_bits();
        for k in bits.saturating_sub(8)..=bits.saturating_add(8) {
            let r = f32::from_bits(k);
            if !(r.is_finite() && r > 0.0 && r <= range) {
                continue;
            }
            let e = error(r);
            if e < best.0 {
                best = (e, r);
            }
        }
    }
    best.1
}

/// The scan of `obs` at `t`: one ray per beam.
pub fn scan_message(obs: &Observation, t: i64) -> LaserScan {
    let increment = 12f64.to_radians() as f32;
    let angle_min = (-60f64).to_radians() as f32;
    LaserScan {
        header: header(t, BODY_FRAME),
        angle_min,
        angle_max: 60f64.to_radians() as f32,
        angle_increment: increment,
        time_increment: 0.0,
        scan_time: 0.0,
        range_min: 0.0,
        range_max: eddy_core::observation::SONAR_RANGE,
        ranges: obs.sonar.iter().enumerate().map(|(k, p)| beam_range(k, *p)).collect(),
        intensities: Vec::new(),
    }
}

/// A planner that only keeps the observation it is given (for [`node_observation`]).
struct Keep;

impl Planner for Keep {
    fn decide(&mut self, _obs: &Observation) -> Decision {
        Decision::action_only(Action::SAFE)
    }
}

/// The observation the node builds from these messages at `t`: the messages serialized
/// ([`msg::encode`]) and fed to a node through its decode path ([`sample::feed`]), as the
/// DDS loop does. An error if the node would not decide (a message it refuses).
pub fn node_observation(goal: &PoseStamped, odom: &Odometry, scan: &LaserScan, t: i64) -> Result<Observation, String> {
    let config =
        NodeConfig { name: "shadow".into(), planner: "keep".into(), weights_crc32: None, sonar: SonarSource::Scan };
    let mut shadow = Node::new(config, Keep);
    let e = |e: msg::DecodeError| e.to_string();
    sample::feed(&mut shadow, Topic::Goal, &msg::encode(goal).map_err(e)?).map_err(e)?;
    sample::feed(&mut shadow, Topic::Odometry, &msg::encode(odom).map_err(e)?).map_err(e)?;
    sample::feed(&mut shadow, Topic::Scan, &msg::encode(scan).map_err(e)?).map_err(e)?;
    let clock = Clock { clock: Time::from_nanos(t) };
    let out = sample::feed(&mut shadow, Topic::Clock, &msg::encode(&clock).map_err(e)?).map_err(e)?;
    let out = out.ok_or("the node would not decide")?;
    match out.observation {
        Some(obs) if out.reasons.is_empty() => Ok(obs),
        _ => Err(format!("the node would not decide on these messages: {:?}", out.reasons)),
    }
}

/// The largest difference between two observations' values (0 when bit for bit equal
/// except signed zeros).
pub fn observation_difference(a: &Observation, b: &Observation) -> f32 {
    a.iter_flat().zip(b.iter_flat()).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn same_bits(a: &Observation, b: &Observation) -> bool {
    a.iter_flat().zip(b.iter_flat()).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn twist_bits(t: &Twist) -> [u64; 6] {
    [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z].map(f64::to_bits)
}

// ---------------------------------------------------------------------------------------
// The node process

/// How eddy-sim runs the node and talks to it.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings {
    /// The `eddy-ros` executable.
    pub program: PathBuf,
    /// The first worker's DDS domain (worker k uses `domain_id + k`).
    pub domain_id: u16,
    /// Discovery and traffic on 127.0.0.1 only (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`).
    pub localhost: bool,
    /// How long a decision may wait for the node's answer.
    pub answer_deadline: Duration,
    /// How long the node may take to start and answer its first decision.
    pub startup_deadline: Duration,
}

impl SimSettings {
    /// The settings of the environment (`env` looks a variable up; `exe` is the running
    /// executable): `EDDY_ROS` (the node's executable; default `eddy-ros` next to `exe`),
    /// `ROS_DOMAIN_ID` (the first worker's domain, default 0), `ROS_AUTOMATIC_DISCOVERY_RANGE`
    /// (`LOCALHOST`, the default here, or `SUBNET`), `EDDY_ROS_DEADLINE_S` (a decision's
    /// deadline, default 10 s; the start's is 6 times it).
    pub fn from_env(env: impl Fn(&str) -> Option<String>, exe: Option<PathBuf>) -> Result<SimSettings, String> {
        let program = match env("EDDY_ROS").filter(|v| !v.is_empty()) {
            Some(p) => PathBuf::from(p),
            None => {
                let exe = exe.ok_or("the running executable's path is unknown: set EDDY_ROS")?;
                exe.with_file_name(format!("eddy-ros{}", std::env::consts::EXE_SUFFIX))
            }
        };
        let domain_id = crate::args::domain_from_env(&env)?;
        let localhost = match env("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref().map(str::trim) {
            None | Some("") | Some("LOCALHOST") => true,
            Some("SUBNET") | Some("SYSTEM_DEFAULT") => false,
            Some(other) => {
                return Err(format!("ROS_AUTOMATIC_DISCOVERY_RANGE `{other}`: eddy-sim supports LOCALHOST and SUBNET"));
            }
        };
        let deadline = match env("EDDY_ROS_DEADLINE_S") {
            None => 10.0,
            Some(v) => v
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|s| s.is_finite() && *s > 0.0 && *s <= 3600.0)
                .ok_or(format!("EDDY_ROS_DEADLINE_S `{v}`: expected seconds in (0, 3600]"))?,
        };
        let answer_deadline = Duration::from_secs_f64(deadline);
        Ok(SimSettings { program, domain_id, localhost, answer_deadline, startup_deadline: answer_deadline * 6 })
    }
}

/// A running `eddy-ros`, killed when dropped.
pub struct NodeProcess {
    child: Child,
    log: Arc<Mutex<Vec<u8>>>,
}

impl NodeProcess {
    /// Spawns the node for `planner` (an eddy-sim specification) on `domain`.
    pub fn spawn(settings: &SimSettings, planner: &str, domain: u16) -> Result<NodeProcess, String> {
        let mut command = Command::new(&settings.program);
        command
            .args(["--exit-with-stdin", "--ros-args", "-p"])
            .arg(format!("planner:={planner}"))
            .args(["-p", "use_sim_time:=true"])
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", if settings.localhost { "LOCALHOST" } else { "SUBNET" })
            .env_remove("ROS_LOCALHOST_ONLY")
            // A pipe the node reads until end of file: it ends when eddy-sim does (even killed).
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let mut child = command.spawn().map_err(|e| format!("cannot start {}: {e}", settings.program.display()))?;
        let log = Arc::new(Mutex::new(Vec::new()));
        if let Some(mut stderr) = child.stderr.take() {
            let log = Arc::clone(&log);
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                while let Ok(n) = stderr.read(&mut buf) {
                    let Some(chunk) = buf.get(..n).filter(|c| !c.is_empty()) else { break };
                    if let Ok(mut log) = log.lock() {
                        // The last 16 KiB are enough to say why it stopped.
                        log.extend_from_slice(chunk);
                        let excess = log.len().saturating_sub(16 * 1024);
                        log.drain(..excess);
                    }
                }
            });
        }
        Ok(NodeProcess { child, log })
    }

    /// What the node wrote to stderr (its last 16 KiB).
    pub fn log(&self) -> String {
        self.log.lock().map(|l| String::from_utf8_lossy(&l).into_owned()).unwrap_or_default()
    }

    /// Its exit status, if it has ended.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Its process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

// ---------------------------------------------------------------------------------------
// DDS

fn err<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e:?}")
}

fn topic<T: RosType>(
    node: &ros2_client::Node,
    name: &str,
    qos: &QosProfile,
) -> Result<ros2_client::dds::rustdds::Topic, String> {
    let parsed = Name::parse(name).map_err(err(name))?;
    node.create_topic(&parsed, MessageTypeName::new(T::PACKAGE, T::NAME), qos).map_err(err(name))
}

fn publisher<T: RosType + Serialize>(node: &mut ros2_client::Node, which: Topic) -> Result<Publisher<T>, String> {
    let (name, qos) = endpoint(which);
    let t = topic::<T>(node, name, &qos)?;
    node.create_publisher::<T>(&t, Some(qos)).map_err(err(name))
}

fn subscription<T: RosType + DeserializeOwned + 'static>(
    node: &mut ros2_client::Node,
    which: Topic,
) -> Result<Subscription<T>, String> {
    let (name, qos) = endpoint(which);
    let t = topic::<T>(node, name, &qos)?;
    node.create_subscription::<T>(&t, Some(qos)).map_err(err(name))
}

/// The node's default topic names (its namespace `/`) and the QoS eddy-sim uses: the node's
/// own for each topic (sensor data and `/clock` best effort, the goal, `cmd_vel` and
/// `/diagnostics` reliable).
fn endpoint(which: Topic) -> (&'static str, QosProfile) {
    let name = match which {
        Topic::Odometry => "/odom",
        Topic::Goal => "/goal_pose",
        Topic::Scan => "/scan",
        Topic::Range => "/range",
        Topic::Clock => "/clock",
        Topic::CmdVel => "/cmd_vel",
        Topic::Diagnostics => "/diagnostics",
    };
    (name, crate::transport::qos(which))
}

struct Endpoints {
    clock: Publisher<Clock>,
    odom: Publisher<Odometry>,
    goal: Publisher<PoseStamped>,
    scan: Publisher<LaserScan>,
    cmd_vel: Subscription<Twist>,
    diagnostics: Subscription<DiagnosticArray>,
    poll: Poll,
    events: Events,
    // Kept alive with the endpoints.
    _node: ros2_client::Node,
    _context: Context,
}

impl Endpoints {
    fn new(domain: u16, localhost: bool) -> Result<Endpoints, String> {
        let mut builder = DomainParticipantBuilder::new(domain);
        if localhost {
            builder = builder.with_only_networks([IpAddr::from([127, 0, 0, 1])]);
        }
        let participant = builder.build().map_err(err("the DDS participant"))?;
        let context = Context::from_domain_participant(participant).map_err(err("the ROS 2 context"))?;
        let name = NodeName::new("/", "eddy_sim").map_err(err("the node name"))?;
        let options = NodeOptions::new().enable_rosout(false).start_parameter_services(false);
        let mut ros = context.new_node(name, options).map_err(err("the node"))?;
        let mut cmd_vel = subscription::<Twist>(&mut ros, Topic::CmdVel)?;
        let mut diagnostics = subscription::<DiagnosticArray>(&mut ros, Topic::Diagnostics)?;
        let poll = Poll::new().map_err(err("poll"))?;
        poll.registry().register(&mut cmd_vel, Token(0), Interest::READABLE).map_err(err("poll"))?;
        poll.registry().register(&mut diagnostics, Token(1), Interest::READABLE).map_err(err("poll"))?;
        Ok(Endpoints {
            clock: publisher(&mut ros, Topic::Clock)?,
            odom: publisher(&mut ros, Topic::Odometry)?,
            goal: publisher(&mut ros, Topic::Goal)?,
            scan: publisher(&mut ros, Topic::Scan)?,
            cmd_vel,
            diagnostics,
            poll,
            events: Events::with_capacity(16),
            _node: ros,
            _context: context,
        })
    }

    /// One step's inputs, then the clock.
    fn publish_step(&self, odom: &Odometry, scan: &LaserScan, t: i64) -> Result<(), String> {
        self.goal.publish(goal_message()).map_err(err("goal_pose"))?;
        self.odom.publish(odom.clone()).map_err(err("odom"))?;
        self.scan.publish(scan.clone()).map_err(err("scan"))?;
        self.publish_clock(t)
    }

    fn publish_clock(&self, t: i64) -> Result<(), String> {
        self.clock.publish(Clock { clock: Time::from_nanos(t) }).map_err(err("/clock"))
    }

    /// Waits at most `timeout` for a sample, then takes what came.
    fn receive(
        &mut self,
        timeout: Duration,
        twists: &mut VecDeque<Twist>,
        diags: &mut Vec<DiagnosticArray>,
    ) -> Result<(), String> {
        if let Err(e) = self.poll.poll(&mut self.events, Some(timeout))
            && e.kind() != std::io::ErrorKind::Interrupted
        {
            return Err(format!("poll: {e}"));
        }
        for _ in 0..10_000 {
            match self.cmd_vel.take() {
                Ok(Some((m, _))) => twists.push_back(m),
                Ok(None) => break,
                Err(e) => return Err(format!("a cmd_vel sample refused: {e:?}")),
            }
        }
        for _ in 0..10_000 {
            match self.diagnostics.take() {
                Ok(Some((m, _))) => diags.push(m),
                Ok(None) => break,
                Err(e) => return Err(format!("a diagnostics sample refused: {e:?}")),
            }
        }
        Ok(())
    }
}

/// What the node's diagnostics say of one decision.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// The decision's time (the diagnostics' stamp), ns.
    pub time_ns: i64,
    /// The action (key `action`).
    pub action: Action,
    /// The odometry's stamp decided on (`odom_stamp_ns`).
    pub odom_stamp_ns: Option<i64>,
    /// The scan's stamp decided on (`scan_stamp_ns`).
    pub scan_stamp_ns: Option<i64>,
    /// The safe reasons (`safe_reason`).
    pub reasons: Vec<String>,
    /// The command as the diagnostics write it (`cmd_linear_x`, `cmd_angular_z`).
    pub command: (f64, f64),
    /// The risk level (`phi`).
    pub phi: Option<f32>,
    /// The planner specification (`planner`).
    pub planner: String,
}

impl Answer {
    /// Reads the node's DiagnosticArray.
    pub fn parse(d: &DiagnosticArray) -> Result<Answer, String> {
        let status = d.status.first().ok_or("a DiagnosticArray without status")?;
        let get = |key: &str| status.values.iter().find(|kv| kv.key == key).map(|kv| kv.value.as_str());
        let need = |key: &str| get(key).ok_or_else(|| format!("the diagnostics have no `{key}`: {}", status.message));
        let number = |key: &str| -> Result<f64, String> {
            need(key)?.parse::<f64>().map_err(|_| format!("diagnostics `{key}` is no number"))
        };
        let index: usize = need("action")?.parse().map_err(|_| "diagnostics `action` is no index".to_owned())?;
        let action = Action::from_index(index).ok_or(format!("diagnostics `action` {index} is no action"))?;
        let stamp = |key: &str| get(key).map(|v| v.parse::<i64>().map_err(|_| format!("diagnostics `{key}` `{v}`")));
        Ok(Answer {
            time_ns: d.header.stamp.nanos(),
            action,
            odom_stamp_ns: stamp("odom_stamp_ns").transpose()?,
            scan_stamp_ns: stamp("scan_stamp_ns").transpose()?,
            reasons: status.values.iter().filter(|kv| kv.key == "safe_reason").map(|kv| kv.value.clone()).collect(),
            command: (number("cmd_linear_x")?, number("cmd_angular_z")?),
            phi: get("phi").and_then(|v| v.parse().ok()),
            planner: need("planner")?.to_owned(),
        })
    }
}

/// Counters of a node's decisions.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RosStats {
    /// Decisions the node made for the episodes.
    pub decisions: u64,
    /// Steps published again because the node decided on older inputs (or none).
    pub retries: u64,
    /// `/clock` samples sent again after [`RESEND`] without an answer.
    pub clock_resends: u64,
    /// Decisions whose node observation differs from the host's (any bit).
    pub observation_differs: u64,
    /// The largest difference of a value between the two observations.
    pub max_observation_diff: f32,
}

impl RosStats {
    fn add(&mut self, o: &RosStats) {
        self.decisions += o.decisions;
        self.retries += o.retries;
        self.clock_resends += o.clock_resends;
        self.observation_differs += o.observation_differs;
        self.max_observation_diff = self.max_observation_diff.max(o.max_observation_diff);
    }
}

/// A planner whose every decision is made by an eddy-ros node over DDS. A failure is kept
/// ([`RosPlanner::take_error`]); every later decision is then the safe action.
pub struct RosPlanner {
    // Declared first: dropped (killed) before the participant goes.
    process: NodeProcess,
    endpoints: Endpoints,
    time_ns: i64,
    domain: u16,
    planner: String,
    deadline: Duration,
    twists: VecDeque<Twist>,
    /// Commands still to come of decisions whose diagnostics were dropped as stale.
    stale_twists: usize,
    /// Publish only `/clock` for the next attempts (a test's lost inputs).
    skip_inputs: u32,
    error: Option<String>,
    /// Counters since the start.
    pub stats: RosStats,
}

impl RosPlanner {
    /// Starts a node for `planner` on `domain` and waits until it decides on eddy-sim's
    /// messages (every topic matched both ways).
    pub fn start(settings: &SimSettings, planner: &str, domain: u16) -> Result<RosPlanner, String> {
        let process = NodeProcess::spawn(settings, planner, domain)?;
        let endpoints = Endpoints::new(domain, settings.localhost)?;
        let mut p = RosPlanner {
            process,
            endpoints,
            time_ns: start_time_ns(),
            domain,
            planner: planner.to_owned(),
            deadline: settings.answer_deadline,
            twists: VecDeque::new(),
            stale_twists: 0,
            skip_inputs: 0,
            error: None,
            stats: RosStats::default(),
        };
        p.warm_up(settings.startup_deadline)?;
        Ok(p)
    }

    /// The node process.
    pub fn process(&mut self) -> &mut NodeProcess {
        &mut self.process
    }

    /// For tests of the retry path: the next `n` attempts publish `/clock` only, as if the
    /// step's inputs were lost on the way; the node then decides on older inputs and the step
    /// must be published again.
    pub fn lose_inputs(&mut self, n: u32) {
        self.skip_inputs = n;
    }

    /// The first failure since the last call.
    pub fn take_error(&mut self) -> Option<String> {
        self.error.take()
    }

    fn node_gone(&mut self) -> Option<String> {
        self.process.exited().map(|status| format!("the node ended ({status}): {}", self.process.log()))
    }

    /// Decides on a still vessel with its goal ahead until the node's answer says it got
    /// every input (odometry, goal, scan) of that step and the command came too; then waits
    /// for the commands still on their way and drops them.
    fn warm_up(&mut self, deadline: Duration) -> Result<(), String> {
        let started = Instant::now();
        let obs = Observation { velocity: [0.0; 2], goal: [10.0, 0.0], sonar: [[0.0; 2]; N_BEAMS] };
        let mut diags = Vec::new();
        loop {
            if started.elapsed() > deadline {
                return Err(format!(
                    "the node did not decide on eddy-sim's messages within {:.0} s of its start (DDS discovery on \
                     domain {}?); its output: {}",
                    deadline.as_secs_f64(),
                    self.domain,
                    self.process.log()
                ));
            }
            if let Some(gone) = self.node_gone() {
                return Err(gone);
            }
            let t = self.time_ns;
            self.time_ns += DECISION_PERIOD_NS;
            self.endpoints.publish_step(&odometry_message(&obs, t), &scan_message(&obs, t), t)?;
            let wait = Instant::now();
            while wait.elapsed() < Duration::from_millis(250) {
                diags.clear();
                self.endpoints.receive(Duration::from_millis(20), &mut self.twists, &mut diags)?;
                for d in &diags {
                    let a = Answer::parse(d)?;
                    if a.time_ns == t
                        && a.reasons.is_empty()
                        && a.odom_stamp_ns == Some(t)
                        && a.scan_stamp_ns == Some(t)
                    {
                        // The command of this decision, then everything before it has come
                        // (reliable, in order); a little longer for stragglers.
                        let until = Instant::now() + self.deadline;
                        while self.twists.back().is_none_or(|tw| (tw.linear.x, tw.angular.z) != a.command) {
                            if Instant::now() > until {
                                return Err("the node's first command did not come".into());
                            }
                            self.endpoints.receive(Duration::from_millis(20), &mut self.twists, &mut Vec::new())?;
                        }
                        self.endpoints.receive(Duration::from_millis(50), &mut self.twists, &mut Vec::new())?;
                        self.twists.clear();
                        return Ok(());
                    }
                }
            }
        }
    }

    /// Waits for the diagnostics of the decision at `t`, sending the clock again every
    /// [`RESEND`].
    fn answer_at(&mut self, t: i64) -> Result<Answer, String> {
        let started = Instant::now();
        let mut last_send = Instant::now();
        let mut diags = Vec::new();
        loop {
            diags.clear();
            self.endpoints.receive(Duration::from_millis(10), &mut self.twists, &mut diags)?;
            for d in &diags {
                let a = Answer::parse(d)?;
                if a.time_ns == t {
                    return Ok(a);
                }
                if a.time_ns > t {
                    return Err(format!("the node decided at {} ns, ahead of eddy-sim's clock ({t} ns)", a.time_ns));
                }
                // An earlier decision's answer (none is expected: each waits for its own):
                // its command is dropped too, keeping the two streams paired.
                self.stale_twists += 1;
            }
            if started.elapsed() > self.deadline {
                let state = self.node_gone().unwrap_or_else(|| format!("running; its output: {}", self.process.log()));
                return Err(format!(
                    "the node did not answer the decision at t = {t} ns within {:.1} s (node {state})",
                    self.deadline.as_secs_f64()
                ));
            }
            if last_send.elapsed() > RESEND {
                if let Some(gone) = self.node_gone() {
                    return Err(gone);
                }
                self.endpoints.publish_clock(t)?;
                self.stats.clock_resends += 1;
                last_send = Instant::now();
            }
        }
    }

    /// Waits for the next command.
    fn next_twist(&mut self) -> Result<Twist, String> {
        let started = Instant::now();
        loop {
            while self.stale_twists > 0 && self.twists.pop_front().is_some() {
                self.stale_twists -= 1;
            }
            if self.stale_twists == 0
                && let Some(t) = self.twists.pop_front()
            {
                return Ok(t);
            }
            if started.elapsed() > self.deadline {
                return Err("the node's diagnostics came without its cmd_vel".into());
            }
            self.endpoints.receive(Duration::from_millis(10), &mut self.twists, &mut Vec::new())?;
        }
    }

    fn decide_over_dds(&mut self, obs: &Observation) -> Result<Decision, String> {
        let mut stale = Vec::new();
        for _ in 0..MAX_ATTEMPTS {
            let t = self.time_ns;
            self.time_ns += DECISION_PERIOD_NS;
            let (odom, scan) = (odometry_message(obs, t), scan_message(obs, t));
            let seen = node_observation(&goal_message(), &odom, &scan, t)?;
            if self.skip_inputs > 0 {
                self.skip_inputs -= 1;
                self.endpoints.publish_clock(t)?;
            } else {
                self.endpoints.publish_step(&odom, &scan, t)?;
            }
            let answer = self.answer_at(t)?;
            let twist = self.next_twist()?;
            if answer.planner != self.planner {
                return Err(format!("a node running `{}` answered, not `{}`", answer.planner, self.planner));
            }
            if (twist.linear.x, twist.angular.z) != answer.command {
                return Err(format!("cmd_vel {twist:?} is not the diagnostics' command {:?}", answer.command));
            }
            let fresh = answer.odom_stamp_ns == Some(t) && answer.scan_stamp_ns == Some(t);
            let planner_fallback = |text: &str| {
                [Fallback::NonFiniteObservation, Fallback::NonFiniteOutput]
                    .into_iter()
                    .find(|f| SafeReason::Planner(*f).text() == text)
            };
            if !fresh || (!answer.reasons.is_empty() && answer.reasons.iter().any(|r| planner_fallback(r).is_none())) {
                self.stats.retries += 1;
                stale.push(format!(
                    "t = {t}: odom {:?}, scan {:?}, {:?}",
                    answer.odom_stamp_ns, answer.scan_stamp_ns, answer.reasons
                ));
                continue;
            }
            self.stats.decisions += 1;
            if !same_bits(obs, &seen) {
                self.stats.observation_differs += 1;
                self.stats.max_observation_diff =
                    self.stats.max_observation_diff.max(observation_difference(obs, &seen));
            }
            if let Some(fallback) = answer.reasons.first().and_then(|r| planner_fallback(r)) {
                if twist_bits(&twist) != twist_bits(&node::SAFE_COMMAND) || answer.action != Action::SAFE {
                    return Err(format!("a planner fallback with the command {twist:?}, action {:?}", answer.action));
                }
                return Ok(Decision::fallback(fallback));
            }
            let want = node::command(answer.action, &seen);
            if twist_bits(&twist) != twist_bits(&want) {
                return Err(format!(
                    "cmd_vel {twist:?} is not the command of action {} on the observation the node was sent ({want:?})",
                    answer.action.index()
                ));
            }
            return Ok(Decision { action: answer.action, q_values: None, phi: answer.phi, fallback: None });
        }
        Err(format!("the node did not decide on a step's inputs in {MAX_ATTEMPTS} attempts: {}", stale.join("; ")))
    }
}

impl Planner for RosPlanner {
    fn decide(&mut self, obs: &Observation) -> Decision {
        if self.error.is_some() {
            return Decision::fallback(Fallback::NonFiniteOutput);
        }
        match self.decide_over_dds(obs) {
            Ok(d) => d,
            Err(e) => {
                self.error = Some(e);
                Decision::fallback(Fallback::NonFiniteOutput)
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Whole evaluations

/// One episode through the node.
#[derive(Clone, Debug, PartialEq)]
pub struct RosEpisode {
    /// Index into the scenario list.
    pub scenario: usize,
    /// The episode (its timing: the wall time of each decision's round trip over DDS).
    pub record: EpisodeRecord,
    /// The node's counters over the episode.
    pub stats: RosStats,
}

/// The result of [`evaluate`].
#[derive(Clone, Debug, PartialEq)]
pub struct RosEvaluation {
    /// Episodes in scenario order.
    pub episodes: Vec<RosEpisode>,
}

impl RosEvaluation {
    /// The counters over every episode.
    pub fn stats(&self) -> RosStats {
        let mut s = RosStats::default();
        for e in &self.episodes {
            s.add(&e.stats);
        }
        s
    }
}

struct RosWorker<'a> {
    planner: RosPlanner,
    scenarios: &'a [Scenario],
    mode: Mode,
    config: &'a LoopConfig,
}

impl Worker for RosWorker<'_> {
    type Output = RosEpisode;
    type Report = ();
    type Error = String;

    fn run(&mut self, index: usize) -> Result<RosEpisode, String> {
        let scenario = self.scenarios.get(index).ok_or_else(|| format!("no scenario {index}"))?;
        let mut world = World::from_scenario(scenario, self.mode).map_err(|e| format!("scenario {index}: {e}"))?;
        // The largest difference per episode; the counts as differences of the running ones.
        self.planner.stats.max_observation_diff = 0.0;
        let before = self.planner.stats;
        let record = run_episode_at(&mut world, &mut self.planner, self.config, index as u64);
        if let Some(e) = self.planner.take_error() {
            return Err(format!("episode {index}: {e}"));
        }
        let s = self.planner.stats;
        let stats = RosStats {
            decisions: s.decisions - before.decisions,
            retries: s.retries - before.retries,
            clock_resends: s.clock_resends - before.clock_resends,
            observation_differs: s.observation_differs - before.observation_differs,
            max_observation_diff: s.max_observation_diff,
        };
        Ok(RosEpisode { scenario: index, record, stats })
    }

    fn finish(self) -> Result<(), String> {
        Ok(())
    }
}

/// Runs `spec` on every scenario through eddy-ros nodes: `threads` workers (at most one per
/// scenario), worker k with its own node on domain `settings.domain_id + k` (workers cannot
/// hear each other), killed at the end. Results in scenario order.
pub fn evaluate(
    spec: &RosSpec,
    scenarios: &[Scenario],
    mode: Mode,
    config: &LoopConfig,
    threads: usize,
    settings: &SimSettings,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<RosEvaluation, String> {
    let workers = pool::workers(threads, scenarios.len());
    if usize::from(settings.domain_id) + workers > 233 {
        return Err(format!(
            "{workers} workers from ROS_DOMAIN_ID {} need domains beyond 232: fewer --threads or a lower ROS_DOMAIN_ID",
            settings.domain_id
        ));
    }
    let next = AtomicUsize::new(0);
    let make = || {
        let k = next.fetch_add(1, Ordering::SeqCst);
        let domain = settings.domain_id + u16::try_from(k).map_err(|_| "too many workers".to_owned())?;
        let planner = RosPlanner::start(settings, &spec.planner.text, domain)?;
        Ok(RosWorker { planner, scenarios, mode, config })
    };
    let pooled = pool::run(scenarios.len(), threads, make, progress)?;
    if pooled.outputs.len() != scenarios.len() {
        return Err(format!("{} of {} episodes ran", pooled.outputs.len(), scenarios.len()));
    }
    Ok(RosEvaluation { episodes: pooled.outputs })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs() {
        let s = RosSpec::parse("ros:iqn:w.eddy,phi=0.5").unwrap().unwrap();
        assert_eq!((s.text.as_str(), s.planner.text.as_str()), ("ros:iqn:w.eddy,phi=0.5", "iqn:w.eddy,phi=0.5"));
        assert!(RosSpec::parse("iqn:w.eddy").is_none());
        assert!(RosSpec::parse("ros:iqn:w.eddy,taus=random:3").unwrap().unwrap_err().contains("taus=random"));
        assert!(RosSpec::parse("ros:nonsense").unwrap().is_err());
        assert!(RosSpec::parse("ros:apf").unwrap().is_ok());
    }

    #[test]
    fn goal_and_velocity_are_exact_sonar_nearest() {
        let mut obs =
            Observation { velocity: [1.2345678, -0.0123], goal: [31.25e-3, -17.123456], sonar: [[0.0; 2]; N_BEAMS] };
        for (k, p) in obs.sonar.iter_mut().enumerate() {
            let [c, s] = BEAM_DIRECTIONS[k];
            *p = if k == 3 { [0.0, 0.0] } else { [3.3 * c + 1e-7, 3.3 * s] };
        }
        obs.sonar[5] = [4.0, 1e-16];
        let t = T0_NS + 7 * DECISION_PERIOD_NS;
        let seen = node_observation(&goal_message(), &odometry_message(&obs, t), &scan_message(&obs, t), t).unwrap();
        assert_eq!(seen.velocity, obs.velocity);
        assert_eq!(seen.goal, obs.goal);
        assert_eq!(seen.sonar[3], [0.0, 0.0]);
        assert_eq!(seen.sonar[5], [4.0, 0.0], "beam 5's y is 0 in the node");
        assert!(observation_difference(&obs, &seen) < 1e-6);
        // A point on the beam's f32 direction comes back bit for bit (from r or a neighbour
        // with the same products).
        let r = 7.123f32;
        let [c, s] = BEAM_DIRECTIONS[9];
        let back = beam_range(9, [r * c, r * s]);
        assert_eq!([back * c, back * s], [r * c, r * s]);
        assert_eq!(beam_range(9, [0.0, 0.0]), f32::INFINITY);
        assert!(beam_range(9, [10.0 * c, 10.0 * s + 1e-6]) <= 10.0);
    }

    #[test]
    fn settings_from_the_environment() {
        let env = |vars: &'static [(&'static str, &'static str)]| {
            move |k: &str| vars.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        let s = SimSettings::from_env(env(&[]), Some("/x/bin/eddy-sim".into())).unwrap();
        assert_eq!(s.program, PathBuf::from(format!("/x/bin/eddy-ros{}", std::env::consts::EXE_SUFFIX)));
        assert!(s.localhost);
        assert_eq!(s.domain_id, 0);
        let s = SimSettings::from_env(
            env(&[("EDDY_ROS", "/y/eddy-ros"), ("ROS_DOMAIN_ID", "42"), ("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")]),
            None,
        )
        .unwrap();
        assert_eq!((s.program, s.domain_id, s.localhost), (PathBuf::from("/y/eddy-ros"), 42, false));
        assert!(SimSettings::from_env(env(&[("ROS_DOMAIN_ID", "300")]), None).is_err());
        assert!(SimSettings::from_env(env(&[]), None).is_err());
    }
}

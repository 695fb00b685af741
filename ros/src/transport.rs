//! The DDS side: ros2-client over RustDDS (no ROS installation). Creates the participant
//! (domain, interfaces), the node, its readers and writers with ROS 2's QoS, and runs the
//! loop that feeds [`Node`] and publishes what it returns.
//!
//! | topic (default) | type | direction | QoS |
//! |---|---|---|---|
//! | `odom` | nav_msgs/Odometry | in | sensor data: best effort, volatile, keep last 5 |
//! | `scan` | sensor_msgs/LaserScan | in | sensor data |
//! | `range` | sensor_msgs/Range | in | sensor data |
//! | `goal_pose` | geometry_msgs/PoseStamped | in | reliable, volatile, keep last 10 (ROS 2's default, RViz's goal) |
//! | `/clock` | rosgraph_msgs/Clock | in (use_sim_time) | best effort, keep last 1 (rclcpp's ClockQoS) |
//! | `cmd_vel` | geometry_msgs/Twist | out | reliable, volatile, keep last 10 |
//! | `/diagnostics` | diagnostic_msgs/DiagnosticArray | out | reliable, volatile, keep last 10 |
//!
//! A best-effort reader matches every writer; a reliable writer matches readers of either
//! kind; volatile matches volatile and transient-local writers. So the sensor and clock
//! subscriptions match any publisher; the goal's needs a reliable one (ROS 2's default);
//! `cmd_vel` and `/diagnostics` reach every subscriber that does not ask for transient-local.
//!
//! ros2-client's own simulated time is not used: its Spinner subscribes `/clock` as
//! `builtin_interfaces/Time`, which a ROS 2 `/clock` publisher (`rosgraph_msgs/Clock`) does
//! not match; this loop reads `/clock` itself. No Spinner runs, so the node offers no
//! parameter services and does not read others' graph announcements.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use eddy_core::Planner;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{History, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, NodeName, NodeOptions, Publisher, QosProfile, Subscription};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::args::{Settings, Topic};
use crate::msg::{Clock, DiagnosticArray, LaserScan, Odometry, PoseStamped, Range, RosType, Twist};
use crate::node::{Node, Output};

/// ROS 2's sensor-data profile (rmw_qos_profile_sensor_data): best effort, volatile, keep
/// last 5.
pub const SENSOR_QOS: QosProfile = QosProfile::subscription_default().history(History::KeepLast { depth: 5 });
/// ROS 2's default profile: reliable, volatile, keep last 10. A full send window waits at
/// most 20 ms (then the sample is dropped and counted), so a stuck subscriber cannot hold up
/// the decisions.
pub const RELIABLE_QOS: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(20)))
    .history(History::KeepLast { depth: 10 });
/// rclcpp's ClockQoS: best effort, keep last 1.
pub const CLOCK_QOS: QosProfile = QosProfile::subscription_default();

/// The QoS of each topic.
pub fn qos(topic: Topic) -> QosProfile {
    match topic {
        Topic::Odometry | Topic::Scan | Topic::Range => SENSOR_QOS,
        Topic::Clock => CLOCK_QOS,
        Topic::Goal | Topic::CmdVel | Topic::Diagnostics => RELIABLE_QOS,
    }
}

/// Counters of the transport.
#[derive(Clone, Copy, Debug, Default)]
pub struct TransportStats {
    /// Samples that did not decode (dropped).
    pub read_errors: u64,
    /// Publications that failed (dropped).
    pub write_errors: u64,
}

fn err<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e}")
}

struct Endpoints {
    odom: Subscription<Odometry>,
    goal: Subscription<PoseStamped>,
    scan: Subscription<LaserScan>,
    range: Subscription<Range>,
    clock: Subscription<Clock>,
    cmd_vel: Publisher<Twist>,
    diagnostics: Publisher<DiagnosticArray>,
}

fn topic_of<T: RosType>(
    node: &ros2_client::Node,
    settings: &Settings,
    which: Topic,
) -> Result<ros2_client::dds::rustdds::Topic, String> {
    let full = settings.topic(which);
    let name = Name::parse(full).map_err(err(full))?;
    node.create_topic(&name, MessageTypeName::new(T::PACKAGE, T::NAME), &qos(which)).map_err(err(full))
}

fn subscribe<T: RosType + DeserializeOwned + 'static>(
    node: &mut ros2_client::Node,
    settings: &Settings,
    which: Topic,
) -> Result<Subscription<T>, String> {
    let topic = topic_of::<T>(node, settings, which)?;
    node.create_subscription::<T>(&topic, Some(qos(which))).map_err(err(settings.topic(which)))
}

fn advertise<T: RosType + Serialize>(
    node: &mut ros2_client::Node,
    settings: &Settings,
    which: Topic,
) -> Result<Publisher<T>, String> {
    let topic = topic_of::<T>(node, settings, which)?;
    node.create_publisher::<T>(&topic, Some(qos(which))).map_err(err(settings.topic(which)))
}

/// Takes every waiting sample (at most 10,000 a call: a flood cannot starve the clock).
fn drain<T: DeserializeOwned + 'static>(sub: &Subscription<T>, stats: &mut TransportStats, mut f: impl FnMut(T)) {
    for _ in 0..10_000 {
        match sub.take() {
            Ok(Some((m, _))) => f(m),
            Ok(None) => break,
            Err(e) => {
                stats.read_errors = stats.read_errors.saturating_add(1);
                if stats.read_errors <= 10 {
                    eprintln!("eddy-ros: a sample refused: {e:?}");
                }
            }
        }
    }
}

/// The system clock, ns since the Unix epoch (ROS time without use_sim_time).
pub fn wall_now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// Runs the node on the bus until `stop` is set. Errors: the participant or an endpoint
/// could not be created.
pub fn run<P: Planner>(settings: &Settings, node: &mut Node<P>, stop: &AtomicBool) -> Result<TransportStats, String> {
    let mut builder = DomainParticipantBuilder::new(settings.domain_id);
    if !settings.interfaces.is_empty() {
        builder = builder.with_only_networks(settings.interfaces.iter().copied());
    }
    let participant = builder.build().map_err(err("the DDS participant"))?;
    let context = Context::from_domain_participant(participant).map_err(err("the ROS 2 context"))?;
    let node_name = NodeName::new(&settings.namespace, &settings.name).map_err(err("the node name"))?;
    let options = NodeOptions::new().enable_rosout(false).start_parameter_services(false);
    let mut ros = context.new_node(node_name, options).map_err(err("the node"))?;
    let mut e = Endpoints {
        odom: subscribe(&mut ros, settings, Topic::Odometry)?,
        goal: subscribe(&mut ros, settings, Topic::Goal)?,
        scan: subscribe(&mut ros, settings, Topic::Scan)?,
        range: subscribe(&mut ros, settings, Topic::Range)?,
        clock: subscribe(&mut ros, settings, Topic::Clock)?,
        cmd_vel: advertise(&mut ros, settings, Topic::CmdVel)?,
        diagnostics: advertise(&mut ros, settings, Topic::Diagnostics)?,
    };
    let mut poll = Poll::new().map_err(err("poll"))?;
    let registry = poll.registry();
    registry.register(&mut e.odom, Token(0), Interest::READABLE).map_err(err("poll"))?;
    registry.register(&mut e.goal, Token(1), Interest::READABLE).map_err(err("poll"))?;
    registry.register(&mut e.scan, Token(2), Interest::READABLE).map_err(err("poll"))?;
    registry.register(&mut e.range, Token(3), Interest::READABLE).map_err(err("poll"))?;
    registry.register(&mut e.clock, Token(4), Interest::READABLE).map_err(err("poll"))?;
    let mut events = Events::with_capacity(16);
    let mut stats = TransportStats::default();
    while !stop.load(Ordering::Relaxed) {
        // Level-insensitive: every subscription is drained after each wake-up, whichever woke it.
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(20)))
            && e.kind() != std::io::ErrorKind::Interrupted
        {
            return Err(format!("poll: {e}"));
        }
        drain_inputs(&e, node, &mut stats);
        let mut outputs = Vec::new();
        if settings.use_sim_time {
            // The clock samples first, then the inputs once more: an input that arrived
            // before a clock sample is taken before that time is given to the node.
            let mut times = Vec::new();
            let before = stats.read_errors;
            drain(&e.clock, &mut stats, |m| times.push(m.clock.nanos()));
            refused_since(node, &stats, before);
            if !times.is_empty() {
                drain_inputs(&e, node, &mut stats);
            }
            outputs.extend(times.into_iter().filter_map(|t| node.on_time(t)));
        } else {
            let before = stats.read_errors;
            drain(&e.clock, &mut stats, |_| {});
            refused_since(node, &stats, before);
            outputs.extend(node.on_time(wall_now()));
        }
        for out in outputs {
            publish(&e, &out, &mut stats);
        }
    }
    Ok(stats)
}

fn drain_inputs<P: Planner>(e: &Endpoints, node: &mut Node<P>, stats: &mut TransportStats) {
    let before = stats.read_errors;
    drain(&e.odom, stats, |m| node.on_odometry(&m));
    drain(&e.goal, stats, |m| node.on_goal(&m));
    drain(&e.scan, stats, |m| node.on_scan(&m));
    drain(&e.range, stats, |m| node.on_range(&m));
    refused_since(node, stats, before);
}

/// Counts on the node the samples refused since the transport's count was `before`.
fn refused_since<P: Planner>(node: &mut Node<P>, stats: &TransportStats, before: u64) {
    for _ in before..stats.read_errors {
        node.refuse_sample();
    }
}

fn publish(e: &Endpoints, out: &Output, stats: &mut TransportStats) {
    if let Err(err) = e.cmd_vel.publish(out.cmd_vel) {
        stats.write_errors = stats.write_errors.saturating_add(1);
        eprintln!("eddy-ros: cmd_vel not sent: {err:?}");
    }
    if let Err(err) = e.diagnostics.publish(out.diagnostics.clone()) {
        stats.write_errors = stats.write_errors.saturating_add(1);
        eprintln!("eddy-ros: diagnostics not sent: {err:?}");
    }
}

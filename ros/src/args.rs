//! The command line, ROS 2's way: `eddy-ros [OPTIONS] --ros-args [-r FROM:=TO]... [-p
//! NAME:=VALUE]... [--]`.
//!
//! - `-r`/`--remap FROM:=TO`: a topic (FROM as the node names it, e.g. `odom`, or fully
//!   qualified, `/odom`; `NODE:FROM:=TO` for this node only), `__ns:=/NS` (the node's
//!   namespace), `__node:=NAME` (its name).
//! - `-p`/`--param NAME:=VALUE` (VALUE a YAML scalar, as `ros2 run` takes it): `planner`
//!   (`apf`, `ba`, `dqn`, `iqn`, or a whole eddy-sim specification such as
//!   `iqn:weights/iqn.eddy,phi=0.5`), `weights` (the `.eddy` file of `dqn` / `iqn`), `phi`
//!   (`adaptive` or a value in (0, 1]), `taus` (`paper`, `grid`, `random:SEED`),
//!   `use_sim_time` (bool: the node's clock is `/clock`), `sonar` (`scan` or `range`),
//!   `range_frame_prefix` (default `sonar_beam_`). An unknown parameter is an error (a typo
//!   must not leave a vessel on a default). ROS 2's parameter services are not offered:
//!   parameters are fixed at start.
//! - Before `--ros-args`: `--dds-interface ADDR` (repeatable): discovery and traffic only on
//!   the interfaces with these addresses; `--exit-with-stdin`: the node ends when its standard
//!   input reaches end of file (eddy-sim runs it with a pipe, so the node cannot outlive it,
//!   even when eddy-sim is killed); `--help`.
//! - Environment: `ROS_DOMAIN_ID` (0..=232, default 0); `ROS_AUTOMATIC_DISCOVERY_RANGE`
//!   (`SUBNET`, the default, or `LOCALHOST`) and Humble's `ROS_LOCALHOST_ONLY=1` (=
//!   LOCALHOST: only 127.0.0.1).

use std::net::IpAddr;

use eddy_sim::planner_spec::PlannerSpec;

use crate::node::SonarSource;

/// The node's default name.
pub const NODE_NAME: &str = "eddy_ros";

/// The topics as the node names them (relative ones resolve in the node's namespace).
pub const TOPICS: [(&str, Topic); 7] = [
    ("odom", Topic::Odometry),
    ("goal_pose", Topic::Goal),
    ("scan", Topic::Scan),
    ("range", Topic::Range),
    ("/clock", Topic::Clock),
    ("cmd_vel", Topic::CmdVel),
    ("/diagnostics", Topic::Diagnostics),
];

/// The node's topics.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topic {
    /// nav_msgs/Odometry in.
    Odometry,
    /// geometry_msgs/PoseStamped in.
    Goal,
    /// sensor_msgs/LaserScan in.
    Scan,
    /// sensor_msgs/Range in.
    Range,
    /// rosgraph_msgs/Clock in (with use_sim_time).
    Clock,
    /// geometry_msgs/Twist out.
    CmdVel,
    /// diagnostic_msgs/DiagnosticArray out.
    Diagnostics,
}

/// Everything the node runs with.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// The node's name.
    pub name: String,
    /// Its namespace (`/` or `/a/b`).
    pub namespace: String,
    /// The planner specification (eddy-sim's syntax), parsed.
    pub planner: PlannerSpec,
    /// The clock is `/clock`.
    pub use_sim_time: bool,
    /// The sonar input.
    pub sonar: SonarSource,
    /// Each topic's fully qualified name, in [`TOPICS`]' order.
    pub topics: [String; 7],
    /// The DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// Only these interfaces (empty: all).
    pub interfaces: Vec<IpAddr>,
    /// End when standard input reaches end of file (`--exit-with-stdin`).
    pub exit_with_stdin: bool,
}

impl Settings {
    /// The fully qualified name of a topic.
    pub fn topic(&self, topic: Topic) -> &str {
        let i = TOPICS.iter().position(|(_, t)| *t == topic).unwrap_or(0);
        self.topics.get(i).map_or("", String::as_str)
    }
}

/// The usage text.
pub const USAGE: &str = "\
usage: eddy-ros [--dds-interface ADDR]... [--exit-with-stdin] --ros-args -p planner:=SPEC [-p NAME:=VALUE]... [-r FROM:=TO]...
parameters: planner (apf | ba | dqn | iqn | an eddy-sim spec), weights (FILE), phi (adaptive | (0, 1]),
  taus (paper | grid | random:SEED), use_sim_time (bool), sonar (scan | range), range_frame_prefix
topics (remap with -r): odom, goal_pose, scan, range, /clock, cmd_vel, /diagnostics; __ns, __node
environment: ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET|LOCALHOST, ROS_LOCALHOST_ONLY=1";

/// A YAML scalar as `-p` gives it: `true`/`false`, a number, else a string (quotes removed).
fn scalar(value: &str) -> String {
    let v = value.trim();
    for q in ['"', '\''] {
        if let Some(inner) = v.strip_prefix(q).and_then(|s| s.strip_suffix(q)) {
            return inner.to_owned();
        }
    }
    v.to_owned()
}

fn yaml_bool(name: &str, value: &str) -> Result<bool, String> {
    match value {
        "true" | "True" | "TRUE" | "yes" | "on" => Ok(true),
        "false" | "False" | "FALSE" | "no" | "off" => Ok(false),
        _ => Err(format!("parameter {name}: `{value}` is not a bool")),
    }
}

/// Resolves a name in a namespace (ROS 2's rule: absolute names stay, relative ones are
/// prefixed by the namespace).
pub fn resolve(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        name.to_owned()
    } else if namespace == "/" || namespace.is_empty() {
        format!("/{name}")
    } else {
        format!("{}/{name}", namespace.trim_end_matches('/'))
    }
}

/// Parses the command line (without the program name) and the environment (`env` looks a
/// variable up).
pub fn parse(args: &[String], env: impl Fn(&str) -> Option<String>) -> Result<Settings, String> {
    let mut interfaces = Vec::new();
    let mut exit_with_stdin = false;
    let mut remaps: Vec<(Option<String>, String, String)> = Vec::new();
    let mut params: Vec<(String, String)> = Vec::new();
    let mut it = args.iter();
    let mut in_ros = false;
    while let Some(arg) = it.next() {
        let arg = arg.as_str();
        if in_ros {
            match arg {
                "--" => in_ros = false,
                "-r" | "--remap" => {
                    let rule = it.next().ok_or("-r needs FROM:=TO")?;
                    let (from, to) =
                        rule.split_once(":=").ok_or_else(|| format!("remap `{rule}`: expected FROM:=TO"))?;
                    let (node, from) = match from.split_once(':') {
                        Some((node, from)) => (Some(node.to_owned()), from),
                        None => (None, from),
                    };
                    remaps.push((node, from.to_owned(), to.to_owned()));
                }
                "-p" | "--param" => {
                    let rule = it.next().ok_or("-p needs NAME:=VALUE")?;
                    let (name, value) =
                        rule.split_once(":=").ok_or_else(|| format!("parameter `{rule}`: expected NAME:=VALUE"))?;
                    params.push((name.to_owned(), scalar(value)));
                }
                "--ros-args" => {}
                other => return Err(format!("unsupported ROS argument `{other}` (supported: -r, -p, --)\n{USAGE}")),
            }
        } else {
            match arg {
                "--ros-args" => in_ros = true,
                "--dds-interface" => {
                    let a = it.next().ok_or("--dds-interface needs an address")?;
                    interfaces
                        .push(a.parse::<IpAddr>().map_err(|_| format!("--dds-interface `{a}`: not an IP address"))?);
                }
                "--exit-with-stdin" => exit_with_stdin = true,
                "-h" | "--help" => return Err(USAGE.to_owned()),
                other => return Err(format!("unknown argument `{other}`\n{USAGE}")),
            }
        }
    }

    // The node's name and namespace first: node-specific rules name the node.
    let mut name = NODE_NAME.to_owned();
    let mut namespace = "/".to_owned();
    for (node, from, to) in &remaps {
        if node.as_deref().is_some_and(|n| n != NODE_NAME) {
            continue;
        }
        match from.as_str() {
            "__node" => name = to.clone(),
            "__ns" => {
                if !to.starts_with('/') {
                    return Err(format!("__ns:={to}: a namespace starts with /"));
                }
                namespace = to.clone();
            }
            _ => {}
        }
    }
    let mut topics: [String; 7] = Default::default();
    for ((default, _), slot) in TOPICS.iter().zip(topics.iter_mut()) {
        let full = resolve(&namespace, default);
        let mut out = full.clone();
        for (node, from, to) in &remaps {
            if node.as_deref().is_some_and(|n| n != name) || from.starts_with("__") {
                continue;
            }
            if from == default || *from == full {
                out = resolve(&namespace, to);
            }
        }
        *slot = out;
    }
    // Two of the node's topics on one name: an output remapped onto an input would feed the
    // node its own commands (a different type on one DDS topic, or its own samples echoed
    // back), two inputs would be read as each other.
    for (i, a) in topics.iter().enumerate() {
        if let Some(j) = topics.iter().skip(i + 1).position(|b| b == a) {
            let (x, y) = (TOPICS.get(i).map_or("?", |t| t.0), TOPICS.get(i + 1 + j).map_or("?", |t| t.0));
            return Err(format!(
                "topics `{x}` and `{y}` are both remapped to {a}: every topic of the node needs its own name"
            ));
        }
    }

    let (mut planner, mut weights, mut phi, mut taus) = (None, None, None, None);
    let (mut use_sim_time, mut sonar, mut prefix) = (false, "scan".to_owned(), "sonar_beam_".to_owned());
    for (key, value) in params {
        match key.as_str() {
            "planner" => planner = Some(value),
            "weights" => weights = Some(value),
            "phi" => phi = Some(value),
            "taus" => taus = Some(value),
            "use_sim_time" => use_sim_time = yaml_bool(&key, &value)?,
            "sonar" => sonar = value,
            "range_frame_prefix" => prefix = value,
            other => return Err(format!("unknown parameter `{other}`\n{USAGE}")),
        }
    }
    let planner = planner.ok_or_else(|| format!("the parameter `planner` is required\n{USAGE}"))?;
    let text = compose_spec(&planner, weights.as_deref(), phi.as_deref(), taus.as_deref())?;
    let planner = text.parse::<PlannerSpec>().map_err(|e| e.to_string())?;
    let sonar = match sonar.as_str() {
        "scan" => SonarSource::Scan,
        "range" => SonarSource::Range { prefix },
        other => return Err(format!("parameter sonar: `{other}` is not scan or range")),
    };

    let domain_id = domain_from_env(&env)?;
    let localhost = match env("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref() {
        None | Some("") | Some("SUBNET") | Some("SYSTEM_DEFAULT") => env("ROS_LOCALHOST_ONLY").as_deref() == Some("1"),
        Some("LOCALHOST") => true,
        Some(other) => {
            return Err(format!("ROS_AUTOMATIC_DISCOVERY_RANGE `{other}`: eddy-ros supports SUBNET and LOCALHOST"));
        }
    };
    if localhost {
        if interfaces.iter().any(|a| !a.is_loopback()) {
            return Err("LOCALHOST discovery with a non-loopback --dds-interface".into());
        }
        if interfaces.is_empty() {
            interfaces.push(IpAddr::from([127, 0, 0, 1]));
        }
    }
    Ok(Settings { name, namespace, planner, use_sim_time, sonar, topics, domain_id, interfaces, exit_with_stdin })
}

/// `ROS_DOMAIN_ID` (0 when unset or empty; 0..=232, ROS 2's usable range).
pub fn domain_from_env(env: impl Fn(&str) -> Option<String>) -> Result<u16, String> {
    match env("ROS_DOMAIN_ID").filter(|v| !v.trim().is_empty()) {
        None => Ok(0),
        Some(v) => {
            v.trim().parse::<u16>().ok().filter(|d| *d <= 232).ok_or(format!("ROS_DOMAIN_ID `{v}`: expected 0..=232"))
        }
    }
}

/// The eddy-sim specification of the `planner`, `weights`, `phi`, `taus` parameters.
pub fn compose_spec(
    planner: &str,
    weights: Option<&str>,
    phi: Option<&str>,
    taus: Option<&str>,
) -> Result<String, String> {
    if planner.contains(':') {
        if weights.is_some() || phi.is_some() || taus.is_some() {
            return Err(format!(
                "planner `{planner}` is a whole specification: give weights, phi and taus inside it, not as parameters"
            ));
        }
        return Ok(planner.to_owned());
    }
    match planner {
        "apf" | "ba" | "bug" => {
            if weights.is_some() || phi.is_some() || taus.is_some() {
                return Err(format!("planner {planner} takes no weights, phi or taus"));
            }
            Ok(planner.to_owned())
        }
        "dqn" => {
            if phi.is_some() || taus.is_some() {
                return Err("planner dqn takes no phi or taus".into());
            }
            Ok(format!("dqn:{}", weights.ok_or("planner dqn needs the parameter weights")?))
        }
        "iqn" => {
            let mut s = format!("iqn:{}", weights.ok_or("planner iqn needs the parameter weights")?);
            if let Some(phi) = phi {
                s.push_str(&format!(",phi={phi}"));
            }
            if let Some(taus) = taus {
                s.push_str(&format!(",taus={taus}"));
            }
            Ok(s)
        }
        other => Err(format!("planner `{other}`: expected apf, ba, dqn, iqn or an eddy-sim specification")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_owned).collect()
    }

    #[test]
    fn ros_arguments() {
        let s = parse(
            &args("--ros-args -p planner:=iqn -p weights:=w.eddy -p phi:=0.5 -p taus:=grid -p use_sim_time:=true -r odom:=/boat/odometry -r __ns:=/usv1 -r eddy_ros:scan:=sonar/scan -r other:cmd_vel:=x"),
            |_| None,
        )
        .unwrap();
        assert_eq!(s.planner.text, "iqn:w.eddy,phi=0.5,taus=grid");
        assert!(s.use_sim_time);
        assert_eq!(s.namespace, "/usv1");
        assert_eq!(s.topic(Topic::Odometry), "/boat/odometry");
        assert_eq!(s.topic(Topic::Scan), "/usv1/sonar/scan");
        assert_eq!(s.topic(Topic::CmdVel), "/usv1/cmd_vel", "a rule for another node");
        assert_eq!(s.topic(Topic::Clock), "/clock");
        assert_eq!(s.topic(Topic::Diagnostics), "/diagnostics");
        assert_eq!((s.domain_id, s.interfaces.len(), s.exit_with_stdin), (0, 0, false));
        assert!(parse(&args("--exit-with-stdin --ros-args -p planner:=apf"), |_| None).unwrap().exit_with_stdin);
        // Fully qualified FROM, a quoted value, a whole spec.
        let s = parse(&args("--ros-args -r /cmd_vel:=/boat/cmd -p planner:='apf' --"), |_| None).unwrap();
        assert_eq!((s.topic(Topic::CmdVel), s.planner.text.as_str()), ("/boat/cmd", "apf"));
        let s = parse(&args("--ros-args -p planner:=iqn:w,phi=adaptive -p sonar:=range"), |v| {
            (v == "ROS_DOMAIN_ID").then(|| "42".to_owned()).or((v == "ROS_LOCALHOST_ONLY").then(|| "1".to_owned()))
        })
        .unwrap();
        assert_eq!(s.domain_id, 42);
        assert_eq!(s.interfaces, vec![IpAddr::from([127, 0, 0, 1])]);
        assert_eq!(s.sonar, SonarSource::Range { prefix: "sonar_beam_".into() });
    }

    #[test]
    fn refusals() {
        for bad in [
            "",
            "--ros-args -p planner:=iqn",
            "--ros-args -p planner:=apf -p weights:=x",
            "--ros-args -p planner:=iqn:w -p phi:=0.5",
            "--ros-args -p planner:=iqn -p weights:=w -p phi:=2",
            "--ros-args -p planner:=apf -p plannr:=ba",
            "--ros-args -p planner:=apf -p use_sim_time:=maybe",
            "--ros-args -p planner:=apf --params-file x.yaml",
            "--ros-args -p planner:=apf -r __ns:=relative",
            "--ros-args -p planner:=apf -p sonar:=lidar",
            "--dds-interface nowhere --ros-args -p planner:=apf",
            "--verbose",
        ] {
            assert!(parse(&args(bad), |_| None).is_err(), "{bad}");
        }
        assert!(parse(&args("--ros-args -p planner:=apf"), |v| (v == "ROS_DOMAIN_ID").then(|| "300".into())).is_err());
    }
}

//! A serialized sample straight into the node: decode ([`crate::msg::decode`]) and dispatch
//! by topic, the path the DDS loop takes, without DDS. The entry point of a fuzz target of
//! the decode path and of a recording's replay.

use eddy_core::Planner;

use crate::args::Topic;
use crate::msg::{self, Clock, DecodeError, LaserScan, Odometry, PoseStamped, Range};
use crate::node::{Node, Output};

/// Takes one sample of an input topic (`bytes`: encapsulation header + CDR). `/clock` gives
/// the node its time (what the loop does with `use_sim_time`) and returns the decision if one
/// was due; the output topics are not inputs (`Ok(None)`). Never panics.
pub fn feed<P: Planner>(node: &mut Node<P>, topic: Topic, bytes: &[u8]) -> Result<Option<Output>, DecodeError> {
    match topic {
        Topic::Odometry => node.on_odometry(&msg::decode::<Odometry>(bytes)?),
        Topic::Goal => node.on_goal(&msg::decode::<PoseStamped>(bytes)?),
        Topic::Scan => node.on_scan(&msg::decode::<LaserScan>(bytes)?),
        Topic::Range => node.on_range(&msg::decode::<Range>(bytes)?),
        Topic::Clock => return Ok(node.on_time(msg::decode::<Clock>(bytes)?.clock.nanos())),
        Topic::CmdVel | Topic::Diagnostics => {}
    }
    Ok(None)
}

//! A serialized sample straight into the node: decode ([`crate::msg::decode`]) and dispatch
//! by topic, the path the DDS loop takes, without DDS. The entry point of a fuzz target of
//! the decode path and of a recording's replay.

use eddy_core::Planner;

use crate::args::Topic;
use crate::msg::{self, Clock, DecodeError, LaserScan, Odometry, PoseStamped, Range};
use crate::node::{Node, Output};

/// Takes one sample of an input topic (`bytes`: encapsulation header + CDR). `/clock` gives
/// the node its time (what the loop does with `use_sim_time`) and returns the decision if one
/// was due; the output topics are not inputs (`Ok(None)`). A sample that does not decode is
/// refused (`Err`) and counted on the node ([`Node::refuse_sample`]). Never panics.
pub fn feed<P: Planner>(node: &mut Node<P>, topic: Topic, bytes: &[u8]) -> Result<Option<Output>, DecodeError> {
    let taken = match topic {
        Topic::Odometry => msg::decode::<Odometry>(bytes).map(|m| node.on_odometry(&m)),
        Topic::Goal => msg::decode::<PoseStamped>(bytes).map(|m| node.on_goal(&m)),
        Topic::Scan => msg::decode::<LaserScan>(bytes).map(|m| node.on_scan(&m)),
        Topic::Range => msg::decode::<Range>(bytes).map(|m| node.on_range(&m)),
        Topic::Clock => {
            let clock = msg::decode::<Clock>(bytes).inspect_err(|_| node.refuse_sample())?;
            return Ok(node.on_time(clock.clock.nanos()));
        }
        Topic::CmdVel | Topic::Diagnostics => Ok(()),
    };
    // A sample that does not decode is counted, as the DDS loop counts it.
    taken.inspect_err(|_| node.refuse_sample()).map(|()| None)
}

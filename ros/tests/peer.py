#!/usr/bin/env python3
"""An independent ROS 2 participant for eddy-ros's integration test: Eclipse Cyclone DDS
(the `cyclonedds` Python package), with the ROS 2 messages defined here from ROS 2's .msg
files (not from eddy-ros's Rust structs), ROS 2's DDS type names (`pkg::msg::dds_::Type_`),
topic prefix (`rt/`), data representation (XCDR1) and QoS (sensor data best effort, goal
and commands reliable).

It starts the node (the command in --node), waits until every endpoint matched, reads the
node's endpoints from the DDS discovery data (topic, type name, reliability, durability),
then plays the scenario (--scenario, written by ros/tests/dds.rs): for each step it
publishes that step's inputs, then /clock, and waits for exactly one cmd_vel and one
DiagnosticArray stamped with the step's time. Every received sample is decoded with the
definitions here and written to --out (JSON) for the Rust test to check.

Run it only inside a network namespace with nothing but `lo` (ros/tests/dds.rs does).
"""

import argparse
import dataclasses
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


# ---- ROS 2 messages (Jazzy's definitions) -------------------------------------------------
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header = field(default_factory=Header)
    angle_min: float32 = 0.0
    angle_max: float32 = 0.0
    angle_increment: float32 = 0.0
    time_increment: float32 = 0.0
    scan_time: float32 = 0.0
    range_min: float32 = 0.0
    range_max: float32 = 0.0
    ranges: sequence[float32] = field(default_factory=list)
    intensities: sequence[float32] = field(default_factory=list)


@dataclass
class Range(IdlStruct, typename="sensor_msgs::msg::dds_::Range_"):
    """Jazzy's Range, with `variance` (Iron and later)."""
    header: Header = field(default_factory=Header)
    radiation_type: uint8 = 0
    field_of_view: float32 = 0.0
    min_range: float32 = 0.0
    max_range: float32 = 0.0
    range: float32 = 0.0
    variance: float32 = 0.0


@dataclass
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time = field(default_factory=Time)


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8 = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: sequence[KeyValue] = field(default_factory=list)


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = field(default_factory=Header)
    status: sequence[DiagnosticStatus] = field(default_factory=list)


# ---- QoS as ROS 2 sets them ---------------------------------------------------------------
XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)
SENSOR = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(5), XCDR1)
CLOCK = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(1), XCDR1)
DEFAULT_W = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.Durability.Volatile,
                Policy.History.KeepLast(10), XCDR1)
# The readers keep every sample the test expects (a count check follows).
DEFAULT_R = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.Durability.Volatile,
                Policy.History.KeepLast(1000), XCDR1)
# A reader that asks for more than ROS 2's default offers: it must not match the node's
# volatile cmd_vel writer (shows that a QoS mismatch is seen here).
LATCHED_R = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.Durability.TransientLocal,
                Policy.History.KeepLast(10), XCDR1)


def build(cls, value):
    """A message of the peer's own class from the scenario's JSON (field names must match)."""
    if value is None:
        return None
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in value:
            raise KeyError(f"{cls.__name__}: field {f.name} missing in the scenario")
        v = value[f.name]
        if dataclasses.is_dataclass(f.type):
            v = build(f.type, v)
        elif cls is DiagnosticStatus and f.name == "values":
            v = [build(KeyValue, kv) for kv in v]
        elif isinstance(v, list):
            v = [float(x) if x is not None else math.nan for x in v]
        elif v is None:  # JSON has no NaN: null stands for it
            v = math.nan
        elif isinstance(v, str) and any(f.type is t for t in (float32, float64)):
            v = float(v)  # "inf", "-inf", "nan"
        kwargs[f.name] = v
    extra = set(value) - {f.name for f in dataclasses.fields(cls)}
    if extra:
        raise KeyError(f"{cls.__name__}: fields {extra} are not in the ROS 2 message")
    return cls(**kwargs)


def plain(x):
    """JSON of a received sample (NaN / inf as strings)."""
    if dataclasses.is_dataclass(x):
        return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return x


def policy_name(qos, scope):
    for p in qos:
        if p.__scope__ == scope:
            return type(p).__name__.split(".")[-1]
    return None


def endpoints(dp, topic_names):
    """The node's endpoints on our topics as discovery describes them."""
    out = []
    for kind, builtin in (("writer", BuiltinTopicDcpsPublication), ("reader", BuiltinTopicDcpsSubscription)):
        reader = BuiltinDataReader(dp, builtin)
        for s in reader.take(N=1000):
            if s.topic_name not in topic_names or s.participant_key == dp.guid:
                continue
            out.append({
                "kind": kind,
                "topic": s.topic_name,
                "type": s.type_name,
                "reliability": policy_name(s.qos, "Reliability"),
                "durability": policy_name(s.qos, "Durability"),
            })
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--node", required=True, help="the node's command, a JSON list")
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    scenario = json.load(open(args.scenario))
    topics = scenario["topics"]  # role -> DDS topic name (rt/...)
    result = {"errors": [], "steps": [], "endpoints": [], "latched_reader_matches": None}

    dp = DomainParticipant(0)
    w = {
        "odom": DataWriter(dp, Topic(dp, topics["odom"], Odometry), qos=SENSOR),
        "goal": DataWriter(dp, Topic(dp, topics["goal"], PoseStamped), qos=DEFAULT_W),
        "clock": DataWriter(dp, Topic(dp, topics["clock"], Clock), qos=CLOCK),
    }
    sonar_cls = LaserScan if scenario["sonar"] == "scan" else Range
    w["sonar"] = DataWriter(dp, Topic(dp, topics["sonar"], sonar_cls), qos=SENSOR)
    cmd_topic = Topic(dp, topics["cmd_vel"], Twist)
    r_cmd = DataReader(dp, cmd_topic, qos=DEFAULT_R)
    r_latched = DataReader(dp, cmd_topic, qos=LATCHED_R)
    r_diag = DataReader(dp, Topic(dp, topics["diagnostics"], DiagnosticArray), qos=DEFAULT_R)

    node = subprocess.Popen(json.loads(args.node), stdout=sys.stderr, stderr=sys.stderr)
    try:
        # Discovery: every writer has the node's reader, every reader the node's writer.
        deadline = time.time() + 30
        while time.time() < deadline:
            if node.poll() is not None:
                raise RuntimeError(f"the node exited with {node.returncode}")
            if all(x.get_matched_subscriptions() for x in w.values()) and r_cmd.get_matched_publications() \
                    and r_diag.get_matched_publications():
                break
            time.sleep(0.05)
        else:
            unmatched = [k for k, x in w.items() if not x.get_matched_subscriptions()]
            unmatched += [k for k, x in (("cmd_vel", r_cmd), ("diagnostics", r_diag)) if not x.get_matched_publications()]
            raise RuntimeError(f"no match within 30 s: {unmatched} (type name, topic or QoS differ)")
        time.sleep(0.3)  # let the node's side finish its matching too
        result["endpoints"] = endpoints(dp, set(topics.values()))
        result["latched_reader_matches"] = len(r_latched.get_matched_publications())

        if "listen_s" in scenario:  # the node on its own clock: only listen
            got = {"twist": [], "diagnostics": []}
            end = time.time() + scenario["listen_s"]
            while time.time() < end:
                got["twist"] += [plain(s) for s in r_cmd.take(N=100)]
                got["diagnostics"] += [plain(s) for s in r_diag.take(N=100)]
                time.sleep(0.005)
            result["listen"] = got

        for i, step in enumerate(scenario["steps"]):
            for m in step.get("goal", []):
                w["goal"].write(build(PoseStamped, m))
            if step.get("odom") is not None:
                w["odom"].write(build(Odometry, step["odom"]))
            for m in step.get("sonar", []):
                w["sonar"].write(build(sonar_cls, m))
            time.sleep(0.05)  # the inputs before the clock (they are on other topics)
            w["clock"].write(Clock(clock=build(Time, step["clock"])))
            got = {"twist": [], "diagnostics": []}
            deadline = time.time() + 5
            while time.time() < deadline and not (got["twist"] and got["diagnostics"]):
                got["twist"] += [plain(s) for s in r_cmd.take(N=100)]
                got["diagnostics"] += [plain(s) for s in r_diag.take(N=100)]
                time.sleep(0.005)
            time.sleep(0.05)  # anything more would be an extra sample
            got["twist"] += [plain(s) for s in r_cmd.take(N=100)]
            got["diagnostics"] += [plain(s) for s in r_diag.take(N=100)]
            result["steps"].append(got)
            if not (got["twist"] and got["diagnostics"]):
                result["errors"].append(f"step {i}: no cmd_vel or diagnostics within 5 s")
                break
    except Exception as e:  # reported to the Rust test, which fails on it
        result["errors"].append(f"{type(e).__name__}: {e}")
    finally:
        node.terminate()
        try:
            node.wait(timeout=5)
        except subprocess.TimeoutExpired:
            node.kill()
        json.dump(result, open(args.out, "w"), indent=1)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""An independent MAVLink peer for eddy's MAVLink firmware: pymavlink (ardupilotmega, MAVLink 2).

  pymav_peer.py decode FILE   -> one JSON object per frame pymavlink finds in FILE's bytes:
                                 {"id", "name", "sys", "comp", "seq", "fields"} or
                                 {"bad": "..."} for bytes pymavlink refuses (bad CRC, ...)
  pymav_peer.py encode        -> reads JSON {"t": ms, "obs": [26 floats], "seq0": n} on stdin,
                                 writes to stdout one action period of the autopilot's stream
                                 (goal, 11 x OBSTACLE_DISTANCE_3D, HEARTBEAT, ODOMETRY) as
                                 eddy-sim's autopilot sends it (firmware-sim/hil/src/mav.rs),
                                 but encoded by pymavlink from system 1, component 1.

Run by firmware-sim/hil/tests/mavlink_board.rs (needs `pip install pymavlink`; scripts/test.sh
installs it).
"""
import io
import json
import math
import struct
import sys

import os
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402


def f32(x):
    """The float32 nearest x, as pymavlink will pack it (struct 'f')."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def clean(value):
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, (bytes, bytearray)):
        return value.decode("latin-1")
    if isinstance(value, list):
        return [clean(v) for v in value]
    return value


def decode(path):
    data = open(path, "rb").read()
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    for byte in data:
        try:
            msg = mav.parse_char(bytes([byte]))
        except mavlink2.MAVError as e:
            print(json.dumps({"bad": str(e)}))
            continue
        if msg is None:
            continue
        if msg.get_type() == "BAD_DATA":
            # bytes between frames (none are expected from the board)
            print(json.dumps({"bad": msg.reason if hasattr(msg, "reason") else "BAD_DATA"}))
            continue
        fields = {k: clean(v) for k, v in msg.to_dict().items() if k != "mavpackettype"}
        print(json.dumps({
            "id": msg.get_msgId(),
            "name": msg.get_type(),
            "sys": msg.get_srcSystem(),
            "comp": msg.get_srcComponent(),
            "seq": msg.get_seq(),
            "crc": msg.get_crc(),
            "fields": fields,
        }))


def encode():
    req = json.load(sys.stdin)
    t = int(req["t"])
    obs = req["obs"]
    out = io.BytesIO()
    mav = mavlink2.MAVLink(out, srcSystem=1, srcComponent=1)
    mav.seq = int(req.get("seq0", 0)) % 256
    vel, goal, sonar = obs[0:2], obs[2:4], obs[4:26]
    mav.set_position_target_local_ned_send(
        0, 1, 191, mavlink2.MAV_FRAME_BODY_FRD, 0x0DFC, goal[0], -goal[1], 0, 0, 0, 0, 0, 0, 0, 0, 0)
    for beam in range(11):
        x, y = sonar[2 * beam], sonar[2 * beam + 1]
        mav.obstacle_distance_3d_send(t, mavlink2.MAV_DISTANCE_SENSOR_ULTRASOUND, mavlink2.MAV_FRAME_BODY_FRD,
                                      beam, x, -y, 0.0, 0.0, 10.0)
    mav.heartbeat_send(mavlink2.MAV_TYPE_SURFACE_BOAT, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                       mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, 15,
                       mavlink2.MAV_STATE_ACTIVE)
    cov = [float("nan")] + [0.0] * 20
    mav.odometry_send(t * 1000, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD, 0.0, 0.0, 0.0,
                      [1.0, 0.0, 0.0, 0.0], vel[0], -vel[1], 0.0, 0.0, 0.0, 0.0, cov, [0.0] * 21)
    sys.stdout.buffer.write(out.getvalue())


if __name__ == "__main__":
    if sys.argv[1:2] == ["decode"]:
        decode(sys.argv[2])
    elif sys.argv[1:2] == ["encode"]:
        encode()
    else:
        sys.exit(__doc__)

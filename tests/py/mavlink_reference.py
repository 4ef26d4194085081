"""pymavlink as the reference for slung's MAVLink mapping.

  decode HEX...   parse each hex string as MAVLink 2 bytes; print one JSON object per message
  encode          print "NAME HEX" for a fixed set of frames that pymavlink packs
"""
import json
import math
import os
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402


def clean(value):
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    if isinstance(value, list):
        return [clean(v) for v in value]
    return value


def decode(hexes):
    mav = mavlink2.MAVLink(None)
    for text in hexes:
        messages = mav.parse_buffer(bytes.fromhex(text)) or []
        for message in messages:
            fields = {k: clean(v) for k, v in message.to_dict().items()}
            fields["_sysid"] = message.get_srcSystem()
            fields["_compid"] = message.get_srcComponent()
            print(json.dumps(fields))


def encode():
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    frames = {
        # Armed, OFFBOARD, as PX4 sends it.
        "HEARTBEAT": mav.heartbeat_encode(2, 12, 157, 6 << 16, 4, 3),
        "LOCAL_POSITION_NED": mav.local_position_ned_encode(123456, 1.5, -2.5, -3.0, 0.25, -0.5, 0.125),
        "ATTITUDE_QUATERNION": mav.attitude_quaternion_encode(2000, 0.5, 0.5, -0.5, 0.5, 0.01, -0.02, 0.03, [0, 0, 0, 0]),
        "ODOMETRY": mav.odometry_encode(
            7_000_000, 1, 12, 1.0, 2.0, -3.0, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, -0.3, 0.01, 0.02, 0.03,
            [0.5] + [0.0] * 5 + [0.6] + [0.0] * 4 + [0.7] + [0.0] * 3 + [0.01, 0.0, 0.0, 0.02, 0.0, 0.03],
            [0.2] + [0.0] * 20, 4, 1, 95),
        "COMMAND_LONG": mav.command_long_encode(3, 1, 176, 2, 1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        "COMMAND_ACK": mav.command_ack_encode(400, 4, 0, 0, 245, 191),
        # Position + yaw (type_mask 2552) in MAV_FRAME_LOCAL_NED.
        "SET_POSITION_TARGET_LOCAL_NED": mav.set_position_target_local_ned_encode(
            5000, 2, 1, 1, 2552, 4.0, 0.0, -3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.25, 0.0),
        "EXTENDED_SYS_STATE": mav.extended_sys_state_encode(3, 2),
        "BATTERY_STATUS": mav.battery_status_encode(
            0, 3, 1, 2900, [4010, 4020, 4030, 4040] + [65535] * 6, 1234, 850, -1, 76, 600, 1, [0, 0, 0, 0], 0, 0),
    }
    for name, message in frames.items():
        print(name, message.pack(mav).hex())


if __name__ == "__main__":
    if sys.argv[1] == "decode":
        decode(sys.argv[2:])
    else:
        encode()

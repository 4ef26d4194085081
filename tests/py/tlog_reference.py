"""Writes a .tlog with pymavlink's own logger format, then reads it back with pymavlink.

  write PATH   three senders, several message types, timestamps 0.1 s apart
  read PATH    print JSON: {"counts": {"NAME/SYSID": n}, "first_us": t, "last_us": t}
"""
import json
import os
import struct
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402


def write(path):
    t0 = 1_700_000_000.0
    with open(path, "wb") as f:
        n = 0
        for step in range(50):
            for sysid in (1, 2, 3):
                mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
                messages = [mav.attitude_quaternion_encode(step * 100, 1, 0, 0, 0, 0, 0, 0, [0, 0, 0, 0]),
                            mav.local_position_ned_encode(step * 100, step * 0.1, 0, -2, 0, 0, 0)]
                if step % 10 == 0:
                    messages.append(mav.heartbeat_encode(2, 12, 157, 6 << 16, 4, 3))
                for message in messages:
                    stamp = int((t0 + n * 0.001) * 1e6)
                    f.write(struct.pack(">Q", stamp) + message.pack(mav))
                    n += 1


def read(path):
    log = mavutil.mavlink_connection(path, dialect="common")
    counts, first, last = {}, None, None
    while True:
        message = log.recv_match()
        if message is None:
            break
        if message.get_type() == "BAD_DATA":
            continue
        key = f"{message.get_type()}/{message.get_srcSystem()}"
        counts[key] = counts.get(key, 0) + 1
        stamp = round(message._timestamp * 1e6)
        first = stamp if first is None else first
        last = stamp
    print(json.dumps({"counts": counts, "first_us": first, "last_us": last}))


if __name__ == "__main__":
    {"write": write, "read": read}[sys.argv[1]](sys.argv[2])

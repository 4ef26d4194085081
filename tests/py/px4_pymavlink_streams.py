"""Reads an emulated PX4 over a pseudo-terminal with pymavlink; prints message rates as JSON.

Usage: px4_pymavlink_streams.py DEVICE SECONDS. Rates are per simulated second, from the span of
ATTITUDE_QUATERNION.time_boot_ms, so a loaded machine does not skew them.
"""
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

device, seconds = sys.argv[1], float(sys.argv[2])
conn = mavutil.mavlink_connection(device, baud=921600, source_system=255, source_component=190)
hb = conn.wait_heartbeat(timeout=10)
if hb is None:
    sys.exit("no HEARTBEAT within 10 s")
counts, first_ms, last_ms = {}, None, None
end = time.time() + seconds
while time.time() < end:
    msg = conn.recv_match(blocking=True, timeout=0.5)
    if msg is None or msg.get_type() == "BAD_DATA":
        continue
    counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    if msg.get_type() == "ATTITUDE_QUATERNION":
        first_ms = msg.time_boot_ms if first_ms is None else first_ms
        last_ms = msg.time_boot_ms
span_s = (last_ms - first_ms) / 1000.0 if first_ms is not None else 0.0
print(json.dumps({
    "sysid": hb.get_srcSystem(),
    "autopilot": hb.autopilot,
    "custom_mode": hb.custom_mode,
    "span_s": span_s,
    "rates": {k: v / span_s for k, v in counts.items()} if span_s > 0 else {},
}))

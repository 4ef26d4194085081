"""Arms a PX4 on its offboard link and climbs in OFFBOARD, as a companion computer would.

Usage: px4_offboard_climb.py PORT Z_M TIMEOUT_S. Prints one JSON line: whether PX4 armed and
entered OFFBOARD, and the highest LOCAL_POSITION_NED altitude it reported.
"""
import json
import sys
import time

from pymavlink import mavutil

port, z, timeout = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
m.wait_heartbeat(timeout=timeout)
POSITION_ONLY = 0b0000_1111_1111_1000
armed = offboard = False
highest = 0.0
last_command = 0.0
start = time.time()
while time.time() - start < timeout and highest < -z - 0.2:
    m.mav.set_position_target_local_ned_send(0, m.target_system, 1, 1, POSITION_ONLY, 0, 0, z, 0, 0, 0, 0, 0, 0, 0, 0)
    if time.time() - last_command > 1.0:
        last_command = time.time()
        m.mav.command_long_send(m.target_system, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
        m.mav.command_long_send(m.target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    msg = m.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=0.05)
    if msg is None:
        continue
    if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == m.target_system:
        armed |= bool(msg.base_mode & 128)
        offboard |= (msg.custom_mode >> 16) & 0xFF == 6
    elif msg.get_type() == "LOCAL_POSITION_NED":
        highest = max(highest, -msg.z)
print(json.dumps({"armed": armed, "offboard": offboard, "highest_m": highest, "seconds": time.time() - start}))

"""Writes a tlog of N frames (default 200000) of a drone's usual telemetry with pymavlink, for
`scripts/bench-read.sh`: an 8-byte big-endian microsecond timestamp before each frame."""
import struct
import sys

from pymavlink.dialects.v20 import common as m


def main():
    path, n = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 200_000
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000_000_000
    with open(path, "wb") as f:
        for i in range(n):
            t_ms = i * 4
            kind = i % 4
            if kind == 0:
                msg = m.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0.0, 0.0, 0.0, 0.01, 0.02, 0.03)
            elif kind == 1:
                msg = m.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)
            elif kind == 2:
                msg = m.MAVLink_highres_imu_message(t_ms * 1000, 0.1, 0.2, -9.8, 0.0, 0.0, 0.0,
                                                    0.2, 0.0, 0.4, 1013.0, 0.0, 10.0, 25.0, 0x1FFF)
            else:
                msg = m.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
            f.write(struct.pack(">Q", t0 + t_ms * 1000) + msg.pack(mav))


if __name__ == "__main__":
    main()

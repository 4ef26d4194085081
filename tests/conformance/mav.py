"""A pymavlink client for the conformance scenarios: one reader thread keeps the vehicle's state
and the target's own clock (the largest time_boot_ms seen), and every wait is in that clock, so a
loaded host or a sped-up SITL gives the same measurements."""
import math
import os
import threading
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

# Messages that carry the autopilot's boot-relative clock in time_boot_ms.
CLOCKED = {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SYSTEM_TIME"}
PREARM_CHECK = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED

# PX4 custom_mode words (main << 16 | sub << 24).
MANUAL = 1 << 16
ALTCTL = 2 << 16
POSCTL = 3 << 16
OFFBOARD = 6 << 16
STABILIZED = 7 << 16
HOLD = 4 << 16 | 3 << 24
LAND = 4 << 16 | 6 << 24
MODE_NAMES = {MANUAL: "MANUAL", ALTCTL: "ALTCTL", POSCTL: "POSCTL", OFFBOARD: "OFFBOARD",
              STABILIZED: "STABILIZED", HOLD: "HOLD", LAND: "LAND",
              4 << 16 | 2 << 24: "TAKEOFF", 4 << 16 | 5 << 24: "RTL"}


def mode_name(custom_mode):
    return MODE_NAMES.get(custom_mode, str(custom_mode))


class Periodic:
    """Calls `send` every `period_s` of wall time on its own thread while running."""

    def __init__(self, send, period_s):
        self.send, self.period_s = send, period_s
        self._stop = threading.Event()
        self._thread = None

    def start(self):
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def stop(self):
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None

    def _run(self):
        while not self._stop.is_set():
            self.send()
            self._stop.wait(self.period_s)


class Vehicle:
    """The autopilot on the other end of udpin:127.0.0.1:PORT, as a companion computer sees it."""

    def __init__(self, port, sysid=None, setpoint_ned=None, wall_slack_s=15.0):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                               source_component=190)
        self.wall_slack_s = wall_slack_s
        self.cv = threading.Condition()
        self.t_ms = 0
        self.sysid = sysid
        self.boot_mode = None
        self.mode = None
        self.armed = None
        self.landed_state = None
        self.prearm_ok = False
        self.z = self.vz = None
        self.acks = []  # (command, result, t_ms)
        self.events = []  # (t_ms, what, value): mode, armed and landed_state changes
        self.last = {}  # the latest message of each type
        self.counting = None  # {type: count} while a rate window is open
        self.inbox = []  # (t_ms, message) of the types in self.watch
        self.watch = set()
        self.setpoint_ned = setpoint_ned
        self.setpoints = Periodic(self._send_setpoint, 0.05)
        self._closed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._heartbeat = Periodic(self._send_heartbeat, 1.0).start()
        if setpoint_ned is not None:
            self.setpoints.start()

    # --- reading ---------------------------------------------------------------------------
    def _read(self):
        while not self._closed:
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.2)
            except OSError:
                return
            if m is None or m.get_type() == "BAD_DATA":
                continue
            with self.cv:
                self._update(m)
                self.cv.notify_all()

    def _update(self, m):
        t = m.get_type()
        if self.sysid is None and t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.sysid = m.get_srcSystem()
            self.boot_mode = m.custom_mode
        if self.sysid is not None and m.get_srcSystem() != self.sysid:
            return
        if t in CLOCKED:
            self.t_ms = max(self.t_ms, m.time_boot_ms)
        self.last[t] = m
        if self.counting is not None:
            self.counting[t] = self.counting.get(t, 0) + 1
        if t in self.watch:
            self.inbox.append((self.t_ms, m))
        if t == "HEARTBEAT" and m.get_srcComponent() == 1:
            armed = bool(m.base_mode & ARMED_FLAG)
            if m.custom_mode != self.mode:
                self.events.append((self.t_ms, "mode", m.custom_mode))
            if armed != self.armed:
                self.events.append((self.t_ms, "armed", armed))
            self.mode, self.armed = m.custom_mode, armed
        elif t == "EXTENDED_SYS_STATE":
            if m.landed_state != self.landed_state:
                self.events.append((self.t_ms, "landed_state", m.landed_state))
            self.landed_state = m.landed_state
        elif t == "SYS_STATUS":
            self.prearm_ok = bool(m.onboard_control_sensors_health & PREARM_CHECK)
        elif t == "LOCAL_POSITION_NED":
            self.z, self.vz = m.z, m.vz
        elif t == "COMMAND_ACK":
            self.acks.append((m.command, m.result, self.t_ms))

    def close(self):
        self.setpoints.stop()
        self._heartbeat.stop()
        self._closed = True
        self._reader.join(timeout=2)
        self.conn.close()

    # --- waiting in the target's clock ------------------------------------------------------
    def wait_for(self, predicate, timeout_s):
        """Waits until `predicate()` (called under the lock) holds or `timeout_s` of target time
        passed; returns whether it held. A target that stops its clock still ends the wait after
        `timeout_s` plus the wall slack."""
        with self.cv:
            end_ms = self.t_ms + timeout_s * 1000.0
            wall_end = time.monotonic() + timeout_s + self.wall_slack_s
            while not predicate():
                if self.t_ms >= end_ms or time.monotonic() > wall_end:
                    return False
                self.cv.wait(0.05)
            return True

    def sleep(self, seconds):
        self.wait_for(lambda: False, seconds)

    def wait_connected(self, timeout_s=60.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self.cv:
                if self.sysid is not None and self.t_ms > 0:
                    return True
            time.sleep(0.05)
        raise RuntimeError(f"no HEARTBEAT and clocked telemetry within {timeout_s:.0f} s")

    # --- sending ----------------------------------------------------------------------------
    def _send_heartbeat(self):
        self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                     mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def command(self, command, *params, timeout_s=2.0):
        """COMMAND_LONG; returns the MAV_RESULT of its ack, or None if none came."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        with self.cv:
            seen = len(self.acks)
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *p)
        got = []

        def acked():
            got[:] = [a for a in self.acks[seen:] if a[0] == command]
            return bool(got)

        return got[0][1] if self.wait_for(acked, timeout_s) else None

    def set_mode(self, custom_mode):
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return self.command(176, 1, main, sub)

    def arm(self, forced=False):
        return self.command(400, 1, 21196 if forced else 0)

    def disarm(self):
        return self.command(400, 0)

    def set_setpoint(self, ned):
        self.setpoint_ned = ned

    def _send_setpoint(self):
        # Until the target is heard, udpin has no address to send to (pymavlink drops it).
        if self.setpoint_ned is not None and self.sysid is not None:
            x, y, z = self.setpoint_ned
            # Position and yaw (type_mask 2552), MAV_FRAME_LOCAL_NED.
            self.conn.mav.set_position_target_local_ned_send(0, self.sysid, 1, 1, 2552, x, y, z,
                                                             0, 0, 0, 0, 0, 0, 0.0, 0)

    def send_setpoint_once(self):
        self._send_setpoint()

    def param(self, name, timeout_s=3.0):
        """A float parameter's value, or None."""
        with self.cv:
            self.watch.add("PARAM_VALUE")
            start = len(self.inbox)
        self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
        found = []

        def arrived():
            found[:] = [m for _, m in self.inbox[start:] if m.get_type() == "PARAM_VALUE"
                        and m.param_id.rstrip("\x00") == name]
            return bool(found)

        return found[0].param_value if self.wait_for(arrived, timeout_s) else None

    def expect_message(self, msg_type, send, timeout_s=2.0):
        """Calls `send`, then waits for a `msg_type` message; returns it or None."""
        with self.cv:
            self.watch.add(msg_type)
            start = len(self.inbox)
        send()
        found = []

        def arrived():
            found[:] = [m for _, m in self.inbox[start:] if m.get_type() == msg_type]
            return bool(found)

        return found[0] if self.wait_for(arrived, timeout_s) else None

    def rates(self, seconds):
        """Messages per second of target time over the next `seconds`, by type."""
        with self.cv:
            self.counting = {}
            t0 = self.t_ms
        self.sleep(seconds)
        with self.cv:
            counts, self.counting = self.counting, None
            span_s = (self.t_ms - t0) / 1000.0
        return {k: v / span_s for k, v in counts.items()} if span_s > 0 else {}

    def wait_ready(self, timeout_s=60.0):
        """Until the autopilot reports its pre-arm checks passing (SYS_STATUS health bit)."""
        return self.wait_for(lambda: self.prearm_ok, timeout_s)

    def state(self):
        with self.cv:
            return {"t_ms": self.t_ms, "mode": self.mode, "armed": self.armed, "z": self.z,
                    "vz": self.vz, "landed_state": self.landed_state}


def finite(v):
    return v is not None and not (isinstance(v, float) and math.isnan(v))

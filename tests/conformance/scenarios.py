"""The conformance checks. Each records what it measured and what PX4 v1.15.4 SITL does; the
expectations are PX4's behaviour (its source: src/modules/commander, failsafe, mavlink), so the
same scenario passes on PX4 and must pass on the emulator.

Times are the target's own (time_boot_ms), positions its estimate (LOCAL_POSITION_NED), heights
relative to where the vehicle was when it armed."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mav import (HOLD, LAND, MANUAL, ALTCTL, OFFBOARD, POSCTL, STABILIZED, Periodic, finite,
                 mode_name)
from targets import port_free

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
RESULT = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
          None: "no ack"}
HERE = Path(__file__).resolve().parent

# The onboard link's streams the emulator sends, with PX4's rate (Hz) for the Onboard mode
# (mavlink_main.cpp, MAVLINK_MODE_ONBOARD) as SITL delivers them.
ONBOARD_RATES = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "SYSTEM_TIME": 1.0, "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 30.0, "ODOMETRY": 30.0,
    "HIGHRES_IMU": 50.0, "TIMESYNC": 10.0, "EXTENDED_SYS_STATE": 5.0,
}

# What else SITL's onboard link streams (at 0.5 to 50 Hz); the emulator sends only the above
# and BATTERY_STATUS (0.5 Hz).
PX4_OTHER_STREAMS = {
    "ALTITUDE", "ATTITUDE_TARGET", "BATTERY_STATUS", "CURRENT_MODE", "DISTANCE_SENSOR",
    "ESTIMATOR_STATUS", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "HOME_POSITION", "MISSION_CURRENT",
    "OPEN_DRONE_ID_LOCATION", "OPEN_DRONE_ID_SYSTEM", "PING", "POSITION_TARGET_LOCAL_NED",
    "SCALED_PRESSURE", "SERVO_OUTPUT_RAW", "VFR_HUD", "VIBRATION",
}


def rate_ok(got, hz):
    return abs(got - hz) <= 0.15 * hz + 0.5


class Results:
    def __init__(self, target):
        self.target = target
        self.checks = []

    def check(self, name, ok, measured, expected):
        entry = {"name": name, "pass": bool(ok), "measured": measured, "expected": expected}
        self.checks.append(entry)
        print(json.dumps({"target": self.target, **entry}), flush=True)
        return ok


def ack_check(res, name, got, want):
    return res.check(name, got == want, RESULT.get(got, got), RESULT[want])


def mode_after(v, want, timeout_s=2.5):
    """Waits for HEARTBEAT to show `want`; returns the mode it shows then."""
    v.wait_for(lambda: v.mode == want, timeout_s)
    return v.mode


# --- on the ground ---------------------------------------------------------------------------

def ground_commands(v, target, res):
    # Refusals below must be the mode's, not an estimator still converging.
    ready = v.wait_ready(90.0)
    res.check("ready_to_arm_after_boot", ready, ready, True)
    res.check("boot_mode_is_hold", v.boot_mode == HOLD, mode_name(v.boot_mode), "HOLD")
    ack_check(res, "unknown_command_unsupported", v.command(31000), UNSUPPORTED)
    ack_check(res, "nav_loiter_unlim_unsupported", v.command(17), UNSUPPORTED)

    got = v.set_mode(OFFBOARD)
    shown = mode_after(v, OFFBOARD)
    res.check("offboard_while_disarmed_without_setpoints",
              got == ACCEPTED and shown == OFFBOARD,
              {"ack": RESULT.get(got), "custom_mode": shown},
              {"ack": "ACCEPTED", "custom_mode": OFFBOARD})
    ack_check(res, "arm_in_offboard_without_setpoints_refused", v.arm(), TEMPORARILY_REJECTED)
    ack_check(res, "forced_arm_from_mavlink_still_runs_checks", v.arm(forced=True),
              TEMPORARILY_REJECTED)

    modes = {}
    for m in (POSCTL, ALTCTL, MANUAL, STABILIZED, LAND, HOLD):
        got = v.set_mode(m)
        modes[mode_name(m)] = {"ack": RESULT.get(got), "custom_mode": mode_name(mode_after(v, m))}
    want = {mode_name(m): {"ack": "ACCEPTED", "custom_mode": mode_name(m)}
            for m in (POSCTL, ALTCTL, MANUAL, STABILIZED, LAND, HOLD)}
    res.check("modes_while_disarmed", modes == want, modes, want)

    v.set_mode(POSCTL)
    mode_after(v, POSCTL)
    ack_check(res, "arm_in_posctl_without_manual_control_refused", v.arm(), TEMPORARILY_REJECTED)
    v.set_mode(LAND)
    mode_after(v, LAND)
    ack_check(res, "arm_in_land_refused", v.arm(), TEMPORARILY_REJECTED)
    ack_check(res, "unknown_auto_submode_rejected", v.command(176, 1, 4, 99),
              TEMPORARILY_REJECTED)
    got = v.command(176, 0, 6, 0)
    res.check("set_mode_without_custom_flag_changes_nothing",
              got == ACCEPTED and v.mode == LAND,
              {"ack": RESULT.get(got), "custom_mode": mode_name(v.mode)},
              {"ack": "ACCEPTED", "custom_mode": "LAND"})
    v.set_mode(HOLD)
    mode_after(v, HOLD)
    got = v.command(185, 1)
    v.sleep(0.5)
    res.check("flight_termination_while_disarmed_denied", got == DENIED and v.mode == HOLD,
              {"ack": RESULT.get(got), "custom_mode": mode_name(v.mode)},
              {"ack": "DENIED", "custom_mode": "HOLD"})
    ack_check(res, "disarm_while_disarmed_accepted", v.disarm(), ACCEPTED)
    ack_check(res, "reboot_param1_0_accepted", v.command(246, 0), ACCEPTED)
    # SITL is built without CONFIG_BOARDCTL_RESET: the reboot is denied and the process runs on.
    got = v.command(246, 1)
    v.sleep(1.0)
    res.check("reboot_denied_in_sitl", got == DENIED and target.alive(),
              {"ack": RESULT.get(got), "still_serving": target.alive()},
              {"ack": "DENIED", "still_serving": True})


def streams(v, target, res):
    rates = v.rates(4.0)
    got = {k: round(rates.get(k, 0.0), 1) for k in ONBOARD_RATES}
    bad = {k: (got[k], hz) for k, hz in ONBOARD_RATES.items() if not rate_ok(got[k], hz)}
    res.check("onboard_stream_rates", not bad, got, ONBOARD_RATES)
    others = sorted(k for k, r in rates.items() if k not in ONBOARD_RATES and r > 0.2)
    res.check("no_stream_px4_does_not_send", set(others) <= PX4_OTHER_STREAMS, others,
              f"a subset of {sorted(PX4_OTHER_STREAMS)}")

    lpn = 32
    got = v.command(511, lpn, 100_000)
    r10 = v.rates(3.0).get("LOCAL_POSITION_NED", 0.0)
    stop = v.command(511, lpn, -1)
    r_off = v.rates(2.0).get("LOCAL_POSITION_NED", 0.0)
    restore = v.command(511, lpn, 0)
    r_def = v.rates(3.0).get("LOCAL_POSITION_NED", 0.0)
    unknown = v.command(511, 9999, 100_000)
    measured = {"10Hz": [RESULT.get(got), round(r10, 1)],
                "off": [RESULT.get(stop), round(r_off, 1)],
                "default": [RESULT.get(restore), round(r_def, 1)],
                "unknown_id": RESULT.get(unknown)}
    expected = {"10Hz": ["ACCEPTED", 10.0], "off": ["ACCEPTED", 0.0], "default": ["ACCEPTED", 30.0],
                "unknown_id": "FAILED"}
    ok = (got == stop == restore == ACCEPTED and rate_ok(r10, 10.0) and r_off < 0.5
          and rate_ok(r_def, 30.0) and unknown == FAILED)
    res.check("set_message_interval", ok, measured, expected)

    acks = []
    msg = v.expect_message("MESSAGE_INTERVAL", lambda: acks.append(v.command(510, 31)))
    interval = msg.interval_us if msg else None
    res.check("get_message_interval", acks == [ACCEPTED] and interval == 20000,
              {"ack": RESULT.get(acks[0]), "interval_us": interval},
              {"ack": "ACCEPTED", "interval_us": 20000})

    measured, expected, ok = {}, {}, True
    for msg_id, name in ((148, "AUTOPILOT_VERSION"), (242, "HOME_POSITION")):
        acks = []
        msg = v.expect_message(name, lambda i=msg_id: acks.append(v.command(512, i)))
        measured[name] = [RESULT.get(acks[0]), msg is not None]
        expected[name] = ["ACCEPTED", True]
        ok = ok and acks[0] == ACCEPTED and msg is not None
    unknown = v.command(512, 9999)
    measured["id 9999"], expected["id 9999"] = RESULT.get(unknown), "DENIED"
    res.check("request_message", ok and unknown == DENIED, measured, expected)


# --- in the air ------------------------------------------------------------------------------

def climb_to(v, z_sp, timeout_s=12.0):
    return v.wait_for(lambda: finite(v.z) and abs(v.z - z_sp) < 0.15, timeout_s)


def flight(v, target, res, setpoint_ned):
    """Takes over the hover MAVSDK left (its stream ends as this one starts), then: what is
    refused in the air, the offboard-loss failsafe and its end, the pilot's stick input
    (MANUAL_CONTROL) and its loss, NAV_LAND, the land detector and auto-disarm."""
    z_sp = setpoint_ned[2]
    back = v.wait_for(lambda: v.mode == OFFBOARD and v.armed, 3.0) and climb_to(v, z_sp)
    if not back:
        res.check("flight_taken_over_at_2m", False, v.state(), "armed in OFFBOARD at 2 m")
        return

    ack_check(res, "disarm_in_air_refused", v.disarm(), TEMPORARILY_REJECTED)
    got = v.set_mode(POSCTL)
    res.check("posctl_in_air_without_manual_control_refused",
              got == TEMPORARILY_REJECTED and v.mode == OFFBOARD,
              {"ack": RESULT.get(got), "custom_mode": mode_name(v.mode)},
              {"ack": "TEMPORARILY_REJECTED", "custom_mode": "OFFBOARD"})
    rc = Periodic(lambda: v.conn.mav.rc_channels_override_send(
        v.sysid, 1, *([1500] * 8)), 0.05).start()
    v.sleep(1.5)
    got = v.set_mode(POSCTL)
    rc.stop()
    res.check("rc_channels_override_is_not_stick_input", got == TEMPORARILY_REJECTED,
              RESULT.get(got), "TEMPORARILY_REJECTED (SITL: COM_RC_IN_MODE 1, MAVLink sticks only)")

    offboard_loss(v, res, z_sp)
    manual_control(v, target, res, z_sp)
    land(v, res)


def offboard_loss(v, res, z_sp):
    loss_t = v.param("COM_OF_LOSS_T")
    v.setpoints.stop()
    t_stop = v.state()["t_ms"]
    z_hover = v.state()["z"]
    # PX4 (COM_OBL_RC_ACT 0, no stick input): the failsafe selects Position mode, whose flight
    # task cannot run without sticks, so the vehicle descends at MPC_LAND_SPEED.
    v.wait_for(lambda: v.mode != OFFBOARD or v.z > z_hover + 0.3, loss_t + 3.0)
    t_failsafe = v.state()["t_ms"]
    mode = mode_after(v, POSCTL)
    fell = v.wait_for(lambda: v.z > z_hover + 1.0, 4.0)
    t_down = v.state()["t_ms"]
    res.check("offboard_loss_failsafe_after_com_of_loss_t",
              loss_t is not None and (t_failsafe - t_stop) / 1000 <= loss_t + 0.8,
              {"com_of_loss_t_s": loss_t, "after_s": round((t_failsafe - t_stop) / 1000, 2)},
              "within COM_OF_LOSS_T + 0.8 s of the last setpoint")
    res.check("offboard_loss_without_rc_descends", fell and mode == POSCTL
              and (t_down - t_stop) / 1000 <= loss_t + 2.5,
              {"custom_mode": mode_name(mode),
               "1m_down_after_s": round((t_down - t_stop) / 1000, 2) if fell else None},
              {"custom_mode": "POSCTL", "1m_down_after_s": f"<= COM_OF_LOSS_T + 2.5 = "
               f"{(loss_t or 0) + 2.5:.1f} (MPC_LAND_SPEED 0.7 m/s)"})
    v.setpoints.start()
    back = mode_after(v, OFFBOARD, 2.5)
    res.check("offboard_resumes_when_setpoints_return", back == OFFBOARD, mode_name(back),
              "OFFBOARD (the mode fallback clears with its cause)")
    climb_to(v, z_sp)


def manual_control(v, target, res, z_sp):
    sticks = Periodic(lambda: v.conn.mav.manual_control_send(v.sysid, 0, 0, 500, 0, 0), 0.05)
    sticks.start()
    v.sleep(1.0)
    got = v.set_mode(POSCTL)
    shown = mode_after(v, POSCTL)
    z_start = v.state()["z"]
    v.sleep(3.0)
    drift = abs(v.state()["z"] - z_start)
    # Holding: PX4 settles its altitude after the switch (0.2-0.31 m seen); a lost hold falls metres.
    res.check("manual_control_allows_posctl_and_holds",
              got == ACCEPTED and shown == POSCTL and drift < 0.5,
              {"ack": RESULT.get(got), "custom_mode": mode_name(shown),
               "z_drift_m": round(drift, 2)},
              {"ack": "ACCEPTED", "custom_mode": "POSCTL", "z_drift_m": "< 0.5"})
    got = v.set_mode(OFFBOARD)
    shown = mode_after(v, OFFBOARD)
    res.check("offboard_again_from_posctl", got == ACCEPTED and shown == OFFBOARD,
              {"ack": RESULT.get(got), "custom_mode": mode_name(shown)},
              {"ack": "ACCEPTED", "custom_mode": "OFFBOARD"})
    climb_to(v, z_sp, 4.0)
    rc_loss_t = v.param("COM_RC_LOSS_T")
    sticks.stop()
    t_stop = v.state()["t_ms"]
    held = v.wait_for(lambda: v.mode == HOLD, rc_loss_t + 3.0)
    after = (v.state()["t_ms"] - t_stop) / 1000
    res.check("stick_input_loss_in_offboard_holds", held and after <= rc_loss_t + 2.0,
              {"custom_mode": mode_name(v.mode), "after_s": round(after, 2),
               "com_rc_loss_t_s": rc_loss_t},
              {"custom_mode": "HOLD", "after_s": "<= COM_RC_LOSS_T + 2.0 (NAV_RCL_ACT 2 delays "
               "its Return by COM_FAIL_ACT_T in Hold)"})


def land(v, res):
    got = v.command(21)
    mode = mode_after(v, LAND)
    res.check("nav_land_accepted", got == ACCEPTED and mode == LAND,
              {"ack": RESULT.get(got), "custom_mode": mode_name(mode)},
              {"ack": "ACCEPTED", "custom_mode": "LAND"})
    v.setpoints.stop()
    landed = v.wait_for(lambda: v.landed_state == 1, 15.0)
    t_landed = v.state()["t_ms"]
    disarmed = v.wait_for(lambda: v.armed is False, 6.0)
    t_disarmed = v.state()["t_ms"]
    disarm_land = v.param("COM_DISARM_LAND")
    after = (t_disarmed - t_landed) / 1000
    res.check("auto_disarm_after_landing", landed and disarmed
              and disarm_land is not None and disarm_land - 0.5 <= after <= disarm_land + 1.0,
              {"landed": landed, "disarmed": disarmed, "after_s": round(after, 2),
               "com_disarm_land_s": disarm_land},
              "disarmed COM_DISARM_LAND (-0.5, +1.0) s after EXTENDED_SYS_STATE says ON_GROUND")
    mode = mode_after(v, OFFBOARD)
    res.check("mode_after_disarm_is_last_armable_intention", mode == OFFBOARD, mode_name(mode),
              "OFFBOARD (LAND prevents arming, so the mode before it comes back)")


# --- MAVSDK ----------------------------------------------------------------------------------

def mavsdk_offboard(target, res, grpc_port):
    """MAVSDK-Python's standard offboard start and a 2 m climb, in a process of its own (its
    mavsdk_server and gRPC threads), on the link the pymavlink client lets go of meanwhile.
    Returns the setpoint it hovers at (its mavsdk_server is stopped on return), or None."""
    script = HERE / "mavsdk_offboard.py"
    proc = subprocess.Popen([sys.executable, str(script), str(target.port), str(grpc_port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=150)
    except subprocess.TimeoutExpired:
        out, err = "", "mavsdk_offboard.py timed out after 150 s"
    finally:
        # mavsdk_server is left behind by the script's os._exit; it is in the script's group.
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        # The kill is asynchronous: the link is ours again once its socket is closed.
        deadline = time.monotonic() + 3.0
        while not port_free(target.port) and time.monotonic() < deadline:
            time.sleep(0.005)
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        res.check("mavsdk_offboard_start", False, (err or out).strip()[-400:], "accepted")
        return None
    r = json.loads(lines[-1])
    res.check("mavsdk_offboard_start", r["start_error"] is None, r["start_error"] or "accepted",
              "accepted (one set_position_ned, arm(), offboard.start() at once)")
    h = r["heights"]
    ok = h["at_8s_m"] is not None and 1.8 <= h["at_8s_m"] <= 2.25 and h["max_m"] <= 2.3
    res.check("offboard_climb_2m", ok, h,
              {"at_8s_m": "1.8 .. 2.25", "max_m": "<= 2.3 (no overshoot)"})
    t = r["times_s"]
    ok = t["to_0.3m"] is not None and 2.0 <= t["to_0.3m"] <= 4.5 and t["to_1.5m"] is not None \
        and t["to_1.5m"] <= 6.5
    res.check("offboard_takeoff_timing", ok, t,
              {"to_0.3m": "2.0 .. 4.5 (spool-up COM_SPOOLUP_TIME, then the MPC_TKO_RAMP_T ramp)",
               "to_1.5m": "<= 6.5"})
    return r["setpoint_ned"] if r["start_error"] is None else None

#!/usr/bin/env python3
"""Runs the conformance suite against one target and prints (and writes) a JSON result per check.

  run.py --target px4-sih|emulator [--json OUT] [--speed 2] [--slung-sim PATH] [--port 14645]

px4-sih: PX4 v1.15.4 SITL with SIH physics, instance 5 (onboard link 127.0.0.1:14545), from
../shared/px4/px4-v1.15.4-sitl-bin.tgz unpacked into a temporary folder. emulator: `slung-sim
serve --drones 1 --udp PORT` (PORT in 14640-14660). The runner starts its target and stops it,
with everything the target started, on success, on an exception and on SIGINT/SIGTERM.
Exit status 0 when every check passed, 1 when one failed, 2 when the suite could not run."""
import argparse
import json
import signal
import socket
import sys
import time
import traceback
from pathlib import Path

# The checkout stays clean: no __pycache__ beside the scenarios.
sys.dont_write_bytecode = True
sys.path.insert(0, str(Path(__file__).resolve().parent))
import scenarios  # noqa: E402
from mav import Vehicle  # noqa: E402
from targets import Emulator, Px4Sih  # noqa: E402


def free_tcp_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(target, res):
    v = Vehicle(target.port)
    try:
        v.wait_connected(90.0)
        sysid = v.sysid
        guarded("ground_commands", res, lambda: scenarios.ground_commands(v, target, res))
        guarded("streams", res, lambda: scenarios.streams(v, target, res))
    finally:
        v.close()
    setpoint = []
    guarded("mavsdk", res,
            lambda: setpoint.append(scenarios.mavsdk_offboard(target, res, free_tcp_port())))
    if not setpoint or setpoint[0] is None:
        return
    # Streams the same setpoint at once, so the hover goes on when MAVSDK's stream ends.
    v = Vehicle(target.port, sysid=sysid, setpoint_ned=setpoint[0])
    try:
        v.wait_connected(30.0)
        guarded("flight", res, lambda: scenarios.flight(v, target, res, setpoint[0]))
    finally:
        v.close()


def guarded(name, res, step):
    """Runs one scenario; an exception becomes a failed check and the next scenario runs."""
    try:
        step()
    except Exception as e:  # noqa: BLE001 - reported as a failed check
        res.check(f"{name}_completed", False, f"{type(e).__name__}: {e}",
                  "the scenario runs to its end")
        traceback.print_exc()


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--target", required=True, choices=["px4-sih", "emulator"])
    p.add_argument("--json", type=Path, help="write the results here")
    p.add_argument("--speed", type=float, default=2.0, help="PX4_SIM_SPEED_FACTOR (px4-sih)")
    p.add_argument("--slung-sim",
                   help="the slung-sim binary (emulator; default $SLUNG_SIM or a build)")
    p.add_argument("--port", type=int, default=14645, help="emulator UDP port (14640-14660)")
    p.add_argument("--keep", action="store_true", help="keep the target's run folder and log")
    a = p.parse_args()

    target = Px4Sih(a.speed, keep=a.keep) if a.target == "px4-sih" else \
        Emulator(a.slung_sim, a.port, keep=a.keep)

    def on_signal(signum, _frame):
        raise KeyboardInterrupt(f"signal {signum}")

    # SIGINT too: a runner started in the background inherits it ignored.
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    res = scenarios.Results(a.target)
    started = time.monotonic()
    status = 2
    try:
        target.start()
        run(target, res)
        status = 0 if res.checks and all(c["pass"] for c in res.checks) else 1
    except KeyboardInterrupt:
        print("conformance: interrupted, stopping the target", file=sys.stderr)
        status = 130
    except Exception as e:  # noqa: BLE001 - the suite could not run: say why
        print(f"conformance: {type(e).__name__}: {e}", file=sys.stderr)
        if target.log_path:
            print(f"conformance: target log {target.log_path}", file=sys.stderr)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        target.stop()
    passed = sum(c["pass"] for c in res.checks)
    summary = {"target": target.describe(), "wall_s": round(time.monotonic() - started, 1),
               "passed": passed, "failed": len(res.checks) - passed, "checks": res.checks}
    if a.json:
        a.json.write_text(json.dumps(summary, indent=1))
    print(f"conformance {a.target}: {summary['passed']} passed, {summary['failed']} failed "
          f"in {summary['wall_s']} s", flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main())

"""MAVSDK-Python's standard offboard sequence against the target on udpin://127.0.0.1:PORT: one
set_position_ned 2 m above, arm(), offboard.start() at once; then the climb in the target's time
(ODOMETRY time_usec). Prints one JSON line and leaves the vehicle hovering in OFFBOARD, with
mavsdk_server still streaming the setpoint, for the caller to take over.

Usage: mavsdk_offboard.py UDP_PORT GRPC_PORT"""
import asyncio
import json
import os
import sys

from mavsdk import System
from mavsdk.offboard import OffboardError, PositionNedYaw

CLIMB_M = 2.0
WATCH_S = 9.0


async def odometry_samples(drone, samples, stop):
    async for o in drone.telemetry.odometry():
        samples.append((o.time_usec / 1e6, o.position_body.z_m))
        if stop.is_set():
            return


async def fly(udp_port, grpc_port):
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://127.0.0.1:{udp_port}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    async for health in drone.telemetry.health():
        if health.is_local_position_ok and health.is_armable:
            break
    async for pv in drone.telemetry.position_velocity_ned():
        start = pv.position
        break
    async for att in drone.telemetry.attitude_euler():
        yaw_deg = att.yaw_deg
        break
    samples, stop = [], asyncio.Event()
    watcher = asyncio.ensure_future(odometry_samples(drone, samples, stop))
    while not samples:
        await asyncio.sleep(0.01)
    z0 = samples[-1][1]
    setpoint = [start.north_m, start.east_m, start.down_m - CLIMB_M]
    # The order of MAVSDK-Python's offboard examples. Setting the setpoint first and arming after
    # races MAVSDK itself: a heartbeat not in OFFBOARD that arrives in between stops its stream.
    await drone.action.arm()
    t_arm = samples[-1][0]
    await drone.offboard.set_position_ned(PositionNedYaw(*setpoint, yaw_deg))
    start_error = None
    try:
        await drone.offboard.start()
    except OffboardError as e:
        start_error = str(e._result.result)
    while samples[-1][0] < t_arm + WATCH_S:
        await asyncio.sleep(0.02)
    stop.set()
    await watcher
    heights = [(t - t_arm, z0 - z) for t, z in samples if t >= t_arm]

    def first(above):
        return next((round(t, 2) for t, h in heights if h >= above), None)

    at_8 = next((h for t, h in heights if t >= 8.0), None)
    result = {
        "start_error": start_error,
        "heights": {"at_8s_m": round(at_8, 2) if at_8 is not None else None,
                    "max_m": round(max(h for _, h in heights), 2)},
        "times_s": {"to_0.3m": first(0.3), "to_1.5m": first(1.5), "to_1.9m": first(1.9)},
        "setpoint_ned": setpoint,
    }
    return result


async def main():
    result = await asyncio.wait_for(fly(int(sys.argv[1]), int(sys.argv[2])), timeout=120)
    print(json.dumps(result), flush=True)


try:
    asyncio.run(main())
except BaseException as e:  # noqa: BLE001 - report and exit; mavsdk's threads would keep us alive
    print(f"mavsdk_offboard: {e!r}", file=sys.stderr, flush=True)
    os._exit(1)
# mavsdk_server's gRPC threads can keep the interpreter from exiting.
os._exit(0)

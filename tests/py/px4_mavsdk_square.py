"""MAVSDK-Python flies an emulated PX4 over UDP: arm, offboard position setpoints, a 4 m square at
3 m altitude, land. Prints a JSON summary. Usage: px4_mavsdk_square.py UDP_PORT GRPC_PORT."""
import asyncio
import json
import sys

from mavsdk import System
import os

from mavsdk.offboard import PositionNedYaw


async def wait_near(drone, target, tol_m=0.3):
    async for pv in drone.telemetry.position_velocity_ned():
        p = pv.position
        err = max(abs(p.north_m - target[0]), abs(p.east_m - target[1]), abs(p.down_m - target[2]))
        if err < tol_m:
            return [p.north_m, p.east_m, p.down_m]


async def fly(udp_port, grpc_port):
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://0.0.0.0:{udp_port}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    async for pv in drone.telemetry.position_velocity_ned():
        start = pv.position
        break
    x0, y0, z0 = start.north_m, start.east_m, start.down_m
    await drone.action.arm()
    # MAVSDK's standard start, which PX4 v1.15 takes at once: one setpoint, then OFFBOARD.
    await drone.offboard.set_position_ned(PositionNedYaw(x0, y0, z0 - 3.0, 0.0))
    await drone.offboard.start()
    reached = []
    for dx, dy in [(0, 0), (4, 0), (4, 4), (0, 4), (0, 0)]:
        target = (x0 + dx, y0 + dy, z0 - 3.0)
        await drone.offboard.set_position_ned(PositionNedYaw(*target, 0.0))
        reached.append(await wait_near(drone, target))
    flight_mode = None
    async for mode in drone.telemetry.flight_mode():
        flight_mode = str(mode)
        break
    await drone.offboard.stop()
    await drone.action.land()
    async for armed in drone.telemetry.armed():
        if not armed:
            break
    async for pv in drone.telemetry.position_velocity_ned():
        end = [pv.position.north_m, pv.position.east_m, pv.position.down_m]
        break
    return {"start": [x0, y0, z0], "reached": reached, "mode_in_square": flight_mode, "end": end, "disarmed": True}


async def main():
    summary = await asyncio.wait_for(fly(int(sys.argv[1]), int(sys.argv[2])), timeout=150)
    print(json.dumps(summary), flush=True)


try:
    asyncio.run(main())
except BaseException as e:  # noqa: BLE001 - report and exit; mavsdk's threads would keep us alive
    print(f"px4_mavsdk_square: {e!r}", file=sys.stderr, flush=True)
    os._exit(1)
# mavsdk_server's gRPC threads can keep the interpreter from exiting.
os._exit(0)

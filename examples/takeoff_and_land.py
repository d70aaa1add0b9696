#!/usr/bin/env python3
"""Arm, take off, hold, land (MAVSDK 4, native asyncio API).

python examples/takeoff_and_land.py --url udpin://0.0.0.0:14540 --altitude 2.5 --hold 3
"""

import argparse
import asyncio

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


async def wait_until(stream, predicate):
    async for value in stream:
        if predicate(value):
            return value


async def main(url: str, altitude: float, hold: float) -> None:
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            raise SystemExit(f"no autopilot on {url}")
        action, telemetry = ActionAsync(system), TelemetryAsync(system)
        await wait_until(telemetry.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok)
        await action.set_takeoff_altitude(altitude)
        print("arming")
        await action.arm()
        print("taking off")
        await action.takeoff()
        await wait_until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > altitude - 0.2)
        print(f"at {altitude} m, holding {hold} s")
        await asyncio.sleep(hold)
        print("landing")
        await action.land()
        await wait_until(telemetry.subscribe_in_air(), lambda in_air: not in_air)
        await wait_until(telemetry.subscribe_armed(), lambda armed: not armed)
        print("landed and disarmed")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--altitude", type=float, default=2.5, help="take-off altitude above home [m]")
    parser.add_argument("--hold", type=float, default=3.0, help="hold time in the air [s]")
    args = parser.parse_args()
    asyncio.run(main(args.url, args.altitude, args.hold))

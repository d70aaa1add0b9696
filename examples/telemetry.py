#!/usr/bin/env python3
"""Print the vehicle's telemetry for a few seconds (MAVSDK 4, native asyncio API).

python examples/telemetry.py --url udpin://0.0.0.0:14540 --duration 5
"""

import argparse
import asyncio
import math

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


async def wait_until(stream, predicate):
    async for value in stream:
        if predicate(value):
            return value


async def main(url: str, duration: float) -> None:
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            raise SystemExit(f"no autopilot on {url}")
        telemetry = TelemetryAsync(system)
        home = await wait_until(telemetry.subscribe_home(), lambda h: math.isfinite(h.latitude_deg))
        print(f"home: lat {home.latitude_deg:.7f} lon {home.longitude_deg:.7f} alt {home.absolute_altitude_m:.1f} m")
        print(
            f"armed: {await telemetry.armed()}, flight mode: {(await telemetry.flight_mode()).name}, "
            f"landed state: {(await telemetry.landed_state()).name}"
        )

        async def positions():
            async for p in telemetry.subscribe_position():
                print(
                    f"position: lat {p.latitude_deg:.7f} lon {p.longitude_deg:.7f} "
                    f"relative altitude {p.relative_altitude_m:.2f} m"
                )

        async def attitudes():
            async for a in telemetry.subscribe_attitude_euler():
                print(f"attitude: roll {a.roll_deg:.2f} pitch {a.pitch_deg:.2f} yaw {a.yaw_deg:.2f} deg")

        async def batteries():
            async for b in telemetry.subscribe_battery():
                print(f"battery: {b.remaining_percent:.0f} %")

        tasks = [asyncio.ensure_future(f()) for f in (positions, attitudes, batteries)]
        await asyncio.sleep(duration)
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        print("telemetry done")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--duration", type=float, default=5.0, help="how long to print [s]")
    args = parser.parse_args()
    asyncio.run(main(args.url, args.duration))

#!/usr/bin/env python3
"""Upload a square mission with MissionRaw, take off, fly it, wait until finished, land
(MAVSDK 4, native asyncio API). The companion's MPC flies MISSION mode.

    python examples/mission_square.py --url udpin://0.0.0.0:14540 --side 2 --altitude 2.5
"""

import argparse
import asyncio
import math

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
EARTH_RADIUS_M = 6378137.0


def offset(lat_deg: float, lon_deg: float, east_m: float, north_m: float) -> tuple[float, float]:
    """The point east_m, north_m from (lat, lon) (flat earth: fine for a few hundred metres)."""
    lat = lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return lat, lon


def waypoint(seq: int, lat: float, lon: float, altitude: float) -> MissionItem:
    return MissionItem(
        seq,
        MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        MAV_CMD_NAV_WAYPOINT,
        1 if seq == 0 else 0,
        1,
        0.0,
        0.0,
        0.0,
        float("nan"),
        round(lat * 1e7),
        round(lon * 1e7),
        altitude,
        0,
    )


async def wait_until(stream, predicate):
    async for value in stream:
        if predicate(value):
            return value


async def main(url: str, side: float, altitude: float) -> None:
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            raise SystemExit(f"no autopilot on {url}")
        action, mission, telemetry = ActionAsync(system), MissionRawAsync(system), TelemetryAsync(system)
        await wait_until(telemetry.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok)
        home = await wait_until(telemetry.subscribe_home(), lambda h: math.isfinite(h.latitude_deg))
        corners = [(side, 0.0), (side, side), (0.0, side), (0.0, 0.0)]
        items = [
            waypoint(k, *offset(home.latitude_deg, home.longitude_deg, e, n), altitude)
            for k, (e, n) in enumerate(corners)
        ]
        await mission.upload_mission(items)
        print(f"uploaded a {side} m square of {len(items)} waypoints at {altitude} m")
        await action.set_takeoff_altitude(altitude)
        await action.arm()
        await action.takeoff()
        await wait_until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > altitude - 0.2)
        print("starting the mission")
        await mission.start_mission()

        async def show_progress():
            async for progress in mission.subscribe_mission_progress():
                print(f"mission progress: {progress.current}/{progress.total}")

        printer = asyncio.ensure_future(show_progress())
        while not await mission.is_mission_finished():  # poll: the last progress event may come first
            await asyncio.sleep(0.5)
        printer.cancel()
        print("mission finished; landing")
        await action.land()
        await wait_until(telemetry.subscribe_in_air(), lambda in_air: not in_air)
        print("landed")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--side", type=float, default=2.0, help="side of the square [m]")
    parser.add_argument("--altitude", type=float, default=2.5, help="altitude above home [m]")
    args = parser.parse_args()
    asyncio.run(main(args.url, args.side, args.altitude))

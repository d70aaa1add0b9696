#!/usr/bin/env python3
"""Upload an exclusion geofence circle (an obstacle for the companion's MPC) and fly a mission past
it, printing the closest approach (MAVSDK 4, native asyncio API).

    python examples/geofence_obstacle.py --url udpin://0.0.0.0:14540 --radius 0.5
"""

import argparse
import asyncio
import math

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
EARTH_RADIUS_M = 6378137.0


def offset(lat_deg: float, lon_deg: float, east_m: float, north_m: float) -> tuple[float, float]:
    """The point east_m, north_m from (lat, lon) (flat earth)."""
    lat = lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return lat, lon


def east_north(lat0: float, lon0: float, lat: float, lon: float) -> tuple[float, float]:
    """(east, north) [m] of (lat, lon) from (lat0, lon0) (flat earth)."""
    return (
        math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0)),
        math.radians(lat - lat0) * EARTH_RADIUS_M,
    )


async def wait_until(stream, predicate):
    async for value in stream:
        if predicate(value):
            return value


async def main(url: str, radius: float, altitude: float) -> None:
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            raise SystemExit(f"no autopilot on {url}")
        action, mission = ActionAsync(system), MissionRawAsync(system)
        geofence, telemetry = GeofenceAsync(system), TelemetryAsync(system)
        await wait_until(telemetry.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok)
        home = await wait_until(telemetry.subscribe_home(), lambda h: math.isfinite(h.latitude_deg))
        centre_en = (1.5, 1.0)  # the obstacle: 1.5 m east, 1 m north of home
        centre = offset(home.latitude_deg, home.longitude_deg, *centre_en)
        await geofence.upload_geofence(GeofenceData(circles=[Circle(Point(*centre), radius, FenceType.EXCLUSION)]))
        print(f"uploaded an exclusion circle of {radius} m at {centre_en} m (east, north)")
        target = offset(home.latitude_deg, home.longitude_deg, 3.0, 0.0)  # 3 m east: passes 1 m from the centre
        item = MissionItem(
            0,
            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            MAV_CMD_NAV_WAYPOINT,
            1,
            1,
            0.0,
            0.0,
            0.0,
            float("nan"),
            round(target[0] * 1e7),
            round(target[1] * 1e7),
            altitude,
            0,
        )
        await mission.upload_mission([item])
        await action.set_takeoff_altitude(altitude)
        await action.arm()
        await action.takeoff()
        await wait_until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > altitude - 0.2)
        await mission.start_mission()
        closest = math.inf
        async for p in telemetry.subscribe_position():
            e, n = east_north(home.latitude_deg, home.longitude_deg, p.latitude_deg, p.longitude_deg)
            closest = min(closest, math.hypot(e - centre_en[0], n - centre_en[1]) - radius)
            if await mission.is_mission_finished():
                break
        print(f"flew past the fence: closest approach {closest:.2f} m from its edge")
        if closest <= 0:
            raise SystemExit("the vehicle entered the exclusion circle")
        await action.land()
        await wait_until(telemetry.subscribe_in_air(), lambda in_air: not in_air)
        print("landed")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--radius", type=float, default=0.5, help="radius of the exclusion circle [m]")
    parser.add_argument("--altitude", type=float, default=2.5, help="altitude above home [m]")
    args = parser.parse_args()
    asyncio.run(main(args.url, args.radius, args.altitude))

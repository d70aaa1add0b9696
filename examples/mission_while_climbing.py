#!/usr/bin/env python3
"""Take off, upload a square mission (MissionRaw) and optionally an exclusion circle while climbing,
and start the mission as soon as the altitude passes a threshold, while the vehicle still climbs
(MAVSDK 4, native asyncio API). Prints what the vehicle said (STATUSTEXT) and how it ended.

    python examples/mission_while_climbing.py --url udpin://0.0.0.0:14540 --side 2 --altitude 3 \
        --start-above 2.5 [--fence] [--land]

Exit codes: 0 the mission finished (then holding, or landed with --land); 3 the vehicle refused the
upload or the start (the reason is printed on one line, "refused: ..."); 4 the vehicle reported a
crash ("crashed: ..."); 1 anything else (time-out, lost vehicle).
"""

import argparse
import asyncio
import math
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
EARTH_RADIUS_M = 6378137.0
REFUSED, CRASHED = 3, 4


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


class Vehicle:
    """The STATUSTEXT the vehicle sends, collected in the background."""

    def __init__(self, telemetry: TelemetryAsync):
        self.texts: list[tuple[str, str]] = []  # (severity name, text)
        self._task = asyncio.ensure_future(self._collect(telemetry))

    async def _collect(self, telemetry) -> None:
        async for status in telemetry.subscribe_status_text():
            self.texts.append((status.type.name, status.text))
            print(f"vehicle: [{status.type.name}] {status.text}", flush=True)

    def crash(self) -> str | None:
        return next((text for kind, text in self.texts if kind in ("EMERGENCY", "CRITICAL") and "Plant" in text), None)

    def refusal(self) -> str | None:
        """The latest refusal the vehicle announced (mission or fence refused, mission denied)."""
        words = ("refused", "denied", "rejected")
        return next((text for _, text in reversed(self.texts) if any(w in text.lower() for w in words)), None)

    def stop(self) -> None:
        self._task.cancel()


async def fly(args) -> int:
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(args.url)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            print(f"no autopilot on {args.url}")
            return 1
        action, mission, telemetry = ActionAsync(system), MissionRawAsync(system), TelemetryAsync(system)
        geofence = GeofenceAsync(system)
        vehicle = Vehicle(telemetry)
        await wait_until(telemetry.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok)
        home = await wait_until(telemetry.subscribe_home(), lambda h: math.isfinite(h.latitude_deg))
        await action.set_takeoff_altitude(args.altitude)
        if not await wait_until(telemetry.subscribe_armed(), lambda armed: True):
            await action.arm()
        await action.takeoff()
        print(f"taking off to {args.altitude} m", flush=True)
        corners = [(args.side, 0.0), (args.side, args.side), (0.0, args.side), (0.0, 0.0)]
        items = [
            waypoint(k, *offset(home.latitude_deg, home.longitude_deg, e, n), args.altitude)
            for k, (e, n) in enumerate(corners)
        ]
        try:
            await mission.upload_mission(items)
            print(f"uploaded a {args.side} m square of {len(items)} waypoints at {args.altitude} m", flush=True)
            if args.fence:
                centre = offset(home.latitude_deg, home.longitude_deg, *args.fence_centre)
                fence = GeofenceData(circles=[Circle(Point(*centre), args.fence_radius, FenceType.EXCLUSION)])
                await geofence.upload_geofence(fence)
                print(f"uploaded an exclusion circle of {args.fence_radius} m at {args.fence_centre} m", flush=True)
        except Exception as exc:  # noqa: BLE001 - MAVSDK raises its own error types
            await asyncio.sleep(0.5)  # the STATUSTEXT with the reason follows the ACK
            print(f"refused: {vehicle.refusal() or exc}", flush=True)
            return REFUSED
        position = await wait_until(
            telemetry.subscribe_position(), lambda p: p.relative_altitude_m > args.start_above or vehicle.crash()
        )
        if vehicle.crash():
            print(f"crashed: {vehicle.crash()}", flush=True)
            return CRASHED
        climb = await wait_until(telemetry.subscribe_velocity_ned(), lambda v: True)
        print(f"starting the mission at {position.relative_altitude_m:.2f} m, climbing at {-climb.down_m_s:.2f} m/s")
        give_up = asyncio.get_running_loop().time() + 120.0
        while True:  # the companion may still be loading the plan (a new fence): retry a temporary refusal
            try:
                await mission.start_mission()
                break
            except Exception as exc:  # noqa: BLE001 - MAVSDK's MissionRawError
                if "temporarily" not in str(exc).lower() or asyncio.get_running_loop().time() > give_up:
                    await asyncio.sleep(0.5)
                    print(f"refused: {vehicle.refusal() or exc}", flush=True)
                    return REFUSED
                await asyncio.sleep(0.1)
        started = await wait_until(telemetry.subscribe_position_velocity_ned(), lambda pv: True)
        print(
            f"mission started at {-started.position.down_m:.2f} m, climbing at {-started.velocity.down_m_s:.2f} m/s",
            flush=True,
        )
        deadline = asyncio.get_running_loop().time() + args.timeout
        while not await mission.is_mission_finished():  # poll: the last progress event may come first
            if vehicle.crash():
                print(f"crashed: {vehicle.crash()}", flush=True)
                return CRASHED
            if asyncio.get_running_loop().time() > deadline:
                print(f"the mission did not finish within {args.timeout} s")
                return 1
            await asyncio.sleep(0.2)
        mode = await wait_until(telemetry.subscribe_flight_mode(), lambda m: True)
        print(f"mission finished; {mode.name}", flush=True)
        if args.land:
            await action.land()
            await wait_until(telemetry.subscribe_in_air(), lambda in_air: not in_air)
            print("landed", flush=True)
        vehicle.stop()
        return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--side", type=float, default=2.0, help="side of the square [m]")
    parser.add_argument("--altitude", type=float, default=3.0, help="take-off and mission altitude above home [m]")
    parser.add_argument("--start-above", type=float, default=2.5, help="start the mission above this altitude [m]")
    parser.add_argument("--fence", action="store_true", help="also upload an exclusion circle")
    parser.add_argument(
        "--fence-centre", type=float, nargs=2, default=(1.0, 0.0), metavar=("EAST", "NORTH"), help="[m] from home"
    )
    parser.add_argument("--fence-radius", type=float, default=0.3, help="radius of the exclusion circle [m]")
    parser.add_argument("--land", action="store_true", help="land after the mission")
    parser.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit of the mission [s]")
    sys.exit(asyncio.run(fly(parser.parse_args())))

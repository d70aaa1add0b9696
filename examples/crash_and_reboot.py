#!/usr/bin/env python3
"""Crash the simulated vehicle on purpose, watch it report the crash, and reboot the simulation so
the session can go on (MAVSDK 4, native asyncio API).

    python examples/crash_and_reboot.py --url udpin://0.0.0.0:14540 --altitude 2

Takes off, kills the motors in the air (PX4's kill: a forced disarm), waits for the crash report
(STATUSTEXT at EMERGENCY, the HEARTBEAT's system status EMERGENCY, landed state), checks that
flying is refused, then reboots the autopilot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: the plant restarts
at its initial state) and waits until the vehicle is ready to arm again. Exit code 0 when all of it
happened, 1 otherwise.
"""

import argparse
import asyncio
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


async def wait_until(stream, predicate, timeout: float = 60.0):
    async def scan():
        async for value in stream:
            if predicate(value):
                return value

    return await asyncio.wait_for(scan(), timeout)


async def main(url: str, altitude: float, wait: float = 0.0) -> int:
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            print(f"no autopilot on {url}")
            return 1
        action, telemetry = ActionAsync(system), TelemetryAsync(system)
        texts: list[tuple[str, str]] = []

        async def collect():
            async for status in telemetry.subscribe_status_text():
                texts.append((status.type.name, status.text))
                print(f"vehicle: [{status.type.name}] {status.text}", flush=True)

        collector = asyncio.ensure_future(collect())
        await wait_until(telemetry.subscribe_health(), lambda h: h.is_armable and h.is_home_position_ok)
        await action.set_takeoff_altitude(altitude)
        if not await wait_until(telemetry.subscribe_armed(), lambda armed: True):
            await action.arm()
        await action.takeoff()
        await wait_until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > altitude - 0.3)
        print(f"at {altitude} m: killing the motors", flush=True)
        await action.kill()
        await wait_until(telemetry.subscribe_landed_state(), lambda s: s.name == "ON_GROUND", 30)
        await asyncio.sleep(1.0)
        crash = next((text for kind, text in texts if kind == "EMERGENCY"), None)
        if crash is None:
            print("no crash report")
            return 1
        print(f"crash reported: {crash}", flush=True)
        try:
            await action.arm()
            print("arming was accepted after the crash")
            return 1
        except Exception as exc:  # noqa: BLE001 - MAVSDK's ActionError: the refusal we expect
            print(f"arming refused after the crash: {exc}", flush=True)
        if wait > 0:
            print(f"crashed: waiting {wait:g} s before the reboot", flush=True)
            await asyncio.sleep(wait)
        await action.reboot()
        print("reboot sent", flush=True)
        for _ in range(100):  # the autopilot says when the simulation restarted
            if any(text.startswith("Rebooted") for _, text in texts):
                break
            await asyncio.sleep(0.1)
        else:
            print("no reboot announced")
            return 1
        await wait_until(telemetry.subscribe_health(), lambda h: h.is_armable, 60)
        print("the vehicle is back and armable", flush=True)
        collector.cancel()
        return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    parser.add_argument("--altitude", type=float, default=2.0, help="take-off altitude above home [m]")
    parser.add_argument("--wait", type=float, default=0.0, help="stay crashed this long before the reboot [s]")
    args = parser.parse_args()
    sys.exit(asyncio.run(main(args.url, args.altitude, args.wait)))

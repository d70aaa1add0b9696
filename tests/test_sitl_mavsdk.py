"""MAVSDK 4 (native asyncio API) against `tiltrotor autopilot` alone (no companion): it connects,
reads telemetry, arms, takes off with the built-in stabiliser, holds, flies an offboard position
setpoint, lands and disarms
(the real process, instance 142, real-time pacing)."""

from __future__ import annotations

import asyncio
import math

import pytest
from support.autopilot_process import FIRST_INSTANCE, AutopilotProcess

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.offboard import PositionNedYaw  # noqa: E402

INSTANCE = FIRST_INSTANCE + 2
ALTITUDE = 1.5  # [m] above home


@pytest.fixture(scope="module")
def autopilot():
    proc = AutopilotProcess(INSTANCE)
    yield proc
    assert proc.stop() == 0, "".join(proc.stderr)


async def first(stream, predicate=lambda value: True, timeout: float = 30.0):
    async def scan():
        async for value in stream:
            if predicate(value):
                return value

    return await asyncio.wait_for(scan(), timeout)


async def _fly(url: str) -> dict:
    out: dict = {}
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=30.0)
        assert system is not None, f"no autopilot on {url}"
        telemetry, action, param = TelemetryAsync(system), ActionAsync(system), ParamAsync(system)
        out["health"] = await first(
            telemetry.subscribe_health(),
            lambda h: h.is_armable and h.is_home_position_ok and h.is_global_position_ok and h.is_local_position_ok,
        )
        out["battery"] = await first(telemetry.subscribe_battery())
        out["gps"] = await first(telemetry.subscribe_gps_info())
        out["home"] = await first(telemetry.subscribe_home())
        out["position"] = await first(telemetry.subscribe_position())
        out["attitude"] = await first(telemetry.subscribe_attitude_euler())
        out["armed0"] = await first(telemetry.subscribe_armed())
        out["mode0"] = await first(telemetry.subscribe_flight_mode())
        out["landed0"] = await first(telemetry.subscribe_landed_state())
        out["rope"] = await param.get_param_float("TR_ROPE_LEN")
        out["action"] = await param.get_param_int("COM_OBL_RC_ACT")
        await action.set_takeoff_altitude(ALTITUDE)
        out["takeoff_alt"] = await param.get_param_float("MIS_TAKEOFF_ALT")
        await action.arm()
        await first(telemetry.subscribe_armed(), bool, 10)
        await action.takeoff()
        out["in_air"] = await first(telemetry.subscribe_in_air(), bool, 20)
        out["hold_mode"] = await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD", 30)
        await asyncio.sleep(2.0)
        out["held"] = await first(telemetry.subscribe_position())
        # offboard position setpoints (flown by the built-in stabiliser): 1 m north, facing north
        offboard = OffboardAsync(system)
        target = PositionNedYaw(1.0, 0.0, -ALTITUDE, 0.0)
        await offboard.set_position_ned(target)
        await offboard.start()
        out["offboard_mode"] = await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "OFFBOARD", 10)
        out["offboard_reached"] = await first(
            telemetry.subscribe_position_velocity_ned(), lambda pv: abs(pv.position.north_m - 1.0) < 0.1, 40
        )
        out["offboard_heading"] = await first(telemetry.subscribe_attitude_euler(), lambda a: abs(a.yaw_deg) < 5, 20)
        await offboard.stop()
        out["after_offboard"] = await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD", 10)
        await action.land()
        out["land_mode"] = await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "LAND", 10)
        speeds = []

        async def watch_descent():
            async for v in telemetry.subscribe_velocity_ned():
                speeds.append(v.down_m_s)

        watcher = asyncio.ensure_future(watch_descent())
        await first(telemetry.subscribe_in_air(), lambda in_air: not in_air, 40)
        out["disarmed"] = await first(telemetry.subscribe_armed(), lambda armed: not armed, 20)
        watcher.cancel()
        out["max_descent"] = max(speeds) if speeds else math.nan
        out["final"] = await first(telemetry.subscribe_position())
    return out


def test_mavsdk_telemetry_takeoff_hold_land(autopilot):
    out = asyncio.run(asyncio.wait_for(_fly(f"udpin://0.0.0.0:{autopilot.api_port}"), 150))
    home, pos = out["home"], out["position"]
    assert home.latitude_deg == pytest.approx(-19.8697, abs=1e-7)
    assert home.longitude_deg == pytest.approx(-43.9640, abs=1e-7)
    assert home.absolute_altitude_m == pytest.approx(800.0, abs=1e-3)
    assert pos.relative_altitude_m == pytest.approx(0.10, abs=1e-3)  # B on its gear
    assert out["attitude"].yaw_deg == pytest.approx(90.0, abs=1e-3)  # psi = 0: facing east
    assert out["battery"].remaining_percent == pytest.approx(100.0) and out["battery"].voltage_v > 16.0
    assert out["gps"].fix_type.name == "FIX_3D" and out["gps"].num_satellites >= 10
    assert out["armed0"] is False and out["landed0"].name == "ON_GROUND"
    assert out["mode0"].name == "READY"
    assert out["rope"] == pytest.approx(1.0) and out["action"] == 4
    assert out["takeoff_alt"] == pytest.approx(ALTITUDE)
    assert out["in_air"] is True and out["hold_mode"].name == "HOLD"
    assert out["held"].relative_altitude_m == pytest.approx(ALTITUDE, abs=0.2)
    assert out["offboard_mode"].name == "OFFBOARD"
    assert out["offboard_reached"].position.east_m == pytest.approx(0.0, abs=0.15)
    assert out["offboard_reached"].position.down_m == pytest.approx(-ALTITUDE, abs=0.2)
    assert out["after_offboard"].name == "HOLD"
    assert out["land_mode"].name == "LAND"
    assert out["disarmed"] is False
    assert out["max_descent"] < 1.0  # touchdown below the plant's 1 m/s limit
    assert out["final"].relative_altitude_m == pytest.approx(0.10, abs=0.02)
    assert autopilot.alive()

"""The autopilot's modes on the real plant with the built-in stabiliser, stepped in-process (no links,
no pacing): take-off to an AMSL altitude, refusals while flying, offboard position setpoints, RTL,
landing below 1 m/s and auto-disarm."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE

from bridge.sitl.autopilot import Autopilot, AutopilotConfig
from bridge.sitl.protocol import FlightMode
from plant.coordinates import UAV


def _until(autopilot, condition, limit_s: float, record=None):
    t_end = autopilot.state.t + limit_s
    while not condition():
        assert autopilot.state.t < t_end, f"not reached within {limit_s} s: {autopilot.mode_changes}"
        assert autopilot.state.outcome is None, autopilot.state.detail
        autopilot.step()
        if record is not None:
            record.append(autopilot.state)


def test_takeoff_offboard_rtl_land_disarm():
    autopilot = Autopilot(AutopilotConfig(instance=FIRST_INSTANCE + 9))
    logic = autopilot.logic
    home_alt = autopilot.home.alt0
    # disarmed on the ground: accepted, waits for arming in TAKEOFF (PX4; QGroundControl arms after it)
    assert logic.takeoff(home_alt + 2.0, home_alt)[0] == M.MAV_RESULT_ACCEPTED
    for _ in range(20):
        autopilot.step()
    assert logic.mode is FlightMode.TAKEOFF and not logic.armed and autopilot.state.uav_on_ground
    assert logic.arm() == (M.MAV_RESULT_ACCEPTED, "")
    # NAV_TAKEOFF param7 is AMSL: 801.8 m is 1.8 m above home
    assert logic.takeoff(home_alt + 1.8, home_alt)[0] == M.MAV_RESULT_ACCEPTED
    _until(autopilot, lambda: logic.mode is FlightMode.HOLD, 20)
    assert autopilot.state.xi_B[2] == pytest.approx(1.8, abs=0.15)
    # flying: no disarm, no rope length change
    assert logic.disarm()[0] == M.MAV_RESULT_DENIED
    ok, reason = autopilot.params.set("TR_ROPE_LEN", 1.3, armed=logic.armed)
    assert not ok and "disarmed" in reason
    # an offboard position setpoint 2 m east, 1 m north, 2.5 m up, facing north
    logic.position_setpoint((2.0, 1.0, 2.5, math.pi / 2), autopilot.state.t)
    assert logic.set_mode(FlightMode.OFFBOARD)[0] == M.MAV_RESULT_ACCEPTED

    def streaming():  # MAVSDK streams its setpoint at 20 Hz: keep it fresh
        logic.position_setpoint((2.0, 1.0, 2.5, math.pi / 2), autopilot.state.t)
        return (
            np.linalg.norm(autopilot.state.xi_B - [2.0, 1.0, 2.5]) < 0.05
            and abs(autopilot.state.x_uav[UAV.q("psi")] - math.pi / 2) < 0.02
        )

    _until(autopilot, streaming, 30)
    assert logic.mode is FlightMode.OFFBOARD
    # RTL: climb to RTL_RETURN_ALT (3 m), return above home, land there, disarm
    assert logic.set_mode(FlightMode.RTL)[0] == M.MAV_RESULT_ACCEPTED
    trace = []
    _until(autopilot, lambda: not logic.armed, 60, trace)
    z = np.array([s.xi_B[2] for s in trace])
    assert z.max() == pytest.approx(autopilot.params["RTL_RETURN_ALT"], abs=0.15)
    assert np.linalg.norm(autopilot.state.xi_B[:2]) < 0.1 and autopilot.state.uav_on_ground
    touchdown = next(k for k, s in enumerate(trace) if s.uav_on_ground)
    descent = -min(s.x_uav[UAV.qdot("z")] for s in trace[:touchdown])
    assert descent < 1.0 and descent == pytest.approx(autopilot.params["MPC_LAND_SPEED"], abs=0.1)
    landed_at = trace[touchdown].t
    assert autopilot.state.t - landed_at == pytest.approx(autopilot.params["COM_DISARM_LAND"], abs=0.03)
    assert [m for _, m, _ in autopilot.mode_changes][-2:] == [FlightMode.RTL, FlightMode.READY]
    # on the ground and disarmed the rope length can change: the plant is rebuilt there
    ok, reason = autopilot.params.set("TR_ROPE_LEN", 1.3, armed=logic.armed)
    assert ok, reason
    assert autopilot.vehicle.l == pytest.approx(1.3) and autopilot.stabiliser.vehicle.l == pytest.approx(1.3)
    assert autopilot.state.uav_on_ground and np.linalg.norm(autopilot.state.xi_B[:2]) < 0.1


def test_mission_selected_disarmed_starts_at_arming():
    from support.autopilot_process import ROOT

    from bridge.sitl.mission_reference import items_from_plan_file

    mission, _, home = items_from_plan_file(ROOT / "missions" / "examples" / "sample.plan")
    autopilot = Autopilot(AutopilotConfig(instance=FIRST_INSTANCE + 9, home=home))
    logic = autopilot.logic
    assert autopilot._validate_upload(M.MAV_MISSION_TYPE_MISSION, tuple(mission)) is None  # as an upload does,
    autopilot.missions.set_list(M.MAV_MISSION_TYPE_MISSION, tuple(mission))  # then stores it
    assert logic.set_mode(FlightMode.MISSION)[0] == M.MAV_RESULT_ACCEPTED
    for _ in range(100):
        autopilot.step()
    assert math.isnan(logic.mission_time_s) and autopilot.state.uav_on_ground  # disarmed: not started
    t_arm = autopilot.state.t
    assert logic.arm()[0] == M.MAV_RESULT_ACCEPTED
    assert logic.mode is FlightMode.MISSION and logic.mission_state == M.MISSION_STATE_ACTIVE
    assert logic.mission_time_s == pytest.approx(0.0)
    _until(autopilot, lambda: autopilot.state.t >= t_arm + 3.0, 4)
    assert logic.mission_time_s == pytest.approx(autopilot.state.t - t_arm)
    # lifted off and climbing the take-off item (the mission reference starts slowly, smooth timing)
    assert not autopilot.state.uav_on_ground and autopilot.state.xi_B[2] > 0.15
    assert autopilot.state.x_uav[UAV.qdot("z")] > 0.05


def test_rtl_goes_to_the_closest_rally_point():
    from bridge.sitl.mission_reference import MissionItem

    autopilot = Autopilot(AutopilotConfig(instance=FIRST_INSTANCE + 9))
    frame = autopilot.home
    rally = []
    for seq, (east, north) in enumerate(((6.0, 0.0), (1.5, 1.5))):
        lat, lon, _ = frame.to_geodetic(east, north, 0.0)
        rally.append(
            MissionItem(
                seq,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                M.MAV_CMD_NAV_RALLY_POINT,
                param4=0.0,
                x=round(float(lat) * 1e7),
                y=round(float(lon) * 1e7),
                z=3.0,
                mission_type=M.MAV_MISSION_TYPE_RALLY,
            )
        )
    assert autopilot._validate_upload(M.MAV_MISSION_TYPE_RALLY, tuple(rally)) is None
    bad = MissionItem(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, param4=0.0, x=1, y=1, z=0.0, mission_type=2)
    assert "NAV_RALLY_POINT" in autopilot._validate_upload(M.MAV_MISSION_TYPE_RALLY, (bad,))
    logic = autopilot.logic
    logic.arm()
    logic.takeoff(None, 0.0)
    _until(autopilot, lambda: logic.mode is FlightMode.HOLD, 20)
    # above home, home itself is the closest destination
    logic.set_mode(FlightMode.RTL)
    assert logic._rtl_xy == (0.0, 0.0)
    logic.set_mode(FlightMode.HOLD)
    # fly to (2, 1.5): now the rally point at (1.5, 1.5) is the closest
    logic.position_setpoint((2.0, 1.5, 2.5, 0.0), autopilot.state.t)
    logic.set_mode(FlightMode.OFFBOARD)

    def there():
        logic.position_setpoint((2.0, 1.5, 2.5, 0.0), autopilot.state.t)
        return np.linalg.norm(autopilot.state.xi_B - [2.0, 1.5, 2.5]) < 0.1

    _until(autopilot, there, 20)
    logic.set_mode(FlightMode.RTL)
    _until(autopilot, lambda: not logic.armed, 60)
    assert np.allclose(autopilot.state.xi_B[:2], [1.5, 1.5], atol=0.1) and autopilot.state.uav_on_ground


def test_fence_upload_replaces_the_file_missions_obstacles():
    """One plan for both processes (bridge.sitl.mission_owner): a fence uploaded while the file's
    mission is the plan replaces the file's obstacles (the reference stays the file's), is enforced as
    a geofence, bumps the plan revision and says so; a mission upload then replaces the reference."""
    from bridge.sitl.mission_reference import MissionItem
    from bridge.sitl.protocol import PlanSource
    from missions import load_mission, resolve_mission
    from missions.obstacles import Cylinder

    mission = load_mission(resolve_mission("hover"))
    autopilot = Autopilot(AutopilotConfig(instance=FIRST_INSTANCE + 9, mission=mission))
    assert autopilot.logic.plan.mission is mission and autopilot.logic.armed and autopilot.logic.mode is FlightMode.HOLD
    assert autopilot.owner.stamp().revision == 0 and autopilot.owner.stamp().mission_source is PlanSource.FILE
    lat, lon, _ = autopilot.home.to_geodetic(3.0, 0.0, 0.0)
    circle = MissionItem(
        0,
        M.MAV_FRAME_GLOBAL_INT,
        M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        1.0,
        param4=0.0,
        x=round(float(lat) * 1e7),
        y=round(float(lon) * 1e7),
        z=0.0,
        mission_type=M.MAV_MISSION_TYPE_FENCE,
    )
    assert autopilot._validate_upload(M.MAV_MISSION_TYPE_FENCE, (circle,)) is None
    stamp = autopilot.owner.stamp()
    assert (stamp.revision, stamp.mission_source, stamp.fence_source) == (1, PlanSource.FILE, PlanSource.UPLOAD)
    (fence,) = autopilot.obstacles
    assert isinstance(fence, Cylinder) and np.allclose(fence.centre_xy, [3.0, 0.0], atol=0.01)
    assert autopilot.geofence.fences == autopilot.obstacles  # enforced, not stored
    assert autopilot.logic.plan.mission.reference is mission.reference
    texts = [e[2] for e in autopilot.logic.events if e[0] == "statustext"]
    assert any("replaces the file's obstacles" in t for t in texts), texts
    # a mission upload replaces the file's reference (from where the vehicle is)
    lat, lon, _ = autopilot.home.to_geodetic(1.0, 0.0, 0.0)
    item = MissionItem(
        0,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        M.MAV_CMD_NAV_WAYPOINT,
        x=round(float(lat) * 1e7),
        y=round(float(lon) * 1e7),
        z=2.0,
    )
    assert autopilot._validate_upload(M.MAV_MISSION_TYPE_MISSION, (item,)) is None
    stamp = autopilot.owner.stamp()
    assert (stamp.revision, stamp.mission_source, stamp.fence_source) == (2, PlanSource.UPLOAD, PlanSource.UPLOAD)
    assert autopilot.logic.plan.mission.tracks == "uav"
    end = autopilot.logic.plan.mission.reference.at(1e9).p
    assert np.allclose(end, [1.0, 0.0, 2.0], atol=0.01)
    texts = [e[2] for e in autopilot.logic.events if e[0] == "statustext"]
    assert any("replaces the file's mission hover" in t for t in texts), texts

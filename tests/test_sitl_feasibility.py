"""bridge.sitl.feasibility and bridge.sitl.geofence: the combinations refused before flying, and the
geofence the autopilot enforces (real missions, the real plant stepped in-process)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE
from support.ports import remotes

from bridge.sitl.autopilot import Autopilot, AutopilotConfig
from bridge.sitl.feasibility import fence_entry, horizontal_extent, mission_problem
from bridge.sitl.geofence import GF_LAND, GF_NONE, GF_WARN
from bridge.sitl.mission_reference import MissionItem, mission_from_items
from bridge.sitl.protocol import FlightMode
from controllers.registry import REGISTRY, avoids_obstacles, controller_names, tracks_position, yaw_range
from missions import load_mission, resolve_mission
from missions.geodesy import LocalFrame, psi_to_heading
from missions.obstacles import Cylinder

HOME = (-19.8697, -43.9640, 800.0)


def _item(seq: int, east: float, north: float, z: float = 3.0, psi: float | None = None) -> MissionItem:
    lat, lon, _ = LocalFrame(*HOME).to_geodetic(east, north, 0.0)
    heading = math.nan if psi is None else psi_to_heading(psi)
    return MissionItem(seq, 6, 16, param4=heading, x=round(float(lat) * 1e7), y=round(float(lon) * 1e7), z=z)


def _square(psi: float | None = None):
    items = [_item(k, e, n, psi=psi) for k, (e, n) in enumerate([(1, 0), (1, 1), (0, 1), (0, 0)])]
    return mission_from_items(items, home=HOME, start=(0.0, 0.0, 3.0), on_ground=False)


def test_the_registry_says_who_tracks_position_and_its_yaw_range():
    assert {n for n in controller_names() if not tracks_position(n)} == {"inner-loop"}
    assert {n for n in controller_names() if math.isfinite(yaw_range(n))} == {"lti-mpc", "lti-mpc-short"}
    assert yaw_range("lti-mpc") == pytest.approx(math.pi / 4)
    assert all(isinstance(info.tracks_position, bool) for info in REGISTRY.values())
    with pytest.raises(ValueError, match="unknown controller"):
        tracks_position("nope")


def test_no_horizontal_tracking_refuses_sideways_missions_only():
    square = _square()
    assert horizontal_extent(square.reference) == pytest.approx(math.sqrt(2), abs=0.02)
    problem = mission_problem(square, "inner-loop")
    assert problem is not None and "does not control x, y" in problem and "1.41 m sideways" in problem
    climb = mission_from_items([_item(0, 0.0, 0.0, z=4.0)], home=HOME, start=(0.0, 0.0, 3.0), on_ground=False)
    assert horizontal_extent(climb.reference) < 0.02
    assert mission_problem(climb, "inner-loop") is None  # a vertical mission is the inner loop's


def test_the_lti_mpc_is_refused_head_on_turns_but_flies_a_fixed_heading():
    head_on = _square()  # yaw follows the legs: 0, pi/2, pi, 3 pi/2
    problem = mission_problem(head_on, "lti-mpc")
    assert problem is not None and "linearised at yaw 0" in problem and "limit 0.79 rad" in problem
    assert mission_problem(head_on, "ltv-mpc") is None
    fixed = _square(psi=0.0)  # every waypoint faces east: psi stays 0
    assert float(np.max(np.abs(fixed.reference.sample(np.linspace(0, fixed.reference.duration, 200)).psi))) < 1e-6
    assert mission_problem(fixed, "lti-mpc") is None


def test_a_fence_on_the_path_refuses_the_controllers_that_do_not_avoid_it():
    square = _square(psi=0.0)
    on_path = Cylinder(np.array([0.5, 0.0]), 0.15, -math.inf, math.inf, 0.5)
    beside = Cylinder(np.array([0.5, -0.45]), 0.2, -math.inf, math.inf, 0.5)
    k, t, point = fence_entry(square.reference, (beside, on_path))
    assert k == 1 and 0.0 < t < square.reference.duration and on_path.distance(point) < 0.0
    assert fence_entry(square.reference, (beside,)) is None
    k, _, point = fence_entry(square.reference, (beside,), reach_m=0.405)  # the rotors reach 0.4 m: they would touch
    assert k == 0 and 0.0 < beside.distance(point) < 0.405
    for name in controller_names():
        if not tracks_position(name):
            continue
        problem = mission_problem(square, name, (on_path,))
        if avoids_obstacles(name):
            assert problem is None, name  # the EMPC and the REMPC fly around it
        else:
            assert problem is not None and "enters exclusion fence 0" in problem and name in problem
        assert mission_problem(square, name, (beside,)) is None


@pytest.fixture
def hovering():
    mission = load_mission(resolve_mission("short_line"))  # B hovers at 1.5 m, armed in HOLD
    return Autopilot(AutopilotConfig(instance=FIRST_INSTANCE + 9, **remotes(FIRST_INSTANCE + 9), mission=mission))


def _step(autopilot, seconds: float) -> list[str]:
    """Step `seconds` of simulated time; the STATUSTEXTs said meanwhile (each step publishes them)."""
    said, say = [], autopilot.logic.say
    autopilot.logic.say = lambda text, severity=M.MAV_SEVERITY_INFO: (said.append(text), say(text, severity))[1]
    end = autopilot.state.t + seconds
    try:
        while autopilot.state.t < end:
            autopilot.step()
    finally:
        autopilot.logic.say = say
    return said


def test_a_breach_is_announced_once_and_acted_on(hovering):
    autopilot = hovering
    assert autopilot.params["GF_ACTION"] == 2  # PX4's default: hold
    fence = Cylinder(np.array([0.0, 0.0]), 0.3, -math.inf, math.inf, 0.5)  # around the hovering aircraft
    autopilot.geofence.fences = (fence,)
    autopilot.params.set("GF_ACTION", GF_LAND, armed=False)
    texts = _step(autopilot, 0.2)
    assert sum("Geofence breached: B in exclusion 0" in t for t in texts) == 1, texts
    assert autopilot.logic.mode is FlightMode.LAND and autopilot.geofence.breaches == 1
    _step(autopilot, 0.5)
    assert autopilot.geofence.breaches == 1  # latched while inside


@pytest.mark.parametrize("action, mode", [(GF_WARN, FlightMode.HOLD), (GF_NONE, FlightMode.HOLD)])
def test_warning_only_and_none_do_not_change_the_mode(hovering, action, mode):
    autopilot = hovering
    autopilot.geofence.fences = (Cylinder(np.array([0.0, 0.0]), 0.3, -math.inf, math.inf, 0.5),)
    autopilot.params.set("GF_ACTION", action, armed=False)
    texts = _step(autopilot, 0.2)
    assert autopilot.logic.mode is mode and autopilot.geofence.breaches == 1
    assert any("Geofence breached" in t for t in texts) == (action == GF_WARN)


def test_gf_action_zero_makes_a_fence_only_obstacles(hovering):
    """A fence the plan's path crosses is refused for a controller that does not avoid it (here the
    file's own 1 m line, flown by the stabiliser: no companion); with GF_ACTION 0 the fence is not
    enforced, only the avoiding controllers' obstacle, and is accepted, as a crossing mission is."""
    autopilot = hovering
    lat, lon, _ = autopilot.home.to_geodetic(0.5, 0.0, 0.0)
    circle = MissionItem(
        0,
        5,
        M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        0.15,
        x=round(float(lat) * 1e7),
        y=round(float(lon) * 1e7),
        mission_type=1,
    )
    problem = autopilot._validate_upload(M.MAV_MISSION_TYPE_FENCE, (circle,))
    assert problem is not None and "enters exclusion fence 0" in problem and "stabiliser does not avoid" in problem
    assert autopilot.owner.stamp().revision == 0 and autopilot.obstacles == ()  # refused: nothing changed
    autopilot.params.set("GF_ACTION", GF_NONE, armed=False)
    assert autopilot._validate_upload(M.MAV_MISSION_TYPE_FENCE, (circle,)) is None
    east = _item(0, 1.0, 0.0, z=1.5, psi=0.0)
    assert autopilot._validate_upload(M.MAV_MISSION_TYPE_MISSION, (east,)) is None
    assert len(autopilot.obstacles) == 1 and autopilot.owner.enforced_fences == ()
    assert autopilot.owner.stamp().revision == 2

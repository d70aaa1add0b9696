"""QGroundControl .plan import: the shipped sample, item semantics, frames, fences, malformed plans."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from missions import Cylinder, MissionError, Prism, load_mission
from missions.catalog import _package_dir
from missions.geodesy import LocalFrame
from missions.qgc import load_plan, mission_dict
from missions.timing import SMOOTHERSTEP_PEAK_RATE
from missions.writer import dump_mission_yaml

SAMPLE = _package_dir() / "examples" / "sample.plan"
HOME = (-19.869, -43.964, 800.0)
FRAME = LocalFrame(*HOME)


def latlon(x, y):
    lat, lon, _ = FRAME.to_geodetic(x, y, 0.0)
    return float(lat), float(lon)


def item(command, params, frame=3):
    return {
        "type": "SimpleItem",
        "command": command,
        "frame": frame,
        "params": params,
        "autoContinue": True,
        "doJumpId": 1,
    }


def plan(items, circles=(), polygons=()):
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": 12,
            "cruiseSpeed": 15,
            "hoverSpeed": 5,
            "items": list(items),
            "plannedHomePosition": list(HOME),
        },
        "geoFence": {"version": 2, "circles": list(circles), "polygons": list(polygons)},
        "rallyPoints": {"version": 2, "points": []},
    }


def takeoff(alt=2.0):
    return item(22, [0, 0, 0, None, *latlon(0, 0), alt])


def waypoint(x, y, alt, hold=0, yaw=None, frame=3):
    return item(16, [hold, 0, 0, yaw, *latlon(x, y), alt], frame)


def land(x=0.0, y=0.0):
    return item(21, [0, 0, 0, None, *latlon(x, y), 0])


def mission_with(tmp_path: Path, plan_data, **reference) -> Path:
    (tmp_path / "p.plan").write_text(json.dumps(plan_data))
    data = {
        "name": "p",
        "description": "plan test",
        "tracks": "uav",
        "reference": {"plan": "p.plan", **reference},
        "controller": "empc",
    }
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# ---------------------------------------------------------------------------------- shipped sample
def test_sample_plan_imports_and_gives_a_reference():
    p = load_plan(SAMPLE)
    assert p.home == HOME and len(p.items) == 7 and len(p.circles) == 1 and not p.circles[0].inclusion
    mission = load_mission(_package_dir() / "examples" / "sample_plan.yaml")
    ref = mission.reference
    assert mission.origin == FRAME and mission.initial.on_ground
    w = ref.window(0.0, 0.1, int(ref.duration / 0.1) + 1)
    # it climbs to 2 m, visits the waypoints and lands on the gear (B at 0.10 m)
    assert w.p[:, 2].max() == pytest.approx(2.5, abs=1e-6)
    for target in ([8.0, 0.0, 2.0], [8.0, 6.0, 2.5], [0.0, 6.0, 2.5], [0.0, 1.0, 2.0]):
        assert np.min(np.linalg.norm(w.p - target, axis=1)) < 1e-3, target
    np.testing.assert_allclose(ref.at(ref.duration).p, [0.0, 0.0, 0.1], atol=1e-5)
    # DO_CHANGE_SPEED 0.8 m/s applies after the take-off; the take-off climbs at the climb speed 0.4 m/s
    horizontal = np.hypot(w.p_d[:, 1, 0], w.p_d[:, 1, 1])
    assert horizontal.max() == pytest.approx(0.8, rel=2e-3)
    assert w.p_d[:, 1, 2].max() <= 0.4 + 1e-9
    # the exclusion circle is a vertical, unbounded cylinder on the first leg
    (fence,) = mission.obstacles
    assert isinstance(fence, Cylinder) and math.isinf(fence.z_max) and fence.d_star == 0.5
    np.testing.assert_allclose(fence.centre_xy, [4.0, 0.3], atol=1e-4)
    assert np.min(fence.distance(w.p)) < 0.0
    # the last waypoint asks to face south (compass 180 deg): psi = -pi/2 modulo 2 pi
    assert math.cos(ref.at(ref.duration).psi + math.pi / 2) == pytest.approx(1.0)


def test_import_writes_a_self_contained_mission_equal_to_the_plan_reference(tmp_path):
    p = load_plan(SAMPLE)
    data = mission_dict(
        p,
        name="imported",
        tracks="uav",
        z_ground=0.1,
        controller="empc",
        cruise_speed=0.6,
        climb_speed=0.4,
        descent_speed=0.3,
        turn_rate=0.8,
    )
    text = dump_mission_yaml(data, ["test"])
    out = tmp_path / "imported.yaml"
    out.write_text(text)
    imported = load_mission(out)
    direct = load_mission(_package_dir() / "examples" / "sample_plan.yaml")
    assert imported.reference.duration == pytest.approx(direct.reference.duration, rel=1e-6)
    t = np.linspace(0.0, direct.reference.duration, 500)
    np.testing.assert_allclose(imported.reference.sample(t).p, direct.reference.sample(t).p, atol=1e-4)
    assert imported.origin == direct.origin
    assert "# [m]" in text and "# peak speed [m/s]" in text


# ------------------------------------------------------------------------------------ semantics
def test_relative_and_amsl_altitudes(tmp_path):
    items = [takeoff(2.0), waypoint(3.0, 0.0, 803.0, frame=0), land()]
    ref = load_mission(mission_with(tmp_path, plan(items))).reference
    assert ref.window(0, 0.1, 2000).p[:, 2].max() == pytest.approx(3.0, abs=1e-6)


def test_waypoint_on_the_ground_climbs_vertically_first(tmp_path):
    ref = load_mission(mission_with(tmp_path, plan([waypoint(4.0, 0.0, 2.0), land(4.0, 0.0)]))).reference
    first = ref.pieces[0]
    assert first.label == "takeoff"
    np.testing.assert_allclose(ref.at(first.t0 + first.T).p, [0.0, 0.0, 2.0], atol=1e-6)


def test_hold_loiter_and_land_elsewhere(tmp_path):
    items = [
        takeoff(1.5),
        waypoint(2.0, 0.0, 1.5, hold=4.0),
        item(19, [3.0, 0, 0, None, *latlon(2.0, 2.0), 1.5]),
        land(0.0, 2.0),
    ]
    ref = load_mission(mission_with(tmp_path, plan(items))).reference
    labels = [p.label for p in ref.pieces if p.label != "turn"]
    assert labels == ["takeoff", "line", "hold", "line", "hold", "line", "land"]
    holds = [p.T for p in ref.pieces if p.label == "hold"]
    assert holds == [4.0, 3.0]
    np.testing.assert_allclose(ref.at(ref.duration).p, [0.0, 2.0, 0.1], atol=1e-5)


def test_speed_changes_and_limits(tmp_path):
    items = [
        takeoff(1.0),
        item(178, [2, 0.1, -1, 0, 0, 0, 0], 2),
        item(178, [1, 0.5, -1, 0, 0, 0, 0], 2),
        waypoint(3.0, 0.0, 2.0),
        land(3.0, 0.0),
    ]
    ref = load_mission(mission_with(tmp_path, plan(items), climb_speed=0.4, descent_speed=0.25)).reference
    line = next(p for p in ref.pieces if p.label == "line")
    w = ref.window(line.t0, line.T / 400, 401)
    assert w.p_d[:, 1, 2].max() == pytest.approx(0.1, rel=1e-4)  # the climb limit binds: 1 m up over 3 m
    assert np.hypot(w.p_d[:, 1, 0], w.p_d[:, 1, 1]).max() <= 0.5 + 1e-9
    take = ref.pieces[0]
    assert take.T == pytest.approx(SMOOTHERSTEP_PEAK_RATE * 0.9 / 0.4)
    landing = ref.pieces[-1]
    assert landing.T == pytest.approx(SMOOTHERSTEP_PEAK_RATE * 1.9 / 0.25)


def test_polygon_exclusion_becomes_a_prism_and_inclusion_is_ignored(tmp_path):
    square = [list(latlon(x, y)) for x, y in ((5, 5), (7, 5), (7, 7), (5, 7))]
    fences = [
        {"polygon": square, "inclusion": False, "version": 1},
        {"polygon": square, "inclusion": True, "version": 1},
    ]
    circles = [{"circle": {"center": list(latlon(-5, 0)), "radius": 1.0}, "inclusion": True, "version": 1}]
    mission = load_mission(
        mission_with(tmp_path, plan([takeoff(), land()], circles=circles, polygons=fences), fence_d_star=0.8)
    )
    (prism,) = mission.obstacles
    assert isinstance(prism, Prism) and prism.d_star == 0.8
    assert prism.contains(np.array([6.0, 6.0, 100.0])) and not prism.contains(np.array([4.0, 6.0, 1.0]))
    assert prism.distance(np.array([6.0, 6.0, 1.0])) == pytest.approx(-1.0, abs=1e-4)


def test_waypoint_yaw_turns_in_place_when_the_point_is_reached(tmp_path):
    items = [takeoff(1.5), waypoint(0.0, 0.0, 1.5, yaw=90.0), land()]
    ref = load_mission(mission_with(tmp_path, plan(items))).reference
    assert ref.at(ref.duration).psi == pytest.approx(0.0, abs=1e-9)  # compass 90 deg is east: psi 0
    items = [takeoff(1.5), waypoint(0.0, 0.0, 1.5, yaw=0.0), land()]
    ref = load_mission(mission_with(tmp_path, plan(items))).reference
    assert ref.at(ref.duration).psi == pytest.approx(math.pi / 2)
    assert any(p.label == "turn" for p in ref.pieces)


# ---------------------------------------------------------------------------------- malformed
def _mutate(path: str, value):
    def apply(data):
        node = data
        parts = path.split(".")
        for part in parts[:-1]:
            node = node[int(part)] if part.isdigit() else node[part]
        last = parts[-1]
        if value is DELETE:
            del node[last]
        else:
            node[int(last) if last.isdigit() else last] = value
        return data

    return apply


DELETE = object()
GOOD = plan(
    [takeoff(), waypoint(2.0, 0.0, 2.0), land()],
    circles=[{"circle": {"center": list(latlon(5, 5)), "radius": 1.0}, "inclusion": False, "version": 1}],
)

MALFORMED = {
    "not JSON": ("{fileType: Plan", "line 1", "not valid JSON"),
    "not a plan": (_mutate("fileType", "Mission"), "fileType", 'expected "Plan"'),
    "no home": (_mutate("mission.plannedHomePosition", DELETE), "mission.plannedHomePosition", "expected 3 numbers"),
    "home off the globe": (
        _mutate("mission.plannedHomePosition", [95.0, 0.0, 0.0]),
        "mission.plannedHomePosition",
        "latitude",
    ),
    "items not a list": (_mutate("mission.items", {}), "mission.items", "expected a list"),
    "unsupported command": (
        _mutate("mission.items.1.command", 20),
        "mission.items[1].command",
        "unsupported command 20 (supported: 16 NAV_WAYPOINT",
    ),
    "complex item": (
        _mutate("mission.items.1", {"type": "ComplexItem", "complexItemType": "survey"}),
        "mission.items[1].type",
        "only SimpleItems are supported, got 'survey'",
    ),
    "six params": (
        _mutate("mission.items.1.params", [0, 0, 0, 0, 0, 0]),
        "mission.items[1].params",
        "expected 7 numbers or nulls",
    ),
    "text param": (
        _mutate("mission.items.1.params.6", "high"),
        "mission.items[1].params[6]",
        "expected a number or null, got 'high'",
    ),
    "terrain frame": (_mutate("mission.items.1.frame", 10), "mission.items[1].frame", "terrain-relative altitude"),
    "local frame": (_mutate("mission.items.1.frame", 1), "mission.items[1].frame", "unsupported MAV_FRAME 1"),
    "latitude only": (
        _mutate("mission.items.1.params.5", None),
        "mission.items[1].params",
        "both be given or both be null",
    ),
    "far away": (_mutate("mission.items.1.params.4", 0.0), "mission.items[1].params", "km from the origin"),
    "take-off downwards": (_mutate("mission.items.0.params.6", -1.0), "mission.items[0].params[6]", "is not above"),
    "zero fence radius": (
        _mutate("geoFence.circles.0.circle.radius", 0),
        "geoFence.circles[0].circle.radius",
        "must be positive",
    ),
    "fence inclusion not boolean": (
        _mutate("geoFence.circles.0.inclusion", "no"),
        "geoFence.circles[0].inclusion",
        "expected true or false",
    ),
    "polygon of two points": (
        _mutate("geoFence.polygons", [{"polygon": [[0, 0], [0, 1]], "inclusion": False}]),
        "geoFence.polygons[0].polygon",
        "at least 3 vertices",
    ),
    "negative speed": (
        _mutate("mission.items", [takeoff(), item(178, [1, -3, -1, 0, 0, 0, 0], 2), land()]),
        "mission.items[1].params[1]",
        "speed must be positive",
    ),
    "nothing to fly": (_mutate("mission.items", []), "mission.items", "no item moves the vehicle"),
}


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_malformed_plan_is_refused_naming_the_plan_field(tmp_path, name):
    change, field, words = MALFORMED[name]
    text = change if isinstance(change, str) else json.dumps(change(copy.deepcopy(GOOD)))
    (tmp_path / "p.plan").write_text(text)
    path = tmp_path / "m.yaml"
    path.write_text(
        yaml.safe_dump(
            {"name": "p", "description": "d", "tracks": "uav", "reference": {"plan": "p.plan"}, "controller": "empc"}
        )
    )
    with pytest.raises(MissionError) as info:
        load_mission(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{tmp_path / 'p.plan'}: {field}: "), message
    assert words in message, message


def test_the_good_plan_of_the_malformed_cases_is_good(tmp_path):
    mission = load_mission(mission_with(tmp_path, GOOD))
    assert len(mission.obstacles) == 1 and mission.reference.duration > 0

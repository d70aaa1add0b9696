"""Mission files: every shipped mission validates; every kind of bad input is refused with one line
naming the file, the field path and the problem."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import missions
from controllers.registry import controller_names
from missions import MissionError, load_mission, shipped_missions
from plant.sensors import SensorNoise
from plant.vehicle import default_vehicle_path

REPO = Path(__file__).resolve().parents[1]

BASE = {
    "version": 1,
    "name": "test",
    "description": "a test mission",
    "tracks": "uav",
    "initial": {"hover": {"position": [0.0, 0.0, 1.5], "psi": 0.0}},
    "reference": {
        "segments": [
            {"kind": "hold", "duration": 1.0},
            {"kind": "line", "to": [2.0, 0.0, 1.5], "duration": 4.0},
            {"kind": "hold", "duration": 1.0},
        ]
    },
    "obstacles": [{"kind": "sphere", "centre": [1.0, 1.0, 1.5], "radius": 0.3, "d_star": 0.5}],
    "controller": "empc",
}


def write(tmp_path: Path, data, name="mission.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def changed(**changes):
    data = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        node = data
        parts = dotted.split("__")
        for part in parts[:-1]:
            node = node[int(part)] if part.isdigit() else node[part]
        last = parts[-1]
        if value is DELETE:
            del node[int(last) if last.isdigit() else last]
        elif last.isdigit():
            node[int(last)] = value
        else:
            node[last] = value
    return data


DELETE = object()


# --------------------------------------------------------------------------------------- good files
@pytest.mark.parametrize("path", shipped_missions(), ids=lambda p: p.stem)
def test_every_shipped_mission_validates(path):
    mission = load_mission(path, known_controllers=controller_names())
    assert mission.description and "\n" not in mission.description
    assert mission.controller in controller_names()
    assert mission.duration > 0 and mission.reference.duration > 0
    assert mission.reference.tracks == mission.tracks == mission.initial.tracks
    np.testing.assert_allclose(mission.reference.at(0.0).p, mission.initial.position, atol=1e-9)


def test_the_shipped_set_has_the_default_and_the_four_thesis_scenarios():
    stems = {p.stem for p in shipped_missions()}
    assert {"hover", "ch3_square", "ch3_takeoff_yaw_landing", "ch4_obstacles", "ch4_square_yaw"} <= stems
    assert missions.default_mission_path().name == "hover.yaml"
    hover = load_mission(missions.default_mission_path())
    assert hover.controller == "lti-mpc" and hover.duration == 20.0 and hover.tracks == "load"
    assert missions.resolve_mission("ch3_square").stem == "ch3_square"


def test_thesis_scenarios_have_the_thesis_features():
    square = load_mission(missions.resolve_mission("ch3_square"))
    assert square.tracks == "load" and not square.noise.enabled
    assert np.all(square.reference.window(0, 0.1, 600).psi == 0.0)  # no yaw motion
    assert square.disturbance.sample(np.arange(0, 60, 0.1))[:, :3].max() == 0.0  # gusts on the load only
    assert np.abs(square.disturbance.sample(np.arange(0, 60, 0.1))[:, 3:]).max() > 0.0

    takeoff = load_mission(missions.resolve_mission("ch3_takeoff_yaw_landing"))
    assert takeoff.initial.on_ground and takeoff.controller == "ltv-mpc"
    np.testing.assert_allclose(takeoff.initial.uav_position[2], 0.10)
    np.testing.assert_allclose(takeoff.initial.load_position[2], 0.0)
    assert takeoff.reference.at(takeoff.reference.duration).p[2] == pytest.approx(0.0)  # the load lands
    assert np.ptp(takeoff.reference.window(0, 0.1, 800).psi) > 3.0  # yaw changes

    obstacles = load_mission(missions.resolve_mission("ch4_obstacles"))
    assert obstacles.tracks == "uav" and obstacles.noise.enabled and len(obstacles.obstacles) == 3
    assert all(isinstance(o, missions.Sphere) and o.d_star == 0.5 for o in obstacles.obstacles)
    path = obstacles.reference.window(0.0, 0.05, 800).p
    assert all(np.min(o.distance(path)) < 0.0 for o in obstacles.obstacles)  # the reference goes through them

    head_on = load_mission(missions.resolve_mission("ch4_square_yaw"))
    w = head_on.reference.window(0.0, 0.05, 1200)
    assert head_on.tracks == "uav" and w.psi.max() == pytest.approx(2 * math.pi)
    forces = head_on.disturbance.sample(w.t)
    assert np.abs(forces[:, :3]).max() > 0.0 and np.all(forces[:, 3:] == 0.0)  # gusts on the UAV only


def test_initial_positions_and_rope_length_override(tmp_path):
    ground = load_mission(
        write(
            tmp_path,
            changed(
                initial={"ground": {"x": 1.0, "y": 2.0, "psi": 0.5}},
                reference={"segments": [{"kind": "takeoff", "altitude": 1.5, "speed": 0.5}]},
            ),
        )
    )
    np.testing.assert_allclose(ground.initial.uav_position, [1.0, 2.0, 0.10])
    np.testing.assert_allclose(ground.initial.load_position, [1.0, 2.0, 0.0])
    assert ground.initial.on_ground and ground.initial.psi == 0.5
    hover = load_mission(
        write(tmp_path, changed(tracks="load", rope_length=0.7, initial={"hover": {"position": [0.0, 0.0, 1.5]}}))
    )
    np.testing.assert_allclose(hover.initial.uav_position, [0.0, 0.0, 2.2])
    assert hover.rope_length == 0.7 and hover.vehicle == default_vehicle_path()


def test_defaults_and_plain_overrides(tmp_path):
    data = changed(controller_overrides={"N_p": 2, "weights": [1.0, 2.5], "solver": {"name": "osqp", "warm": True}})
    del data["obstacles"]
    mission = load_mission(write(tmp_path, data))
    assert mission.noise == SensorNoise(False, 0.15, 0.02, 0.01, 0.02)
    assert mission.seed == 0 and mission.duration == mission.reference.duration == 6.0
    assert mission.controller_overrides["weights"] == (1.0, 2.5)
    assert mission.controller_overrides["solver"]["warm"] is True
    with pytest.raises(TypeError):
        mission.controller_overrides["N_p"] = 3  # read-only
    assert load_mission(write(tmp_path, data), known_controllers=["empc", "mine"]).controller == "empc"


def test_the_loader_keeps_no_list_of_controller_names(tmp_path):
    """The names are controllers.registry's (a floor above): without a list any name loads; with
    the registry's, every registered controller (stabiliser too) does."""
    assert load_mission(write(tmp_path, changed(controller="not-yet-written"))).controller == "not-yet-written"
    for name in controller_names():
        assert load_mission(write(tmp_path, changed(controller=name)), known_controllers=controller_names())


def test_relative_vehicle_path_is_relative_to_the_mission_file(tmp_path):
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "vehicles" / "v.yaml").write_text(default_vehicle_path().read_text())
    (tmp_path / "sub").mkdir()
    mission = load_mission(write(tmp_path / "sub", changed(vehicle="../vehicles/v.yaml")))
    assert mission.vehicle.resolve() == (tmp_path / "vehicles" / "v.yaml").resolve()


# ---------------------------------------------------------------------------------------- bad files
BAD_VEHICLE = "name: broken\ngravity: -9.81\n"

BAD_CASES = {
    # name: (mission data or text, field path, words the problem must contain)
    "unknown top-level key": (changed(colour="red"), "colour", "unknown field (allowed: version, name"),
    "unknown segment key": (
        changed(reference__segments__1__speedd=3.0),
        "reference.segments[1].speedd",
        "unknown field (allowed:",
    ),
    "unknown obstacle key": (changed(obstacles__0__colour="blue"), "obstacles[0].colour", "unknown field"),
    "wrong type": (
        changed(reference__segments__0__duration="five"),
        "reference.segments[0].duration",
        "expected a number, got 'five'",
    ),
    "boolean for a number": (
        changed(reference__segments__0__duration=True),
        "reference.segments[0].duration",
        "expected a number",
    ),
    "negative duration": (
        changed(reference__segments__0__duration=-1.0),
        "reference.segments[0].duration",
        "must be greater than 0, got -1.0",
    ),
    "zero duration": (
        changed(reference__segments__1__duration=0),
        "reference.segments[1].duration",
        "must be greater than 0",
    ),
    "zero mission duration": (changed(duration=0.0), "duration", "greater than 0"),
    "negative speed": (
        changed(reference__segments__1={"kind": "line", "to": [2, 0, 1.5], "speed": -0.5}),
        "reference.segments[1].speed",
        "greater than 0",
    ),
    "NaN": (
        changed(initial={"hover": {"position": [0.0, 0.0, float("nan")]}}),
        "initial.hover.position[2]",
        "finite number",
    ),
    "infinite speed": (
        changed(reference__segments__1={"kind": "line", "to": [2, 0, 1.5], "speed": float("inf")}),
        "reference.segments[1].speed",
        "finite number",
    ),
    "zero radius": (changed(obstacles__0__radius=0.0), "obstacles[0].radius", "greater than 0"),
    "negative radius": (
        changed(obstacles=[{"kind": "cylinder", "centre": [5, 5], "radius": -1.0}]),
        "obstacles[0].radius",
        "greater than 0",
    ),
    "zero d_star": (changed(obstacles__0__d_star=0.0), "obstacles[0].d_star", "greater than 0"),
    "wrong vector length": (
        changed(obstacles__0__centre=[1.0, 1.0]),
        "obstacles[0].centre",
        "expected 3 numbers, got 2",
    ),
    "missing field": (changed(controller=DELETE), "controller", "missing (required)"),
    "missing kind": (
        changed(reference__segments__0={"duration": 1.0}),
        "reference.segments[0]",
        "missing `kind` (one of: hold, takeoff",
    ),
    "unknown kind": (
        changed(reference__segments__0={"kind": "loop", "duration": 1.0}),
        "reference.segments[0]",
        "unknown kind 'loop'",
    ),
    "unknown yaw kind": (
        changed(reference__segments__0__yaw="spin"),
        "reference.segments[0].yaw",
        "unknown kind 'spin' (one of: constant, ramp, head_on)",
    ),
    "duration and speed": (
        changed(reference__segments__1={"kind": "line", "to": [2, 0, 1.5], "speed": 1.0, "duration": 2.0}),
        "reference.segments[1]",
        "give only one of duration, speed",
    ),
    "neither to nor by": (
        changed(reference__segments__1={"kind": "line", "duration": 2.0}),
        "reference.segments[1]",
        "give one of to, by",
    ),
    "bad tracks": (changed(tracks="rope"), "tracks", "must be 'load' or 'uav', got 'rope'"),
    "two-line name": (changed(name="a\nb"), "name", "must be one line"),
    "empty description": (changed(description="  "), "description", "must not be empty"),
    "negative seed": (changed(seed=-1), "seed", "at least 0"),
    "no segments": (changed(reference={"segments": []}), "reference.segments", "needs at least 1 item"),
    "both initial states": (
        changed(initial={"ground": {}, "hover": {"position": [0, 0, 1.5]}}),
        "initial",
        "give only one of ground, hover",
    ),
    "segments do not join": (
        changed(
            reference__segments__2={
                "kind": "sinusoid",
                "centre": [0, 0, 1.5],
                "amplitude": [1, 0, 0],
                "frequency": [0.1, 0, 0],
                "duration": 4,
                "ramp": 1,
            }
        ),
        "reference.segments[2].start",
        "but the previous segment ends at [2, 0, 1.5] m",
    ),
    "velocity jump at a joint": (
        changed(
            reference__segments__2={
                "kind": "sinusoid",
                "centre": [2, 0, 1.5],
                "amplitude": [1, 0, 0],
                "frequency": [0.1, 0, 0],
                "duration": 4,
            }
        ),
        "reference.segments[2].start",
        "velocity jumps",
    ),
    "start inside an obstacle": (
        changed(obstacles__0__centre=[0.1, 0.0, 1.5]),
        "initial",
        "the UAV's B starts at [0, 0, 1.5] m (its ball of 0.15 m), inside obstacles[0]",
    ),
    "a rotor starts inside an obstacle": (  # B 0.35 m clear, the left propeller's ball 0.055 m inside
        changed(obstacles__0__centre=[0.0, 0.65, 1.55]),
        "initial",
        "the UAV's rotor_L starts at",
    ),
    "load starts inside an obstacle": (
        changed(obstacles__0__centre=[0.0, 0.0, 0.5]),
        "initial",
        "the load starts at [0, 0, 0.5] m (its ball of 0.0086 m), inside obstacles[0]",
    ),
    "load below the ground in hover": (
        changed(
            initial={"hover": {"position": [0, 0, 0.5]}}, reference={"segments": [{"kind": "hold", "duration": 1}]}
        ),
        "initial.hover.position",
        "load below the ground",
    ),
    "unknown controller": (changed(controller="pid"), "controller", "unknown controller 'pid' (known: lti-mpc"),
    "missing vehicle": (changed(vehicle="nowhere/vehicle.yaml"), "vehicle", "file not found"),
    "invalid vehicle": ("VEHICLE", "vehicle", "invalid vehicle file"),
    "missing plan": (changed(reference={"plan": "missing.plan"}), "reference.plan", "file not found"),
    "prism crossing itself": (
        changed(obstacles=[{"kind": "prism", "vertices": [[5, 5], [6, 6], [6, 5], [5, 6]]}]),
        "obstacles[0].vertices",
        "cross",
    ),
    "z_min above z_max": (
        changed(obstacles=[{"kind": "cylinder", "centre": [5, 5], "radius": 1, "z_min": 2, "z_max": 1}]),
        "obstacles[0]",
        "z_min (2 m) must be below z_max (1 m)",
    ),
    "corner radius too big": (
        changed(reference__segments__1={"kind": "square", "side": 1.0, "corner_radius": 0.6, "speed": 1}),
        "reference.segments[1]",
        "corner_radius",
    ),
    "sinusoid ramp too long": (
        changed(
            reference__segments__1={
                "kind": "sinusoid",
                "centre": [0, 0, 1.5],
                "amplitude": [0, 0, 0],
                "frequency": [0, 0, 0],
                "duration": 2,
                "ramp": 1.5,
            }
        ),
        "reference.segments[1]",
        "at most half the duration",
    ),
    "non-plain override": ("DATE", "controller_overrides.when", "must be a plain value"),
    "gust negative rise": (
        changed(disturbance=[{"kind": "gust", "body": "load", "force": [1, 0, 0], "rise": -1}]),
        "disturbance[0].rise",
        "greater than 0",
    ),
    "disturbance on an unknown body": (
        changed(disturbance=[{"kind": "constant", "body": "rope", "force": [1, 0, 0]}]),
        "disturbance[0].body",
        "must be 'uav' or 'load'",
    ),
    "noise not a boolean": (changed(noise={"enabled": "yes please"}), "noise.enabled", "expected true or false"),
    "negative noise": (
        changed(noise={"enabled": True, "position_3sigma": -0.1}),
        "noise.position_3sigma",
        "at least 0",
    ),
    "bad version": (changed(version=2), "version", "must be 1"),
    "top level is a list": ("- a\n- b\n", "(top level)", "expected a mapping of fields, got a list"),
    "YAML syntax": ("name: [unclosed\n", "line 2", "not valid YAML"),
    "duplicate key": ("name: a\nname: b\n", "line 2", "duplicate key 'name' (first at line 1)"),
    "empty file": ("", "(top level)", "got nothing"),
}


def _materialise(tmp_path: Path, case):
    data = case
    if case == "VEHICLE":
        (tmp_path / "bad_vehicle.yaml").write_text(BAD_VEHICLE)
        data = changed(vehicle="bad_vehicle.yaml")
    elif case == "DATE":
        return write(tmp_path, yaml.safe_dump(BASE, sort_keys=False) + "controller_overrides:\n  when: 2024-01-01\n")
    return write(tmp_path, data)


@pytest.mark.parametrize("name", sorted(BAD_CASES))
def test_bad_mission_is_refused_with_one_line_naming_file_field_and_problem(tmp_path, name):
    case, field, words = BAD_CASES[name]
    path = _materialise(tmp_path, case)
    with pytest.raises(MissionError) as info:
        load_mission(path, known_controllers=controller_names())  # the names the bridge passes
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {field}: "), message
    assert words in message, message
    assert isinstance(info.value, ValueError)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(MissionError, match=r"nothere.yaml: file not found$"):
        load_mission(tmp_path / "nothere.yaml")


def test_several_problems_are_reported_as_the_first_with_a_count(tmp_path):
    path = write(tmp_path, changed(seed=-1, controller=5, colour="x"))
    with pytest.raises(MissionError, match=r"\(and 2 more problems\)$"):
        load_mission(path)


def test_missions_package_does_not_import_controllers_or_bridge():
    code = "import sys, missions, missions.plot, missions.qgc; bad = [m for m in sys.modules if m.split('.')[0] in ('controllers', 'bridge')]; print(bad); sys.exit(1 if bad else 0)"
    result = subprocess.run(
        [sys.executable, "-c", code],
        cwd=REPO,
        env={"PYTHONPATH": str(REPO), "PATH": ""},
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    for source in (REPO / "missions").glob("*.py"):
        text = source.read_text()
        assert "import controllers" not in text and "from controllers" not in text, source
        assert "import bridge" not in text and "from bridge" not in text, source


def test_the_documented_example_is_a_valid_mission(tmp_path):
    text = (REPO / "docs" / "missions" / "index.md").read_text().split("## Example", 1)[1]
    block = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "demo.yaml"
    path.write_text(block)
    mission = load_mission(path)
    assert mission.name == "demo" and len(mission.obstacles) == 2 and len(mission.disturbance.pieces) == 3
    assert mission.initial.on_ground and mission.reference.at(mission.reference.duration).p[2] == pytest.approx(0.1)


def test_missions_pickle_for_worker_processes():
    import pickle

    for path in shipped_missions():
        mission = load_mission(path)
        copy_ = pickle.loads(pickle.dumps(mission))
        np.testing.assert_array_equal(
            copy_.reference.window(1.0, 0.012, 100).p_d, mission.reference.window(1.0, 0.012, 100).p_d
        )
        assert dict(copy_.controller_overrides) == dict(mission.controller_overrides)
        np.testing.assert_array_equal(
            copy_.disturbance.sample(np.arange(0.0, 30.0)), mission.disturbance.sample(np.arange(0.0, 30.0))
        )

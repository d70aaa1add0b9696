"""The typed contract of `controllers.base.Diagnostics`, for every registered controller.

Every controller of `controllers.registry.controller_names()` flies a few seconds in process (the
obstacle avoiders near an obstacle of ch4_obstacles, the RMPC on ch4_square_yaw, the others on a
noisy move of the load) and every typed field it fills is checked against its documented shape and
units, and against what the flight did: a prediction's point i is where the vehicle (or the load)
was at t + (i + 1) dt_s, a load prediction hangs the rope length below the aircraft, tube boxes
bound their zonotopes and start at W, goals stay out of the obstacles. Then `tiltrotor fly --record`
of the chapter 4 flights is read back with the `mcap` reader: the prediction, tube and goal channels
are there and every message validates against its channel's JSON schema.
"""

from __future__ import annotations

import dataclasses
import json
import math

import jsonschema
import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from bridge.cli import main
from bridge.flight import fly
from controllers.base import Diagnostics, LoopTimes, Point, Prediction, Status, Tube, outside, saturation
from controllers.registry import REGISTRY, avoids_obstacles, controller_names
from missions import load_mission, resolve_mission
from missions.loader import mission_from_data

DURATION_S = 1.5  # [s] of each contract flight (125 inner steps, 13 outer steps of the cascades)
AVOIDING_S = 3.0  # [s] of the obstacle avoiders' flights (B passes beside the first sphere)
V_MAX = 3.0  # [m/s] bound on any predicted speed (the thesis's references peak below 1 m/s)
NOISE_SLACK_M = 0.3  # [m] the predictions start from noisy measurements (3 sigma = 0.15 m)
TRACKED_M = 0.15  # [m] a predicted point against where that point was at its time (the first 0.3 s)
NOMINAL_M = 0.35  # [m] the same for the tube MPCs' nominal, which the vehicle follows up to the mismatch e_k
# (0.31 m measured for the REMPC as a detour round the aircraft's 0.41 m body ball starts, t = 0.24 s)
CASCADES = {"rmpc": 5, "rempc": 10}  # N_p of the outer loop
HORIZON = {"lti-mpc": 100, "lti-mpc-short": 2, "ltv-mpc": 100, "empc": 10, **CASCADES}  # N_p
LOAD_PREDICTORS = {"lti-mpc", "lti-mpc-short", "ltv-mpc"}  # the chapter 3 MPCs predict the load
CLIPPING = {"empc", "inner-loop", "rmpc", "rempc"}  # clip their raw request themselves
NO_SOLVER = {"inner-loop", "stabiliser"}  # explicit control laws


def _mission_for(name: str):
    """The contract flight of controller `name` (see the module docstring)."""
    if avoids_obstacles(name):
        # ch4_obstacles with its first sphere 1 m ahead of B and a reference that goes there at once
        # (0.94 m/s at most): the avoidance acts within the flight
        data = yaml.safe_load(resolve_mission("ch4_obstacles").read_text())
        data["obstacles"][0]["centre"] = [1.0, 0.05, 1.5]
        # no noise: the tube MPCs' nominal starts from the measured state (docs/decisions.md, "Tube MPCs
        # started in motion"), so a noisy start would be predicted, not flown; checked noise-free
        data.pop("noise", None)
        data["reference"]["segments"] = [
            {"kind": "hold", "duration": 0.2},
            {"kind": "line", "to": [2.0, 0.0, 1.5], "duration": 4.0},
        ]
        source = resolve_mission("ch4_obstacles")
    elif name in CASCADES:
        data = yaml.safe_load(resolve_mission("ch4_square_yaw").read_text())
        source = resolve_mission("ch4_square_yaw")
    else:  # the load moves at once from a hover (no noise: the predictions can be checked tightly)
        data = yaml.safe_load(resolve_mission("hover").read_text())
        data["reference"]["segments"] = [{"kind": "line", "to": [0.6, 0.3, 1.2], "duration": 2.0}]
        source = resolve_mission("hover")
    data["duration"] = AVOIDING_S if avoids_obstacles(name) else DURATION_S
    return mission_from_data(data, source)


class _Steps:
    """A `bridge.flight.FlightObserver` that keeps (t, diagnostics) of every control step."""

    def __init__(self):
        self.steps = []
        self.controller = None

    def flight_started(self, mission, vehicle, controller, seed, state):
        self.controller = controller

    def control_step(self, t, state, command, u_cmd, diagnostics):
        assert command is not None and command.diagnostics is diagnostics
        self.steps.append((t, diagnostics))

    def flight_ended(self, result):
        pass


@pytest.fixture(scope="module", params=controller_names())
def flown(request):
    """(name, FlightResult, [(t, Diagnostics)], controller) of one contract flight per controller."""
    name = request.param
    steps = _Steps()
    result = fly(_mission_for(name), name, observer=steps)
    assert result.outcome.ok and result.summary["controller_errors"] == 0, result.summary
    assert result.summary["telemetry_errors"] == 0  # the observer's assertions raised nowhere (they are counted)
    return name, result, steps.steps, steps.controller


def _at(result, t: float) -> int | None:
    """The log row at time t [s] (None when the flight did not reach it)."""
    times = np.asarray(result.log.t)
    k = int(np.argmin(np.abs(times - t)))
    return k if abs(times[k] - t) < 1e-6 else None


def _positions(result, point: Point) -> np.ndarray:
    x = np.asarray(result.log.x_uav if point is Point.AIRCRAFT else result.log.x_load, dtype=float)
    return x[:, :3]  # B's (A.11) or the load's (A.31) position comes first in both perspectives


def test_the_contract_types_check_their_shapes_and_compute_lazy_points_once():
    calls = []

    def points():
        calls.append(1)
        return np.zeros((4, 3))

    lazy = Prediction(points, Point.LOAD, 0.012)
    assert not calls and lazy.points.shape == (4, 3) and lazy.points is lazy.points and calls == [1]
    with pytest.raises(dataclasses.FrozenInstanceError):
        lazy.dt_s = 1.0
    with pytest.raises(ValueError, match=r"Prediction.points must have shape \(N, 3\)"):
        Prediction(np.zeros((4, 2)), Point.AIRCRAFT, 0.12)
    with pytest.raises(ValueError, match="Prediction.points"):
        _ = Prediction(lambda: np.zeros(3), Point.AIRCRAFT, 0.12).points
    with pytest.raises(ValueError, match="differ"):
        Tube(np.zeros((5, 3)), np.zeros((4, 3)), None, Point.AIRCRAFT, 0.12)
    with pytest.raises(ValueError, match="generators"):
        Tube(np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 2, 7)), Point.AIRCRAFT, 0.12)
    lo, hi = np.array([0.0, 0.0, -2.0, -2.0]), np.array([15.0, 15.0, 2.0, 2.0])
    assert saturation(np.array([0.0, 7.0, 2.0, 1.9999]), lo, hi) == (True, False, True, False)
    assert saturation(np.array([-1.0, 16.0, 0.0, 0.0]), lo, hi) == (True, True, False, False)  # beyond is at
    assert outside(np.array([0.0, 15.0, -2.0, 2.0]), lo, hi) is False
    assert outside(np.array([0.0, 15.0, -2.0, 2.0 + 1e-9]), lo, hi) is True
    assert Diagnostics(status=Status.FALLBACK, detail="iteration_limit").status_text == "fallback (iteration_limit)"
    assert Diagnostics().status_text == "optimal"


def test_lazy_extra_computes_its_entries_when_read_once():
    import pickle

    from controllers.base import LazyExtra

    calls = []
    extra = LazyExtra({"slack": 0.0}, lazy={"x_bar_predicted": lambda: calls.append(1) or np.ones(2)})
    assert isinstance(extra, dict) and "x_bar_predicted" in extra and len(extra) == 2 and not calls
    assert extra["x_bar_predicted"] is extra["x_bar_predicted"] and calls == [1]
    for copy in (
        dict(LazyExtra({}, lazy={"p": lambda: 3})),
        LazyExtra({}, lazy={"p": lambda: 3}).copy(),
        pickle.loads(pickle.dumps(LazyExtra({}, lazy={"p": lambda: 3}))),
    ):
        assert copy == {"p": 3}
    merged = {}
    merged.update(LazyExtra({}, lazy={"p": lambda: 3}))
    assert merged == {"p": 3} and LazyExtra({}, lazy={"p": lambda: 3}).get("p") == 3
    assert list(LazyExtra({}, lazy={"p": lambda: 3}).values()) == [3]


def test_the_registry_has_one_factory_signature_and_says_who_avoids_obstacles(vehicle):
    assert set(controller_names()) == set(HORIZON) | NO_SOLVER
    assert {n for n in controller_names() if avoids_obstacles(n)} == {"empc", "rempc"}
    for name, info in REGISTRY.items():
        assert info.name == name and isinstance(info.avoids_obstacles, bool)
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        avoids_obstacles("nope")


def test_scalar_fields_have_their_types_and_units(flown):
    name, result, steps, controller = flown
    assert len(steps) == round(result.mission.duration / controller.period_s)
    failures = 0
    for k, (_, d) in enumerate(steps):
        assert isinstance(d.status, Status) and d.status is not Status.ERROR  # ERROR is the flight loop's
        assert isinstance(d.detail, str) and (d.detail == "" or d.status_text.endswith(f"({d.detail})"))
        assert isinstance(d.iterations, int) and d.iterations >= 0
        assert isinstance(d.step_time_s, float) and 0.0 < d.step_time_s < 10.0
        assert isinstance(d.solver_failures, int) and d.solver_failures >= failures  # counted since reset
        failures = d.solver_failures
        assert isinstance(d.saturated, tuple) and len(d.saturated) == 4
        assert all(isinstance(s, bool) for s in d.saturated)
        assert isinstance(d.extra, dict)
        outer_step = name in CASCADES and k % controller.ratio == 0
        if name in NO_SOLVER or (name in CASCADES and not outer_step):
            assert d.solve_time_s is None, (name, k)
        else:
            assert isinstance(d.solve_time_s, float) and 0.0 < d.solve_time_s <= d.step_time_s, (name, k)
        if name in CLIPPING:
            assert isinstance(d.raw_limit_violation, bool)
        else:
            assert d.raw_limit_violation is None
    assert failures == result.summary["solver_failures"]
    assert [d.status for _, d in steps] == result.log.status and [d.detail for _, d in steps] == result.log.detail


def test_saturation_says_where_the_command_is_at_its_limit(flown):
    name, result, steps, _ = flown
    limits = result.vehicle.limits
    for (_, d), u in zip(steps, result.log.u_cmd, strict=True):
        at_limit = (u <= limits.u_min + 1e-6) | (u >= limits.u_max - 1e-6)
        assert d.saturated == tuple(bool(a) for a in at_limit)
        if d.raw_limit_violation is False:  # a request inside the limits is commanded as it is
            assert np.all(u >= limits.u_min) and np.all(u <= limits.u_max)


def test_prediction_is_where_the_point_went(flown):
    """World positions (N_p, 3), finite, dt_s the controller's (outer) period; points[i] against the
    logged position of the same point at t + (i + 1) dt_s; consecutive points at a flyable speed."""
    name, result, steps, controller = flown
    predictions = [(k, t, d.prediction) for k, (t, d) in enumerate(steps) if d.prediction is not None]
    if name in NO_SOLVER:
        assert not predictions
        return
    if name in CASCADES:  # the outer steps only
        assert [k for k, _, _ in predictions] == list(range(0, len(steps), controller.ratio))
    else:
        assert len(predictions) == len(steps)
    period = controller.outer.period_s if name in CASCADES else controller.period_s
    point = Point.LOAD if name in LOAD_PREDICTORS else Point.AIRCRAFT
    actual = _positions(result, point)
    tolerance = NOMINAL_M if name in CASCADES else TRACKED_M
    compared = 0
    for _, t, p in predictions:
        assert isinstance(p, Prediction) and p.point is point and p.dt_s == pytest.approx(period, abs=1e-12)
        assert p.points.shape == (HORIZON[name], 3) and np.all(np.isfinite(p.points))
        now = actual[_at(result, t)]
        assert np.linalg.norm(p.points[0] - now) <= V_MAX * p.dt_s + NOISE_SLACK_M
        steps_apart = np.linalg.norm(np.diff(p.points, axis=0), axis=1)
        assert np.all(steps_apart <= V_MAX * p.dt_s), steps_apart.max() / p.dt_s
        for i, predicted in enumerate(p.points):
            row = _at(result, t + (i + 1) * p.dt_s)
            if row is None or (i + 1) * p.dt_s > 0.3 + 1e-9:
                break
            assert np.linalg.norm(predicted - actual[row]) < tolerance, (name, t, i)
            compared += 1
    assert compared >= 10


def test_a_load_prediction_hangs_the_rope_length_below_the_aircraft(flown):
    """The chapter 3 MPCs predict the load (3.53): one rope length l from the aircraft, below it; and,
    on this noise-free flight, points[0] is where the load was one period later to 1 mm (the model's
    one-step error), much closer than to where it was at t (the load moves ~3 mm per period here)."""
    name, result, steps, _ = flown
    if name not in LOAD_PREDICTORS:
        return
    l = result.vehicle.l
    B = _positions(result, Point.AIRCRAFT)
    L = _positions(result, Point.LOAD)
    for t, d in steps[::10]:
        for i, predicted in enumerate(d.prediction.points[:20]):
            row = _at(result, t + (i + 1) * d.prediction.dt_s)
            if row is None:
                break
            below = B[row] - predicted  # the rope: length l, within ~15 degrees of the vertical here
            assert np.linalg.norm(below) == pytest.approx(l, abs=0.05) and below[2] > 0.95 * l
    one_step, unshifted = [], []
    for t, d in steps[:-1]:
        one_step.append(np.linalg.norm(d.prediction.points[0] - L[_at(result, t + d.prediction.dt_s)]))
        unshifted.append(np.linalg.norm(d.prediction.points[0] - L[_at(result, t)]))
    assert max(one_step) < 1e-3 and np.median(unshifted) > 2e-3


def test_tube_is_boxes_around_the_nominal_that_bound_its_zonotopes(flown):
    """Cascades only, at the outer steps: (N_p, 3) centres on B's nominal (the prediction), half-widths
    >= 0 and finite, z unbounded by the planar tube (0), the first box W's x, y half-widths (R_1 = W,
    (4.43)), every box the bounding box of its zonotope (half-width = sum |G| over the generators)."""
    name, _, steps, controller = flown
    tubes = [(k, d) for k, (_, d) in enumerate(steps) if d.tube is not None]
    if name not in CASCADES:
        assert not tubes
        return
    assert [k for k, _ in tubes] == list(range(0, len(steps), controller.ratio))
    W_half = np.asarray(controller.outer.tuning.W_half)
    for _, d in tubes:
        tube = d.tube
        assert isinstance(tube, Tube) and tube.point is Point.AIRCRAFT
        assert tube.dt_s == d.prediction.dt_s == pytest.approx(controller.outer.period_s)
        assert tube.centres.shape == tube.half_widths.shape == (CASCADES[name], 3)
        assert np.all(np.isfinite(tube.centres)) and np.all(np.isfinite(tube.half_widths))
        assert np.all(tube.half_widths >= 0.0) and np.all(tube.half_widths[:, 2] == 0.0)
        assert np.allclose(tube.centres, d.prediction.points, atol=1e-9)
        assert tube.half_widths[0, :2] == pytest.approx(W_half[:2], abs=1e-12)
        assert np.all(np.diff(tube.half_widths[:, :2], axis=0) >= -1e-12)  # this A_K only grows them
        G = tube.generators
        assert G.shape[:2] == (CASCADES[name], 3) and np.all(G[:, 2, :] == 0.0)
        assert np.abs(G).sum(axis=2) == pytest.approx(tube.half_widths, abs=1e-12)


def test_goal_is_world_positions_out_of_the_obstacles(flown):
    """Economic MPCs: goal (N_p + 1, 3), goal[0] the goal now, near the aircraft, out of the obstacle
    that acts (4.20), (4.81), and for the REMPC at the altitude the cascade holds."""
    name, result, steps, controller = flown
    goals = [(t, d) for t, d in steps if d.goal is not None]
    if name not in ("empc", "rempc"):
        assert not goals
        return
    if name == "rempc":  # at the outer steps
        assert len(goals) == math.ceil(len(steps) / controller.ratio)
    else:
        assert len(goals) == len(steps)
    B = _positions(result, Point.AIRCRAFT)
    sphere = result.mission.obstacles[0]
    moved = 0.0
    for t, d in goals:
        goal = d.goal
        assert goal.shape == (HORIZON[name] + 1, 3) and np.all(np.isfinite(goal))
        assert np.linalg.norm(goal[0] - B[_at(result, t)]) < 1.0
        assert np.min(sphere.distance(goal[1:])) > 0.0
        if name == "rempc":
            assert goal[:, 2] == pytest.approx(1.5, abs=1e-9)  # ch4_obstacles: B's reference altitude
        moved = max(moved, float(np.max(np.abs(goal[:, 1]))))
    assert moved > 0.02  # the obstacle 0.5 m ahead moved the goal off the path


def test_loops_and_in_tube_are_the_cascades_own(flown):
    name, result, steps, controller = flown
    for k, (_, d) in enumerate(steps):
        if name not in CASCADES:
            assert d.loops is None and d.in_tube is None and d.tube_check is None
            continue
        assert isinstance(d.loops, LoopTimes)
        assert 0.0 < d.loops.inner_s <= d.step_time_s and d.loops.inner_cpu_s >= 0.0
        if k % controller.ratio == 0:
            assert 0.0 < d.loops.outer_s <= d.step_time_s and d.loops.outer_cpu_s >= 0.0
            assert isinstance(d.in_tube, bool) and d.tube_check.in_reachable_set is d.in_tube
            assert isinstance(d.tube_check.in_first_section, bool)
            assert (d.tube_check.disturbance_in_W is None) == (k == 0)  # no residual before the second step
        else:
            assert d.loops.outer_s is None and d.loops.outer_cpu_s is None and d.in_tube is None
            assert d.tube_check is None
    if name in CASCADES:
        in_tube = [d.in_tube for _, d in steps if d.in_tube is not None]
        assert result.summary["tube_containment"] == pytest.approx(np.mean(in_tube))
        checks = [d.tube_check for _, d in steps if d.tube_check is not None]
        first = np.mean([c.in_first_section for c in checks])
        assert result.summary["tube_first_section_containment"] == pytest.approx(first)
        residual = np.mean([c.disturbance_in_W for c in checks[1:]])
        assert result.summary["tube_disturbance_in_W"] == pytest.approx(residual)
        assert set(result.summary["step_time_ms"]) >= {"inner", "outer"}


# ------------------------------------------------------------------------------ recordings
RECORDED = {  # controller: (mission, duration of the short recording [s])
    "empc": ("ch4_obstacles", 2.0),
    "rempc": ("ch4_obstacles", 2.0),
    "rmpc": ("ch4_square_yaw", 2.0),
}
CONTROLLER_TOPICS = ("prediction", "tube", "goal", "stats", "scene_controller", "state_uav")


def _read_back(path, controller: str, vehicle: str) -> dict[str, list[dict]]:
    """{topic name: payloads} of a recording, every controller message validated against the JSON
    schema its channel carries (what any MCAP reader sees)."""
    from bridge.telemetry.topics import topic

    keys = {topic(n).key_for(vehicle, controller): n for n in CONTROLLER_TOPICS}
    out: dict[str, list[dict]] = {n: [] for n in CONTROLLER_TOPICS}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic for c in summary.channels.values()}
        assert set(keys) <= channels, set(keys) - channels
        validators = {}
        for schema, channel, message in reader.iter_messages(topics=list(keys)):
            if channel.topic not in validators:
                assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                validators[channel.topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
            payload = json.loads(message.data)
            validators[channel.topic].validate(payload)
            out[keys[channel.topic]].append(payload)
    return out


def _check_recording(path, controller: str, vehicle: str, duration_s: float) -> None:
    messages = _read_back(path, controller, vehicle)
    expected = math.ceil(duration_s / 0.12 - 1e-9)  # the controller topics' period: 10 T_s
    assert len(messages["stats"]) == math.ceil(duration_s / 0.012 - 1e-9)  # the last period may be short
    assert len(messages["prediction"]) == expected and len(messages["scene_controller"]) == expected
    assert len(messages["tube"]) == (expected if controller in CASCADES else 0)
    assert len(messages["goal"]) == (expected if controller in ("empc", "rempc") else 0)
    B = {round(m["t"], 6): np.array([m["q"][c] for c in ("x", "y", "z")]) for m in messages["state_uav"]}
    compared = 0
    for p in messages["prediction"]:
        assert p["point"] == "aircraft" and p["controller"] == controller
        assert p["dt"] == pytest.approx(0.12 if controller in CASCADES else 0.012)
        later = B.get(round(p["t"] + p["dt"], 6))  # where B was when the first point says
        if later is not None:
            assert np.linalg.norm(np.asarray(p["positions"][0]) - later) < NOMINAL_M
            compared += 1
    assert compared >= len(messages["prediction"]) - 1
    for tube in messages["tube"]:
        assert len(tube["centres"]) == len(tube["half_widths"]) == CASCADES[controller]
        assert min(min(h) for h in tube["half_widths"]) >= 0.0
    for goal in messages["goal"]:
        assert len(goal["plan"]) == HORIZON[controller]
        assert np.linalg.norm(np.asarray(goal["position"]) - B[round(goal["t"], 6)]) < 1.0
    for s in messages["stats"]:
        assert s["status"] in ("optimal", "fallback") and s["error"] is False
        assert (s.get("in_tube") is not None) == (controller in CASCADES and s.get("outer_ms") is not None)
        assert ("tube_in_first_section" in s) == (s.get("in_tube") is not None)


@pytest.mark.parametrize("controller", sorted(RECORDED))
def test_fly_record_of_a_chapter_4_flight_has_valid_prediction_tube_and_goal_channels(controller, tmp_path):
    name, duration = RECORDED[controller]
    data = yaml.safe_load(resolve_mission(name).read_text())
    data["duration"] = duration
    mission = tmp_path / f"{name}.yaml"
    mission.write_text(yaml.safe_dump(data))
    path = tmp_path / "out.mcap"
    args = ["fly", str(mission), "--controller", controller, "--record", str(path), "--quiet"]
    assert main([*args, "--vehicle-name", "c"]) == 0
    _check_recording(path, controller, "c", duration)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("mission", "controller"), [("ch4_obstacles", "empc"), ("ch4_obstacles", "rempc"), ("ch4_square_yaw", "rmpc")]
)
def test_the_whole_chapter_4_flights_record(mission, controller, tmp_path):
    """`tiltrotor fly MISSION --controller C --record out.mcap`, as a user types it, to the end."""
    path, summary = tmp_path / "out.mcap", tmp_path / "summary.json"
    args = ["fly", mission, "--controller", controller, "--record", str(path), "--quiet", "--summary", str(summary)]
    assert main(args) == 0
    result = json.loads(summary.read_text())
    assert result["outcome"] == "completed"
    assert result["duration_s"] == pytest.approx(load_mission(resolve_mission(mission)).duration)
    _check_recording(path, controller, "provant2_load", result["duration_s"])  # the vehicle file's stem

"""The flight summary's `input_limit_violations` and `saturated_steps` count real limit hits, for every
controller family (controllers.metrics.limit_summary): a downward force on B of 15 N (weight 20.3 N,
thrust limit 2 x 15 N) makes every controller ask for more thrust than it has."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bridge.reports import FlightData, metrics
from controllers.base import Diagnostics, Status
from controllers.metrics import DiagnosticsRecord, limit_summary
from controllers.registry import controller_names
from missions import load_mission, resolve_mission
from missions.disturbance import ConstantForce, DisturbanceProfile

# the controllers that clip their own request (Diagnostics.raw_limit_violation is a bool)
CLIPPING = {"empc", "inner-loop", "rmpc", "rempc"}
# the chapter 3 MPCs: input rows (3.20)-(3.22) hard, state rows soft by default (controllers.linear.soft)
CHAPTER3 = {"lti-mpc", "lti-mpc-short", "ltv-mpc"}


def _flight(controller: str, force_n: float, overrides: dict | None = None):
    from bridge.flight import fly

    mission = load_mission(resolve_mission("hover"))
    push = DisturbanceProfile((ConstantForce("uav", np.array([0.0, 0.0, -force_n])),))
    mission = dataclasses.replace(
        mission, duration=0.6, disturbance=push, controller=controller, controller_overrides=overrides or {}
    )
    return fly(mission)


def _outside(result, vehicle) -> np.ndarray:
    """Per step: the command the plant got left the actuator limits (recounted from the log)."""
    u_cmd = np.array(result.log.u_cmd)
    return np.any((u_cmd < vehicle.limits.u_min - 1e-9) | (u_cmd > vehicle.limits.u_max + 1e-9), axis=1)


@pytest.mark.parametrize("controller", controller_names())
def test_every_controller_counts_the_thrust_limit_it_hits(vehicle, controller):
    """(The same hover without the force saturates nothing: tests/test_flight.py.)"""
    result = _flight(controller, 15.0)
    s = result.summary
    # recounted from the commands the plant got, independently of the diagnostics
    u_cmd = np.array(result.log.u_cmd)
    at_thrust_limit = np.any(u_cmd[:, :2] >= vehicle.limits.u_max[:2] - 1e-6, axis=1)
    assert at_thrust_limit.sum() > 0
    assert s["saturated_steps"] >= at_thrust_limit.sum() > 0
    for i, name in enumerate(("f_R", "f_L")):  # per input: at least the steps its command sat at 15 N
        assert s["saturated_steps_by_input"][name] >= int(np.sum(u_cmd[:, i] >= vehicle.limits.u_max[i] - 1e-6))
    assert s["saturated_steps_by_input"]["f_R"] + s["saturated_steps_by_input"]["f_L"] > 0
    if controller in CHAPTER3:  # soft state rows: no fallback; the hard input rows hold the request
        assert s["input_limit_violations"] == 0 and s["solver_failures"] == 0
    else:
        assert s["input_limit_violations"] > 0  # the request (raw, or the command) left the limits
    report = metrics(FlightData.from_result(result))  # the report counts the same from the series
    for key in ("input_limit_violations", "saturated_steps", "saturated_steps_by_input"):
        assert report[key] == s[key], key
    raw = [r for r in result.log.raw_limit_violation if r is not None]
    if controller in CLIPPING:
        assert raw and sum(raw) == s["input_limit_violations"]
        assert np.all(u_cmd <= vehicle.limits.u_max + 1e-9)  # it clipped: the command itself never left
    else:  # the chapter 3 MPCs and the stabiliser: their command is their request
        assert not raw and s["input_limit_violations"] == int(_outside(result, vehicle).sum())


@pytest.mark.parametrize("controller", sorted(CHAPTER3))
def test_hard_state_rows_fall_back_and_the_fallback_requests_are_counted(vehicle, controller):
    """With the thesis's hard state rows (`soft_state_constraints=False`) the same push makes the QP
    infeasible; the fallback (the shifted plan plus the feedback) asks beyond the thrust limit, and the
    summary counts those requests: every counted step is a fallback step whose command left the limits
    (measured: lti-mpc 7 of 7 fallbacks, lti-mpc-short 25 of 26, ltv-mpc 9 of 9)."""
    result = _flight(controller, 15.0, {"soft_state_constraints": False})
    s, outside = result.summary, _outside(result, vehicle)
    fallback = np.array([status is Status.FALLBACK for status in result.log.status])
    assert s["solver_failures"] == int(fallback.sum()) > 0
    assert all("infeasible" in d for d, f in zip(result.log.detail, fallback, strict=True) if f)
    assert s["input_limit_violations"] == int(outside.sum()) > 0
    assert not np.any(outside & ~fallback)  # only fallbacks leave the limits: the solved QPs' input rows hold
    assert int((outside & fallback).sum()) >= int(fallback.sum()) // 2


def test_iteration_capped_empc_steps_count_their_requests(vehicle):
    """EMPC with `qp_iteration_limit` 1 under the push: the capped QPs fall back (detail "daqp exitflag
    -4") on the shifted plan, whose raw request is checked like any other: the summary's count is the
    number of steps whose raw request left the limits, the capped steps among them (measured: 38 of 38),
    and the commands never leave the limits (the EMPC clips)."""
    result = _flight("empc", 15.0, {"qp_iteration_limit": 1})
    s = result.summary
    raw = np.array([bool(r) for r in result.log.raw_limit_violation])
    capped = np.array([status is Status.FALLBACK for status in result.log.status])
    assert capped.sum() > 0 and all("exitflag -4" in d for d, c in zip(result.log.detail, capped, strict=True) if c)
    assert s["solver_failures"] == int(capped.sum())
    assert s["input_limit_violations"] == int(raw.sum()) and int((raw & capped).sum()) > 0
    assert not np.any(_outside(result, vehicle))


def test_limit_summary_counts_raw_requests_saturation_and_held_commands():
    """Known answers: the raw flag where there is one, else the command; a raised step's held command."""
    u_min, u_max = np.array([0.0, 0.0, -2.0, -2.0]), np.array([15.0, 15.0, 2.0, 2.0])
    record = DiagnosticsRecord(u_min, u_max)
    inside, at_limit, outside = (
        np.array([7.0, 7.0, 0.0, 0.0]),
        np.array([15.0, 7.0, 0.0, -2.0]),
        np.array([16.0, 7, 0, 0]),
    )
    record.record(Diagnostics(), inside)  # no raw request, command inside
    record.record(Diagnostics(saturated=(True, False, False, True), raw_limit_violation=True), at_limit)
    record.record(Diagnostics(saturated=(True, False, False, True), raw_limit_violation=False), at_limit)
    record.record(Diagnostics(saturated=(True, False, False, False)), outside)  # a command beyond the limit
    record.record(Diagnostics(status=Status.ERROR), at_limit, raised=True)  # held command at the limit
    s = record.summary()
    assert s["input_limit_violations"] == 2
    assert s["saturated_steps"] == 4
    assert s["saturated_steps_by_input"] == {"f_R": 4, "f_L": 0, "tau_alpha_R": 0, "tau_alpha_L": 3}
    assert "tube_containment" not in s
    direct = limit_summary(np.array([inside, outside]), np.zeros((2, 4), bool), [None, None], u_min, u_max)
    assert direct["input_limit_violations"] == 1 and direct["saturated_steps"] == 0


def test_a_recording_reports_the_same_limit_counts(tmp_path):
    """`tiltrotor fly --record` of a saturating flight, then `FlightData.from_mcap`: the counts come back
    from the recorded controller/stats (saturated, raw_limit_violation) and setpoints."""
    import json

    import yaml

    from bridge.cli import main

    data = yaml.safe_load(resolve_mission("hover").read_text())
    data["duration"] = 0.6
    data["disturbance"] = [{"kind": "constant", "body": "uav", "force": [0.0, 0.0, -15.0]}]
    path = tmp_path / "pushed.yaml"
    path.write_text(yaml.safe_dump(data))
    out, summary = tmp_path / "out.mcap", tmp_path / "s.json"
    main(["fly", str(path), "--controller", "inner-loop", "--record", str(out), "--summary", str(summary), "--quiet"])
    s = json.loads(summary.read_text())
    m = metrics(FlightData.from_mcap(out))
    assert s["saturated_steps"] > 0 and s["input_limit_violations"] > 0
    for key in ("input_limit_violations", "saturated_steps", "saturated_steps_by_input"):
        assert m[key] == s[key], key

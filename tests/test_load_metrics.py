"""The load's metrics (`controllers.load_metrics`) against known answers: analytic pendulums, a
pendulum released at a known angle in the real plant, the steady deflection of a pushed load, and
the slack events of a take-off with the load on the ground."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.flight import fly
from bridge.reports import FlightData, metrics, metrics_markdown
from controllers.load_metrics import flat_columns, load_swing, rope_tension, swing
from controllers.registry import make_controller
from missions import load_mission
from plant.coordinates import LOAD, UAV, Perspective
from plant.sensors import SensorNoise, measure

G, L_ROPE, M_LOAD = 9.81, 1.0, 0.09  # the shipped vehicle's g [m/s^2], rope length l [m], load mass [kg]


def _rows(b: np.ndarray, b_dot: np.ndarray, load: np.ndarray, load_dot: np.ndarray):
    """State rows (x_uav, x_load) with only the positions and velocities of B and of the load set."""
    n = len(b)
    x_uav, x_load = np.zeros((n, 2 * UAV.n_q)), np.zeros((n, 2 * LOAD.n_q))
    x_uav[:, UAV.qs("x", "y", "z")], x_uav[:, UAV.qdots("x", "y", "z")] = b, b_dot
    x_load[:, LOAD.qs("x_L", "y_L", "z_L")], x_load[:, LOAD.qdots("x_L", "y_L", "z_L")] = load, load_dot
    return x_uav, x_load


def test_planar_pendulum_swing_has_the_rms_max_and_rate_of_its_cosine():
    """theta(t) = theta0 cos(w t) over whole periods: RMS theta0 / sqrt 2, max theta0, max rate theta0 w,
    RMS rate theta0 w / sqrt 2 (B fixed)."""
    theta0, w = 0.3, math.sqrt(G / L_ROPE)
    t = np.linspace(0.0, 3 * 2 * math.pi / w, 30001)[:-1]
    theta, theta_dot = theta0 * np.cos(w * t), -theta0 * w * np.sin(w * t)
    b = np.tile([1.0, 2.0, 3.0], (len(t), 1))
    load = b + L_ROPE * np.column_stack([np.sin(theta), np.zeros_like(t), -np.cos(theta)])
    load_dot = L_ROPE * theta_dot[:, None] * np.column_stack([np.cos(theta), np.zeros_like(t), np.sin(theta)])
    x_uav, x_load = _rows(b, np.zeros_like(b), load, load_dot)
    out = load_swing(x_uav, x_load, ["carried"] * len(t))
    assert out["rms_rad"] == pytest.approx(theta0 / math.sqrt(2), rel=1e-4)
    assert out["max_rad"] == pytest.approx(theta0, rel=1e-9)
    assert out["max_rate_rad_s"] == pytest.approx(theta0 * w, rel=1e-6)
    assert out["rms_rate_rad_s"] == pytest.approx(theta0 * w / math.sqrt(2), rel=1e-4)
    assert out["steps"] == len(t)


def test_conical_pendulum_has_a_constant_angle_and_the_rate_of_its_circle():
    """A rope at a constant cone angle theta0 turning at W about the vertical: the angle is theta0 at every
    step (RMS = max) and the direction turns at W sin(theta0); B moving with the load changes nothing."""
    theta0, W = 0.4, 2.5
    t = np.linspace(0.0, 4.0, 2001)
    v_B = np.array([0.5, -0.2, 0.1])
    b = v_B * t[:, None]
    ring = np.column_stack([np.cos(W * t), np.sin(W * t), np.zeros_like(t)])
    ring_dot = W * np.column_stack([-np.sin(W * t), np.cos(W * t), np.zeros_like(t)])
    load = b + L_ROPE * (math.sin(theta0) * ring + [0.0, 0.0, -math.cos(theta0)])
    load_dot = v_B + L_ROPE * math.sin(theta0) * ring_dot
    theta, rate = swing(*_rows(b, np.tile(v_B, (len(t), 1)), load, load_dot))
    assert theta == pytest.approx(np.full(len(t), theta0), abs=1e-12)
    assert rate == pytest.approx(np.full(len(t), W * math.sin(theta0)), rel=1e-9)


def test_only_carried_steps_count_and_slack_events_are_taut_to_slack_transitions():
    """A load resting or on a slack rope does not swing; slack events count taut -> slack only (the
    initial slack rope of a take-off is none)."""
    x_uav, x_load = _rows(np.zeros((4, 3)), np.zeros((4, 3)), np.array([[1.0, 0, 0]] * 4), np.zeros((4, 3)))
    assert load_swing(x_uav, x_load, ["slack", "tethered", "slack", "slack"])["max_rad"] is None
    modes = ["slack", "tethered", "carried", "slack", "carried", "tethered", "slack", "slack"]
    rope = rope_tension([0, 0.5, 0.9, 0, 1.2, 0.8, 0, 0], modes, 0.012)
    assert rope == {"min_n": 0.0, "max_n": 1.2, "slack_events": 2, "slack_time_s": pytest.approx(4 * 0.012)}


def test_a_pendulum_released_at_a_known_angle_in_the_plant(simulator, vehicle):
    """The real plant, the load released at gamma_1 = 0.2 rad from a level hover, the stabiliser holding B:
    the swing's maximum is the release angle (the controller only takes energy out), and its peak rate is
    that of a pendulum of length l released there, theta0 sqrt(g / l), less the damping (within 10 %)."""
    theta0 = 0.2
    state = simulator.reset_hover((0.0, 0.0, 2.0), 0.0, Perspective.UAV)
    x = state.x_uav.copy()
    x[UAV.q("gamma_1")] += theta0
    state = simulator.reset_state(x)
    controller = make_controller("stabiliser", vehicle)
    noise, rng = SensorNoise(enabled=False), np.random.default_rng(0)
    controller.reset(measure(state, noise, rng))
    rows_uav, rows_load, modes = [state.x_uav], [state.x_load], [state.mode.value]
    for _ in range(round(3.0 / 0.012)):
        state = simulator.step(controller.update(state.t, measure(state, noise, rng)).u)
        rows_uav.append(state.x_uav)
        rows_load.append(state.x_load)
        modes.append(state.mode.value)
    out = load_swing(np.array(rows_uav), np.array(rows_load), modes)
    assert out["max_rad"] == pytest.approx(theta0, abs=1e-9)
    peak = theta0 * math.sqrt(G / L_ROPE)
    assert 0.9 * peak < out["max_rate_rad_s"] < 1.01 * peak
    assert out["rms_rad"] < theta0 / math.sqrt(2)  # a decaying swing


STEADY_PUSH = """
version: 1
name: steady_push
description: B held in hover while a constant horizontal force pushes the load
tracks: uav
initial: {hover: {position: [0.0, 0.0, 2.0], psi: 0.0}}
duration: 15.0
reference: {yaw: constant, segments: [{kind: hold, duration: 15.0}]}
obstacles: []
disturbance: [{kind: ramp, body: load, force: [0.08, 0.0, 0.0], start: 0.5, duration: 3.0}]
noise: {enabled: false}
controller: lti-mpc
seed: 0
"""


def test_a_pushed_load_hangs_at_atan_f_over_mg_and_misses_its_reference_by_the_chord(tmp_path):
    """B held at its reference (tracks "uav") while F = 0.08 N pushes the load: at equilibrium the rope
    hangs at theta = atan(F / (m_L g)) from the vertical, the load misses the point l below B's reference
    by the chord 2 l sin(theta / 2), and the tension is sqrt((m_L g)^2 + F^2). The summary, the report
    (from the same flight) and the campaign columns agree."""
    path = tmp_path / "push.yaml"
    path.write_text(STEADY_PUSH)
    result = fly(load_mission(path), "stabiliser")
    theta = math.atan(0.08 / (M_LOAD * G))
    a = result.log.arrays()
    period = round(
        2 * math.pi * math.sqrt(L_ROPE / G) / 0.012
    )  # the last swing period: the residual swing averages out
    angles, _ = swing(a["x_uav"][-period:], a["x_load"][-period:])
    assert np.mean(angles) == pytest.approx(theta, abs=3e-4)
    misses = a["x_load"][-period:, LOAD.qs("x_L", "y_L", "z_L")] - (a["ref_p"][-period:] - [0, 0, L_ROPE])
    error = float(np.mean(np.linalg.norm(misses, axis=1)))
    assert error == pytest.approx(2 * L_ROPE * math.sin(theta / 2), abs=3e-4)
    assert a["rope_tension"][-1] == pytest.approx(math.hypot(M_LOAD * G, 0.08), rel=1e-3)
    summary = result.summary
    assert summary["load_swing"]["max_rad"] >= theta > summary["load_swing"]["rms_rad"] > 0.8 * theta
    assert summary["load_position_error_m"]["reference"] == "B reference - l e_z"
    assert summary["load_position_error_m"]["max"] >= error
    assert summary["rope_tension"]["slack_events"] == 0
    report = metrics(FlightData.from_result(result))
    for key in ("load_swing", "load_position_error_m", "rope_tension"):
        assert report[key] == pytest.approx(summary[key])
    for key in ("input_limit_violations", "saturated_steps", "saturated_steps_by_input"):
        assert report[key] == summary[key]
    assert "swing: rope angle from the vertical" in metrics_markdown(FlightData.from_result(result), report)
    columns = flat_columns(summary)
    assert columns["load_swing_max_rad"] == summary["load_swing"]["max_rad"] and columns["slack_events"] == 0


TAKEOFF = """
version: 1
name: takeoff_hold_land
description: the chapter 3 take-off with the load on the ground, a hold, the landing that sets it down
tracks: load
initial: {ground: {x: 0.0, y: 0.0, psi: 0.0}}
duration: 22.0
reference:
  yaw: constant
  segments: [{kind: takeoff, altitude: 1.0, duration: 6.0}, {kind: hold, duration: 4.0}, {kind: land, duration: 10.0}]
obstacles: []
disturbance: []
noise: {enabled: false}
controller: lti-mpc
seed: 0
"""


def test_the_take_off_scenario_counts_the_slack_rope_of_the_landing(tmp_path):
    """Take-off with the load on the ground (the rope starts slack: not an event), carried, landing: the
    rope goes slack when the load is set down — at least one slack event, the first after the load
    touched the ground, the tension range from 0 (slack) to above m_L g (lifting the load)."""
    path = tmp_path / "takeoff.yaml"
    path.write_text(TAKEOFF)
    result = fly(load_mission(path), "stabiliser")
    assert result.outcome.ok
    modes, t = result.log.mode, np.asarray(result.log.t)
    assert modes[0] == "slack" and "carried" in modes
    first = next(i for i in range(1, len(modes)) if modes[i - 1] in ("carried", "tethered") and modes[i] == "slack")
    assert t[first] > 16.0  # during the landing, not the take-off
    assert result.log.x_load[first][LOAD.q("z_L")] < 0.05  # the load is on the ground
    rope = result.summary["rope_tension"]
    assert rope["slack_events"] >= 1 and rope["min_n"] == 0.0 and rope["max_n"] > M_LOAD * G
    assert rope["slack_time_s"] > 0.0

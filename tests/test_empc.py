"""The whole-body EMPC (4.1, 4.4.4): known answers, no-fly zones on the solution, closed-loop flights."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from bridge.flight import fly, obstacle_clearance
from controllers.base import Point, Status
from controllers.economic.empc import Empc
from controllers.registry import make_controller
from missions import ConstantReference, load_mission
from missions.obstacles import Sphere
from plant.coordinates import UAV
from plant.sensors import SensorNoise, measure
from plant.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def empc_free(vehicle):
    """The EMPC without obstacles (its terminal set comes from the offline cache after the first run)."""
    return Empc(vehicle)


def _hover_measurement(vehicle, position=(0.0, 0.0, 1.5), psi=0.0):
    sim = Simulator(vehicle)
    state = sim.reset_hover(position, psi)
    return sim, state, measure(state, SensorNoise(enabled=False), np.random.default_rng(0))


def test_model_and_weights_are_the_thesis(empc_free):
    c = empc_free
    assert c.A_d.shape == (24, 24) and c.B_d.shape == (24, 4)  # (4.89)-(4.91)
    assert c.L.N_p == 10 and c.L.N_c == 5 and c.period_s == pytest.approx(0.012)
    # (4.86): our trim reproduces the thesis's hover
    assert c.trim.q[UAV.q("theta")] == pytest.approx(-0.0411, abs=5e-4)
    assert c.trim.u[:2] == pytest.approx([10.1838, 10.2197], abs=2e-3)
    # (4.108): x weight 10/2^2, gamma 30/(pi/2)^2, integrals 10, 10, 10, 5
    assert c.Q[0, 0] == pytest.approx(2.5) and c.Q[UAV.q("gamma_1"), UAV.q("gamma_1")] == pytest.approx(
        30 / (np.pi / 2) ** 2
    )
    assert np.diag(c.Q)[-4:] == pytest.approx([10, 10, 10, 5])
    # the goal offsets enter only the integral rows, as -T_s (exact ZOH)
    assert c.B_eta[c.i_int] == pytest.approx(-0.012 * np.eye(3))
    assert np.count_nonzero(np.delete(c.B_eta, c.i_int, axis=0)) == 0
    # K stabilises the model and the terminal set exists
    assert np.max(np.abs(np.linalg.eigvals(c.A_d + c.B_d @ c.K))) < 1.0
    assert c.terminal_set is not None


def test_without_obstacles_the_empc_is_the_lqr(vehicle, empc_free):
    """No obstacle and no binding constraint: z = 0, u = u_tr + K Delta x_hat (dual-mode MPC = LQR)."""
    c = empc_free
    _, _, meas = _hover_measurement(vehicle)
    x = meas.x_uav.copy()
    x[UAV.q("x")] += 0.05
    x[UAV.qdot("y")] -= 0.03
    x[UAV.q("psi")] += 0.02
    meas = dataclasses.replace(meas, x_uav=x)
    reference = ConstantReference([0.0, 0.0, 1.5])
    c.reset(meas, reference)
    command = c.update(0.0, meas, reference)
    assert command.diagnostics.status is Status.OPTIMAL and command.diagnostics.detail == ""
    assert not command.diagnostics.extra["avoiding"]
    dx_hat = np.concatenate([x - _trim_x(c), np.zeros(4)])
    u_lqr = c.trim.u + c.K @ dx_hat
    assert command.u == pytest.approx(u_lqr, abs=1e-6)
    # and the predicted states are the LQR's closed-loop rollout
    A_K = c.A_d + c.B_d @ c.K
    rollout = [dx_hat]
    for _ in range(c.L.N_p):
        rollout.append(A_K @ rollout[-1])
    predicted = command.diagnostics.extra["x_predicted"] - _trim_x(c)
    assert predicted == pytest.approx(np.array(rollout[1:])[:, :20], abs=1e-6)
    # the typed prediction is B's positions of that rollout, one control period apart
    prediction = command.diagnostics.prediction
    assert prediction.point is Point.AIRCRAFT and prediction.dt_s == c.period_s
    assert prediction.points == pytest.approx(predicted[:, UAV.qs("x", "y", "z")] + [0.0, 0.0, 1.5], abs=1e-9)
    # the goal is the path
    assert command.diagnostics.goal == pytest.approx(np.tile([0.0, 0.0, 1.5], (11, 1)), abs=1e-12)


def _trim_x(c):
    x = c.trim.x.copy()
    x[UAV.qs("x", "y", "z")] = [0.0, 0.0, 1.5]
    return x


def test_no_fly_zones_hold_on_the_solution(vehicle):
    """The reference sits inside a sphere: the predicted B, load and goal stay out of the sphere grown by
    the margin and the body's radius (the aircraft's bounding ball about B and the goal, the load's ball)."""
    # B starts 0.29 m clear of the sphere grown by the aircraft's bounding ball (0.41 m)
    sphere = Sphere(centre=np.array([1.0, 0.0, 2.5]), radius=0.3, d_star=0.5)
    c = make_controller("empc", vehicle, {}, obstacles=[sphere])
    reference = ConstantReference([1.0, 0.02, 2.5])
    sim, state, meas = _hover_measurement(vehicle, position=(0.0, 0.0, 2.5))
    c.reset(meas, reference)
    margin = c.tuning.no_fly_margin
    r_B, r_L = vehicle.body.bounding_radius, vehicle.body.load_radius
    for k in range(150):
        command = c.update(state.t, meas, reference)
        d = command.diagnostics
        assert d.status is Status.OPTIMAL, d.status_text
        assert d.extra["avoiding"]
        assert np.min(sphere.distance(d.prediction.points)) >= margin + r_B - 1e-6
        # the goal starts on the reference, deep inside; it moves out at the goal's speed bound (soft rows
        # relaxed meanwhile), and then stays out with every row satisfied
        # (0.74 m to the surface grown by the aircraft's ball, at <= 1 m/s: 62 steps at least; 110 measured)
        if k >= 120:
            assert d.status is Status.OPTIMAL and d.detail == "", (k, d.status_text)
            assert np.min(sphere.distance(d.goal[1:])) >= margin + r_B - 1e-6
        # the load's kinematics are linearised: its rows hold to second order
        assert np.min(sphere.distance(d.extra["predicted_load"])) >= margin + r_L - 0.01
        state = sim.step(command.u)
        meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(k))
        assert sphere.distance(state.x_uav[:3]) > r_B and sphere.distance(state.x_load[:3]) > r_L
    assert d.solver_failures == 0
    # pushed out of the safe zone by the repulsion, it stays near it (the weak attraction kappa)
    assert r_B < sphere.distance(state.x_uav[:3]) < r_B + 0.8


def test_summary_clearance_counts_steps_inside(vehicle):
    sphere = Sphere(centre=np.array([0.0, 0.0, 1.0]), radius=0.5, d_star=0.5)
    x_uav = np.zeros((3, 20))
    x_load = np.zeros((3, 20))
    x_uav[:, 2] = [3.0, 1.2, 2.0]  # B: 1.5, -0.3 (inside), 0.5 m
    x_load[:, 2] = [2.0, 0.2, 1.0]  # load: 0.5, 0.3, -0.5 (inside)
    out = obstacle_clearance({"t": np.arange(3), "x_uav": x_uav, "x_load": x_load}, (sphere,), vehicle.body)
    # the load's centre 0.5 m inside, its ball by its radius more (the body balls: tests/test_collision.py)
    assert out["min_obstacle_clearance_m"] == pytest.approx(-0.5 - vehicle.body.load_radius)
    assert out["no_fly_violations"] == 2
    empty = obstacle_clearance({"t": np.arange(3), "x_uav": x_uav, "x_load": x_load}, (), vehicle.body)
    assert empty["min_obstacle_clearance_m"] is None and empty["no_fly_violations"] == 0


def test_short_flight_of_the_obstacle_mission():
    """The first 12 s of ch4_obstacles (noise on): the approach to the first sphere, flown in lockstep."""
    mission = load_mission(ROOT / "missions/thesis/ch4_obstacles.yaml")
    result = fly(dataclasses.replace(mission, duration=12.0), "empc")
    s = result.summary
    assert s["outcome"] == "completed"
    assert s["solver_failures"] == 0 and s["controller_errors"] == 0 and s["input_limit_violations"] == 0
    assert s["min_obstacle_clearance_m"] > 0.0 and s["no_fly_violations"] == 0
    assert s["mse"]["z"] < 0.01


@pytest.mark.slow
def test_ch4_obstacles_passes_all_three_and_returns_to_the_path():
    """Thesis Figures 4.7-4.9: past three spheres with clearance, back on the path, every request inside
    the input limits. Since the supporting-halfspace detours (house, obstacles branch) no actuator
    reaches its limit (thrust at most 12.5 N of 15 N; before them f_R, f_L touched 15 N at 4 steps):
    the saturated count equals the recount from the commands, 0."""
    mission = load_mission(ROOT / "missions/thesis/ch4_obstacles.yaml")
    result = fly(mission, "empc")
    s = result.summary
    assert s["outcome"] == "completed"
    assert s["min_obstacle_clearance_m"] > 0.0 and s["no_fly_violations"] == 0
    assert s["input_limit_violations"] == 0 and s["controller_errors"] == 0
    u_cmd, limits = np.array(result.log.u_cmd), result.vehicle.limits
    at_limit = np.any((u_cmd <= limits.u_min + 1e-6) | (u_cmd >= limits.u_max - 1e-6), axis=1)
    assert s["saturated_steps"] == int(at_limit.sum()) == 0
    assert s["solver_failures"] <= 5
    log = result.log.arrays()
    t, x_uav, ref = log["t"], log["x_uav"], log["ref_p"]
    # all three passed: the aircraft ends beyond the last sphere, and it left the path to do it
    assert np.max(np.abs(x_uav[:, 1])) > 0.3
    assert x_uav[-1, 0] > 9.5
    # back on the path over the last 3 s (the reference rests at its end)
    end = t > t[-1] - 3.0
    err = np.linalg.norm(x_uav[end, :3] - ref[end], axis=1)
    assert np.max(err) < 0.15


@pytest.mark.slow
def test_sample_qgc_plan_flies_with_its_own_controller():
    """missions/examples/sample_plan.yaml names empc: take-off with the load on the ground, the
    waypoints past the exclusion fence (a vertical cylinder on the first leg), yaw turns, landing."""
    mission = load_mission(ROOT / "missions/examples/sample_plan.yaml")
    result = fly(mission)
    s = result.summary
    assert s["controller"] == "empc"
    assert s["outcome"] == "completed", s["outcome_detail"]
    assert s["min_obstacle_clearance_m"] > 0.0 and s["no_fly_violations"] == 0
    assert s["input_limit_violations"] == 0 and s["controller_errors"] == 0
    assert s["mse"]["z"] < 0.01

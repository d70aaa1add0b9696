"""Soft state-error rows with an exact penalty (controllers.linear.soft): known answers."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.linear.qp import INFINITE_BOUND, make_backend
from controllers.linear.soft import ExactPenaltyBackend
from controllers.tracking.mpc import LtiMpc, LtvMpc
from controllers.tracking.tuning import Chapter3Tuning
from missions import ConstantReference
from plant.coordinates import LOAD, Perspective
from plant.sensors import SensorNoise, measure

BIG = INFINITE_BOUND


def soft(n_hard, scale, groups, rho=1e5, rho_2=1.0):
    return ExactPenaltyBackend(make_backend("daqp"), make_backend("daqp"), n_hard, scale, groups, rho, rho_2)


def test_feasible_binding_row_gives_the_hard_solution_exactly():
    """min 1/2 (z - 2)^2 s.t. z <= 1 (soft): the multiplier is 1 < rho_1, so z = 1 and sigma = 0."""
    backend = soft(0, [1.0], [0])
    A, lo, hi = np.array([[1.0]]), np.array([-BIG]), np.array([1.0])
    backend.setup(np.eye(1), A, lo, hi)
    result = backend.solve(np.array([-2.0]), lo, hi)
    assert result.ok and result.z[0] == pytest.approx(1.0, abs=1e-12) and result.slack == 0.0
    assert result.active == 1 and backend.relaxed_steps == 0


def test_penalty_below_the_multiplier_relaxes_by_the_known_amount():
    """rho_1 = 0.5 < the multiplier 1: stationarity of 1/2 (z - 2)^2 + 0.5 s + 1/2 s^2 with z = 1 + s
    gives (z - 2) + 0.5 + (z - 1) = 0, z = 1.25, sigma = 0.25."""
    backend = soft(0, [1.0], [0], rho=0.5, rho_2=1.0)
    A, lo, hi = np.array([[1.0]]), np.array([-BIG]), np.array([1.0])
    backend.setup(np.eye(1), A, lo, hi)
    result = backend.solve(np.array([-2.0]), lo, hi)
    assert result.z[0] == pytest.approx(1.25, abs=1e-9) and result.slack == pytest.approx(0.25, abs=1e-9)
    assert backend.relaxed_steps == 1


def test_infeasible_rows_are_relaxed_to_the_least_violation():
    """z <= -1 (group 0) and z >= 1 (group 1) cannot both hold; with min 1/2 z^2 the relaxed QP is
    symmetric: z = 0, sigma_0 = sigma_1 = 1 (their sum is 2 for every z in [-1, 1])."""
    backend = soft(0, [1.0, 1.0], [0, 1])
    A = np.array([[1.0], [1.0]])
    lo, hi = np.array([-BIG, 1.0]), np.array([-1.0, BIG])
    backend.setup(np.eye(1), A, lo - 2.0, hi + 2.0)  # set up feasible, with the same finite sides
    result = backend.solve(np.zeros(1), lo, hi)
    assert result.ok and result.z[0] == pytest.approx(0.0, abs=1e-7)
    assert np.allclose(backend.last_slacks, [1.0, 1.0], atol=1e-7) and result.slack == pytest.approx(1.0, abs=1e-7)


def test_hard_rows_stay_hard_and_scale_is_the_unit_of_the_slack():
    """A hard row z <= 0.5 and a soft row z >= 2 (scale 4): z = 0.5, the soft row violated by 1.5 =
    0.375 of its scale."""
    backend = soft(1, [4.0], [0])
    A = np.array([[1.0], [1.0]])
    backend.setup(np.eye(1), A, np.array([-BIG, 0.0]), np.array([0.5, BIG]))
    result = backend.solve(np.zeros(1), np.array([-BIG, 2.0]), np.array([0.5, BIG]))
    assert result.z[0] == pytest.approx(0.5, abs=1e-7) and result.slack == pytest.approx(0.375, abs=1e-7)


@pytest.mark.parametrize("kind", ["lti-mpc", "ltv-mpc"])
def test_chapter3_mpc_flies_on_when_the_state_error_already_exceeds_its_bound(vehicle, simulator, kind):
    """A 1.5 m position error (bound 1 m, (3.48)): the hard QP (3.30)/(3.45) is infeasible and falls
    back; the soft one gives an optimal command whose predicted error starts 0.5 m over the bound
    (sigma ~= 0.5) and that still meets the input limits."""
    state = simulator.reset_hover((0, 0, 2), 0.0, Perspective.LOAD)
    ref = ConstantReference(state.xi_L + np.array([1.5, 0.0, 0.0]), tracks="load")
    meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
    cls = LtvMpc if kind == "ltv-mpc" else LtiMpc
    hard, relaxed = cls(vehicle, Chapter3Tuning(soft_state_constraints=False)), cls(vehicle)
    for mpc in (hard, relaxed):
        mpc.reset(meas, ref)
    assert hard.update(meas.t, meas, ref).diagnostics.detail == "infeasible"
    command = relaxed.update(meas.t, meas, ref)
    d = command.diagnostics
    assert d.status.value == "optimal" and d.active_constraints > 0
    assert d.extra["slack"] == pytest.approx(0.5, abs=0.02)
    assert abs(d.extra["x_bar_predicted"][0, LOAD.q("x_L")]) > 1.0
    assert np.all(command.u >= vehicle.limits.u_min - 1e-9) and np.all(command.u <= vehicle.limits.u_max + 1e-9)


class _Active:
    """Observer of `fly`: per control step, whether a QP row was active and the soft rows' slack."""

    def __init__(self):
        self.active, self.slack = [], []

    def flight_started(self, *args) -> None: ...

    def control_step(self, t, state, command, u_cmd, diagnostics) -> None:
        self.active.append(bool(diagnostics.active_constraints))
        self.slack.append(diagnostics.extra.get("slack") or 0.0)

    def flight_ended(self, result) -> None: ...


@pytest.mark.parametrize("duration", [8.0, pytest.param(None, marks=pytest.mark.slow)])
def test_fast_square_binds_the_constraints_and_flies(duration):
    """missions/examples/ch3_fast_square.yaml (issue 15): rows active at >= 20 % of the steps, the
    relaxed QP needed at some, and the LTV-MPC flies it without a fallback (the whole mission: slow)."""
    import dataclasses

    from bridge.flight import fly
    from bridge.mission_files import load_mission_file

    mission = load_mission_file("missions/examples/ch3_fast_square.yaml")
    if duration is not None:
        mission = dataclasses.replace(mission, duration=duration)
    observer = _Active()
    result = fly(mission, observer=observer)
    assert result.outcome.ok, result.detail
    assert result.summary["solver_failures"] == 0 and result.summary["input_limit_violations"] == 0
    assert np.mean(observer.active) >= 0.2
    assert 0.05 <= np.mean(np.array(observer.slack) > 0) < 1.0 and max(observer.slack) < 2.0

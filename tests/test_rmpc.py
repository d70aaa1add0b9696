"""The RMPC (4.2, Algorithm 4.2): the nominal QP, the tube on the linear outer model, and flights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.base import Status
from controllers.linear.qp import finite_bounds, make_backend
from controllers.sets import HPolytope
from controllers.tube.outer_model import OuterModel, ix
from controllers.tube.outer_policy import OuterState
from controllers.tube.rmpc import Rmpc
from missions import ConstantReference


@pytest.fixture(scope="module")
def rmpc(vehicle):
    return Rmpc(vehicle)


def _state(model: OuterModel, t: float, dx: np.ndarray) -> OuterState:
    return OuterState(t, np.r_[dx[:2], dx[2:4] + model.gamma_eq], dx[4:8].copy())


def _models(rmpc, zeta=(0.3, -0.2)):
    ref = np.zeros((rmpc.tuning.N_p + 1, 3, 2))
    ref[:, 2, :] = zeta
    return rmpc.models(ref, rmpc.tuning.N_p)


def test_unconstrained_nominal_mpc_is_its_closed_form(rmpc, rng):
    """With no constraint active the QP's minimiser is -Lambda^-1 f (the unconstrained optimum)."""
    zeta, A, B, K = _models(rmpc)
    x0 = 0.01 * rng.normal(size=10)
    Lambda, f, rows, lower, upper, pred, tight = rmpc.nominal_qp(x0, A, B, K, K[0])
    qp = make_backend("daqp")
    lower, upper = finite_bounds(lower, upper)
    qp.setup(Lambda, rows, lower, upper)
    result = qp.solve(f, lower, upper)
    assert result.ok
    closed = -np.linalg.solve(Lambda, f)
    assert np.allclose(result.z, closed, atol=1e-9)
    g = rows @ closed
    assert np.all(g > lower + 1e-6) and np.all(g < upper - 1e-6)  # indeed unconstrained


def test_nominal_mpc_respects_the_tightened_constraints(rmpc):
    """A nominal far from the reference: constraints bind, and the solution satisfies them all."""
    zeta, A, B, K = _models(rmpc)
    x0 = np.zeros(10)
    x0[ix("x")], x0[ix("x_dot")] = 0.3, 0.6  # feasible, with active constraints
    Lambda, f, rows, lower, upper, pred, tight = rmpc.nominal_qp(x0, A, B, K, K[0])
    qp = make_backend("daqp")
    lower, upper = finite_bounds(lower, upper)
    qp.setup(Lambda, rows, lower, upper)
    result = qp.solve(f, lower, upper)
    assert result.ok
    g = rows @ result.z
    assert np.all(g >= lower - 1e-7) and np.all(g <= upper + 1e-7)
    assert not np.allclose(result.z, -np.linalg.solve(Lambda, f), atol=1e-6)  # a constraint is active
    # the terminal rows are Omega minus R_Np (4.51), as the set layer's Pontryagin difference says
    Omega = HPolytope(rmpc.design.Omega_H, rmpc.design.Omega_b)
    shrunk = Omega.minus(tight.R_N)
    n_t = len(rmpc.design.Omega_b)
    x_N = pred.P[-1] @ x0 + pred.H[-1] @ result.z
    assert np.allclose(upper[-n_t:], shrunk.b - rmpc.design.Omega_H @ (pred.P[-1] @ x0))
    assert shrunk.contains(x_N, tol=1e-7)


def test_tube_contains_the_error_on_the_linear_model(vehicle, rng):
    """On the linear outer model with w in W, the mismatch error stays in the flight's reachable set
    at every step, every one-step residual is in W, the state converges, and Upsilon stays in V;
    with w at 3 W (random signs) the residuals are never in W and the error leaves the set."""
    policy = Rmpc(vehicle)
    model = policy.model
    m = model.nominal()
    reference = ConstantReference(np.zeros(3))  # hover at the origin (the linear error model's reference)
    dx = np.zeros(10)
    policy.reset(_state(model, 0.0, dx), reference)
    W = policy.W
    for k in range(60):
        command = policy.update(_state(model, 0.12 * k, dx), reference)
        assert command.diagnostics.status is Status.OPTIMAL
        assert np.all(np.abs(command.Upsilon) <= np.array(policy.tuning.Upsilon_max) + 1e-9)
        w = rng.uniform(W.lower, W.upper)
        w[8:] = 0.0  # the integrals are the controller's own (computed by the model's rows)
        dx = m.A @ dx + m.B @ command.Upsilon + w
        dx[8:] = policy._integral  # what the controller will use at the next step
    assert policy.tube.containment == 1.0
    counts = policy.tube.counts
    assert counts.disturbance_in_W == counts.residuals == 59
    assert np.all(np.abs(dx[:2]) < 0.3)
    dx = np.zeros(10)
    policy.reset(_state(model, 0.0, dx), reference)
    for k in range(60):
        command = policy.update(_state(model, 0.12 * k, dx), reference)
        w = 3.0 * W.upper * rng.choice([-1.0, 1.0], 10)
        w[8:] = 0.0
        dx = m.A @ dx + m.B @ command.Upsilon + w
        dx[8:] = policy._integral
    assert policy.tube.counts.disturbance_in_W == 0 and policy.tube.containment < 0.5


def test_rmpc_short_flight_on_the_plant(vehicle):
    """The cascade (RMPC over the inner loop) flies the first seconds of ch4_square_yaw with noise."""
    from bridge.flight import fly
    from missions import load_mission, resolve_mission

    mission = load_mission(resolve_mission("ch4_square_yaw"))
    result = fly(dataclasses.replace(mission, duration=6.0), "rmpc")
    s = result.summary
    assert s["outcome"] == "completed"
    assert s["solver_failures"] == 0 and s["controller_errors"] == 0 and s["input_limit_violations"] == 0
    assert set(s["step_time_ms"]) >= {"rmpc", "plant", "inner", "outer"}
    # the noisy start is off the nominal (which starts at 0): e_0 is not in R_0 = {0}, the first
    # outer steps are out; then the tube holds, while the one-step residual is rarely in W
    verdicts = [c.in_reachable_set for c in result.log.tube_check if c is not None]
    assert len(verdicts) == 50 and verdicts[0] is False
    assert s["tube_containment"] == pytest.approx(np.mean(verdicts)) and 0.9 < s["tube_containment"] < 1.0
    assert s["tube_first_section_containment"] == 0.0 and s["tube_disturbance_in_W"] < 0.2
    xy = np.array(result.log.x_uav)[:, :2] - np.array(result.log.ref_p)[:, :2]
    assert np.max(np.abs(xy)) < 0.2


@pytest.mark.slow
def test_ch4_square_yaw_with_gusts():
    """Acceptance: x, y tracked with bounded error by the RMPC while the inner loop tracks z and the
    head-on yaw, under the gusts of Figure 4.6 and the thesis's noise; tube_containment reported."""
    from bridge.flight import fly
    from missions import load_mission, resolve_mission

    result = fly(load_mission(resolve_mission("ch4_square_yaw")), "rmpc")
    s = result.summary
    assert s["outcome"] == "completed"
    assert s["input_limit_violations"] == 0 and s["solver_failures"] == 0
    err = np.array(result.log.x_uav)[:, :3] - np.array(result.log.ref_p)
    assert np.max(np.abs(err[:, :2])) < 0.3  # bounded planar error [m]
    assert s["mse"]["x"] < 5e-3 and s["mse"]["y"] < 5e-3
    assert s["mse"]["z"] < 1e-3 and s["mse"]["psi"] < 5e-3
    assert 0.85 < s["tube_containment"] < 0.95  # measured 0.914 (the exact reachable set: 0.892)
    assert s["tube_disturbance_in_W"] < 0.1  # measured 0.022: W does not bound the flight's residuals


def test_fast_zonotope_membership_agrees_with_the_set_layer(rng):
    """The flight tube's feasibility LP decides x ∈ Z as `Zonotope.contains` does (inside and out)."""
    from controllers.sets import Zonotope
    from controllers.tube.outer_policy import zonotope_contains

    verdicts = []
    for _ in range(60):
        Z = Zonotope(rng.normal(size=10), rng.normal(size=(10, 30)))
        x = Z.center + Z.generators @ rng.uniform(-1, 1, 30) * rng.uniform(0.5, 3.0)
        verdicts.append(zonotope_contains(Z, x))
        assert verdicts[-1] == Z.contains(x, tol=1e-6)
    assert any(verdicts) and not all(verdicts)

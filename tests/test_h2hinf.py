"""The mixed H2/H-inf LMIs (B.16)-(B.23): known answers and checks at the solution."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from controllers.inner.h2hinf import (
    LmiInfeasible,
    MixedProblem,
    MixedSolution,
    check_design,
    closed_loop_norms,
    lqr_gain,
    minimal_hinf_bound,
    solve_mixed,
)
from controllers.inner.tuning import ChannelTuning, InnerLoopTuning, channel_problem, design_channel, inner_gains
from plant.linearize import zoh


def small_problem() -> MixedProblem:
    """An open-loop unstable 3-state, 1-input system with a disturbance entering elsewhere."""
    A_c = np.array([[0.0, 1.0, 0.0], [2.0, -0.5, 1.0], [0.0, 0.0, -3.0]])
    B_c = np.array([[0.0], [0.0], [3.0]])
    A, B = zoh(A_c, B_c, 0.05)
    B_pi = np.array([[0.1], [0.3], [0.0]])
    H = np.vstack([np.diag([2.0, 0.5, 0.1]), np.zeros((1, 3))])
    D_u = np.array([[0.0], [0.0], [0.0], [0.7]])
    return MixedProblem(A=A, B_u=B, B_pi=B_pi, H=H, D_u=D_u)


def test_pure_h2_equals_the_riccati_solution():
    """Without (B.21)-(B.23) the LMI problem is the exact H2 state-feedback problem: K is the LQR
    gain of Q = H^T H, R = D_u^T D_u and tr N the optimal H2 cost tr(B_pi^T P_dare B_pi)."""
    problem = small_problem()
    K_lqr, P_dare = lqr_gain(problem)
    sol = solve_mixed(problem)
    h2_opt = float(np.trace(problem.B_pi.T @ P_dare @ problem.B_pi))
    assert sol.h2_bound == pytest.approx(h2_opt, rel=1e-6)
    np.testing.assert_allclose(sol.K, K_lqr, rtol=1e-4, atol=1e-6 * np.max(np.abs(K_lqr)))
    h2, _ = closed_loop_norms(problem, sol.K)
    assert h2 == pytest.approx(h2_opt, rel=1e-6)


def test_pure_h2_of_an_inner_chain_equals_lqr():
    """The same known answer on the inner loop's 5-integrator chain (ill-conditioned: the scaling)."""
    problem = dataclasses.replace(channel_problem(ChannelTuning(bandwidth=10.0), 0.012), epsilon=None, varpi=None)
    K_lqr, P_dare = lqr_gain(problem)
    sol = solve_mixed(problem)
    np.testing.assert_allclose(sol.K, K_lqr, rtol=2e-4)
    assert sol.h2_bound == pytest.approx((problem.B_pi.T @ P_dare @ problem.B_pi).item(), rel=1e-5)


@pytest.fixture(scope="module")
def designs():
    """The default channels' designs, solved once for the module (z and psi share a tuning)."""
    tuning = InnerLoopTuning()
    solved = {}
    for name in ("z", "phi", "theta"):
        solved[name] = design_channel(getattr(tuning, name), tuning.period_s)
    solved["psi"] = solved["z"] if tuning.psi == tuning.z else design_channel(tuning.psi, tuning.period_s)
    return solved


@pytest.mark.parametrize("name", ["z", "phi", "theta", "psi"])
def test_inner_channel_designs_satisfy_their_lmis_and_regions(name, designs):
    """Every LMI holds at the solution (minimum eigenvalues), the poles lie in the disk and the
    half plane, the achieved H-inf norm is below the prescribed bound and the H2 norm below tr N."""
    problem, sol = designs[name]
    assert problem.rho is not None and problem.epsilon is not None and problem.varpi is not None
    check = check_design(problem, sol)
    assert check.ok, check
    assert set(check.min_eigenvalues) == {"B.19", "B.20", "B.21", "B.22", "B.23", "T > 0"}
    # strict: positive definite in the Riccati coordinates (the solver's margin is 1e-7)
    assert min(check.min_eigenvalues.values()) > 5e-8, check.min_eigenvalues
    assert np.all(check.poles.real > problem.epsilon)
    assert np.all(np.abs(check.poles) < problem.varpi)
    assert check.hinf_norm**2 <= problem.rho
    assert check.h2_norm_sq <= sol.h2_bound * (1 + 1e-6)
    # X = T is symmetric positive definite (the merge of (B.22), (B.23))
    np.testing.assert_allclose(sol.X, sol.X.T, atol=1e-9 * np.max(np.abs(sol.X)))


def test_cached_gains_are_the_designed_ones(designs):
    gains = inner_gains(InnerLoopTuning())
    assert gains.K.shape == (4, 5)
    for i, name in enumerate(("z", "phi", "theta", "psi")):
        np.testing.assert_allclose(gains.K[i], designs[name][1].K.ravel(), rtol=1e-6)


def test_hinf_bound_is_the_minimum_plus_margin():
    """minimal_hinf_bound is feasible just above and infeasible below (bisection-free check)."""
    problem = channel_problem(ChannelTuning(bandwidth=4.0), 0.012)
    rho_min = minimal_hinf_bound(problem)
    sol = solve_mixed(dataclasses.replace(problem, rho=1.05 * rho_min))
    assert check_design(dataclasses.replace(problem, rho=1.05 * rho_min), sol).ok
    with pytest.raises(LmiInfeasible):
        solve_mixed(dataclasses.replace(problem, rho=0.8 * rho_min))


def test_the_check_rejects_a_gain_outside_the_region():
    """The LQR gain of a slow design violates a tight disk: the check must say so."""
    problem = channel_problem(ChannelTuning(bandwidth=2.0, decay=8.0, hinf_factor=None), 0.012)
    K_lqr, _ = lqr_gain(problem)
    fake = MixedSolution(K=K_lqr, P=np.eye(5), X=np.eye(5), Y=-K_lqr, N=np.eye(6), solver="none", status="fake")
    check = check_design(problem, fake)
    assert not check.poles_in_region
    assert not check.ok


def test_an_empty_region_is_infeasible_and_the_design_relaxes(caplog):
    """Re(lambda) > 0.9 and |lambda| < 0.5 cannot both hold: the LMIs are infeasible, and the
    channel design falls back (logged) to H2 without the region."""
    tuning = ChannelTuning(bandwidth=4.0, epsilon=0.9, decay=-np.log(0.5) / 0.012)
    with pytest.raises(LmiInfeasible):
        solve_mixed(channel_problem(tuning, 0.012))
    with caplog.at_level(logging.WARNING):
        problem, sol = design_channel(tuning, 0.012)
    assert problem.epsilon is None and problem.varpi is None
    assert check_design(problem, sol).ok
    assert "relaxed" in caplog.text

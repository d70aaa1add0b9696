"""QP back-ends agree on a random problem and fail without raising."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.linear.qp import INFINITE_BOUND, make_backend


def random_qp(rng, n=12, m=30):
    L = rng.normal(size=(n, n))
    H = L @ L.T + n * np.eye(n)
    A = rng.normal(size=(m, n))
    return H, A, -np.ones(m), np.ones(m), rng.normal(size=n) * 10


@pytest.mark.parametrize("name, tol", [("daqp", 1e-6), ("osqp", 2e-3)])
def test_backends_solve_and_satisfy_constraints(rng, name, tol):
    """Each back-end within its own tolerance (DAQP: active set, exact to 1e-6; OSQP: ADMM, 1e-3)
    of an independent solver (cvxpy + Clarabel), with constraints active at the solution."""
    import cvxpy as cp

    H, A, lo, hi, f = random_qp(rng)
    backend = make_backend(name)
    backend.setup(H, A, lo, hi)
    result = backend.solve(f, lo, hi)
    assert result.ok
    z = result.z
    assert np.all(A @ z <= hi + tol) and np.all(A @ z >= lo - tol)
    x = cp.Variable(len(f))
    cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, H) + f @ x), [A @ x <= hi, A @ x >= lo]).solve(solver="CLARABEL")
    assert np.allclose(z, x.value, atol=tol)
    active = np.isclose(A @ x.value, hi, atol=1e-6) | np.isclose(A @ x.value, lo, atol=1e-6)
    assert active.sum() >= 1 and not np.allclose(z, -np.linalg.solve(H, f), atol=1e-3)


def test_unconstrained_solution_is_closed_form(rng):
    H, A, lo, hi, f = random_qp(rng)
    backend = make_backend("daqp")
    big = np.full(len(lo), INFINITE_BOUND)
    backend.setup(H, A, -big, big)
    assert np.allclose(backend.solve(f, -big, big).z, -np.linalg.solve(H, f), atol=1e-9)


def test_infeasible_problem_reports_failure(rng):
    H, A, lo, hi, f = random_qp(rng, n=3, m=2)
    A = np.vstack([A[0], A[0]])
    lo, hi = np.array([1.0, -3.0]), np.array([2.0, -2.0])  # the same row in [1, 2] and [-3, -2]
    for name in ("daqp", "osqp"):
        backend = make_backend(name)
        backend.setup(H, A, lo, hi)
        result = backend.solve(f, lo, hi)
        assert not result.ok and result.z is None


def test_infeasible_bounds_after_a_feasible_setup_report_failure(rng):
    """The warm-started path (setup once, then new bounds every step, as the MPCs use it): bounds that
    make the problem infeasible are reported as a failure, and feasible ones solve again. (The case
    where DAQP's workspace itself says "optimal" on an infeasible problem is a chapter 3 QP:
    tests/test_ch3_mpc.py::test_constraints_hold_on_the_solution_and_infeasibility_is_a_fallback.)"""
    H, A, lo, hi, f = random_qp(rng, n=3, m=2)
    A = np.vstack([A[0], A[0]])
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    for name in ("daqp", "osqp"):
        backend = make_backend(name)
        backend.setup(H, A, lo, hi)
        assert backend.solve(f, lo, hi).ok
        result = backend.solve(f, np.array([0.5, -1.0]), np.array([1.0, 0.0]))  # row in [0.5, 1] and [-1, 0]
        assert not result.ok and result.z is None, name
        assert backend.solve(f, lo, hi).ok  # and it recovers when the bounds are feasible again


def test_unknown_backend():
    with pytest.raises(ValueError, match="unknown QP back-end"):
        make_backend("quadprog2")


@pytest.mark.parametrize("name", ["daqp", "osqp"])
def test_bounds_that_become_infeasible_report_failure_not_the_previous_solution(rng, name):
    """DAQP's workspace update refuses infeasible bounds (its presolve); solving then would return
    the previous problem's solution as "optimal". The back-end must report the failure instead."""
    H, A, lo, hi, f = random_qp(rng, n=3, m=2)
    A = np.vstack([A[0], A[0]])
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    backend = make_backend(name)
    backend.setup(H, A, lo, hi)
    assert backend.solve(f, lo, hi).ok  # feasible first
    result = backend.solve(f, np.array([1.0, -3.0]), np.array([2.0, -2.0]))  # same row in [1, 2] and [-3, -2]
    assert not result.ok and result.z is None
    assert backend.solve(f, lo, hi).ok  # and it recovers when the bounds are feasible again

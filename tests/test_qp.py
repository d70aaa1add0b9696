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


@pytest.mark.parametrize("name", ["daqp", "osqp"])
def test_backends_solve_and_satisfy_constraints(rng, name):
    H, A, lo, hi, f = random_qp(rng)
    backend = make_backend(name)
    backend.setup(H, A, lo, hi)
    result = backend.solve(f, lo, hi)
    assert result.ok
    z = result.z
    assert np.all(A @ z <= hi + 1e-3) and np.all(A @ z >= lo - 1e-3)
    reference = make_backend("daqp")
    reference.setup(H, A, lo, hi)
    assert np.allclose(z, reference.solve(f, lo, hi).z, atol=2e-3)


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

"""The slid condensed prediction of the LTV-MPC equals a full rebuild (controllers.linear.sliding)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.linear.augmented import zoh_taylor
from controllers.linear.condensed import ConstraintSpec, condensed_constraints, condensed_cost, prediction_matrices
from controllers.linear.sliding import SlidingCondensed
from plant.linearize import zoh


def _models(rng, count, n=6, m=2):
    """Random stable-ish step models A_K = A + B K with per-step gains."""
    A = np.eye(n) + 0.1 * rng.normal(size=(count, n, n))
    B = rng.normal(size=(count, n, m))
    K = 0.05 * rng.normal(size=(count, m, n))
    return A + np.matmul(B, K), B, K


@pytest.mark.parametrize("N_c", [1, 3])
@pytest.mark.parametrize("terminal", [False, True])
def test_slide_equals_rebuild_after_many_slides(rng, N_c, terminal):
    N_p, n, m = 12, 6, 2
    Q = np.diag(rng.uniform(0.5, 2.0, n))
    R = np.diag(rng.uniform(0.5, 2.0, m))
    Q_T = Q + (np.eye(n) * 3.0 if terminal else 0.0)
    x_max = np.full(n, np.inf)
    x_max[[0, 2]] = 1.0
    spec = ConstraintSpec(-np.ones(m), np.ones(m), -x_max, x_max, slice(n - m, n))
    A_K, B, K = _models(rng, N_p + 30, n, m)
    sliding = SlidingCondensed(N_p, N_c, Q, R, Q_T, spec)
    sliding.rebuild(A_K[:N_p], B[:N_p], K[:N_p])
    for s in range(1, 31):
        sliding.slide(A_K[N_p + s - 1], B[N_p + s - 1], K[N_p + s - 1])
    window = slice(30, 30 + N_p)
    # the reference: the generic condensing with the same per-step gains
    A_open = A_K[window] - np.matmul(B[window], K[window])
    pred = prediction_matrices(A_open, B[window], N_c, K[window])
    Lambda, F = condensed_cost(pred, Q, R, Q_T)
    rows = condensed_constraints(pred, spec)
    assert np.allclose(sliding.H, pred.H, atol=1e-10) and np.allclose(sliding.P, pred.P, atol=1e-10)
    assert np.allclose(sliding.H_u, pred.H_u, atol=1e-10) and np.allclose(sliding.P_u, pred.P_u, atol=1e-10)
    assert np.allclose(sliding.Lambda, Lambda, rtol=1e-10, atol=1e-10)
    x = rng.normal(size=n)
    Px, Pux = sliding.free_response(x)
    assert np.allclose(sliding.linear_term(Px, Pux), F @ x, rtol=1e-10, atol=1e-10)
    assert np.allclose(sliding.A_rows, rows.A) and np.allclose(sliding.state_shift(Px), rows.G @ x)
    assert np.allclose(sliding.lower0, rows.lower0) and np.allclose(sliding.upper0, rows.upper0)


def test_zoh_taylor_equals_the_matrix_exponential(rng):
    """The scaled Taylor ZOH agrees with scipy's expm, also for a stiff block (|A period_s| ~ 30)."""
    A = rng.normal(size=(8, 8))
    A[0, 0] = -2500.0
    B = rng.normal(size=(8, 3))
    for period_s in (0.001, 0.012):
        (A1, B1), (A2, B2) = zoh(A, B, period_s), zoh_taylor(A, B, period_s)
        assert np.allclose(A1, A2, rtol=1e-12, atol=1e-13) and np.allclose(B1, B2, rtol=1e-12, atol=1e-13)


def test_compiled_window_recursions_equal_the_numpy_loops(rng):
    """controllers.linear.kernels: C[i] = A_K[i] C[i-1] and X[i+1] = A_K[i] X[i], compiled and in numpy."""
    from controllers.linear.kernels import Kernels

    kernels = Kernels()
    assert kernels.compiled  # a C compiler is part of this project's machine
    N, n, m = 30, 7, 3
    A_K = np.ascontiguousarray(rng.normal(size=(N, n, n)) * 0.4)
    C = np.zeros((N, n, m))
    C[4] = rng.normal(size=(n, m))
    expected = C.copy()
    for i in range(5, N):
        expected[i] = A_K[i] @ expected[i - 1]
    kernels.propagate(A_K, C, 5)
    assert np.abs(C - expected).max() <= 1e-12 * np.abs(expected).max()
    x0, X = rng.normal(size=n), np.empty((N + 1, n))
    kernels.free_response(A_K, x0, X)
    x = x0
    for i in range(N):
        x = A_K[i] @ x
        assert np.abs(X[i + 1] - x).max() <= 1e-12 * max(1.0, np.abs(x).max())

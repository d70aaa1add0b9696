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


@pytest.mark.parametrize("m", [4, 3])
def test_compiled_propagation_is_the_plain_loop_bit_for_bit(rng, m):
    """The m = 4 path (rows in pairs) and the generic one sum every entry in the same order as the
    plain loop over s: the same numbers exactly (the LTV-MPC's commands did not change)."""
    from controllers.linear.kernels import Kernels

    kernels = Kernels()
    N, n = 20, 9
    A_K = np.ascontiguousarray(rng.normal(size=(N, n, n)) * 0.4)
    C = np.zeros((N, n, m))
    C[2] = rng.normal(size=(n, m))
    expected = C.copy()
    for i in range(3, N):
        for r in range(n):
            for c in range(m):
                acc = 0.0
                for s in range(n):
                    acc += A_K[i, r, s] * expected[i - 1, s, c]
                expected[i, r, c] = acc
    kernels.propagate(A_K, C, 3)
    assert np.array_equal(C, expected)


def test_shifted_bounds_are_finite_bounds_of_the_differences(rng):
    """Kernels.shifted_bounds = finite_bounds(lower0 - s, upper0 - s), s = values[index] (+ offset on
    the first rows), bit for bit, compiled and in numpy; infinite bounds clipped, NaN kept."""
    from controllers.linear.kernels import Kernels
    from controllers.linear.qp import INFINITE_BOUND, finite_bounds

    kernels = Kernels()
    n, n_values = 40, 60
    lower0, upper0 = rng.normal(size=n) - 2.0, rng.normal(size=n) + 2.0
    lower0[[3, 7]], upper0[[5, 7]] = -np.inf, np.inf
    values = rng.normal(size=n_values) * 10.0
    values[11] = np.nan
    index = rng.integers(0, n_values, size=n)
    index[0] = 11
    offset = rng.normal(size=6)
    s = values[index]
    s[:6] += offset
    expected = finite_bounds(lower0 - s, upper0 - s)
    lo, hi = kernels.shifted_bounds(lower0, upper0, values, index, offset)
    assert np.array_equal(lo, expected[0], equal_nan=True) and np.array_equal(hi, expected[1], equal_nan=True)
    assert lo[3] == -INFINITE_BOUND and hi[7] == INFINITE_BOUND and np.isnan(lo[0])
    lo, hi = kernels.shifted_bounds(lower0, upper0, values[:n])
    assert np.array_equal(lo, finite_bounds(lower0 - values[:n], upper0 - values[:n])[0], equal_nan=True)
    kernels._lib = None  # the numpy fallback
    lo, hi = kernels.shifted_bounds(lower0, upper0, values, index, offset)
    assert np.array_equal(lo, expected[0], equal_nan=True) and np.array_equal(hi, expected[1], equal_nan=True)


def test_a_held_H_is_never_overwritten_by_the_slides(rng):
    """A caller holding the H of a step (the MPCs' lazy predicted states) still reads that step's H
    after any number of slides; the window's own H is the rebuilt one's all the same."""
    N_p, N_c, n, m = 10, 3, 5, 2
    Q, R = np.eye(n), np.eye(m)
    spec = ConstraintSpec(-np.ones(m), np.ones(m), np.full(n, -np.inf), np.full(n, np.inf), slice(n - m, n))
    A_K, B, K = _models(rng, N_p + 6, n, m)
    sliding = SlidingCondensed(N_p, N_c, Q, R, Q, spec)
    sliding.rebuild(A_K[:N_p], B[:N_p], K[:N_p])
    sliding.slide(A_K[N_p], B[N_p], K[N_p])
    held, copy = sliding.H, sliding.H.copy()
    for s in range(1, 6):
        sliding.slide(A_K[N_p + s], B[N_p + s], K[N_p + s])
    assert np.array_equal(held, copy) and sliding.H is not held
    fresh = SlidingCondensed(N_p, N_c, Q, R, Q, spec)
    fresh.rebuild(A_K[6 : 6 + N_p], B[6 : 6 + N_p], K[6 : 6 + N_p])
    assert np.allclose(sliding.H, fresh.H, rtol=1e-10, atol=1e-12)

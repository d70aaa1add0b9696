"""Tube tightening (4.43), (4.46), (4.47), (4.51): row-wise support formulas against brute-force
vertex enumeration of the Minkowski sums, for small n and N, time-varying A_K."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.sets import Box, HPolytope, Zonotope, reachable_sets, tightened_bounds, tightened_terminal


def brute_force_reachable_points(A_sequence, W: Box) -> list[np.ndarray]:
    """Point sets whose convex hulls are R_0 … R_N: every sum of vertices, no hull pruning.

    R_{i+1} = A_i R_i ⊕ W has the vertices of A_i R_i + the vertices of W among these sums."""
    points = [np.zeros((1, W.dim))]
    corners = W.vertices()
    for A in A_sequence:
        mapped = points[-1] @ A.T
        points.append((mapped[:, None, :] + corners[None, :, :]).reshape(-1, W.dim))
    return points


def random_problem(n: int, m: int, N: int, rng: np.random.Generator):
    A_K = [0.8 * np.linalg.qr(rng.standard_normal((n, n)))[0] + 0.1 * rng.standard_normal((n, n)) for _ in range(N)]
    K = [rng.standard_normal((m, n)) for _ in range(N)]
    W = Box(-rng.uniform(0.05, 0.2, n), rng.uniform(0.02, 0.2, n))  # not centred: c_W ≠ 0
    E = Box(-rng.uniform(2, 3, n), rng.uniform(2, 3, n))
    V = Box(-rng.uniform(2, 3, m), rng.uniform(2, 3, m))
    return A_K, K, W, E, V


@pytest.mark.parametrize("n, m, N", [(2, 1, 5), (3, 2, 4), (2, 2, 1)])
def test_tightened_bounds_equal_vertex_enumeration(n, m, N, rng):
    A_K, K, W, E, V = random_problem(n, m, N, rng)
    tightened = tightened_bounds(A_K, K, W, E, V)
    points = brute_force_reachable_points(A_K, W)
    assert tightened.state_upper.shape == (N, n) and tightened.input_upper.shape == (N, m)
    for i in range(1, N + 1):  # (4.46): Ē_i = E ⊖ R_i
        P = points[i]
        np.testing.assert_allclose(tightened.state_upper[i - 1], E.upper - P.max(axis=0), atol=1e-12, rtol=0)
        np.testing.assert_allclose(tightened.state_lower[i - 1], E.lower - P.min(axis=0), atol=1e-12, rtol=0)
    for i in range(N):  # (4.47): V̄_i = V ⊖ K_i R_i, V̄_0 = V
        KP = points[i] @ K[i].T
        np.testing.assert_allclose(tightened.input_upper[i], V.upper - KP.max(axis=0), atol=1e-12, rtol=0)
        np.testing.assert_allclose(tightened.input_lower[i], V.lower - KP.min(axis=0), atol=1e-12, rtol=0)
    assert tightened.feasible


def test_reachable_set_at_the_horizon_matches_recursion_and_vertices(rng):
    A_K, K, W, E, V = random_problem(3, 1, 4, rng)
    R_N = tightened_bounds(A_K, K, W, E, V).R_N
    R = reachable_sets(A_K, W)
    assert len(R) == 5 and R[0].n_generators == 0
    D = rng.standard_normal((50, 3))
    brute = brute_force_reachable_points(A_K, W)[-1]
    np.testing.assert_allclose(R_N.support(D), (brute @ D.T).max(axis=0), atol=1e-12, rtol=0)
    np.testing.assert_allclose(R[-1].support(D), R_N.support(D), atol=1e-12, rtol=0)


def test_a_single_gain_is_used_at_every_step(rng):
    A_K, K, W, E, V = random_problem(3, 2, 4, rng)
    one = tightened_bounds(A_K, K[0], W, E, V)
    many = tightened_bounds(A_K, [K[0]] * 4, W, E, V)
    np.testing.assert_array_equal(one.input_upper, many.input_upper)
    np.testing.assert_array_equal(one.input_lower, many.input_lower)


def test_time_varying_closed_loops_are_not_treated_as_one(rng):
    A_K, K, W, E, V = random_problem(2, 1, 4, rng)
    varying = tightened_bounds(A_K, K, W, E, V)
    frozen = tightened_bounds([A_K[0]] * 4, K, W, E, V)
    assert not np.allclose(varying.state_upper[2:], frozen.state_upper[2:])


def test_tightened_terminal_set_is_the_pontryagin_difference(rng):
    """Ω ⊖ R_N against the vertex algorithm ⋂_v (Ω - v) over the vertices of R_N (2-D)."""
    A_K, K, W, E, V = random_problem(2, 1, 3, rng)
    R_N = tightened_bounds(A_K, K, W, E, V).R_N
    Omega = HPolytope(np.array([[1.0, 0.5], [-1.0, 0.2], [0.1, -1.0], [0.3, 1.0], [-0.4, -1.0]]), np.full(5, 2.0))
    nominal = tightened_terminal(Omega, R_N)
    assert nominal.n_rows == Omega.n_rows
    np.testing.assert_array_equal(nominal.H, Omega.H)
    V_R = brute_force_reachable_points(A_K, W)[-1]
    reference = HPolytope(np.vstack([Omega.H] * len(V_R)), np.concatenate([Omega.b - Omega.H @ v for v in V_R]))
    assert nominal.equals(reference, tol=1e-10)
    assert nominal.equals(Omega.minus(R_N.as_polytope()), tol=1e-8)


def test_too_large_disturbance_makes_the_tightening_infeasible(rng):
    A_K, K, _, E, V = random_problem(2, 1, 5, rng)
    tightened = tightened_bounds(A_K, K, Box.symmetric([2.0, 2.0]), E, V)
    assert not tightened.feasible
    assert np.any(tightened.state_lower > tightened.state_upper)


def test_bad_shapes_are_rejected(rng):
    A_K, K, W, E, V = random_problem(2, 1, 3, rng)
    with pytest.raises(ValueError):
        tightened_bounds(A_K, K[:2], W, E, V)
    with pytest.raises(ValueError):
        tightened_bounds([np.ones((2, 3))] * 3, K, W, E, V)
    with pytest.raises(ValueError):
        tightened_bounds(A_K, K, Box.symmetric([1.0, 1.0, 1.0]), E, V)
    with pytest.raises(ValueError):
        tightened_bounds(A_K, [np.ones((2, 2))] * 3, W, E, V)


def test_zonotope_reachable_sets_hold_sampled_disturbed_trajectories(rng):
    """Monte-Carlo: the error e_{i+1} = A_K,i e_i + w_i from e_0 = 0 stays in R_{i+1}."""
    A_K, K, W, E, V = random_problem(3, 1, 5, rng)
    tightened = tightened_bounds(A_K, K, W, E, V)
    R = reachable_sets(A_K, W)
    e = np.zeros((2000, 3))
    for i, A in enumerate(A_K):
        w = W.sample(2000, rng)
        w[:40] = np.where(rng.random((40, 3)) < 0.5, W.lower, W.upper)  # corners: points on R's boundary
        e = e @ A.T + w
        box = R[i + 1].interval_hull()
        assert np.all(box.contains(e, tol=1e-12))
        assert np.all(R[i + 1].contains(e[:40], tol=1e-9))  # in the zonotope itself, not only its box
        np.testing.assert_allclose(box.upper, E.upper - tightened.state_upper[i], atol=1e-12)
    assert isinstance(tightened.R_N, Zonotope)

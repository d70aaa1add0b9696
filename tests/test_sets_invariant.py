"""Invariant sets: known answers, invariance and maximality by sampling, and agreement with the
naive (unpruned) Gilbert-Tan / Kolmanovsky-Gilbert stacks."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from support.closed_loops import mechanical_closed_loop, random_closed_loop

from controllers.sets import (
    Box,
    HPolytope,
    maximal_positively_invariant,
    maximal_robust_positively_invariant,
    maximal_robust_positively_invariant_polytopic,
    minimal_rpi_outer,
    polytopic_rpi_by_mismatch_bound,
)
from controllers.sets.invariant import closed_loop_constraints


def rotation(theta: float) -> np.ndarray:
    return np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


def assert_invariant_at_every_vertex(O: HPolytope, x: np.ndarray, A_vertices, w_vertices) -> None:
    """A x + w stays in O for the sample points x of O, every vertex A of the model and every w given."""
    for A in A_vertices:
        for w in w_vertices:
            assert np.all(O.contains(x @ A.T + w, tol=1e-7))


def naive_stack(A_list, X: HPolytope, W, depth: int) -> HPolytope:
    """{x : H A_{i_j}⋯A_{i_1} x ≤ b - Σ h_W(…) for every vertex sequence of length ≤ depth}."""
    rows, rhs = [X.H], [X.b]
    frontier = [(X.H, X.b)]
    for _ in range(depth):
        nxt = []
        for H, b in frontier:
            margin = b if W is None else b - W.support_rows(H)
            for A in A_list:
                nxt.append((H @ A, margin))
        frontier = nxt
        rows += [H for H, _ in nxt]
        rhs += [b for _, b in nxt]
    return HPolytope(np.vstack(rows), np.concatenate(rhs))


def leaves_within(A: np.ndarray, X: HPolytope, x: np.ndarray, steps: int) -> np.ndarray:
    """For each point, whether x, A x, …, A^steps x leaves X at some step."""
    left = np.zeros(x.shape[0], dtype=bool)
    for _ in range(steps + 1):
        left |= ~X.contains(x, tol=1e-9)
        x = x @ A.T
    return left


# ---------------------------------------------------------------------- MPI (3.27)
def test_a_contraction_in_a_box_leaves_the_box_invariant():
    X = HPolytope.from_box([-1.0, -1.0], [1.0, 1.0])
    result = maximal_positively_invariant(np.diag([0.5, 0.5]), X)
    assert result.converged and result.iterations == 1
    assert result.polytope.equals(X, tol=1e-12)
    assert result.n_rows == 4


def test_rotation_contraction_mpi_is_invariant_and_maximal(rng):
    A = 0.9 * rotation(0.7)
    X = HPolytope.from_box([-1.0, -2.0], [1.0, 2.0])
    result = maximal_positively_invariant(A, X)
    O = result.polytope
    assert result.converged and result.iterations > 2 and O.n_rows > 4
    assert O.is_subset(X)
    x = O.sample(2000, rng)
    assert np.all(O.contains(x @ A.T, tol=1e-7))  # invariance
    outside = Box([-1.0, -2.0], [1.0, 2.0]).sample(4000, rng)
    outside = outside[~O.contains(outside, tol=1e-7)]
    assert outside.shape[0] > 100
    assert np.all(leaves_within(A, X, outside, result.iterations))  # maximality
    assert O.equals(naive_stack([A], X, None, result.iterations + 5), tol=1e-7)


def test_8_state_lqr_closed_loop_mpi_by_sampling_and_naive_stack(rng):
    plant = mechanical_closed_loop(8, 2, np.random.default_rng(11), period_s=0.2)
    E, V = Box.symmetric(np.ones(8)), Box.symmetric(np.full(2, 0.3))
    X = closed_loop_constraints(E, V, plant.K)
    result = maximal_positively_invariant(plant.A_K, X)
    O = result.polytope
    assert result.converged and result.iterations >= 3
    x = O.sample(500, rng, steps=100)
    assert np.all(O.contains(x @ plant.A_K.T, tol=1e-7))
    assert np.all(V.contains(x @ plant.K.T, tol=1e-7)) and np.all(E.contains(x, tol=1e-7))
    naive = naive_stack([plant.A_K], X, None, result.iterations + 3)
    assert O.equals(naive, tol=1e-6)
    outside = X.sample(2000, rng, steps=100)
    outside = outside[~O.contains(outside, tol=1e-6)]
    assert outside.shape[0] > 50
    assert np.all(leaves_within(plant.A_K, X, outside, result.iterations))


def test_backends_compute_the_same_mpi():
    A = 0.9 * rotation(0.7)
    X = HPolytope.from_box([-1.0, -2.0], [1.0, 2.0])
    warm = maximal_positively_invariant(A, X).polytope
    cold = maximal_positively_invariant(A, X, backend="scipy").polytope
    assert warm.equals(cold, tol=1e-8)


def test_marginally_stable_loop_is_not_finitely_determined():
    """A pure rotation by an irrational angle has the inscribed disc as MPI set: never reached."""
    result = maximal_positively_invariant(rotation(1.0), HPolytope.from_box([-1.0, -1.0], [1.0, 1.0]), max_iter=15)
    assert result.status == "max_iter" and not result.converged
    assert result.iterations == 15


def test_empty_constraint_set_is_reported_at_once():
    X = HPolytope(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), np.array([-1.0, 0.0, 1.0, 1.0]))
    result = maximal_positively_invariant(np.eye(2) * 0.5, X)
    assert result.status == "empty" and result.is_empty and result.iterations == 0
    assert result.polytope.is_empty()


def test_closed_loop_constraints_are_E_and_the_input_preimages():
    K = np.array([[1.0, 2.0]])
    X = closed_loop_constraints(Box.symmetric([1.0, 1.0]), Box.symmetric([0.5]), [K, 2 * K])
    assert X.n_rows == 8
    assert X.contains(np.array([0.05, 0.05])) and not X.contains(np.array([0.0, 0.2]))
    with pytest.raises(ValueError):
        closed_loop_constraints(Box.symmetric([1.0, 1.0]), Box.symmetric([0.5]), np.ones((2, 2)))


# ---------------------------------------------------------------------- robust MPI (4.50)
def test_robust_mpi_is_invariant_for_every_disturbance_vertex_and_equals_kolmanovsky_gilbert(rng):
    A = 0.9 * rotation(0.7)
    X = HPolytope.from_box([-1.0, -2.0], [1.0, 2.0])
    W = Box.symmetric([0.05, 0.1])
    result = maximal_robust_positively_invariant(A, X, W)
    O = result.polytope
    assert result.converged
    nominal = maximal_positively_invariant(A, X).polytope
    assert O.is_subset(nominal) and not nominal.is_subset(O)
    x = O.sample(1000, rng)
    for w in W.vertices():
        assert np.all(O.contains(x @ A.T + w, tol=1e-7))
    assert O.equals(naive_stack([A], X, W, result.iterations + 5), tol=1e-7)


def test_robust_mpi_with_a_zonotope_disturbance(rng):
    A = 0.8 * rotation(0.3)
    X = HPolytope.from_box([-1.0, -1.0], [1.0, 1.0])
    from controllers.sets import Zonotope

    W = Zonotope(np.zeros(2), np.array([[0.05, 0.02], [0.0, 0.04]]))
    O = maximal_robust_positively_invariant(A, X, W).polytope
    x = O.sample(500, rng)
    for s in itertools.product((-1.0, 1.0), repeat=2):
        assert np.all(O.contains(x @ A.T + W.generators @ np.array(s), tol=1e-7))


def test_too_large_disturbance_gives_an_empty_set_not_a_loop():
    result = maximal_robust_positively_invariant(
        0.9 * rotation(0.7), HPolytope.from_box([-1.0, -1.0], [1.0, 1.0]), Box.symmetric([0.5, 0.5]), max_iter=1000
    )
    assert result.status == "empty" and result.iterations < 20
    assert result.polytope.is_empty()


# ---------------------------------------------------------------------- polytopic robust MPI
def test_polytopic_rpi_is_invariant_for_every_vertex_and_their_convex_hull(rng):
    A_vertices = [0.85 * rotation(0.5), 0.9 * rotation(0.8)]
    X = HPolytope.from_box([-1.0, -2.0], [1.0, 2.0])
    W = Box.symmetric([0.03, 0.03])
    result = maximal_robust_positively_invariant_polytopic(A_vertices, X, W)
    O = result.polytope
    assert result.converged
    x = O.sample(1000, rng)
    assert_invariant_at_every_vertex(O, x, A_vertices, W.vertices())
    iota = rng.random(1000)[:, None, None]
    A_mix = iota * A_vertices[0] + (1 - iota) * A_vertices[1]
    w = W.sample(1000, rng)
    assert np.all(O.contains(np.einsum("kij,kj->ki", A_mix, x) + w, tol=1e-7))
    # maximal: it equals the intersection over every vertex sequence
    assert O.equals(naive_stack(A_vertices, X, W, result.iterations + 2), tol=1e-7)
    single = maximal_robust_positively_invariant(A_vertices[0], X, W).polytope
    assert O.is_subset(single) and not single.is_subset(O)


def test_polytopic_rpi_four_vertices_six_states(rng):
    base = random_closed_loop(6, 2, np.random.default_rng(4), open_loop_radius=1.0)
    A_vertices = [
        base.A_K * s + 0.02 * np.random.default_rng(i).uniform(-1, 1, (6, 6))
        for i, s in enumerate([0.95, 1.0, 1.02, 0.98])
    ]
    X = closed_loop_constraints(Box.symmetric(np.ones(6)), Box.symmetric(np.ones(2)), base.K)
    W = Box.symmetric(np.full(6, 0.01))
    result = maximal_robust_positively_invariant_polytopic(A_vertices, X, W)
    assert result.converged
    O = result.polytope
    x = O.sample(500, rng, steps=150)
    assert_invariant_at_every_vertex(O, x, A_vertices, W.vertices()[::7])


def test_mismatch_bound_rpi_is_sound_and_inside_the_maximal_one(rng):
    A_vertices = [0.85 * rotation(0.5), 0.87 * rotation(0.55)]
    X = HPolytope.from_box([-1.0, -2.0], [1.0, 2.0])
    W = Box.symmetric([0.03, 0.03])
    result = polytopic_rpi_by_mismatch_bound(A_vertices, X, W)
    O = result.polytope
    assert result.converged
    x = O.sample(1000, rng)
    assert_invariant_at_every_vertex(O, x, A_vertices, W.vertices())
    maximal = maximal_robust_positively_invariant_polytopic(A_vertices, X, W).polytope
    assert O.is_subset(maximal) and not maximal.is_subset(O)  # sound but conservative
    far_apart = polytopic_rpi_by_mismatch_bound([0.5 * np.eye(2), 0.95 * rotation(1.5)], X, W)
    assert far_apart.is_empty  # the mismatch box swallows X: reported, not looped on


# ---------------------------------------------------------------------- minimal RPI
def test_minimal_rpi_of_a_diagonal_contraction_is_the_geometric_series():
    """x+ = x/2 + w, |w| ≤ 1: F_∞ = {|x| ≤ 2} exactly."""
    result = minimal_rpi_outer(np.diag([0.5, 0.5]), Box.symmetric([1.0, 1.0]), eps=1e-4)
    hull = result.zonotope.interval_hull()
    assert np.all(hull.upper >= 2.0 - 1e-12) and np.all(hull.upper <= 2.0 + 1e-4)
    assert np.all(hull.lower <= -2.0 + 1e-12) and np.all(hull.lower >= -2.0 - 1e-4)


def test_minimal_rpi_outer_bound_is_rpi_and_eps_close(rng):
    A = 0.8 * rotation(0.9)
    W = Box([-0.1, -0.05], [0.1, 0.08])
    eps = 1e-3
    result = minimal_rpi_outer(A, W, eps=eps)
    F = result.zonotope
    D = rng.standard_normal((200, 2))
    # F_k for large k approximates F_∞ from inside
    F_k = W.as_zonotope()
    for _ in range(200):
        F_k = F_k.linear_map(A).minkowski_sum(W)
    assert np.all(F.support(D) >= F_k.support(D) - 1e-12)
    assert np.all(F.support(D) <= F_k.support(D) + eps * np.abs(D).sum(axis=1) + 1e-9)
    # robust positive invariance: A x + w ∈ F for points of F and vertices of W
    xi = rng.uniform(-1, 1, (40, F.n_generators))
    xi[:8] = np.sign(xi[:8])  # include vertices of F
    x = F.center + xi @ F.generators.T
    for w in W.vertices():
        assert np.all(F.contains(x @ A.T + w, tol=1e-9))
    with pytest.raises(ValueError):
        minimal_rpi_outer(rotation(0.3), W)

"""Boxes, zonotopes and H-polytopes: closed forms against LPs, set operations against vertex
enumeration in 2-D/3-D, redundancy removal against known redundant rows."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from controllers.sets import Box, EmptySetError, HPolytope, UnboundedSetError, Zonotope
from controllers.sets._lp import HalfspaceLP, highspy_available


def random_polytope(n: int, k: int, rng: np.random.Generator) -> HPolytope:
    """Convex hull of k random points in R^n, as an H-polytope (from scipy's Qhull facets)."""
    hull = ConvexHull(rng.standard_normal((k, n)))
    return HPolytope(hull.equations[:, :-1], -hull.equations[:, -1])


def zonotope_vertices(Z: Zonotope) -> np.ndarray:
    """All 2^p sums c ± g_1 ± … ± g_p (a superset of the vertices), by brute force."""
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=Z.n_generators)))
    return Z.center + signs @ Z.generators.T


def unit_directions(k: int, n: int, rng: np.random.Generator) -> np.ndarray:
    D = rng.standard_normal((k, n))
    return D / np.linalg.norm(D, axis=1, keepdims=True)


# ---------------------------------------------------------------------- LP engine
@pytest.mark.skipif(not highspy_available(), reason="highspy not installed")
def test_lp_backends_agree_on_optimal_unbounded_and_infeasible(rng):
    P = random_polytope(4, 30, rng)
    D = unit_directions(20, 4, rng)
    warm, cold = HalfspaceLP(P.H, P.b, "highspy"), HalfspaceLP(P.H, P.b, "scipy")
    for d in D:
        a, b = warm.maximize(d), cold.maximize(d)
        assert a.status == b.status == "optimal"
        assert a.value == pytest.approx(b.value, abs=1e-9)
        assert np.all(P.H @ a.x <= P.b + 1e-8)
    halfplane = HalfspaceLP(np.array([[1.0, 0.0]]), np.array([1.0]), "highspy")
    assert halfplane.maximize(np.array([0.0, 1.0])).status == "unbounded"
    empty = HalfspaceLP(np.array([[1.0], [-1.0]]), np.array([-1.0, -1.0]), "highspy")
    assert empty.maximize(np.array([1.0])).status == "infeasible"


def test_lp_rows_can_be_relaxed_restored_and_added():
    lp = HalfspaceLP(np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]), np.ones(4))
    c = np.array([1.0, 1.0])
    assert lp.maximize(c).value == pytest.approx(2.0)
    lp.set_row_upper(0, np.inf)
    assert lp.maximize(c).status == "unbounded"
    lp.set_row_upper(0, 1.0)
    lp.add_rows(np.array([[1.0, 1.0]]), np.array([0.5]))
    assert lp.maximize(c).value == pytest.approx(0.5)


# ---------------------------------------------------------------------- support functions
@pytest.mark.parametrize("n", [2, 3])
def test_box_support_closed_form_equals_lp(n, rng):
    box = Box(rng.uniform(-2, 0, n), rng.uniform(0.1, 3, n))
    D = unit_directions(25, n, rng)
    np.testing.assert_allclose(box.support(D), box.as_polytope().support(D), atol=1e-9)
    np.testing.assert_allclose(box.support(D), (box.vertices() @ D.T).max(axis=0), atol=1e-12)


@pytest.mark.parametrize("n, p", [(2, 5), (3, 6)])
def test_zonotope_support_closed_form_equals_lp_and_vertices(n, p, rng):
    Z = Zonotope(rng.standard_normal(n), rng.standard_normal((n, p)))
    D = unit_directions(25, n, rng)
    closed = Z.support(D)
    np.testing.assert_allclose(closed, (zonotope_vertices(Z) @ D.T).max(axis=0), atol=1e-12)
    np.testing.assert_allclose(closed, Z.as_polytope().support(D), atol=1e-8)


def test_support_of_scalar_direction_is_a_float_and_shapes_are_checked(rng):
    Z = Zonotope(np.zeros(2), np.eye(2))
    assert isinstance(Z.support(np.array([1.0, 0.0])), float)
    with pytest.raises(ValueError):
        Z.support_rows(np.ones((3, 3)))
    with pytest.raises(ValueError):
        Box([0.0, 1.0], [1.0])
    with pytest.raises(ValueError):
        Box([1.0], [0.0])
    with pytest.raises(ValueError):
        HPolytope(np.ones((2, 2)), np.ones(3))
    with pytest.raises(ValueError):
        HPolytope(np.array([[np.inf, 0.0]]), np.ones(1))


def test_polytope_support_is_inf_when_unbounded_and_minus_inf_when_empty():
    halfplane = HPolytope(np.array([[1.0, 0.0]]), np.array([1.0]))
    assert halfplane.support(np.array([1.0, 0.0])) == pytest.approx(1.0)
    assert halfplane.support(np.array([0.0, 1.0])) == np.inf
    empty = HPolytope(np.array([[1.0], [-1.0]]), np.array([-1.0, -1.0]))
    assert empty.is_empty()
    assert np.all(empty.support(np.array([[1.0], [-1.0]])) == -np.inf)
    with pytest.raises(UnboundedSetError):
        halfplane.bounding_box()
    with pytest.raises(EmptySetError):
        empty.chebyshev_ball()


# ---------------------------------------------------------------------- zonotope operations
def test_zonotope_linear_map_and_minkowski_sum_act_on_support(rng):
    Z1 = Zonotope(rng.standard_normal(3), rng.standard_normal((3, 4)))
    Z2 = Box(-np.ones(3), 2 * np.ones(3))
    A = rng.standard_normal((2, 3))
    D3, D2 = unit_directions(20, 3, rng), unit_directions(20, 2, rng)
    np.testing.assert_allclose(Z1.minkowski_sum(Z2).support(D3), Z1.support(D3) + Z2.support(D3), atol=1e-12)
    np.testing.assert_allclose(Z1.linear_map(A).support(D2), Z1.support(D2 @ A), atol=1e-12)
    np.testing.assert_allclose(Z2.linear_image(A).support(D2), Z2.support(D2 @ A), atol=1e-12)


def test_interval_hull_is_the_lp_bounding_box(rng):
    Z = Zonotope(rng.standard_normal(3), rng.standard_normal((3, 5)))
    hull, box = Z.interval_hull(), Z.as_polytope().bounding_box()
    np.testing.assert_allclose(hull.lower, box.lower, atol=1e-8)
    np.testing.assert_allclose(hull.upper, box.upper, atol=1e-8)


def test_reduce_order_is_a_sound_over_approximation(rng):
    Z = Zonotope(rng.standard_normal(4), rng.standard_normal((4, 30)))
    reduced = Z.reduce_order(8)
    assert reduced.n_generators <= 8
    D = unit_directions(500, 4, rng)
    assert np.all(reduced.support(D) >= Z.support(D) - 1e-12)
    assert np.any(reduced.support(D) > Z.support(D) + 1e-3)  # it did reduce something
    assert Z.reduce_order(40).n_generators == 30
    with pytest.raises(ValueError):
        Z.reduce_order(3)


def test_zonotope_point_membership(rng):
    Z = Zonotope(np.array([1.0, -1.0]), rng.standard_normal((2, 3)))
    vertices = zonotope_vertices(Z)
    assert Z.contains(Z.center)
    assert np.all(Z.contains(vertices))
    d = unit_directions(1, 2, rng)[0]
    outside = Z.center + (Z.support(d) - d @ Z.center + 1e-3) * d
    assert not Z.contains(outside)
    flat = Zonotope(np.zeros(2), np.array([[1.0], [0.0]]))
    assert flat.contains(np.array([0.5, 0.0])) and not flat.contains(np.array([0.5, 0.1]))
    with pytest.raises(ValueError):
        flat.as_polytope()


# ---------------------------------------------------------------------- polytope queries
def test_membership_is_vectorised():
    P = HPolytope.from_box([-1.0, -1.0], [1.0, 1.0])
    points = np.array([[0.0, 0.0], [1.0, 1.0], [1.1, 0.0]])
    np.testing.assert_array_equal(P.contains(points), [True, True, False])
    assert P.contains(np.zeros(2)) is True
    with pytest.raises(ValueError):
        P.contains(np.zeros(3))


def test_chebyshev_ball_of_a_box_and_of_the_3_4_5_triangle():
    center, radius = HPolytope.from_box([0.0, 0.0], [2.0, 4.0]).chebyshev_ball()
    assert radius == pytest.approx(1.0)
    assert center[0] == pytest.approx(1.0) and 1.0 - 1e-9 <= center[1] <= 3.0 + 1e-9
    # triangle (0,0), (3,0), (0,4): inradius (3 + 4 - 5) / 2 = 1 at (1, 1)
    triangle = HPolytope(np.array([[-1.0, 0.0], [0.0, -1.0], [4.0, 3.0]]), np.array([0.0, 0.0, 12.0]))
    center, radius = triangle.chebyshev_ball()
    assert radius == pytest.approx(1.0)
    np.testing.assert_allclose(center, [1.0, 1.0], atol=1e-8)


def test_emptiness():
    assert not HPolytope.from_box([0.0], [1.0]).is_empty()
    assert (
        HPolytope.from_box([0.0, 0.0], [1.0, 1.0])
        .intersect(HPolytope(np.array([[1.0, 1.0]]), np.array([-0.5])))
        .is_empty()
    )
    assert HPolytope.empty(3).is_empty()
    assert HPolytope.empty(2).remove_redundancy().is_empty()


def test_linear_preimage_and_affine_map_agree_with_point_maps(rng):
    P = random_polytope(3, 20, rng)
    A = rng.standard_normal((3, 3))
    t = rng.standard_normal(3)
    x = 2 * rng.standard_normal((500, 3))
    np.testing.assert_array_equal(P.linear_preimage(A).contains(x), P.contains(x @ A.T))
    image = P.affine_map(A, t)
    np.testing.assert_array_equal(image.contains(x @ A.T + t, tol=1e-9), P.contains(x, tol=1e-9))
    with pytest.raises(ValueError):
        P.affine_map(np.zeros((3, 3)))


def test_bounding_box_subset_and_equality():
    P = HPolytope(np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]), np.array([1.0, 0.0, 0.0]))
    box = P.bounding_box()
    np.testing.assert_allclose(box.lower, [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(box.upper, [1.0, 1.0], atol=1e-9)
    assert P.is_subset(box.as_polytope())
    assert not box.as_polytope().is_subset(P)
    assert not P.equals(box.as_polytope())
    assert P.equals(HPolytope(2 * P.H, 2 * P.b))


def test_vertices_in_2d_and_3d():
    square = HPolytope.from_box([-1.0, -2.0], [1.0, 2.0])
    v = square.vertices()
    assert v.shape == (4, 2)
    assert {tuple(p) for p in np.round(v, 9)} == {(-1, -2), (1, -2), (1, 2), (-1, 2)}
    assert HPolytope.from_box(np.zeros(3), np.ones(3)).vertices().shape == (8, 3)
    with pytest.raises(ValueError):
        HPolytope.from_box(np.zeros(4), np.ones(4)).vertices()


def test_hit_and_run_samples_are_inside_and_spread_uniformly(rng):
    box = HPolytope.from_box([0.0, 0.0], [1.0, 2.0])
    x = box.sample(4000, rng)
    assert np.all(box.contains(x, tol=1e-9))
    np.testing.assert_allclose(x.mean(axis=0), [0.5, 1.0], atol=0.04)
    np.testing.assert_allclose(x.var(axis=0), [1 / 12, 4 / 12], rtol=0.1)  # uniform variances
    with pytest.raises(UnboundedSetError):
        HPolytope(np.array([[1.0, 0.0]]), np.array([1.0])).sample(3, rng)


# ---------------------------------------------------------------------- Pontryagin difference
def test_box_minus_box_is_the_analytic_box():
    P = HPolytope.from_box([-2.0, -1.0], [3.0, 1.0])
    S = Box([-0.5, -0.3], [0.2, 0.3])
    expected = HPolytope.from_box([-1.5, -0.7], [2.8, 0.7])
    assert P.minus(S).equals(expected, tol=1e-12)
    assert P.minus(S.as_polytope()).equals(expected, tol=1e-8)  # LP support of an H-polytope
    assert P.minus(S.as_zonotope()).equals(expected, tol=1e-12)


def test_polytope_minus_zonotope_equals_vertex_enumeration_in_2d(rng):
    """P ⊖ Z = ⋂_{v ∈ vert(Z)} (P - v): the classic vertex algorithm as the reference."""
    P = random_polytope(2, 12, rng).affine_map(3.0 * np.eye(2))
    Z = Zonotope(np.array([0.1, -0.2]), 0.3 * rng.standard_normal((2, 3)))
    difference = P.minus(Z)
    V = zonotope_vertices(Z)
    reference = HPolytope(np.vstack([P.H] * len(V)), np.concatenate([P.b - P.H @ v for v in V]))
    assert difference.equals(reference, tol=1e-9)
    ours = difference.vertices()
    theirs = reference.remove_redundancy().vertices()
    assert len(ours) == len(theirs)
    distances = np.linalg.norm(ours[:, None, :] - theirs[None, :, :], axis=2)
    assert distances.min(axis=1).max() < 1e-8
    # Definition 2.11 by sampling: x ∈ P ⊖ Z  ⇔  x + v ∈ P for every vertex v of Z
    x = P.sample(1000, rng)
    inside = difference.contains(x)
    shifted_inside = np.all([P.contains(x + v) for v in V], axis=0)
    np.testing.assert_array_equal(inside, shifted_inside)
    assert inside.any() and not inside.all()


# ---------------------------------------------------------------------- redundancy removal
def test_redundancy_removal_drops_known_rows_and_keeps_the_set():
    H_box = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    b_box = np.ones(4)
    redundant_H = np.array(
        [
            [2.0, 0.0],  # x ≤ 1 again, scaled
            [1.0, 0.0],  # x ≤ 3: parallel and looser
            [1.0, 1.0],  # x + y ≤ 2: touches the corner only
            [1.0, -1.0],  # x - y ≤ 5: inactive
            [0.0, 0.0],  # 0 ≤ 1
        ]
    )
    redundant_b = np.array([2.0, 3.0, 2.0, 5.0, 1.0])
    P = HPolytope(
        np.vstack([redundant_H[:2], H_box, redundant_H[2:]]), np.concatenate([redundant_b[:2], b_box, redundant_b[2:]])
    )
    reduced = P.remove_redundancy()
    assert reduced.n_rows == 4
    assert reduced.equals(HPolytope(H_box, b_box), tol=1e-12)
    assert {tuple(r) for r in np.round(reduced.H, 12) + 0.0} == {tuple(r) for r in H_box + 0.0}


@pytest.mark.parametrize("n", [3, 6])
def test_redundancy_removal_removes_all_nonnegative_combinations(n, rng):
    """Rows λᵀH x ≤ λᵀb + s (λ ≥ 0, s ≥ 0) are redundant by construction; every row of a
    Qhull facet list is irredundant. The reduction must return exactly the facets."""
    P = random_polytope(n, 4 * n, rng)
    lam = rng.exponential(size=(2 * P.n_rows, P.n_rows)) * (rng.random((2 * P.n_rows, P.n_rows)) < 0.3)
    lam[lam.sum(axis=1) == 0, 0] = 1.0
    extra_H, extra_b = lam @ P.H, lam @ P.b + rng.uniform(0, 0.1, lam.shape[0])
    order = rng.permutation(P.n_rows + lam.shape[0])
    stacked = HPolytope(np.vstack([P.H, extra_H])[order], np.concatenate([P.b, extra_b])[order])
    reduced = stacked.remove_redundancy()
    assert reduced.equals(P, tol=1e-8)
    unit = P.H / np.linalg.norm(P.H, axis=1, keepdims=True)
    match = np.abs(reduced.H @ unit.T - 1.0) < 1e-9
    assert reduced.n_rows == len(np.unique(np.round(unit, 9), axis=0))
    assert np.all(match.any(axis=1))


def test_redundancy_removal_with_the_scipy_backend_matches(rng):
    P = random_polytope(3, 15, rng)
    extra = HPolytope(P.H[:5] * 0.5 + P.H[5:10] * 0.5, 0.5 * (P.b[:5] + P.b[5:10]) + 0.01)
    both = P.intersect(extra)
    assert (
        both.remove_redundancy(backend="scipy").n_rows
        == both.remove_redundancy().n_rows
        == P.remove_redundancy().n_rows
    )

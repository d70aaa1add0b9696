"""Potential fields (4.5)-(4.10): known values, gradients against finite differences and CasADi AD."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from controllers.economic.potentials import (
    attractive_gradient,
    attractive_potential,
    distance_gradient,
    obstacle_switch,
    repulsive_gradient,
    repulsive_potential,
    repulsive_residuals,
    signed_distance,
)
from missions.obstacles import Cylinder, Prism, Sphere

SPHERE = Sphere(centre=np.array([2.5, 0.05, 1.5]), radius=0.4, d_star=0.5)
CYLINDER = Cylinder(centre_xy=np.array([1.0, -1.0]), radius=0.3, z_min=0.0, z_max=2.0, d_star=0.5)
PRISM = Prism(vertices_xy=np.array([[4.0, 4.0], [5.0, 4.0], [4.5, 5.0]]), z_min=0.0, z_max=2.0, d_star=0.5)
OBSTACLES = (SPHERE, CYLINDER, PRISM)


def _fd_gradient(fun, p, h=1e-6):
    g = np.zeros_like(p)
    for j in range(len(p)):
        e = np.zeros_like(p)
        e[j] = h
        g[j] = (fun(p + e) - fun(p - e)) / (2 * h)
    return g


def _points_near(obstacle, rng, n=40):
    """Points around the obstacle, inside and outside, away from its kinks."""
    centre = {
        "sphere": lambda: obstacle.centre,
        "cylinder": lambda: np.r_[obstacle.centre_xy, 1.0],
        "prism": lambda: np.r_[obstacle.vertices_xy.mean(axis=0), 1.0],
    }[obstacle.kind]()
    pts = centre + rng.uniform(-1.0, 1.0, size=(n, 3))
    return pts


def test_sphere_distance_and_repulsion_known_values():
    p = SPHERE.centre + np.array([0.0, 0.65, 0.0])  # 0.25 m from the surface
    assert signed_distance(p, SPHERE) == pytest.approx(0.25)
    # (4.7): 1/2 lambda (1/d - 1/d*)^2 = 0.5 * 15 * (4 - 2)^2 = 30
    assert repulsive_potential(p, [SPHERE], lam=15.0) == pytest.approx(30.0)
    # beyond d* the field vanishes, and so does its gradient
    far = SPHERE.centre + np.array([0.0, 0.0, 0.91])
    assert repulsive_potential(far, [SPHERE], lam=15.0) == 0.0
    assert np.all(repulsive_gradient(far, [SPHERE], lam=15.0) == 0.0)
    # the gradient points towards the obstacle (the force -grad U pushes away), magnitude lambda r / d^2
    g = repulsive_gradient(p, [SPHERE], lam=15.0)
    assert g == pytest.approx(np.array([0.0, -15.0 * 2.0 / 0.25**2, 0.0]))


def test_attractive_potential_and_gradient():
    goal, tr = np.array([1.0, 2.0, 3.0]), np.array([1.5, 1.0, 3.0])
    assert attractive_potential(goal, tr, kappa=0.1) == pytest.approx(0.5 * 0.1 * 1.25)
    fd = _fd_gradient(lambda g: attractive_potential(g, tr, 0.1), goal)
    assert attractive_gradient(goal, tr, 0.1) == pytest.approx(fd, abs=1e-8)


@pytest.mark.parametrize("obstacle", OBSTACLES, ids=lambda o: o.kind)
def test_distance_gradient_matches_finite_differences(obstacle, rng):
    for p in _points_near(obstacle, rng):
        fd = _fd_gradient(lambda q, ob=obstacle: signed_distance(q, ob), p)
        if not np.all(np.isfinite(fd)) or abs(np.linalg.norm(fd) - 1.0) > 1e-3:
            continue  # on a kink (rim, medial axis): no gradient to compare
        assert distance_gradient(p, obstacle) == pytest.approx(fd, abs=1e-5)


def test_repulsive_gradient_matches_finite_differences(rng):
    checked = 0
    for obstacle in OBSTACLES:
        for p in _points_near(obstacle, rng):
            d = min(signed_distance(p, ob) for ob in OBSTACLES)
            if not 0.02 < d < 0.48:
                continue
            fd = _fd_gradient(lambda q: repulsive_potential(q, OBSTACLES, lam=15.0), p, h=1e-7)
            if abs(np.linalg.norm(_fd_gradient(lambda q, ob=obstacle: signed_distance(q, ob), p)) - 1) > 1e-3:
                continue
            g = repulsive_gradient(p, OBSTACLES, lam=15.0)
            assert g == pytest.approx(fd, rel=1e-4, abs=1e-4)
            checked += 1
    assert checked > 10


def test_residual_form_gives_the_potential(rng):
    """U_rep = 1/2 lambda |r|^2 with the Gauss-Newton residuals, rows of points at once."""
    pts = np.vstack([_points_near(ob, rng, 20) for ob in OBSTACLES])
    r, J = repulsive_residuals(pts, OBSTACLES)
    assert r.shape == (len(pts), 3) and J.shape == (len(pts), 3, 3)
    assert 0.5 * 15.0 * np.sum(r**2, axis=1) == pytest.approx(repulsive_potential(pts, OBSTACLES, lam=15.0))


@pytest.mark.parametrize("obstacle", (SPHERE, CYLINDER), ids=lambda o: o.kind)
def test_casadi_form_equals_numpy_and_its_ad_gradient(obstacle, rng):
    p = ca.SX.sym("p", 3)
    U = repulsive_potential(p, [obstacle], lam=15.0)
    d = signed_distance(p, obstacle)
    fun = ca.Function("U", [p], [U, ca.gradient(U, p), d])
    checked = 0
    for q in _points_near(obstacle, rng):
        U_ca, g_ca, d_ca = (np.asarray(v).ravel() for v in fun(q))
        assert float(d_ca[0]) == pytest.approx(signed_distance(q, obstacle), abs=1e-12)
        assert float(U_ca[0]) == pytest.approx(repulsive_potential(q, [obstacle], lam=15.0), rel=1e-12, abs=1e-12)
        if 0.01 < float(d_ca[0]) < 0.49:
            assert g_ca == pytest.approx(repulsive_gradient(q, [obstacle], lam=15.0), rel=1e-6, abs=1e-6)
            checked += 1
    assert checked > 0


def test_planar_form_for_the_rempc():
    """2-D points: the obstacle's cut by the horizontal plane (a sphere is the disc of its radius)."""
    xy = np.array([2.5, 0.05 + 0.65])
    assert signed_distance(xy, SPHERE) == pytest.approx(0.25)
    assert repulsive_potential(xy, [SPHERE], lam=15.0) == pytest.approx(30.0)
    p = ca.SX.sym("p", 2)
    U = ca.Function("U", [p], [repulsive_potential(p, [SPHERE], lam=15.0)])
    assert float(U(xy)) == pytest.approx(30.0)
    fd = _fd_gradient(lambda q: repulsive_potential(q, [SPHERE], lam=15.0), xy)
    assert repulsive_gradient(xy, [SPHERE], lam=15.0) == pytest.approx(fd, rel=1e-5)


def test_obstacle_switch_looks_ahead():
    """chi_l (4.10): on when a reference point within the look-ahead is within d_l^* of obstacle l."""
    line = np.column_stack([np.linspace(0.0, 1.5, 11), np.zeros(11), np.full(11, 1.5)])
    assert list(obstacle_switch(line, OBSTACLES)) == [False, False, False]
    longer = np.column_stack([np.linspace(0.0, 1.7, 11), np.zeros(11), np.full(11, 1.5)])
    assert list(obstacle_switch(longer, OBSTACLES)) == [True, False, False]  # 1.7 is 0.4 m from the sphere

"""Supporting halfspaces of the EMPC's no-fly rows (controllers.economic.halfspaces): support functions
against sampled solids, detour normals, collision courses and the choice of detour."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.economic import halfspaces
from missions.obstacles import Cylinder, Prism, Sphere

T = np.array([1.0, 0.0, 0.0])  # travel along +x

SOLIDS = {
    "sphere": Sphere(np.array([5.0, 0.0, 1.5]), 0.4, 0.5),
    "drum": Cylinder(np.array([5.0, 0.2]), 0.45, 0.9, 2.1, 0.5),
    "pillar": Cylinder(np.array([5.0, 0.0]), 0.45, -math.inf, math.inf, 0.5),
    # an L-shaped (non-convex) footprint, 0.8 m high: its hull stands in for it
    "ell": Prism(
        np.array([[4.0, -1.0], [6.0, -1.0], [6.0, 0.0], [5.0, 0.0], [5.0, 1.0], [4.0, 1.0]]), -math.inf, 0.8, 0.5
    ),
}


def _inside(solid, rng, n=40000):
    """Points of the solid (rejection sampling in a box round it, z clipped to [-3, 5] m)."""
    lo, hi = np.array([3.0, -2.0, -3.0]), np.array([7.0, 2.0, 5.0])
    p = rng.uniform(lo, hi, size=(n, 3))
    return p[solid.distance(p) <= 0.0]


@pytest.mark.parametrize("name", sorted(SOLIDS))
def test_support_is_the_max_over_the_solid_and_every_halfspace_excludes_it(name, rng):
    solid = SOLIDS[name]
    inside = _inside(solid, rng)
    assert len(inside) > 50
    n = rng.normal(size=(200, 3))
    n[:100, 2] = 0.0  # horizontal ones too (the only finite ones of the pillar)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = halfspaces.support(solid, n)
    # no point of the solid lies beyond its supporting plane; the sampled maximum comes close to it
    assert np.all(inside @ n.T <= h[None, :] + 1e-12)
    finite = np.isfinite(h)
    gap = h[finite] - np.max(inside @ n[finite].T, axis=0)
    assert np.median(gap) < 0.2


def test_support_known_answers():
    assert halfspaces.support(SOLIDS["sphere"], [[0, 0, 1]])[0] == pytest.approx(1.9)
    assert halfspaces.support(SOLIDS["sphere"], [[-1, 0, 0]])[0] == pytest.approx(-4.6)
    assert halfspaces.support(SOLIDS["drum"], [[0, 0, -1]])[0] == pytest.approx(-0.9)
    assert halfspaces.support(SOLIDS["drum"], [[0, 1, 0]])[0] == pytest.approx(0.65)
    assert halfspaces.support(SOLIDS["pillar"], [[0, 0, 1]])[0] == math.inf
    assert halfspaces.support(SOLIDS["pillar"], [[0, 0.6, 0.8]])[0] == math.inf
    assert halfspaces.support(SOLIDS["ell"], [[0, 1, 0]])[0] == pytest.approx(1.0)
    # the hull of the L: its notch corner (6, 1) is not a vertex, the diagonal support is (5, 1) or (6, 0)
    d = np.array([[1, 1, 0]]) / math.sqrt(2)
    assert halfspaces.support(SOLIDS["ell"], d)[0] == pytest.approx(6 / math.sqrt(2))


def test_on_course_rays():
    pillar = SOLIDS["pillar"]
    rho = 0.46
    p = np.array([[3.5, 0.0, 1.5], [3.5, 0.9, 1.5], [3.5, 0.95, 1.5], [6.5, 0.0, 1.5]])
    # dead centre: hit; 0.9 m aside: within 0.45 + 0.46; 0.95 m: a miss; past the pillar: a miss (rays look ahead)
    assert halfspaces.on_course(pillar, p, T, rho, 2.0).tolist() == [True, True, False, False]
    # the drum floats at 0.9..2.1 m: a load at 0.5 m passes under it, B at 1.5 m does not
    assert halfspaces.on_course(
        SOLIDS["drum"], np.array([[3.5, 0.0, 0.5], [3.5, 0.0, 1.5]]), T, 0.06, 2.0
    ).tolist() == [
        False,
        True,
    ]
    assert halfspaces.on_course(pillar, p[:1], T, rho, 0.5).tolist() == [False]  # out of reach


def test_detour_normal_is_the_tangent_from_the_point():
    """Dead centre 1.5 m before a pillar grown to R = 0.91 m: the halfspace through p that touches the
    grown pillar on the left, at theta = arccos(R / D) from -t (within the grid's 2.8 degrees)."""
    pillar = SOLIDS["pillar"]
    rho = 0.46
    p = np.array([[3.5, 0.0, 1.5]])
    left = halfspaces.detour_candidates(T)["left"]
    n = halfspaces.normals(pillar, p, rho, T, left)[0]
    theta = math.atan2(n @ left, n @ -T)
    assert theta == pytest.approx(math.acos((0.45 + rho) / 1.5), abs=math.radians(2.9))
    slack = float(p[0] @ n - halfspaces.support(pillar, n[None])[0] - rho)
    assert 0.0 <= slack < 0.05  # p is (just) inside its halfspace
    # without a detour: the tangent plane faces the traveller (the stop-in-front plane)
    assert halfspaces.normals(pillar, p, rho)[0] == pytest.approx(-T)


def test_detour_normals_of_a_point_already_too_close_violate_least():
    pillar = SOLIDS["pillar"]
    p = np.array([[4.3, 0.0, 1.5]])  # 0.25 m from the surface, inside the pillar grown by 0.46 m
    left = halfspaces.detour_candidates(T)["left"]
    n = halfspaces.normals(pillar, p, 0.46, T, left)
    family = [np.cos(a) * -T + np.sin(a) * left for a in np.linspace(0, np.pi / 2, 200)]
    f = [float(p[0] @ m - halfspaces.support(pillar, m[None])[0] - 0.46) for m in family]
    assert float(p[0] @ n[0] - halfspaces.support(pillar, n)[0] - 0.46) == pytest.approx(max(f), abs=2e-3)


def test_choose_detour_goes_the_short_way_and_over_low_wide_boxes():
    speeds = {"left": 1.0, "right": 1.0, "up": 0.25}
    B, L = np.array([3.0, 0.0, 1.5]), np.array([3.0, 0.0, 0.5])
    # the box of issue 12 reaching half across the path (y in [-1, 0], unbounded in z): left
    half = Prism(np.array([[4.5, -1.0], [5.5, -1.0], [5.5, 0.0], [4.5, 0.0]]), -math.inf, math.inf, 0.5)
    name, s, cost = halfspaces.choose_detour(half, [(B, 0.46)], T, 2.5, speeds)
    assert name == "left" and s @ np.array([0, 1, 0]) == 1.0 and cost == pytest.approx(0.5, abs=0.051)
    # a box 0.8 m high under the path: the load must clear it; narrow (1 m): round it; wide (5 m): over it
    narrow = Prism(np.array([[4.5, -0.5], [5.5, -0.5], [5.5, 0.5], [4.5, 0.5]]), -math.inf, 0.8, 0.5)
    wide = Prism(np.array([[4.5, -2.5], [5.5, -2.5], [5.5, 2.5], [4.5, 2.5]]), -math.inf, 0.8, 0.5)
    bodies = [(B, 0.46), (L, 0.06)]
    assert halfspaces.choose_detour(narrow, bodies, T, 2.5, speeds)[0] in ("left", "right")
    name, _, cost = halfspaces.choose_detour(wide, bodies, T, 2.5, speeds)
    assert name == "up" and cost == pytest.approx((0.8 + 0.06 - 0.5) / 0.25, abs=0.05 / 0.25 + 1e-9)
    # a tie (dead centre) goes to the side the vehicle already is on
    pillar = SOLIDS["pillar"]
    assert halfspaces.choose_detour(pillar, [(B, 0.46)], T, 2.5, speeds, prefer=np.array([0, -0.01, 0]))[0] == "right"
    assert halfspaces.choose_detour(pillar, [(B, 0.46)], T, 2.5, speeds, prefer=np.array([0, 0.01, 0]))[0] == "left"

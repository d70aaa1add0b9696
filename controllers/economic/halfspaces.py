"""Supporting halfspaces of obstacles: the linear no-fly rows (4.19)-(4.20) of the economic MPC.

Every no-fly row of the EMPC keeps a predicted point p out of obstacle O grown by a radius rho (the
body's radius plus a margin) with one halfspace

    n . p >= h_O(n) + rho,        h_O(n) = max_{y in O} n . y   (the support function, |n| = 1)

Any unit n gives a halfspace that excludes the grown convex hull of O, so the rows are safe for every
kind: spheres, vertical cylinders and prisms, bounded or not in z (h = +inf where O is unbounded
along n; such n are never used), convex or not (a non-convex polygon is replaced by its hull).
Which n? (`normals`)

- Tangent: n = grad d(p_bar) at the linearisation point p_bar. For a convex obstacle this is the
  tangent plane of the grown obstacle at the point nearest to p_bar: the usual linearisation of the
  signed distance, which slides a point round the obstacle as it is relinearised step by step.
- Detour: if p_bar is on a collision course (the ray from it along the reference's horizontal
  direction of travel t meets the grown obstacle within `reach`, `on_course`), the tangent plane
  faces the traveller (n = -t at the dead centre) and only stops it: the stop-in-front deadlock of
  tangent planes. Then n is taken in the plane of -t and a detour direction s (left, right or up,
  `choose_detour`, kept per obstacle while it is near): n(theta) = cos(theta) (-t) + sin(theta) s with
  theta the largest angle of a grid on [0, pi/2] whose halfspace still holds p_bar (the plane through
  p_bar that touches the grown obstacle on the s side: "go round it along the tangent from where you
  are"); if none holds p_bar (it is already too close), the one it violates least.

The REMPC (`controllers.tube.rempc`, planar, discs only) does the same with a lateral normal ahead of
each disc; this module is the 3-D generalisation for every obstacle kind, with "up" as a detour too.
"""

from __future__ import annotations

import numpy as np

from controllers.economic.potentials import distance_gradient, signed_distance

N_THETA = 33  # grid of detour angles on [0, pi/2] (2.8 degree steps)
RAY_STEP = 0.05  # [m] spacing of the points sampled along a ray (`on_course`)
DETOUR_STEP = 0.05  # [m] resolution of the detour displacement (`choose_detour`)
DETOUR_MAX = 4.0  # [m] largest detour displacement considered


def _z_support(obstacle, n_z: np.ndarray) -> np.ndarray:
    """max over [z_min, z_max] of n_z z (0 where n_z = 0, +inf where unbounded along n_z)."""
    out = np.zeros_like(n_z)
    up, down = n_z > 0.0, n_z < 0.0
    out[up] = n_z[up] * obstacle.z_max
    out[down] = n_z[down] * obstacle.z_min
    return out


def support(obstacle, n: np.ndarray) -> np.ndarray:
    """h_O(n) = max_{y in O} n . y [m] for directions n (m, 3) (any length): the support function of
    the obstacle's convex hull; +inf where the obstacle is unbounded along n."""
    n = np.atleast_2d(np.asarray(n, dtype=float))
    if obstacle.kind == "sphere":
        return n @ np.asarray(obstacle.centre, dtype=float) + obstacle.radius * np.linalg.norm(n, axis=1)
    n_xy = n[:, :2]
    if obstacle.kind == "cylinder":
        planar = n_xy @ np.asarray(obstacle.centre_xy, dtype=float) + obstacle.radius * np.linalg.norm(n_xy, axis=1)
    elif obstacle.kind == "prism":
        planar = np.max(n_xy @ np.asarray(obstacle.vertices_xy, dtype=float).T, axis=1)
    else:
        raise ValueError(f"unknown obstacle kind {obstacle.kind!r}")
    return planar + _z_support(obstacle, n[:, 2])


def horizontal_direction(velocity: np.ndarray, min_speed: float = 0.05) -> np.ndarray | None:
    """The unit horizontal direction (3,) of a velocity [m/s], or None below `min_speed` [m/s]."""
    t = np.array([velocity[0], velocity[1], 0.0], dtype=float)
    speed = np.linalg.norm(t)
    return t / speed if speed >= min_speed else None


def on_course(obstacle, p: np.ndarray, t: np.ndarray, rho: float, reach: float) -> np.ndarray:
    """True for each point p (m, 3) whose ray p + tau t, 0 <= tau <= reach [m], meets the obstacle
    grown by rho [m] (sampled every RAY_STEP along the ray; a grazing ray may count as a miss, which
    only leaves the tangent row in place)."""
    p = np.atleast_2d(p)
    tau = np.arange(0.0, reach + 1e-9, RAY_STEP)
    samples = (p[:, None, :] + tau[None, :, None] * t[None, None, :]).reshape(-1, 3)
    d = np.asarray(signed_distance(samples, obstacle)).reshape(len(p), len(tau))
    return np.min(d, axis=1) <= rho


def detour_candidates(t: np.ndarray) -> dict[str, np.ndarray]:
    """The detour directions for horizontal travel along t: left (z x t), right and up."""
    left = np.array([-t[1], t[0], 0.0])
    return {"left": left, "right": -left, "up": np.array([0.0, 0.0, 1.0])}


def choose_detour(
    obstacle,
    bodies: list[tuple[np.ndarray, float]],
    t: np.ndarray,
    reach: float,
    speeds: dict[str, float],
    prefer: np.ndarray | None = None,
) -> tuple[str, np.ndarray, float]:
    """(name, s, time) of the cheapest detour round `obstacle` for points travelling along t.

    bodies: (p (3,), rho) of each point that must clear the obstacle (B with the aircraft's radius, the
    load with its own), moving together; for each direction s the displacement delta along s that
    takes every point off its collision course is found on a grid (DETOUR_STEP up to DETOUR_MAX), and
    its cost is the time delta / speeds[s] (the goal's speed bounds: climbing is slower than moving
    sideways). Ties (within 1 %) go to the side `prefer` (a vector, e.g. the vehicle's offset from the
    path) points to. The time is inf if no direction clears within DETOUR_MAX.
    """
    deltas = np.arange(0.0, DETOUR_MAX + 1e-9, DETOUR_STEP)
    candidates = detour_candidates(t)
    costs = {}
    for name, s in candidates.items():
        clear = np.ones(len(deltas), dtype=bool)
        for p, rho in bodies:
            clear &= ~on_course(obstacle, p[None, :] + deltas[:, None] * s[None, :], t, rho, reach)
        first = np.flatnonzero(clear)
        costs[name] = deltas[first[0]] / speeds[name] if len(first) else np.inf
    ranked = sorted(costs, key=lambda k: costs[k])
    name = ranked[0]
    if prefer is not None and costs[ranked[1]] <= costs[name] * 1.01 + 1e-9:
        name = max(ranked[:2], key=lambda k: float(candidates[k] @ prefer))
    return name, candidates[name], costs[name]


def normals(
    obstacle, p: np.ndarray, rho: float, t: np.ndarray | None = None, s: np.ndarray | None = None
) -> np.ndarray:
    """Unit normals (m, 3) of the no-fly halfspaces of points p (m, 3) (see the module docstring):
    tangent (t or s None), or detour in the plane of -t and s."""
    p = np.atleast_2d(p)
    if t is None or s is None:
        g = np.atleast_2d(distance_gradient(p, obstacle))
        return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
    theta = np.linspace(0.0, 0.5 * np.pi, N_THETA)
    family = np.cos(theta)[:, None] * (-t)[None, :] + np.sin(theta)[:, None] * s[None, :]  # (K, 3), unit
    h = support(obstacle, family)  # (K,)
    f = p @ family.T - h[None, :] - rho  # (m, K): slack of each halfspace at p
    feasible = f >= 0.0
    last = N_THETA - 1 - np.argmax(feasible[:, ::-1], axis=1)  # the largest feasible angle
    pick = np.where(np.any(feasible, axis=1), last, np.argmax(f, axis=1))
    return family[pick]

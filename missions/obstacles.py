"""Obstacles: spheres, vertical cylinders and vertical prisms (geofence polygons), in metres.

Each obstacle l is a closed set of the workspace (part of the set O of (4.19)-(4.20)) with a safe
distance d_l^* [m] of (4.7): the repulsive potential acts where the distance to the obstacle is at
most d_l^*. `distance(p)` is the signed Euclidean distance from points to the obstacle's surface
(negative inside), i.e. min{d_l(xi, xi_l^obs)} of (4.6)-(4.7) for non-punctual obstacles.

Cylinders and prisms may be unbounded in z (z_min = -inf and/or z_max = +inf), as the exclusion
fences of a QGroundControl plan are.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def _points(p: np.ndarray) -> tuple[np.ndarray, bool]:
    arr = np.asarray(p, dtype=float)
    single = arr.ndim == 1
    return arr.reshape(-1, 3), single


def _extrusion_distance(d_xy: np.ndarray, z: np.ndarray, z_min: float, z_max: float) -> np.ndarray:
    """Signed distance to {horizontal signed distance <= 0} x [z_min, z_max]."""
    with np.errstate(invalid="ignore"):
        d_z = np.maximum(z_min - z, z - z_max)
    outside = np.hypot(np.maximum(d_xy, 0.0), np.maximum(d_z, 0.0))
    return np.minimum(np.maximum(d_xy, d_z), 0.0) + outside


def _frozen(values: np.ndarray) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    return arr


class _Solid:
    """What every obstacle shares: containment from its signed distance."""

    def contains(self, p: np.ndarray) -> np.ndarray | bool:
        """True where p is inside the obstacle or on its surface (the safe zone not included)."""
        d = self.distance(p)
        return bool(d <= 0.0) if np.isscalar(d) else d <= 0.0


@dataclasses.dataclass(frozen=True, eq=False)
class Sphere(_Solid):
    """Ball of centre xi^obs (3,) [m] and radius [m]; d_star: safe distance d_l^* [m]."""

    centre: np.ndarray
    radius: float
    d_star: float

    kind = "sphere"

    def distance(self, p: np.ndarray) -> np.ndarray | float:
        """Signed distance [m] from p (3,) or (n, 3) to the sphere's surface; negative inside."""
        pts, single = _points(p)
        d = np.linalg.norm(pts - self.centre, axis=1) - self.radius
        return float(d[0]) if single else d

    def translated(self, dx: float, dy: float) -> Sphere:
        """The same sphere moved by (dx, dy) [m] horizontally."""
        return dataclasses.replace(self, centre=_frozen(self.centre + np.array([dx, dy, 0.0])))

    def describe(self) -> str:
        c = ", ".join(f"{v:g}" for v in self.centre)
        return f"sphere centre [{c}] m, radius {self.radius:g} m, d* {self.d_star:g} m"


@dataclasses.dataclass(frozen=True, eq=False)
class Cylinder(_Solid):
    """Vertical cylinder: axis through centre_xy (2,) [m], radius [m], from z_min to z_max [m]."""

    centre_xy: np.ndarray
    radius: float
    z_min: float
    z_max: float
    d_star: float

    kind = "cylinder"

    def distance(self, p: np.ndarray) -> np.ndarray | float:
        """Signed distance [m] to the cylinder's surface; negative inside."""
        pts, single = _points(p)
        d_xy = np.linalg.norm(pts[:, :2] - self.centre_xy, axis=1) - self.radius
        d = _extrusion_distance(d_xy, pts[:, 2], self.z_min, self.z_max)
        return float(d[0]) if single else d

    def translated(self, dx: float, dy: float) -> Cylinder:
        """The same cylinder moved by (dx, dy) [m] horizontally."""
        return dataclasses.replace(self, centre_xy=_frozen(self.centre_xy + np.array([dx, dy])))

    def describe(self) -> str:
        c = ", ".join(f"{v:g}" for v in self.centre_xy)
        return f"cylinder axis [{c}] m, radius {self.radius:g} m, z {_z_text(self.z_min, self.z_max)}, d* {self.d_star:g} m"


@dataclasses.dataclass(frozen=True, eq=False)
class Prism(_Solid):
    """Vertical prism over a simple polygon: vertices_xy (m, 2) [m] counter-clockwise, z_min..z_max [m]."""

    vertices_xy: np.ndarray
    z_min: float
    z_max: float
    d_star: float

    kind = "prism"

    def distance(self, p: np.ndarray) -> np.ndarray | float:
        """Signed distance [m] to the prism's surface; negative inside."""
        pts, single = _points(p)
        d_xy = polygon_signed_distance(pts[:, :2], self.vertices_xy)
        d = _extrusion_distance(d_xy, pts[:, 2], self.z_min, self.z_max)
        return float(d[0]) if single else d

    def translated(self, dx: float, dy: float) -> Prism:
        """The same prism moved by (dx, dy) [m] horizontally."""
        return dataclasses.replace(self, vertices_xy=_frozen(self.vertices_xy + np.array([dx, dy])))

    def describe(self) -> str:
        return f"prism of {len(self.vertices_xy)} vertices, z {_z_text(self.z_min, self.z_max)}, d* {self.d_star:g} m"


Obstacle = Sphere | Cylinder | Prism


def _z_text(z_min: float, z_max: float) -> str:
    low = "-inf" if math.isinf(z_min) else f"{z_min:g}"
    high = "+inf" if math.isinf(z_max) else f"{z_max:g}"
    return f"{low}..{high} m"


def polygon_signed_distance(xy: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Signed distance [m] from points xy (n, 2) to a simple polygon's boundary; negative inside."""
    a = vertices
    b = np.roll(vertices, -1, axis=0)
    edge = b - a  # (m, 2)
    rel = xy[:, None, :] - a[None, :, :]  # (n, m, 2)
    length2 = np.sum(edge * edge, axis=1)
    s = np.clip(np.sum(rel * edge, axis=2) / length2, 0.0, 1.0)
    closest = rel - s[:, :, None] * edge
    dist = np.sqrt(np.min(np.sum(closest * closest, axis=2), axis=1))
    # even-odd crossing test along +x
    ya, yb = a[:, 1], b[:, 1]
    py = xy[:, 1:2]
    straddle = (ya > py) != (yb > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[:, 0] + (py - ya) * edge[:, 0] / edge[:, 1]
    inside = np.sum(straddle & (xy[:, 0:1] < x_cross), axis=1) % 2 == 1
    return np.where(inside, -dist, dist)


def polygon_area(vertices: np.ndarray) -> float:
    """Signed area [m^2] (positive when counter-clockwise)."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polygon_problem(vertices: np.ndarray) -> str:
    """Why the polygon is not simple and non-degenerate ("" if it is fine)."""
    m = len(vertices)
    if m < 3:
        return f"a polygon needs at least 3 vertices, got {m}"
    for i in range(m):
        if np.linalg.norm(vertices[(i + 1) % m] - vertices[i]) < 1e-9:
            return f"vertices {i} and {(i + 1) % m} coincide"
    for i in range(m):
        for j in range(i + 1, m):
            if j == i + 1 or (i == 0 and j == m - 1):
                continue
            if _segments_cross(vertices[i], vertices[(i + 1) % m], vertices[j], vertices[(j + 1) % m]):
                return f"edges {i} and {j} cross (the polygon must be simple)"
    if abs(polygon_area(vertices)) < 1e-9:
        return "the polygon has zero area"
    return ""


def _segments_cross(p1, p2, q1, q2) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 < 0 and d3 * d4 < 0:
        return True
    return False


def counter_clockwise(vertices: np.ndarray) -> np.ndarray:
    """The vertices in counter-clockwise order."""
    return vertices if polygon_area(vertices) > 0 else vertices[::-1].copy()

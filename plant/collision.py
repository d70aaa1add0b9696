"""Solid obstacles against the vehicle's body: where the body points are, their clearance, contact.

The simulator takes obstacles as plain geometry: any object with

    distance(points (n, 3)) -> (n,)   signed Euclidean distance [m] to its surface, negative inside
    describe() -> str                 one line for people ("sphere centre [2.5, 0, 1.5] m, radius 0.4 m")

is a `Solid` (a Protocol: the plant imports nothing from `missions`, whose Sphere, Cylinder and Prism
are Solids by their shape). The vehicle's extent is `plant.vehicle.BodyGeometry`: balls fixed in the
body frame B (B itself, the rotor centres d_C2^B, d_C3^B, ...) and the load's ball. A body point k at
p_k with radius r_k has the clearance d(p_k) - r_k to a solid; it touches the solid when that is <= 0.

The distance of our solids is an exact Euclidean distance, so it is 1-Lipschitz: a point that moved
by s is at least d - s from the solid. `ContactChecker` uses this to skip the solids that no body
point can have reached since the last evaluation (a far obstacle then costs nothing per step).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from plant.vehicle import BodyGeometry


class Solid(Protocol):
    """An obstacle the vehicle must not touch (see the module docstring)."""

    def distance(self, p: np.ndarray) -> np.ndarray | float: ...

    def describe(self) -> str: ...


@dataclasses.dataclass(frozen=True)
class Contact:
    """The first contact of a run: which solid (its index in the list the simulator was given, and
    its description), which body point ("B", "rotor_R", ..., "load"), when [s], and how deep the
    point's ball reached into the solid at that instant (-(d - r) >= 0) [m]."""

    solid: int
    solid_text: str
    point: str
    t: float
    depth_m: float

    def describe(self) -> str:
        return (
            f"body point {self.point} touched obstacles[{self.solid}] ({self.solid_text}) at t = {self.t:.3f} s "
            f"({1000 * self.depth_m:.1f} mm deep)"
        )


def rotations_zyx(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """R_B^I = Rz(psi) Ry(theta) Rx(phi) of (A.12) for n angle triples at once: (n, 3, 3)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R = np.empty((len(np.atleast_1d(phi)), 3, 3))
    R[:, 0, 0] = cp * ct
    R[:, 0, 1] = cp * st * sf - sp * cf
    R[:, 0, 2] = cp * st * cf + sp * sf
    R[:, 1, 0] = sp * ct
    R[:, 1, 1] = sp * st * sf + cp * cf
    R[:, 1, 2] = sp * st * cf - cp * sf
    R[:, 2, 0] = -st
    R[:, 2, 1] = ct * sf
    R[:, 2, 2] = ct * cf
    return R


def rope_rotations(gamma_1: np.ndarray, gamma_2: np.ndarray) -> np.ndarray:
    """R_C4^B = Ry(gamma_2) Rx(gamma_1) (A.20) for n angle pairs: (n, 3, 3)."""
    c1, s1 = np.cos(gamma_1), np.sin(gamma_1)
    c2, s2 = np.cos(gamma_2), np.sin(gamma_2)
    R = np.zeros((len(np.atleast_1d(gamma_1)), 3, 3))
    R[:, 0, 0] = c2
    R[:, 0, 1] = s2 * s1
    R[:, 0, 2] = s2 * c1
    R[:, 1, 1] = c1
    R[:, 1, 2] = -s1
    R[:, 2, 0] = -s2
    R[:, 2, 1] = c2 * s1
    R[:, 2, 2] = c2 * c1
    return R


def body_points(body: BodyGeometry, xi_B: np.ndarray, R_B: np.ndarray, xi_L: np.ndarray) -> np.ndarray:
    """World positions [m] of the aircraft's points and of the load: (n, k + 1, 3) in the order of
    `body.names`, from B's positions xi_B (n, 3), the attitudes R_B (n, 3, 3) and the load's xi_L (n, 3)."""
    offsets = np.array([p.position_B for p in body.points])  # (k, 3) in B
    aircraft = xi_B[:, None, :] + np.einsum("nij,kj->nki", R_B, offsets)
    return np.concatenate([aircraft, xi_L[:, None, :]], axis=1)


def clearances(solids: Sequence[Solid], body: BodyGeometry, points: np.ndarray) -> np.ndarray:
    """Clearance d_l(p_k) - r_k [m] of every body point (points (n, k + 1, 3) of `body_points`) to
    every solid: (n, n_solids, k + 1); negative where a point's ball is inside a solid."""
    n, k1, _ = points.shape
    flat = points.reshape(-1, 3)
    radii = body.radii
    out = np.empty((n, len(solids), k1))
    for l, solid in enumerate(solids):
        out[:, l, :] = np.atleast_1d(solid.distance(flat)).reshape(n, k1) - radii
    return out


class ContactChecker:
    """First contact of the body with any solid along a sequence of sub-step states (simulator use).

    `first_contact(xi_B, R_B, xi_L, times)` evaluates only the solids that a body point may have
    reached: each solid keeps the distance d_ref of B at its last evaluation and that position B_ref;
    every body point lies within `reach` of B (the aircraft's bounding radius, or the rope length
    plus the load's radius), so while d_ref - |B - B_ref| > reach no point can touch it (1-Lipschitz).
    """

    def __init__(self, solids: Sequence[Solid], body: BodyGeometry, rope_length: float):
        self.solids = tuple(solids)
        self.body = body
        self.reach = max(body.bounding_radius, rope_length + body.load_radius) + 1e-6
        self._ref_B = [None] * len(self.solids)
        self._ref_d = np.full(len(self.solids), -np.inf)

    def first_contact(
        self, xi_B: np.ndarray, attitude_and_load: Callable[[], tuple[np.ndarray, np.ndarray]], times: np.ndarray
    ) -> tuple[int, Contact] | None:
        """(column j, Contact) of the earliest column in contact, or None. xi_B (n, 3) [m];
        attitude_and_load() -> (R_B (n, 3, 3), xi_L (n, 3) [m]), called only if a solid is near; times (n,) [s]."""
        if not self.solids:
            return None
        best: tuple[int, Contact] | None = None
        points = None
        start = xi_B[0]
        spread = float(np.max(np.linalg.norm(xi_B - start, axis=1)))  # B stays within this of its first column
        for l, solid in enumerate(self.solids):
            ref = self._ref_B[l]
            if ref is not None and self._ref_d[l] - math.dist(start, ref) - spread > self.reach:
                continue
            if points is None:
                points = body_points(self.body, xi_B, *attitude_and_load())
            n, k1, _ = points.shape
            d = np.atleast_1d(solid.distance(points.reshape(-1, 3))).reshape(n, k1)
            self._ref_B[l] = xi_B[-1].copy()
            self._ref_d[l] = float(d[-1, 0])  # B's distance (point 0 is B at the origin of B)
            clear = d - self.body.radii
            hit = np.flatnonzero(np.min(clear, axis=1) <= 0.0)
            if len(hit) == 0:
                continue
            j = int(hit[0])
            if best is None or j < best[0]:
                k = int(np.argmin(clear[j]))
                best = (
                    j,
                    Contact(l, solid.describe(), self.body.names[k], float(times[j]), float(-clear[j, k])),
                )
        return best

    def forget(self) -> None:
        """Drop the cached distances (after a reset: the vehicle jumped)."""
        self._ref_B = [None] * len(self.solids)
        self._ref_d = np.full(len(self.solids), -np.inf)

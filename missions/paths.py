"""Evaluators of one reference piece: position path and yaw profile with their time derivatives.

A piece lasts T seconds; its evaluators take tau = time since the piece started [s] (an array,
already clipped to [0, T]) and return derivatives 0..4 (position [m], velocity [m/s], acceleration
[m/s^2], jerk [m/s^3], snap [m/s^4]; yaw [rad] and its rates [rad/s^k]).

Position paths:
- `PolyPath`: a polynomial in u = tau / T per axis (holds, take-offs, landings, lines, square legs,
  polynomials in time). One matrix product gives all derivatives, which keeps `Reference.window`
  fast.
- `ComposedPath`: a geometry G(theta) (arc, sinusoid, polynomial in a normalised parameter)
  composed with a time law theta(tau) (see `missions.timing`).

Yaw profiles: `YawConst`, `YawRamp` (smootherstep from psi_0 to psi_0 + delta over T_r seconds)
and `YawHeading` (head-on: psi = heading of the horizontal tangent of the geometry + offset).
Head-on uses the tangent of the geometry dG/dtheta, not the velocity, so it stays defined where a
rest-to-rest segment starts and ends with zero speed; the loader refuses head-on where the tangent
itself vanishes or turns abruptly (see `heading_table`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from missions.timing import ORDERS, TimeLaw, clip01, compose, poly_derivative_table, power_basis, smootherstep
from plant.rotations import wrap_angle

_GEOMETRY_ORDERS = ORDERS + 1  # head-on needs the 5th derivative of G for the 4th of psi


# ----------------------------------------------------------------------------------------- geometries
@dataclasses.dataclass(frozen=True, eq=False)
class PolyGeometry:
    """G(theta) = sum_k c_k theta^k per axis; coeffs (d+1, 3) [m / unit(theta)^k]."""

    coeffs: np.ndarray

    def __post_init__(self):
        table = poly_derivative_table(self.coeffs, _GEOMETRY_ORDERS)  # (6, d+1, 3)
        object.__setattr__(self, "_matrix", np.ascontiguousarray(table.transpose(1, 0, 2).reshape(table.shape[1], -1)))

    def derivs(self, theta: np.ndarray) -> np.ndarray:
        """G and its derivatives with respect to theta, orders 0..5, shape (n, 6, 3)."""
        basis = power_basis(theta, self.coeffs.shape[0] - 1)
        return (basis @ self._matrix).reshape(theta.shape[0], _GEOMETRY_ORDERS, 3)


@dataclasses.dataclass(frozen=True, eq=False)
class SineGeometry:
    """G_i(theta) = c_i + A_i sin(omega_i theta + phi_i) per axis i (theta in seconds).

    centre c [m], amplitude A [m], omega = 2 pi f [rad/s], phase phi [rad], each (3,).
    """

    centre: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def derivs(self, theta: np.ndarray) -> np.ndarray:
        arg = theta[:, None] * self.omega + self.phase
        s, c = np.sin(arg), np.cos(arg)
        cycle = (s, c, -s, -c)  # d^k/darg^k sin(arg)
        out = np.empty((theta.shape[0], _GEOMETRY_ORDERS, 3))
        for k in range(_GEOMETRY_ORDERS):
            out[:, k] = self.amplitude * self.omega**k * cycle[k % 4]
        out[:, 0] += self.centre
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class ArcGeometry:
    """Horizontal circular arc G(theta) = c + r [cos a, sin a, 0], a = a_0 + sweep theta, theta in [0, 1].

    centre c (3,) [m] (its z is the arc's altitude), radius r [m], a_0 [rad], sweep [rad] (> 0: ccw).
    """

    centre: np.ndarray
    radius: float
    angle0: float
    sweep: float

    def derivs(self, theta: np.ndarray) -> np.ndarray:
        a = self.angle0 + self.sweep * theta
        s, c = np.sin(a), np.cos(a)
        cos_cycle = (c, -s, -c, s)  # d^k/da^k cos a
        sin_cycle = (s, c, -s, -c)
        out = np.zeros((theta.shape[0], _GEOMETRY_ORDERS, 3))
        for k in range(_GEOMETRY_ORDERS):
            scale = self.radius * self.sweep**k
            out[:, k, 0] = scale * cos_cycle[k % 4]
            out[:, k, 1] = scale * sin_cycle[k % 4]
        out[:, 0] += self.centre
        return out


Geometry = PolyGeometry | SineGeometry | ArcGeometry


# ---------------------------------------------------------------------------------------------- paths
@dataclasses.dataclass(frozen=True, eq=False)
class PolyPath:
    """p(tau) = sum_k c_k u^k with u = tau / T; coeffs (d+1, 3) [m], T [s]."""

    coeffs: np.ndarray
    T: float

    def __post_init__(self):
        table = poly_derivative_table(self.coeffs, ORDERS)  # (5, d+1, 3) in powers of u
        table = table / (self.T ** np.arange(ORDERS))[:, None, None]  # d/dtau = (1/T) d/du
        object.__setattr__(self, "_matrix", np.ascontiguousarray(table.transpose(1, 0, 2).reshape(table.shape[1], -1)))

    def eval(self, tau: np.ndarray) -> np.ndarray:
        """Position derivatives 0..4, shape (n, 5, 3)."""
        basis = np.vander(tau * (1.0 / self.T), self.coeffs.shape[0], increasing=True)
        return (basis @ self._matrix).reshape(tau.shape[0], ORDERS, 3)


@dataclasses.dataclass(frozen=True, eq=False)
class ComposedPath:
    """p(tau) = G(theta(tau)): a geometry travelled along a time law."""

    geometry: Geometry
    law: TimeLaw

    def eval(self, tau: np.ndarray) -> np.ndarray:
        h = self.law.derivs(tau)
        return compose(self.geometry.derivs(h[:, 0])[:, :ORDERS], h)


Path = PolyPath | ComposedPath


# ------------------------------------------------------------------------------------------------ yaw
@dataclasses.dataclass(frozen=True)
class YawConst:
    """psi = constant [rad]."""

    psi: float

    def eval(self, tau: np.ndarray) -> np.ndarray:
        out = np.zeros((tau.shape[0], ORDERS))
        out[:, 0] = self.psi
        return out


@dataclasses.dataclass(frozen=True)
class YawRamp:
    """psi = psi_0 + delta S((tau + offset) / T_r), held at psi_0 + delta afterwards.

    psi_0 [rad], delta [rad], T_r [s]; offset [s] shifts the ramp's clock (a ramp spanning several
    pieces of one segment, e.g. the legs of a square).
    """

    psi0: float
    delta: float
    T_r: float
    offset: float = 0.0

    def eval(self, tau: np.ndarray) -> np.ndarray:
        u = clip01((tau + self.offset) / self.T_r)
        out = smootherstep(u) * (self.delta / self.T_r ** np.arange(ORDERS))
        out[:, 0] += self.psi0
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class YawHeading:
    """Head-on yaw: psi = atan2(G'_y, G'_x)(theta(tau)) + offset, on a continuous branch.

    The derivatives come from those of log g, g = G'_x + i G'_y (psi = Im log g): with
    r_k = g^(k) / g, (log g)' = r_1, '' = r_2 - r_1^2, ''' = r_3 - 3 r_1 r_2 + 2 r_1^3,
    '''' = r_4 - 4 r_1 r_3 - 3 r_2^2 + 12 r_1^2 r_2 - 6 r_1^4, then composed with theta(tau).
    The branch (multiple of 2 pi) follows the unwrapped table `branch_psi` on `branch_theta`.
    """

    geometry: Geometry
    law: TimeLaw
    offset: float
    branch_theta: np.ndarray
    branch_psi: np.ndarray

    def eval(self, tau: np.ndarray) -> np.ndarray:
        h = self.law.derivs(tau)
        theta = h[:, 0]
        G = self.geometry.derivs(theta)
        g = G[:, 1:, 0] + 1j * G[:, 1:, 1]  # g, g', ..., g'''' (n, 5)
        r1, r2, r3, r4 = (g[:, k] / g[:, 0] for k in range(1, 5))
        H = np.empty((theta.shape[0], ORDERS))
        guide = np.interp(theta, self.branch_theta, self.branch_psi)
        H[:, 0] = guide + wrap_angle(np.angle(g[:, 0]) + self.offset - guide)
        H[:, 1] = r1.imag
        H[:, 2] = (r2 - r1 * r1).imag
        H[:, 3] = (r3 - 3.0 * r1 * r2 + 2.0 * r1**3).imag
        H[:, 4] = (r4 - 4.0 * r1 * r3 - 3.0 * r2 * r2 + 12.0 * r1 * r1 * r2 - 6.0 * r1**4).imag
        return compose(H, h)


Yaw = YawConst | YawRamp | YawHeading


def nearest_branch(angle: float, reference: float) -> float:
    """angle + 2 pi k closest to reference [rad]."""
    return angle + 2.0 * math.pi * round((reference - angle) / (2.0 * math.pi))


@dataclasses.dataclass(frozen=True)
class HeadingTable:
    """Result of sampling the horizontal tangent of a geometry along its parameter range.

    defined: False if the geometry has no horizontal motion at all (head-on then keeps the yaw);
    theta, psi: unwrapped heading table [rad]; problem: why head-on is unusable ("" if usable);
    where: the parameter value of the problem.
    """

    defined: bool
    theta: np.ndarray
    psi: np.ndarray
    problem: str = ""
    where: float = 0.0


def heading_table(geometry: Geometry, theta_range: tuple[float, float], samples: int = 4097) -> HeadingTable:
    """Sample atan2(G'_y, G'_x) over theta_range and check head-on is well defined there.

    Refused (problem set) where the horizontal tangent vanishes (|g| below 1e-6 of its maximum) or
    turns by more than 0.5 rad between neighbouring samples (a cusp, e.g. a sinusoid along one
    axis reversing its direction): there the heading of motion jumps and no smooth yaw follows it.
    """
    theta = np.linspace(theta_range[0], theta_range[1], samples)
    G = geometry.derivs(theta)
    g = G[:, 1, 0] + 1j * G[:, 1, 1]
    size = np.abs(g)
    peak = float(size.max())
    if peak <= 1e-9:
        return HeadingTable(False, theta, np.zeros_like(theta))
    weak = np.flatnonzero(size < 1e-6 * peak)
    if weak.size:
        return HeadingTable(
            True, theta, np.zeros_like(theta), "the horizontal direction of motion is undefined", float(theta[weak[0]])
        )
    psi = np.unwrap(np.angle(g))
    jumps = np.flatnonzero(np.abs(np.diff(psi)) > 0.5)
    if jumps.size:
        return HeadingTable(
            True, theta, psi, "the horizontal direction of motion turns abruptly", float(theta[jumps[0]])
        )
    return HeadingTable(True, theta, psi)

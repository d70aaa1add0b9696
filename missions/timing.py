"""Time scaling of reference segments, and the chain rule for composed functions.

Every segment of a reference is a geometric path G(theta) travelled with a time law theta(tau),
tau being the time since the segment started [s]. Three time laws exist:

- `SmoothTime(T)`: theta = S(tau / T), theta in [0, 1], with S the 9th-order "smootherstep"
      S(u) = 126 u^5 - 420 u^6 + 540 u^7 - 315 u^8 + 70 u^9,
  the rest-to-rest polynomial whose 1st to 4th derivatives vanish at u = 0 and u = 1. A segment
  timed with it starts and ends at rest in velocity, acceleration, jerk and snap, so consecutive
  segments join with position continuous up to the 4th derivative (snap), one order more than the
  jerk-continuity the flatness-based inner loop needs. Its peak rate is S'(1/2) = 315/128, so a
  segment of length L travelled at peak speed v lasts T = (315/128) L / v.
- `LinearTime(T)`: theta = tau [s] (the geometry is already a function of time, e.g. a sinusoid);
  `UnitTime(T)`: theta = tau / T (a polynomial in normalised time).
- `RampedTime(T, T_r)`: theta advances at rate 1 except during the first and last T_r seconds,
  where the rate rises from 0 to 1 (and falls back to 0) along S. A sinusoid timed with it starts
  and ends at rest, with derivatives 1 to 5 vanishing at both ends; theta(T) = T - T_r.

`compose(f, h)` is Faa di Bruno's formula up to the 4th derivative: the time derivatives of
f(theta(tau)) from the derivatives of f with respect to theta and those of theta(tau).
"""

from __future__ import annotations

import dataclasses

import numpy as np

ORDERS = 5  # derivatives 0..4 are returned by every evaluator (position ... snap)

#: Coefficients of S(u), ascending powers of u.
SMOOTHERSTEP = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0])
#: max S'(u) = S'(1/2) [-]: peak rate of a rest-to-rest segment relative to its mean rate.
SMOOTHERSTEP_PEAK_RATE = 315.0 / 128.0


def poly_derivative_table(coeffs: np.ndarray, orders: int) -> np.ndarray:
    """Coefficients of the derivatives 0..orders-1 of polynomials given by ascending coefficients.

    coeffs: (d+1,) or (d+1, k); returns (orders, d+1, ...) with the k-th derivative's coefficients
    (zero-padded at the high powers).
    """
    coeffs = np.asarray(coeffs, dtype=float)
    table = np.zeros((orders,) + coeffs.shape)
    current = coeffs.copy()
    powers = np.arange(coeffs.shape[0], dtype=float).reshape((-1,) + (1,) * (coeffs.ndim - 1))
    for order in range(orders):
        table[order] = current
        shifted = np.zeros_like(current)
        shifted[:-1] = (current * powers)[1:]
        current = shifted
    return table


def power_basis(u: np.ndarray, degree: int) -> np.ndarray:
    """Vandermonde rows [1, u, u^2, ..., u^degree] for each u, shape (n, degree+1)."""
    return np.vander(u, degree + 1, increasing=True)


def clip01(x: np.ndarray) -> np.ndarray:
    """x clipped to [0, 1] (np.clip has a large fixed cost on small arrays)."""
    return np.minimum(np.maximum(x, 0.0), 1.0)


_S_TABLE = poly_derivative_table(SMOOTHERSTEP, ORDERS + 1)  # S, S', ..., S^(5)
_S_MATRIX = _S_TABLE.T.copy()  # (10, 6): power basis @ matrix -> derivatives
_S_INTEGRAL = np.concatenate(([0.0], SMOOTHERSTEP / np.arange(1, SMOOTHERSTEP.size + 1)))  # int_0^u S
_S_RAMP_MATRIX = np.column_stack([_S_INTEGRAL, np.concatenate((_S_TABLE[:ORDERS].T, np.zeros((1, ORDERS))))])
for _constant in (SMOOTHERSTEP, _S_TABLE, _S_MATRIX, _S_INTEGRAL, _S_RAMP_MATRIX):
    _constant.setflags(write=False)  # module constants, not state
del _constant


def smootherstep(u: np.ndarray) -> np.ndarray:
    """S(u) and its derivatives with respect to u, orders 0..4, shape (n, 5); u in [0, 1]."""
    return power_basis(u, SMOOTHERSTEP.size - 1) @ _S_MATRIX[:, :ORDERS]


@dataclasses.dataclass(frozen=True)
class SmoothTime:
    """theta = S(tau / T): rest-to-rest over the duration T [s], theta from 0 to 1."""

    T: float

    @property
    def theta_range(self) -> tuple[float, float]:
        return 0.0, 1.0

    def derivs(self, tau: np.ndarray) -> np.ndarray:
        """theta and its time derivatives, orders 0..4, shape (n, 5) [1/s^k]."""
        u = clip01(tau / self.T)
        return smootherstep(u) / self.T ** np.arange(ORDERS)


@dataclasses.dataclass(frozen=True)
class LinearTime:
    """theta = tau [s]: the geometry is a function of time already."""

    T: float

    @property
    def theta_range(self) -> tuple[float, float]:
        return 0.0, self.T

    def derivs(self, tau: np.ndarray) -> np.ndarray:
        out = np.zeros((tau.shape[0], ORDERS))
        out[:, 0] = tau
        out[:, 1] = 1.0
        return out


@dataclasses.dataclass(frozen=True)
class RampedTime:
    """theta(tau) with rate S(tau/T_r) rising over [0, T_r], 1 in between, falling over [T-T_r, T].

    T: duration [s]; T_r: ramp time [s], 0 < T_r <= T/2. theta runs from 0 to T - T_r [s].
    """

    T: float
    T_r: float

    @property
    def theta_range(self) -> tuple[float, float]:
        return 0.0, self.T - self.T_r

    def derivs(self, tau: np.ndarray) -> np.ndarray:
        T, Tr = self.T, self.T_r
        out = np.zeros((tau.shape[0], ORDERS))
        out[:, 0] = Tr / 2.0 + (tau - Tr)
        out[:, 1] = 1.0
        scale = Tr ** np.arange(ORDERS - 1)  # 1, Tr, Tr^2, Tr^3 for S, S', S'', S'''
        rise = tau < Tr
        if np.any(rise):
            basis = power_basis(clip01(tau[rise] / Tr), _S_RAMP_MATRIX.shape[0] - 1)
            values = basis @ _S_RAMP_MATRIX  # [int S, S, S', S'', S''']
            out[rise, 0] = Tr * values[:, 0]
            out[rise, 1:] = values[:, 1:ORDERS] / scale
        fall = tau > T - Tr
        if np.any(fall):
            basis = power_basis(clip01((T - tau[fall]) / Tr), _S_RAMP_MATRIX.shape[0] - 1)
            values = basis @ _S_RAMP_MATRIX
            signs = (-1.0) ** np.arange(ORDERS - 1)  # d/dtau of v = (T - tau)/Tr flips sign each order
            out[fall, 0] = (T - Tr) - Tr * values[:, 0]
            out[fall, 1:] = values[:, 1:ORDERS] * signs / scale
        return out


@dataclasses.dataclass(frozen=True)
class UnitTime:
    """theta = tau / T, theta in [0, 1]: a polynomial in normalised time, travelled uniformly."""

    T: float

    @property
    def theta_range(self) -> tuple[float, float]:
        return 0.0, 1.0

    def derivs(self, tau: np.ndarray) -> np.ndarray:
        out = np.zeros((tau.shape[0], ORDERS))
        out[:, 0] = tau / self.T
        out[:, 1] = 1.0 / self.T
        return out


TimeLaw = SmoothTime | LinearTime | RampedTime | UnitTime


def compose(f: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Derivatives 0..4 of f(theta(tau)) by Faa di Bruno's formula.

    f: (n, 5, ...) derivatives of f with respect to theta at theta(tau); h: (n, 5) theta(tau) and
    its time derivatives. Returns (n, 5, ...) time derivatives of the composition.
    """
    extra = (1,) * (f.ndim - 2)
    h1, h2, h3, h4 = (h[:, k].reshape((-1,) + extra) for k in range(1, 5))
    f0, f1, f2, f3, f4 = (f[:, k] for k in range(5))
    h1_2 = h1 * h1
    out = np.empty_like(f)
    out[:, 0] = f0
    out[:, 1] = f1 * h1
    out[:, 2] = f2 * h1_2 + f1 * h2
    out[:, 3] = f3 * h1_2 * h1 + 3.0 * f2 * h1 * h2 + f1 * h3
    out[:, 4] = f4 * h1_2 * h1_2 + 6.0 * f3 * h1_2 * h2 + f2 * (4.0 * h1 * h3 + 3.0 * h2 * h2) + f1 * h4
    return out

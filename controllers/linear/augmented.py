"""Prediction models of the chapter 3 MPCs: integral action, zero-order hold, incremental form.

From the continuous linearisation (A, B) of the load-perspective model (3.51)/(3.59):

- integral action on the regulated variables (3.53)-(3.54)/(3.63)-(3.64): the state is augmented with
  the integrals of the errors of x_L, y_L, z_L and psi_L, d/dt int = S dx, giving 24 states;
- zero-order hold at T_s (3.55)/(3.65);
- incremental form (3.8)/(3.36): x_bar = [dx_hat, du_{k-1}] (28 states), input delta_u:
      A_bar = [[A_d, B_d], [0, I]],   B_bar = [[B_d], [I]].
"""

from __future__ import annotations

import dataclasses

import numpy as np

from plant.coordinates import Coordinates
from plant.linearize import zoh

REGULATED = {"load": ("x_L", "y_L", "z_L", "psi_L"), "uav": ("x", "y", "z", "psi")}


@dataclasses.dataclass(frozen=True)
class IncrementalLayout:
    """Index layout of the incremental state x_bar = [dx (n_x), integrals (n_i), du_{k-1} (n_u)]."""

    coords: Coordinates
    regulated: tuple[str, ...]
    n_u: int = 4

    @property
    def n_x(self) -> int:
        return self.coords.n_x

    @property
    def n_i(self) -> int:
        return len(self.regulated)

    @property
    def n_hat(self) -> int:
        """States with integral action (24)."""
        return self.n_x + self.n_i

    @property
    def n_bar(self) -> int:
        """States of the incremental model (28)."""
        return self.n_hat + self.n_u

    @property
    def integral_slice(self) -> slice:
        return slice(self.n_x, self.n_hat)

    @property
    def du_slice(self) -> slice:
        return slice(self.n_hat, self.n_bar)

    @property
    def regulated_indices(self) -> list[int]:
        """Indices in dx of the regulated variables whose errors are integrated."""
        return self.coords.qs(*self.regulated)


def integral_augmentation(A: np.ndarray, B: np.ndarray, layout: IncrementalLayout):
    """(A_hat, B_hat) of (3.54): the error integrals of the regulated variables appended."""
    n, m, r = layout.n_x, B.shape[1], layout.n_i
    A_hat = np.zeros((n + r, n + r))
    A_hat[:n, :n] = A
    A_hat[n + np.arange(r), layout.regulated_indices] = 1.0
    B_hat = np.vstack([B, np.zeros((r, m))])
    return A_hat, B_hat


def incremental(A_d: np.ndarray, B_d: np.ndarray):
    """(A_bar, B_bar) of (3.8): the previous input deviation appended, delta_u as input."""
    n, m = B_d.shape
    A_bar = np.zeros((n + m, n + m))
    A_bar[:n, :n] = A_d
    A_bar[:n, n:] = B_d
    A_bar[n:, n:] = np.eye(m)
    B_bar = np.vstack([B_d, np.eye(m)])
    return A_bar, B_bar


def zoh_taylor(A: np.ndarray, B: np.ndarray, period_s: float, order: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) of the zero-order hold at period_s [s], like `plant.linearize.zoh`, by scaling and squaring
    a Taylor series of the Van Loan block exponential: 2^-s ||M||_1 <= 1/2, then `order` terms
    (truncation below 0.5^17/17! = 2e-20 relative), then s squarings.

    For the one step model the LTV-MPC linearises per step: about 20 small products, where scipy's
    `expm` spends most of its time in Python-level norm estimates (and, fed the Jacobians' 1e-41
    round-off, ~20x longer: entries below 1e-30 are set to zero first, as `incremental_model` does
    with the result). Agrees with `zoh` to ~1e-13 relative (tests/test_sliding.py).
    """
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * period_s
    M[:n, n:] = B * period_s
    M[np.abs(M) < 1e-30] = 0.0
    norm = float(np.abs(M).sum(axis=0).max())
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    M /= 2.0**s
    eye = np.eye(n + m)
    E = eye + M / order
    T = np.empty_like(E)
    for j in range(order - 1, 0, -1):  # Horner: I + M (I + M/2 (I + ... (I + M/order))), in place
        np.matmul(M, E, out=T)
        T /= j
        T += eye
        E, T = T, E
    for _ in range(s):
        np.matmul(E, E, out=T)
        E, T = T, E
    return E[:n, :n].copy(), E[:n, n:].copy()


def incremental_model(A: np.ndarray, B: np.ndarray, period_s: float, layout: IncrementalLayout, fast: bool = False):
    """(A_bar, B_bar) from the continuous Jacobians: integral action, ZOH at period_s [s], incremental form.

    fast: the ZOH by `zoh_taylor` (the LTV-MPC's per-step model) instead of scipy's `expm`.
    """
    A_hat, B_hat = integral_augmentation(A, B, layout)
    A_d, B_d = (zoh_taylor if fast else zoh)(A_hat, B_hat, period_s)
    # round-off below 1e-30 would become subnormal in long products and slow every later product
    A_d[np.abs(A_d) < 1e-30] = 0.0
    B_d[np.abs(B_d) < 1e-30] = 0.0
    return incremental(A_d, B_d)

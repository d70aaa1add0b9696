"""Linearisation of the nonlinear model and zero-order-hold discretisation.

`linearize` gives the exact Jacobians A = d phi / d x, B = d phi / d u (and B_d = d phi / d d) of
the state-space map (A.30) / (A.49) at any (x, u, d, l) by CasADi's automatic differentiation.
`discretize_zoh` gives the zero-order-hold equivalent at a sampling time T_s:
    A_d = e^(A T_s),  B_d = int_0^T_s e^(A s) ds B,
from one matrix exponential of the block matrix [[A, B], [0, 0]] T_s (Van Loan).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from plant.coordinates import Coordinates
from plant.model import N_DIST, Model


@dataclasses.dataclass(frozen=True)
class LinearModel:
    """x_dot = A (x - x0) + B (u - u0) + B_d (d - d0) about the point (x0, u0, d0); or, when period_s is set,
    the discrete x+ = A x + B u in deviations, sampled with zero-order hold every period_s seconds."""

    coords: Coordinates
    A: np.ndarray
    B: np.ndarray
    B_d: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    d0: np.ndarray
    l: float  # rope length of the point [m]
    period_s: float | None = None  # sampling time [s]; None for continuous time


def linearize(model: Model, x0, u0, d0=None, l: float | None = None) -> LinearModel:
    """Continuous-time Jacobians of phi at (x0, u0, d0) with rope length l (default the vehicle's)."""
    l = model.vehicle.l if l is None else float(l)
    x0 = np.asarray(x0, dtype=float)
    u0 = np.asarray(u0, dtype=float)
    d0 = np.zeros(N_DIST) if d0 is None else np.asarray(d0, dtype=float)
    A, B, Bd = (np.asarray(m) for m in model.jacobians(x0, u0, d0, l))
    return LinearModel(model.coords, A, B, Bd, x0, u0, d0, l)


def zoh(A: np.ndarray, B: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) = (e^(A T_s), int_0^T_s e^(A s) ds B), T_s = period_s [s], by one matrix exponential (Van Loan)."""
    from scipy.linalg import expm  # here: the LTV-MPC's flight uses `zoh_taylor` and needs no scipy (0.2 s import)

    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    E = expm(block * period_s)
    return E[:n, :n], E[:n, n:]


def discretize_zoh(lin: LinearModel, period_s: float) -> LinearModel:
    """Zero-order-hold discretisation of a continuous LinearModel at sampling time period_s [s]."""
    if lin.period_s is not None:
        raise ValueError("the model is already discrete")
    if not period_s > 0:
        raise ValueError(f"sampling time must be positive, got {period_s}")
    m = lin.B.shape[1]
    A_d, B_all = zoh(lin.A, np.hstack([lin.B, lin.B_d]), period_s)
    return dataclasses.replace(lin, A=A_d, B=B_all[:, :m], B_d=B_all[:, m:], period_s=float(period_s))

"""Performance indexes of a flight (3.67) and timing statistics.

MSE_i = 1/n sum_k (x_i,k - x_i,k^tr)^2 over the regulated variables x, y, z, psi.
IADU_i = sum_k |u_i,k+1 - u_i,k|: the integrated absolute derivative of each input. The printed
(3.67) sums |u_{k+2} - u_{k+1}| - |u_{k+1} - u_k|, which telescopes to its last minus its first
term; we use the usual definition above (README, notes).
"""

from __future__ import annotations

import numpy as np

from plant.coordinates import INPUT_NAMES
from plant.rotations import wrap_angle

REGULATED_NAMES = ("x", "y", "z", "psi")


def mse(actual: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """MSE of x, y, z, psi: actual and reference are (n x 4); the yaw error is wrapped to [-pi, pi)."""
    err = np.asarray(actual, dtype=float) - np.asarray(reference, dtype=float)
    err[:, 3] = wrap_angle(err[:, 3])
    return {name: float(np.mean(err[:, i] ** 2)) for i, name in enumerate(REGULATED_NAMES)}


def iadu(u: np.ndarray) -> dict[str, float]:
    """IADU of each input over the rows of u (n x 4)."""
    d = np.abs(np.diff(np.asarray(u, dtype=float), axis=0)).sum(axis=0) if len(u) > 1 else np.zeros(4)
    return {name: float(d[i]) for i, name in enumerate(INPUT_NAMES)}


def timing(samples_s: np.ndarray) -> dict[str, float]:
    """{mean, p50, p99, max} of a series of durations, in milliseconds."""
    s = np.asarray(samples_s, dtype=float) * 1e3
    if s.size == 0:
        return {"mean": 0.0, "p50": 0.0, "p99": 0.0, "max": 0.0}
    return {
        "mean": float(s.mean()),
        "p50": float(np.median(s)),
        "p99": float(np.percentile(s, 99)),
        "max": float(s.max()),
    }

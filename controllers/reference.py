"""What controllers need of a reference trajectory, and the reference states of the thesis.

Controllers do not read mission files: they take any object with the `ReferenceLike` shape (the
mission module's `Reference` is one): `at(t)` and `window(t0, dt, n)` with position derivatives
`p_d` (rows: position, velocity, acceleration, jerk, snap) [m, m/s, ...], yaw derivatives `psi_d`
[rad, rad/s, ...], and `tracks` ("load" or "uav": which point the position is for).

`load_reference_states` builds the load-perspective reference of (3.57)/(3.61):
    q_tr = [x_tr, y_tr, z_tr, phi_eq, theta_eq, psi_tr, gamma_1_eq, gamma_2_eq, alpha_R_eq, alpha_L_eq]
with q_dot_tr and q_ddot_tr from the position and yaw derivatives (the other rates zero).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from plant.coordinates import LOAD, UAV


class SampleLike(Protocol):
    t: float
    p_d: np.ndarray  # (5, 3)
    psi_d: np.ndarray  # (5,)
    tracks: str


class WindowLike(Protocol):
    t: np.ndarray  # (n,)
    p_d: np.ndarray  # (n, 5, 3)
    psi_d: np.ndarray  # (n, 5)


class ReferenceLike(Protocol):
    tracks: str

    def at(self, t: float) -> SampleLike: ...

    def window(self, t0: float, dt: float, n: int) -> WindowLike: ...


def load_reference_states(window: WindowLike, q_eq: np.ndarray, tracks: str, l: float):
    """(Q, Q_dot, Q_ddot), each (n x 10), of the load-perspective reference (3.57) along a window.

    q_eq is the load-perspective hover equilibrium (its attitude, rope and tilt angles are used).
    A reference that tracks the UAV is turned into one for the load hanging plumb l below B.
    """
    p = np.asarray(window.p_d, dtype=float)
    psi = np.asarray(window.psi_d, dtype=float)
    n = p.shape[0]
    offset = np.array([0.0, 0.0, -l]) if tracks == "uav" else np.zeros(3)
    pos = LOAD.qs("x_L", "y_L", "z_L")
    i_psi = LOAD.q("psi_L")
    Q = np.tile(q_eq, (n, 1))
    Q[:, pos] = p[:, 0, :] + offset
    Q[:, i_psi] = psi[:, 0]
    Q_dot = np.zeros((n, LOAD.n_q))
    Q_dot[:, pos] = p[:, 1, :]
    Q_dot[:, i_psi] = psi[:, 1]
    Q_ddot = np.zeros((n, LOAD.n_q))
    Q_ddot[:, pos] = p[:, 2, :]
    Q_ddot[:, i_psi] = psi[:, 2]
    return Q, Q_dot, Q_ddot


def uav_reference_states(window: WindowLike, q_eq: np.ndarray, tracks: str, l: float):
    """(Q, Q_dot, Q_ddot) of the UAV-perspective reference, like (4.92): positions and yaw from the
    window, the other coordinates at their hover values. A load reference is lifted by l."""
    p = np.asarray(window.p_d, dtype=float)
    psi = np.asarray(window.psi_d, dtype=float)
    n = p.shape[0]
    offset = np.array([0.0, 0.0, l]) if tracks == "load" else np.zeros(3)
    pos = UAV.qs("x", "y", "z")
    i_psi = UAV.q("psi")
    Q = np.tile(q_eq, (n, 1))
    Q[:, pos] = p[:, 0, :] + offset
    Q[:, i_psi] = psi[:, 0]
    Q_dot = np.zeros((n, UAV.n_q))
    Q_dot[:, pos] = p[:, 1, :]
    Q_dot[:, i_psi] = psi[:, 1]
    Q_ddot = np.zeros((n, UAV.n_q))
    Q_ddot[:, pos] = p[:, 2, :]
    Q_ddot[:, i_psi] = psi[:, 2]
    return Q, Q_dot, Q_ddot

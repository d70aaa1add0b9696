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


def _reference_states(
    window: WindowLike, q_eq: np.ndarray, coords, position: tuple[str, ...], yaw: str, offset: np.ndarray
):
    """(Q, Q_dot, Q_ddot), each (n x n_q): positions (+ offset) and yaw with their first two
    derivatives from the window, every other coordinate at its hover value q_eq, its rates zero."""
    p = np.asarray(window.p_d, dtype=float)
    psi = np.asarray(window.psi_d, dtype=float)
    n = p.shape[0]
    pos, i_psi = coords.qs(*position), coords.q(yaw)
    if pos == list(range(pos[0], pos[0] + len(pos))):  # consecutive: a slice (no fancy indexing)
        pos = slice(pos[0], pos[0] + len(pos))
    # the three matrices in one buffer, filled by three assignments (not three per matrix)
    out = np.zeros((3, n, coords.n_q))
    out[0] = q_eq
    out[:, :, pos] = p[:, :3, :].transpose(1, 0, 2)
    out[:, :, i_psi] = psi[:, :3].T
    Q, Q_dot, Q_ddot = out
    Q[:, pos] += offset
    return Q, Q_dot, Q_ddot


def load_reference_states(window: WindowLike, q_eq: np.ndarray, tracks: str, l: float):
    """(Q, Q_dot, Q_ddot), each (n x 10), of the load-perspective reference (3.57) along a window.

    q_eq is the load-perspective hover equilibrium (its attitude, rope and tilt angles are used).
    A reference that tracks the UAV is turned into one for the load hanging plumb l below B.
    """
    offset = np.array([0.0, 0.0, -l]) if tracks == "uav" else np.zeros(3)
    return _reference_states(window, q_eq, LOAD, ("x_L", "y_L", "z_L"), "psi_L", offset)


def uav_reference_states(window: WindowLike, q_eq: np.ndarray, tracks: str, l: float):
    """(Q, Q_dot, Q_ddot) of the UAV-perspective reference, like (4.92): positions and yaw from the
    window, the other coordinates at their hover values. A load reference is lifted by l."""
    offset = np.array([0.0, 0.0, l]) if tracks == "load" else np.zeros(3)
    return _reference_states(window, q_eq, UAV, ("x", "y", "z"), "psi", offset)


class ReferenceBlock:
    """Reference states (Q, Q_dot, Q_ddot) of the steps ahead, sampled `block` steps at a time.

    A controller that needs the reference at t, t + T_s, ..., t + (n - 1) T_s every step (the EMPC's
    window (4.92)) calls the reference's window once per `block` steps instead of once per step: a
    window costs about as much for 1 point as for 100. `states(reference, t, n, l)` returns read-only
    views of the rows of the steps t .. t + (n - 1) T_s out of the block sampled at t_b, t_b + T_s, ...;
    their times are t_b + j T_s (the same instants as t + i T_s to round-off, 1e-15 s). A new block is
    sampled at t when the reference object or the rope length l [m] changed, when t is not on the
    block's grid (within `grid_tolerance_s`), or when the rows would run past the block's end.

    states_of: (reference, window, l) -> (Q, Q_dot, Q_ddot), e.g. `uav_reference_states` with its q_eq
    and the reference's `tracks`.
    """

    def __init__(self, states_of, period_s: float, block: int = 256, grid_tolerance_s: float = 1e-9):
        self._states_of = states_of
        self.period_s = float(period_s)  # T_s [s]
        self.block = int(block)  # steps sampled per window call
        self.grid_tolerance_s = float(grid_tolerance_s)  # [s]
        self._key = None  # (reference, l) of the block
        self._t_b = 0.0  # time of the block's first row [s]
        self._rows: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def clear(self) -> None:
        """Forget the block (the next call samples a new one)."""
        self._key, self._rows = None, None

    def states(self, reference, t: float, n: int, l: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Q, Q_dot, Q_ddot), each (n x n_q), of the reference at t + i T_s, i = 0 .. n - 1."""
        rows = self._rows
        if rows is not None and self._key[0] is reference and self._key[1] == l:
            j = round((t - self._t_b) / self.period_s)
            on_grid = abs(t - (self._t_b + j * self.period_s)) <= self.grid_tolerance_s
            if on_grid and 0 <= j and j + n <= rows[0].shape[0]:
                return rows[0][j : j + n], rows[1][j : j + n], rows[2][j : j + n]
        window = reference.window(t, self.period_s, max(self.block, n))
        sampled = tuple(np.ascontiguousarray(a) for a in self._states_of(reference, window, l))
        for a in sampled:
            a.flags.writeable = False
        self._rows, self._key, self._t_b = sampled, (reference, l), float(t)
        return sampled[0][:n], sampled[1][:n], sampled[2][:n]

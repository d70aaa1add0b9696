"""The reference trajectory: position of the tracked point and yaw, with derivatives up to the 4th.

`Reference.at(t)` and `Reference.window(t0, dt, n)` are what controllers read: the MPC's
trajectory x^tr, its derivatives (q^tr, q_dot^tr, q_ddot^tr of (4.92)-(4.93), (4.99)-(4.100)) and
the jerk and snap a flatness-based inner loop needs. Positions are in the thesis's inertial frame
(z up) [m], of the load's centre (`tracks == "load"`, chapter 3) or of the UAV's point B
(`tracks == "uav"`, chapter 4); yaw psi [rad] is the regulated yaw of that perspective ((A.31)
psi_L, (A.11) psi), continuous (not wrapped to +-pi).

The reference is a sequence of pieces (built by `missions.segments`), each starting and ending at
rest unless it joins a neighbour with equal derivatives; position and yaw are continuous up to the
4th derivative everywhere. Before t = 0 the start is held, after the end the last point is held
(derivatives zero).

`at`, `window` and `sample` read a table of degree-9 polynomials compiled from the pieces' exact
evaluators when the reference is built (`missions.compiled`: exact for polynomial pieces, within
1e-9 relative for positions elsewhere), so a 100-sample horizon costs one search, one Vandermonde
matrix and one matrix product whatever the segment kinds; `sample_exact` evaluates the pieces
themselves.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from typing import Literal

import numpy as np

from missions.compiled import CHANNELS, DEGREE, compile_pieces
from missions.paths import Path, Yaw
from missions.timing import ORDERS

Tracks = Literal["load", "uav"]
_POWERS = np.arange(DEGREE + 1)
_POWERS.setflags(write=False)


@dataclasses.dataclass(frozen=True)
class RefSample:
    """The reference at one time.

    t [s]; p (3,) position [m]; p_d (5, 3): rows position [m], velocity [m/s], acceleration
    [m/s^2], jerk [m/s^3], snap [m/s^4]; psi_d (5,): yaw [rad] and its derivatives [rad/s^k];
    tracks: which point p is ("load" or "uav").
    """

    t: float
    p: np.ndarray
    p_d: np.ndarray
    psi_d: np.ndarray
    tracks: Tracks

    @property
    def psi(self) -> float:
        """Yaw [rad]."""
        return float(self.psi_d[0])


@dataclasses.dataclass(frozen=True)
class RefWindow:
    """The reference at n times (an MPC horizon).

    t (n,) [s]; p_d (n, 5, 3) derivatives 0..4 of the position [m/s^k]; psi_d (n, 5) yaw
    derivatives [rad/s^k]; tracks as in `RefSample`.
    """

    t: np.ndarray
    p_d: np.ndarray
    psi_d: np.ndarray
    tracks: Tracks

    @property
    def p(self) -> np.ndarray:
        """Positions (n, 3) [m]."""
        return self.p_d[:, 0]

    @property
    def psi(self) -> np.ndarray:
        """Yaw angles (n,) [rad]."""
        return self.psi_d[:, 0]

    def __len__(self) -> int:
        return self.t.shape[0]

    def __getitem__(self, k: int) -> RefSample:
        return RefSample(t=float(self.t[k]), p=self.p_d[k, 0], p_d=self.p_d[k], psi_d=self.psi_d[k], tracks=self.tracks)


@dataclasses.dataclass(frozen=True)
class Piece:
    """One timed piece of the reference: starts at t0 [s], lasts T [s].

    segment: index of the mission segment it belongs to (None for pieces the builder inserted,
    i.e. turns in place); label: what it is, e.g. "line", "square leg 2 of 4", "turn".
    """

    t0: float
    T: float
    path: Path
    yaw: Yaw
    segment: int | None
    label: str

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p_d (n, 5, 3), psi_d (n, 5)) at times tau since the piece started, tau in [0, T]."""
        return self.path.eval(tau), self.yaw.eval(tau)


class Reference:
    """A piecewise reference; see the module docstring. Immutable once built.

    pieces: consecutive `Piece`s starting at t = 0; tracks: "load" or "uav".
    """

    def __init__(self, pieces: tuple[Piece, ...], tracks: Tracks):
        if not pieces:
            raise ValueError("a reference needs at least one piece")
        self._pieces = tuple(pieces)
        self._tracks: Tracks = tracks
        self._t_end = self._pieces[-1].t0 + self._pieces[-1].T
        self._starts, self._matrices = compile_pieces(self._pieces)
        self._lengths = np.append(self._starts[1:], self._t_end) - self._starts
        self._inverse_lengths = 1.0 / self._lengths
        self._start_list = self._starts.tolist()
        self._inverse_list = self._inverse_lengths.tolist()

    @property
    def tracks(self) -> Tracks:
        """Which point the positions are of: "load" or "uav"."""
        return self._tracks

    @property
    def duration(self) -> float:
        """Time of the last point [s]; the reference holds it afterwards."""
        return self._t_end

    @property
    def pieces(self) -> tuple[Piece, ...]:
        """The timed pieces (for plots, summaries and tests)."""
        return self._pieces

    @property
    def intervals(self) -> int:
        """Number of polynomial intervals of the compiled table (see `missions.compiled`)."""
        return int(self._starts.shape[0])

    def at(self, t: float) -> RefSample:
        """The reference at time t [s] (the same numbers as `window`, with less overhead)."""
        t = float(t)
        clipped = min(max(t, 0.0), self._t_end)
        k = bisect.bisect_right(self._start_list, clipped) - 1
        u = (clipped - self._start_list[k]) * self._inverse_list[k]
        values = (u**_POWERS @ self._matrices[k]).reshape(ORDERS, CHANNELS)
        if t < 0.0 or t > self._t_end:
            values[1:] = 0.0
        values.flags.writeable = False
        return RefSample(t=t, p=values[0, :3], p_d=values[:, :3], psi_d=values[:, 3], tracks=self._tracks)

    def window(self, t0: float, dt: float, n: int) -> RefWindow:
        """The reference at t0, t0 + dt, ..., t0 + (n-1) dt [s], vectorised."""
        if n == 1:  # the controllers' sliding samples: one point per step
            return self._evaluate_one(float(t0))
        return self._evaluate(t0 + dt * np.arange(n), monotonic=dt >= 0.0)

    def _evaluate_one(self, t: float) -> RefWindow:
        """`_evaluate` of one time t [s] with the same numbers bit for bit (the same sequential powers
        as `np.vander` and the same (1, DEGREE + 1) product), in Python floats where `_evaluate`
        spends a dozen numpy calls on one point."""
        clipped = min(max(t, 0.0), self._t_end)
        k = bisect.bisect_right(self._start_list, clipped) - 1
        u = (clipped - self._start_list[k]) * self._inverse_list[k]
        basis = [1.0] * (DEGREE + 1)
        power = u
        for j in range(1, DEGREE + 1):  # u, u*u, (u*u)*u, ... as np.multiply.accumulate in np.vander
            basis[j] = power
            power = power * u
        values = (np.array([basis]) @ self._matrices[k]).reshape(1, ORDERS, CHANNELS)
        if t < 0.0 or t > self._t_end:  # the start / last point is held: derivatives zero
            values[0, 1:] = 0.0
        values.flags.writeable = False
        times = np.array([t])
        times.flags.writeable = False
        return RefWindow(t=times, p_d=values[:, :, :3], psi_d=values[:, :, 3], tracks=self._tracks)

    def sample(self, t: np.ndarray) -> RefWindow:
        """The reference at arbitrary times t (n,) [s]."""
        return self._evaluate(np.array(t, dtype=float).reshape(-1), monotonic=False)

    def sample_exact(self, t: np.ndarray) -> RefWindow:
        """Like `sample`, from the pieces' exact evaluators instead of the compiled table (slower;
        for tests and checks of the table's accuracy)."""
        t = np.array(t, dtype=float).reshape(-1)
        clipped = np.minimum(np.maximum(t, 0.0), self._t_end)
        starts = np.array([piece.t0 for piece in self._pieces])
        index = np.searchsorted(starts, clipped, side="right") - 1
        p_d = np.empty((t.shape[0], ORDERS, 3))
        psi_d = np.empty((t.shape[0], ORDERS))
        for k in np.unique(index):
            mask = index == k
            piece = self._pieces[k]
            p_d[mask], psi_d[mask] = piece.evaluate(clipped[mask] - piece.t0)
        held = (t < 0.0) | (t > self._t_end)
        p_d[held, 1:] = 0.0
        psi_d[held, 1:] = 0.0
        return RefWindow(t=t, p_d=p_d, psi_d=psi_d, tracks=self._tracks)

    def _evaluate(self, t: np.ndarray, monotonic: bool) -> RefWindow:
        n = t.shape[0]
        if n == 0:
            return RefWindow(t=t, p_d=np.zeros((0, ORDERS, 3)), psi_d=np.zeros((0, ORDERS)), tracks=self._tracks)
        clipped = np.minimum(np.maximum(t, 0.0), self._t_end)
        index = np.searchsorted(self._starts, clipped, side="right") - 1  # >= 0 since clipped >= 0
        first, last = index[0], index[-1]
        if first == last and (monotonic or n < 2 or not np.any(index != first)):
            u = (clipped - self._starts[first]) * self._inverse_lengths[first]
            values = np.vander(u, DEGREE + 1, increasing=True) @ self._matrices[first]
        else:
            u = (clipped - self._starts[index]) * self._inverse_lengths[index]
            basis = np.vander(u, DEGREE + 1, increasing=True)
            bounds = np.flatnonzero(index[1:] != index[:-1]) + 1
            if len(bounds) <= 2:  # a few intervals: one product each
                values = np.empty((n, ORDERS * CHANNELS))
                for a, b in zip([0, *bounds.tolist()], [*bounds.tolist(), n], strict=False):
                    values[a:b] = basis[a:b] @ self._matrices[index[a]]
            else:  # many: one batched product over gathered matrices
                values = np.matmul(basis[:, None, :], self._matrices[index])[:, 0]
        values = values.reshape(n, ORDERS, CHANNELS)
        if monotonic:
            outside = t[0] < 0.0 or t[-1] > self._t_end
        else:
            outside = t.min() < 0.0 or t.max() > self._t_end
        if outside:  # the start / last point is held: derivatives zero
            values[(t < 0.0) | (t > self._t_end), 1:] = 0.0
        values.flags.writeable = False
        t.flags.writeable = False
        return RefWindow(t=t, p_d=values[:, :, :3], psi_d=values[:, :, 3], tracks=self._tracks)


class ConstantReference:
    """A reference that holds one point: `position` (3,) [m] and yaw `psi` [rad], every derivative
    zero, of the point `tracks` ("uav": B, "load": the load's centre), for `duration` [s] (inf:
    forever). The `Reference` interface (`at`, `window`, `sample`) with the same sample and window
    types; e.g. the companion's OFFBOARD hold and the controllers' hover tests."""

    def __init__(self, position, psi: float = 0.0, tracks: Tracks = "uav", duration: float = math.inf):
        if tracks not in ("load", "uav"):
            raise ValueError(f"tracks must be 'load' or 'uav', got {tracks!r}")
        self._p_d = np.zeros((ORDERS, 3))
        self._p_d[0] = np.asarray(position, dtype=float).reshape(3)
        self._psi_d = np.zeros(ORDERS)
        self._psi_d[0] = float(psi)
        for a in (self._p_d, self._psi_d):
            a.flags.writeable = False
        self._tracks: Tracks = tracks
        self.duration = float(duration)

    @property
    def tracks(self) -> Tracks:
        """Which point the position is of: "load" or "uav"."""
        return self._tracks

    @property
    def position(self) -> np.ndarray:
        """The point held (3,) [m]."""
        return self._p_d[0]

    @property
    def psi(self) -> float:
        """The yaw held [rad]."""
        return float(self._psi_d[0])

    def at(self, t: float) -> RefSample:
        """The reference at time t [s]: the point, at rest."""
        return RefSample(t=float(t), p=self._p_d[0], p_d=self._p_d, psi_d=self._psi_d, tracks=self._tracks)

    def window(self, t0: float, dt: float, n: int) -> RefWindow:
        """The reference at t0, t0 + dt, ..., t0 + (n-1) dt [s]."""
        return self.sample(t0 + dt * np.arange(n))

    def sample(self, t: np.ndarray) -> RefWindow:
        """The reference at arbitrary times t (n,) [s]."""
        t = np.array(t, dtype=float).reshape(-1)
        n = t.shape[0]
        return RefWindow(
            t=t,
            p_d=np.broadcast_to(self._p_d, (n, ORDERS, 3)),
            psi_d=np.broadcast_to(self._psi_d, (n, ORDERS)),
            tracks=self._tracks,
        )

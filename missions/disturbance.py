"""External disturbance forces d(t) = [d_B, d_L]: on the UAV's point B and on the load [N].

Both are 3-vectors in the inertial frame I (z up), the disturbance vector d of the state equations
(A.30)/(A.49), as in Figure 3.3 (gusts on the load, chapter 3) and Figure 4.6 (gusts on the UAV,
chapter 4). A profile is the sum (superposition) of pieces, each acting on one body:

- `ConstantForce`: F on [start, end) (end = inf: forever); steps at both edges.
- `RampForce`: rises linearly from 0 at `start` to F at start + duration, holds F until `end`.
- `GustForce`: the "1 - cosine" discrete gust shape: F (1 - cos(pi s / rise)) / 2 over the rise
  time, F for `hold` seconds, then back to 0 along the mirrored shape over the fall time; with
  hold = 0 it is a single smooth pulse. Continuous with a continuous first derivative.

`DisturbanceProfile(t)` returns (6,), `.sample(t)` (n, 6); both are plain numpy, no state.

Each piece also gives its `support` (t_on, t_off) [s]: its envelope is exactly 0 for t <= t_on and
for t >= t_off, so `sample` leaves out the pieces whose support a batch of times misses. The plant
samples d at every 1 ms sub-step, and the three gusts of a thesis mission act over half of it: this
halves the plant's time outside the compiled integrator, with the same numbers bit for bit (an
envelope that is exactly 0 adds nothing; a -0.0 product added to 0.0 gives 0.0).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from types import MappingProxyType
from typing import Literal

import numpy as np

Body = Literal["uav", "load"]
_COLUMNS = MappingProxyType({"uav": slice(0, 3), "load": slice(3, 6)})


@dataclasses.dataclass(frozen=True, eq=False)
class ConstantForce:
    """F (3,) [N] on `body` for start <= t < end [s]."""

    body: Body
    force: np.ndarray
    start: float = 0.0
    end: float = math.inf

    def envelope(self, t: np.ndarray) -> np.ndarray:
        return ((t >= self.start) & (t < self.end)).astype(float)

    @property
    def support(self) -> tuple[float, float]:
        """(t_on, t_off) [s]: the envelope is 0 for t < start and t >= end (t_on is just below start)."""
        return math.nextafter(self.start, -math.inf), self.end


@dataclasses.dataclass(frozen=True, eq=False)
class RampForce:
    """Linear rise of F (3,) [N] on `body` over [start, start + duration] [s], held until end [s]."""

    body: Body
    force: np.ndarray
    start: float
    duration: float
    end: float = math.inf

    def envelope(self, t: np.ndarray) -> np.ndarray:
        rise = np.clip((t - self.start) / self.duration, 0.0, 1.0)
        return np.where(t < self.end, rise, 0.0)

    @property
    def support(self) -> tuple[float, float]:
        """(t_on, t_off) [s]: the envelope is 0 for t <= start (t - start <= 0) and t >= end."""
        return self.start, self.end


@dataclasses.dataclass(frozen=True, eq=False)
class GustForce:
    """Sustained 1-cosine gust of peak F (3,) [N] on `body`: rise, hold, fall [s] from `start` [s]."""

    body: Body
    force: np.ndarray
    start: float
    rise: float
    hold: float = 0.0
    fall: float | None = None

    @property
    def fall_time(self) -> float:
        """Fall time [s] (the rise time unless given)."""
        return self.rise if self.fall is None else self.fall

    @property
    def end(self) -> float:
        """When the gust has died out [s]."""
        return self.start + self.rise + self.hold + self.fall_time

    def envelope(self, t: np.ndarray) -> np.ndarray:
        s = t - self.start
        up = 0.5 * (1.0 - np.cos(math.pi * np.clip(s / self.rise, 0.0, 1.0)))
        s_down = s - self.rise - self.hold
        down = 0.5 * (1.0 + np.cos(math.pi * np.clip(s_down / self.fall_time, 0.0, 1.0)))
        return np.where(s_down <= 0.0, up, down)

    @property
    def support(self) -> tuple[float, float]:
        """(t_on, t_off) [s]: the envelope is 0 for t <= start (1 - cos 0 = 0) and, once the fall has
        ended, 0.5 (1 + cos pi) = 0. t_off is `end` plus a margin of 1e-9 (1 + |end|) s, far above
        the round-off of s_down / fall, so that the clipped ratio is surely 1 there."""
        return self.start, self.end + 1e-9 * (1.0 + abs(self.end))


DisturbancePiece = ConstantForce | RampForce | GustForce


@dataclasses.dataclass(frozen=True)
class DisturbanceProfile:
    """d(t) = sum of the pieces: [d_B (3), d_L (3)] inertial forces [N] on B and on the load."""

    pieces: tuple[DisturbancePiece, ...] = ()

    def __call__(self, t: float) -> np.ndarray:
        """d(t), shape (6,) [N]."""
        return self.sample(np.array([float(t)]))[0]

    def sample(self, t: np.ndarray) -> np.ndarray:
        """d at the times t (n,) [s], shape (n, 6) [N]; the pieces whose `support` the times miss
        are left out (module docstring)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.zeros((t.shape[0], 6))
        if t.shape[0] == 0:
            return out
        first, last = float(t.min()), float(t.max())
        for piece, (t_on, t_off) in zip(self.pieces, self._supports, strict=True):
            if last <= t_on or first >= t_off:
                continue
            out[:, _COLUMNS[piece.body]] += piece.envelope(t)[:, None] * piece.force
        return out

    @functools.cached_property
    def _supports(self) -> tuple[tuple[float, float], ...]:
        """The pieces' `support`s, computed once (the profile is immutable)."""
        return tuple(piece.support for piece in self.pieces)

    @property
    def is_zero(self) -> bool:
        """True if no force ever acts."""
        return not any(np.any(piece.force != 0.0) for piece in self.pieces)

    def active_until(self) -> float:
        """Time after which d is constant [s] (inf if a piece lasts forever)."""
        ends = [piece.end for piece in self.pieces]
        return max(ends, default=0.0)

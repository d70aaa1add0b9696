"""A reference that starts from a moving vehicle: the brake, the way to a plan's start, the join.

A mission file's reference starts at rest at its initial point, and a MAVLink mission is built from
where the vehicle is. But MISSION mode can start while the vehicle still moves (climbing at the
take-off speed, braking from a previous leg): a reference at rest there would ask the controllers
to stop the vehicle at once. So a mission flown from a state (position p0 [m], velocity v0 [m/s],
yaw psi0 [rad], yaw rate r0 [rad/s] of the tracked point) starts with

1. a **brake** piece (when |v0| or |r0| is not negligible): per axis the degree-9 polynomial in
   u = tau / T with p(0) = p0, p'(0) = v0, zero acceleration, jerk and snap at the start, and rest
   (velocity to snap zero) at p(T) = p0 + v0 T / 2:

       p(u) = p0 + (v0 T / 2) S(u) + v0 T B(u),   B(u) = u - 70 u^5 + 224 u^6 - 280 u^7 + 160 u^8 - 35 u^9

   (S the smootherstep of `missions.timing`; B has B'(0) = 1 and every other derivative 0..4 zero at
   both ends). The stop point v0 T / 2 is the one that minimises the peak deceleration of this
   family: |p''| <= BRAKE_PEAK |v0| / T with BRAKE_PEAK = 35/16, and the velocity falls monotonically
   from v0 to 0 (no reversal). T is chosen so that the peak deceleration is BRAKE_ACCELERATION
   (and the yaw's BRAKE_YAW_ACCELERATION), at least MIN_BRAKE_S. The same polynomial brakes the yaw.
2. for a plan with a fixed start (a mission file), a **line** from the stop point to the plan's
   start point, rest to rest (smootherstep), its duration from the horizontal and vertical speed
   limits and the turn rate, the yaw ramped to the plan's initial yaw on the way (none when the stop
   point is within `AT_START_M` and `AT_START_RAD` of it);
3. the plan's own pieces, shifted in time.

The inserted pieces have `segment = None` (like the turns the segment builder inserts), so the
item or segment bookkeeping of the plan (`Mission.segment_origins`) is unchanged; only the times move.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from missions.paths import PolyPath, YawConst, YawRamp
from missions.reference import Piece, Reference
from missions.timing import ORDERS, SMOOTHERSTEP, SMOOTHERSTEP_PEAK_RATE, poly_derivative_table

BRAKE_ACCELERATION = 1.0  # peak deceleration of the brake piece [m/s^2] (about a tenth of g)
BRAKE_YAW_ACCELERATION = 1.0  # peak yaw deceleration [rad/s^2] (the stabiliser's yaw_acc_max)
BRAKE_PEAK = 35.0 / 16.0  # max |p''(tau)| T / |v0| of the brake polynomial [-]
BRAKE_STOP_FRACTION = 0.5  # p(T) - p0 = BRAKE_STOP_FRACTION v0 T
MIN_BRAKE_S = 0.5  # shortest brake [s]
AT_REST_SPEED = 1e-3  # below this speed [m/s] and yaw rate [rad/s] no brake is inserted
AT_START_M = 0.02  # the way to a plan's start is left out closer than this [m] ...
AT_START_RAD = 0.02  # ... and this yaw difference [rad]
MIN_LINE_S = 1.0  # shortest way to a plan's start [s]
#: B(u) of the module docstring, ascending powers of u.
BRAKE_VELOCITY_BASIS = np.array([0.0, 1.0, 0.0, 0.0, 0.0, -70.0, 224.0, -280.0, 160.0, -35.0])
BRAKE_VELOCITY_BASIS.setflags(write=False)


@dataclasses.dataclass(frozen=True)
class MovingStart:
    """Where a flown mission starts: the tracked point's position p (3,) [m] and velocity v (3,)
    [m/s], yaw psi [rad] and yaw rate r [rad/s] (thesis frame, z up)."""

    p: tuple[float, float, float]
    v: tuple[float, float, float] = (0.0, 0.0, 0.0)
    psi: float = 0.0
    r: float = 0.0

    @property
    def moving(self) -> bool:
        return float(np.linalg.norm(self.v)) > AT_REST_SPEED or abs(self.r) > AT_REST_SPEED


@dataclasses.dataclass(frozen=True, eq=False)
class YawPoly:
    """psi(tau) = sum_k c_k u^k, u = tau / T: a yaw profile of polynomial form; coeffs (d+1,) [rad]."""

    coeffs: np.ndarray
    T: float

    def __post_init__(self):
        table = poly_derivative_table(np.asarray(self.coeffs, dtype=float), ORDERS)  # (5, d+1) in powers of u
        table = table / (self.T ** np.arange(ORDERS))[:, None]
        object.__setattr__(self, "_matrix", np.ascontiguousarray(table.T))

    def eval(self, tau: np.ndarray) -> np.ndarray:
        """Yaw derivatives 0..4, shape (n, 5)."""
        basis = np.vander(np.asarray(tau, dtype=float) * (1.0 / self.T), len(self.coeffs), increasing=True)
        return basis @ self._matrix


def brake_duration(v0, r0: float = 0.0) -> float:
    """T [s] of the brake from speed |v0| [m/s] and yaw rate r0 [rad/s] (module docstring)."""
    speed = float(np.linalg.norm(np.asarray(v0, dtype=float)))
    return max(
        MIN_BRAKE_S, BRAKE_PEAK * speed / BRAKE_ACCELERATION, BRAKE_PEAK * abs(float(r0)) / BRAKE_YAW_ACCELERATION
    )


def brake_coefficients(p0, v0, T: float, p_end=None) -> np.ndarray:
    """(10, k) coefficients in u = tau / T of the brake from p0 (k,) with velocity v0 (k,) [m/s] to
    rest at p_end (default the natural stop p0 + v0 T / 2): p0 + (p_end - p0) S(u) + v0 T B(u)."""
    p0 = np.atleast_1d(np.asarray(p0, dtype=float))
    v0 = np.atleast_1d(np.asarray(v0, dtype=float))
    p_end = p0 + BRAKE_STOP_FRACTION * v0 * T if p_end is None else np.atleast_1d(np.asarray(p_end, dtype=float))
    coeffs = np.outer(SMOOTHERSTEP, p_end - p0) + np.outer(BRAKE_VELOCITY_BASIS, v0 * T)
    coeffs[0] += p0
    return coeffs


def stop_point(start: MovingStart) -> tuple[np.ndarray, float]:
    """(position (3,) [m], yaw [rad]) where the brake from `start` ends (the start itself at rest)."""
    if not start.moving:
        return np.array(start.p, dtype=float), float(start.psi)
    T = brake_duration(start.v, start.r)
    p = np.asarray(start.p, dtype=float) + BRAKE_STOP_FRACTION * np.asarray(start.v, dtype=float) * T
    return p, float(start.psi) + BRAKE_STOP_FRACTION * float(start.r) * T


def brake_piece(start: MovingStart, end: tuple | None = None, t0: float = 0.0) -> Piece | None:
    """The brake piece from `start` (module docstring, item 1) to rest at end = (position (3,) [m],
    yaw [rad]) (default `stop_point(start)`; a given end a few mm away, e.g. the stop point rounded,
    changes the peak deceleration negligibly); None when `start` is at rest."""
    if not start.moving:
        return None
    T = brake_duration(start.v, start.r)
    p_end, psi_end = stop_point(start) if end is None else end
    coeffs = brake_coefficients(start.p, start.v, T, p_end)
    yaw = brake_coefficients([start.psi], [start.r], T, [psi_end])[:, 0]
    return Piece(t0=t0, T=T, path=PolyPath(coeffs, T), yaw=YawPoly(yaw, T), segment=None, label="brake")


def way_to(
    a: np.ndarray,
    psi_a: float,
    b: np.ndarray,
    psi_b: float,
    *,
    cruise_speed: float,
    climb_speed: float,
    descent_speed: float,
    turn_rate: float,
    t0: float = 0.0,
) -> Piece | None:
    """The rest-to-rest line from (a, psi_a) to (b, psi_b) (module docstring, item 2), None when
    they are within AT_START_M and AT_START_RAD. Peak speeds: cruise_speed horizontally,
    climb_speed / descent_speed vertically [m/s], turn_rate [rad/s] for the yaw (from psi_a to psi_b as given: put them on one branch)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = b - a
    turn = float(psi_b) - float(psi_a)
    if float(np.linalg.norm(d)) < AT_START_M and abs(turn) < AT_START_RAD:
        return None
    vertical = climb_speed if d[2] > 0 else descent_speed
    T = SMOOTHERSTEP_PEAK_RATE * max(
        float(np.hypot(d[0], d[1])) / cruise_speed, abs(float(d[2])) / vertical, abs(turn) / turn_rate
    )
    T = max(T, MIN_LINE_S)
    coeffs = np.outer(SMOOTHERSTEP, d)
    coeffs[0] += a
    yaw = YawRamp(float(psi_a), turn, T) if abs(turn) > 0.0 else YawConst(float(psi_a))
    return Piece(t0=t0, T=T, path=PolyPath(coeffs, T), yaw=yaw, segment=None, label="way to the mission start")


def prepend(head: list[Piece], reference: Reference, from_t: float = 0.0) -> Reference:
    """`head` (consecutive pieces from t = 0) followed by `reference` from its time `from_t` on (a
    piece boundary, e.g. where an item starts; earlier pieces are dropped), shifted to start where
    `head` ends. `reference` unchanged when `head` is empty and from_t is 0."""
    rest = [p for p in reference.pieces if p.t0 + p.T > from_t + 1e-9]
    if not head and (not rest or abs(rest[0].t0) < 1e-12):
        return reference
    if rest and abs(rest[0].t0 - from_t) > 1e-6:
        raise ValueError(f"t = {from_t:.6g} s is not a piece boundary of the reference")
    shift = (head[-1].t0 + head[-1].T if head else 0.0) - (rest[0].t0 if rest else 0.0)
    pieces = list(head) + [dataclasses.replace(p, t0=p.t0 + shift) for p in rest]
    return Reference(tuple(pieces), reference.tracks)


def from_moving_start(
    start: MovingStart,
    reference: Reference,
    *,
    from_t: float = 0.0,
    cruise_speed: float,
    climb_speed: float,
    descent_speed: float,
    turn_rate: float,
) -> Reference:
    """`reference` (from its time `from_t` on) flown from `start`: brake, way to its point at from_t,
    then its pieces (module docstring). The reference itself when `start` is at rest there."""
    target = reference.at(from_t)
    goal, psi_goal = np.asarray(target.p, dtype=float), float(target.psi)
    _, psi_stop = stop_point(start)  # the head's yaw on the branch nearest the plan's (yaw is not wrapped)
    start = dataclasses.replace(start, psi=start.psi + 2.0 * math.pi * round((psi_goal - psi_stop) / (2.0 * math.pi)))
    p_stop, psi_stop = stop_point(start)
    line = way_to(
        p_stop,
        psi_stop,
        goal,
        psi_goal,
        cruise_speed=cruise_speed,
        climb_speed=climb_speed,
        descent_speed=descent_speed,
        turn_rate=turn_rate,
    )
    # a brake that ends (within the tolerance) at the plan's point ends there exactly
    brake = brake_piece(start, None if line is not None else (goal, psi_goal))
    head = [brake] if brake is not None else []
    if line is not None:
        head.append(dataclasses.replace(line, t0=brake.T if brake is not None else 0.0))
    return prepend(head, reference, from_t)

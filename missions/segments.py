"""Builds a `Reference` from validated segment specs (see `missions.schema`).

Decisions (also in the README section):

- Every segment kind except `polynomial` (parameter: time) and `sinusoid` (ramp: 0) is timed
  rest-to-rest with the 9th-order smootherstep (`missions.timing`): it starts and ends with zero
  velocity, acceleration, jerk and snap, so consecutive segments join with position continuous up
  to the 4th derivative. `speed` is the segment's peak speed: T = (315/128) L / speed.
- Segments must join: each starts where the previous one ends (or, for the first, at the initial
  position of the tracked point) and, for segments that do not start at rest, with the same
  velocity, acceleration and jerk; otherwise the mission is refused naming
  `reference.segments[i].start`. The first segment must start at rest and the last must end at
  rest, since the reference holds its start before t = 0 and its last point after the end.
- Yaw is continuous (not wrapped). Where a segment's yaw profile starts at another angle than the
  previous segment ended with (a `constant` psi, a `head_on` heading after a corner), a turn in
  place is inserted: a hold with a smootherstep yaw ramp of peak rate `turn_rate`, lasting
  max(1 s, (315/128) |delta psi| / turn_rate). It needs the path at rest at the joint. A head-on
  line whose heading differs by at most 0.01 rad from the yaw ramps to it over the line instead.
- `head_on` uses the tangent of the path's geometry, so it is defined at the ends of rest-to-rest
  segments; on segments without horizontal motion (hold, take-off, landing, vertical lines) it keeps
  the yaw; where the horizontal tangent vanishes or turns abruptly inside a segment it is refused.
- `takeoff` climbs vertically to `altitude`; `land` descends vertically to the ground height of the
  tracked point (z = 0 for the load's centre, the vehicle's gear clearance for B).
- `square`: starts at the current point, first leg along `heading`, turning left (`ccw`) or right
  (`cw`), back to the start; with corner_radius r > 0 the corners are quarter circles, each leg
  and each arc a rest-to-rest piece, and the start point is r from the (virtual) first corner.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from missions.errors import MissionError, join_path
from missions.paths import (
    ArcGeometry,
    ComposedPath,
    Geometry,
    PolyGeometry,
    PolyPath,
    SineGeometry,
    YawConst,
    YawHeading,
    YawRamp,
    heading_table,
    nearest_branch,
)
from missions.reference import Piece, Reference, Tracks
from missions.schema import (
    HoldSpec,
    LandSpec,
    LineSpec,
    PolynomialSpec,
    SinusoidSpec,
    SquareSpec,
    TakeoffSpec,
    YawConstantSpec,
    YawHeadOnSpec,
    YawRampSpec,
)
from missions.timing import SMOOTHERSTEP, SMOOTHERSTEP_PEAK_RATE, LinearTime, RampedTime, SmoothTime, TimeLaw, UnitTime

POSITION_TOLERANCE = 1e-6  # [m] segments closer than this join
YAW_TOLERANCE = 1e-9  # [rad]
MIN_TURN_TIME = 1.0  # [s]
HEAD_ON_ABSORB = 0.01  # [rad] smaller head-on heading changes ramp over the segment instead of a turn
_NAMES = ("position", "velocity", "acceleration", "jerk", "snap")
_UNITS = ("m", "m/s", "m/s^2", "m/s^3", "m/s^4")
_YAW_UNITS = ("rad", "rad/s", "rad/s^2", "rad/s^3", "rad/s^4")

#: locate(i) -> (file, field path) of segment i, for error messages.
Locator = Callable[[int], tuple[str, str]]


@dataclasses.dataclass(frozen=True)
class _Motion:
    """What head-on follows on a piece: nothing, a fixed heading, an arc, or a sampled tangent."""

    kind: str  # "none" | "const" | "arc" | "table"
    heading: float = 0.0
    sweep: float = 0.0
    geometry: Geometry | None = None
    law: TimeLaw | None = None


def build_reference(
    segments: Sequence,
    *,
    tracks: Tracks,
    start: np.ndarray,
    psi0: float,
    z_ground: float,
    default_yaw=None,
    turn_rate: float = 1.0,
    locate: Locator,
) -> Reference:
    """The reference through `segments`, from the tracked point's initial position `start` (3,) [m]
    and yaw psi0 [rad]; z_ground [m] is where `land` ends. Raises MissionError."""
    builder = _Builder(
        tracks,
        np.asarray(start, float),
        psi0,
        z_ground,
        default_yaw or YawConstantSpec(kind="constant"),
        turn_rate,
        locate,
    )
    for i, spec in enumerate(segments):
        builder.segment(i, spec)
    return builder.finish(len(segments) - 1)


def line_coefficients(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Coefficients in u of a + (b - a) S(u), shape (10, 3)."""
    coeffs = np.outer(SMOOTHERSTEP, b - a)
    coeffs[0] += a
    return coeffs


def _fmt(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in np.asarray(v).ravel()) + "]"


class _Builder:
    def __init__(self, tracks, start, psi0, z_ground, default_yaw, turn_rate, locate):
        self.tracks = tracks
        self.z_ground = z_ground
        self.default_yaw = default_yaw
        self.turn_rate = turn_rate
        self.locate = locate
        self.pieces: list[Piece] = []
        self.t = 0.0
        self.p_end = np.zeros((5, 3))
        self.p_end[0] = start
        self.psi_end = np.zeros(5)
        self.psi_end[0] = psi0

    # ------------------------------------------------------------------------------------ helpers
    @property
    def p(self) -> np.ndarray:
        return self.p_end[0].copy()

    @property
    def psi(self) -> float:
        return float(self.psi_end[0])

    def fail(self, i: int, field: str, problem: str):
        file, path = self.locate(i)
        raise MissionError(file, join_path(path, field) if field else path, problem)

    def previous(self) -> str:
        return "the previous segment ends" if self.pieces else f"the initial position of the {self.tracks} is"

    def add(self, i: int, path, yaw, T: float, label: str) -> None:
        """Append a piece after checking it joins the reference so far (inserting a turn if needed)."""
        p_d = path.eval(np.array([0.0, T]))
        psi_d = yaw.eval(np.array([0.0, T]))
        start = p_d[0]
        gap = float(np.linalg.norm(start[0] - self.p_end[0]))
        if gap > POSITION_TOLERANCE:
            self.fail(
                i,
                "start",
                f"starts at {_fmt(start[0])} m but {self.previous()} at {_fmt(self.p_end[0])} m ({gap:.3g} m apart)",
            )
        for k in (1, 2, 3):
            jump = float(np.max(np.abs(start[k] - self.p_end[k])))
            if jump > 1e-6 * max(1.0, float(np.max(np.abs(start[k]))), float(np.max(np.abs(self.p_end[k])))):
                if self.pieces:
                    self.fail(
                        i,
                        "start",
                        f"the {_NAMES[k]} jumps from {_fmt(self.p_end[k])} to {_fmt(start[k])} {_UNITS[k]} at the joint (t = {self.t:.6g} s); segments must join smoothly (start at rest, use `ramp` on a sinusoid or `parameter: normalised` on a polynomial, or match the previous segment's derivatives)",
                    )
                self.fail(
                    i,
                    "start",
                    f"the first segment must start at rest (the reference holds its start before t = 0), but its {_NAMES[k]} is {_fmt(start[k])} {_UNITS[k]} (use `ramp` on a sinusoid or `parameter: normalised` on a polynomial)",
                )
        delta = float(psi_d[0, 0] - self.psi_end[0])
        if abs(delta) > YAW_TOLERANCE:
            at_rest = np.allclose(self.p_end[1:], 0.0, atol=1e-9) and np.allclose(start[1:], 0.0, atol=1e-9)
            yaw_rest = np.allclose(self.psi_end[1:], 0.0, atol=1e-9) and np.allclose(psi_d[0, 1:], 0.0, atol=1e-9)
            if not (at_rest and yaw_rest):
                self.fail(
                    i,
                    "yaw",
                    f"the yaw jumps from {self.psi:.6g} to {psi_d[0, 0]:.6g} rad at the joint (t = {self.t:.6g} s) while moving, so no turn in place can be inserted",
                )
            T_turn = max(MIN_TURN_TIME, SMOOTHERSTEP_PEAK_RATE * abs(delta) / self.turn_rate)
            self._append(PolyPath(self.p[None, :], T_turn), YawRamp(self.psi, delta, T_turn), T_turn, i, "turn")
        for k in (1, 2, 3):
            jump = abs(float(psi_d[0, k] - self.psi_end[k]))
            if jump > 1e-6 * max(1.0, abs(float(psi_d[0, k])), abs(float(self.psi_end[k]))):
                self.fail(
                    i,
                    "yaw",
                    f"the yaw {_NAMES[k]} jumps from {self.psi_end[k]:.6g} to {psi_d[0, k]:.6g} {_YAW_UNITS[k]} at the joint (t = {self.t:.6g} s)",
                )
        self._check_ground(i, path, T)
        self._append(path, yaw, T, i, label)

    def _append(self, path, yaw, T, i, label):
        self.pieces.append(Piece(t0=self.t, T=T, path=path, yaw=yaw, segment=i, label=label))
        self.p_end = path.eval(np.array([T]))[0].copy()
        self.psi_end = yaw.eval(np.array([T]))[0].copy()
        self.t += T

    def _check_ground(self, i, path, T):
        tau = np.linspace(0.0, T, 257)
        z = path.eval(tau)[:, 0, 2]
        k = int(np.argmin(z))
        if z[k] < self.z_ground - 1e-6:
            self.fail(
                i,
                "",
                f"goes below the ground: the {self.tracks} would be at z = {z[k]:.4g} m at t = {self.t + tau[k]:.4g} s (its ground height is {self.z_ground:g} m)",
            )

    def timed(self, i: int, spec, length: float, what: str) -> float:
        """Duration [s] of a rest-to-rest piece of `length` [m] from spec.duration or spec.speed."""
        if spec.duration is not None:
            return float(spec.duration)
        if length < 1e-9:
            self.fail(
                i, "speed", f"the {what} has zero length, so a speed gives no duration; use hold or give a duration"
            )
        return SMOOTHERSTEP_PEAK_RATE * length / float(spec.speed)

    def yaw(
        self,
        i: int,
        spec,
        T_segment: float,
        motion: _Motion,
        psi_segment: float,
        offset: float = 0.0,
        T_piece: float | None = None,
    ):
        """The yaw evaluator of one piece of segment i (offset [s]: piece start within the segment)."""
        spec = spec if spec is not None else self.default_yaw
        if isinstance(spec, YawConstantSpec):
            value = psi_segment if spec.psi is None else float(spec.psi)
            if spec.shortest:
                value = nearest_branch(value, psi_segment)
            return YawConst(value)
        if isinstance(spec, YawRampSpec):
            T_r = float(spec.duration) if spec.duration is not None else T_segment
            if T_r > T_segment + 1e-9:
                self.fail(i, "yaw.duration", f"the yaw ramp ({T_r:g} s) is longer than the segment ({T_segment:.6g} s)")
            target = nearest_branch(float(spec.target), psi_segment) if spec.shortest else float(spec.target)
            return YawRamp(psi_segment, target - psi_segment, T_r, offset)
        assert isinstance(spec, YawHeadOnSpec)
        off = float(spec.offset)
        if motion.kind == "none":
            return YawConst(self.psi)
        if motion.kind == "const":
            heading = nearest_branch(motion.heading + off, self.psi)
            if 0.0 < abs(heading - self.psi) <= HEAD_ON_ABSORB and T_piece is None:
                return YawRamp(self.psi, heading - self.psi, T_segment)  # no turn for a hair's breadth
            return YawConst(heading)
        if motion.kind == "arc":
            return YawRamp(nearest_branch(motion.heading + off, self.psi), motion.sweep, float(T_piece))
        table = heading_table(motion.geometry, motion.law.theta_range)
        if not table.defined:
            return YawConst(self.psi)
        if table.problem:
            lo, hi = motion.law.theta_range
            share = (table.where - lo) / (hi - lo) if hi > lo else 0.0
            self.fail(
                i,
                "yaw",
                f"head_on is undefined on this segment: {table.problem} at {share:.0%} of its path; use constant or ramp yaw",
            )
        first = float(table.psi[0]) + off
        shift = nearest_branch(first, self.psi) - first
        return YawHeading(motion.geometry, motion.law, off, table.theta, table.psi + off + shift)

    # ---------------------------------------------------------------------------------- segments
    def segment(self, i: int, spec) -> None:
        if spec.start is not None:
            given = np.array(spec.start, float)
            gap = float(np.linalg.norm(given - self.p))
            if gap > POSITION_TOLERANCE and not isinstance(spec, (PolynomialSpec, SinusoidSpec)):
                self.fail(
                    i, "start", f"is {_fmt(given)} m but {self.previous()} at {_fmt(self.p)} m ({gap:.3g} m apart)"
                )
        handler = {
            HoldSpec: self.hold,
            TakeoffSpec: self.takeoff,
            LandSpec: self.land,
            LineSpec: self.line,
            PolynomialSpec: self.polynomial,
            SinusoidSpec: self.sinusoid,
            SquareSpec: self.square,
        }[type(spec)]
        handler(i, spec)
        if spec.start is not None and isinstance(spec, (PolynomialSpec, SinusoidSpec)):
            first = next(piece for piece in self.pieces if piece.segment == i and piece.label != "turn")
            actual = first.path.eval(np.array([0.0]))[0, 0]
            if np.linalg.norm(actual - np.array(spec.start)) > POSITION_TOLERANCE:
                self.fail(i, "start", f"is {_fmt(spec.start)} m but the segment's own start is {_fmt(actual)} m")

    def hold(self, i: int, spec: HoldSpec) -> None:
        T = float(spec.duration)
        psi0 = self.psi
        self.add(i, PolyPath(self.p[None, :], T), self.yaw(i, spec.yaw, T, _Motion("none"), psi0), T, "hold")

    def _straight(self, i, spec, target, label, what):
        a = self.p
        T = self.timed(i, spec, float(np.linalg.norm(target - a)), what)
        d = target - a
        motion = _Motion("const", heading=math.atan2(d[1], d[0])) if np.hypot(d[0], d[1]) > 1e-9 else _Motion("none")
        yaw = self.yaw(i, spec.yaw, T, motion, self.psi)
        self.add(i, PolyPath(line_coefficients(a, target), T), yaw, T, label)

    def takeoff(self, i: int, spec: TakeoffSpec) -> None:
        z = float(spec.altitude)
        if z <= self.p[2] + 1e-9:
            self.fail(
                i, "altitude", f"{z:g} m is not above the current altitude of the {self.tracks} ({self.p[2]:.6g} m)"
            )
        self._straight(i, spec, np.array([self.p[0], self.p[1], z]), "takeoff", "take-off")

    def land(self, i: int, spec: LandSpec) -> None:
        if self.p[2] <= self.z_ground + 1e-9:
            self.fail(i, "", f"the {self.tracks} is already on the ground (z = {self.p[2]:.6g} m)")
        self._straight(i, spec, np.array([self.p[0], self.p[1], self.z_ground]), "land", "landing")

    def line(self, i: int, spec: LineSpec) -> None:
        target = np.array(spec.to, float) if spec.to is not None else self.p + np.array(spec.by, float)
        self._straight(i, spec, target, "line", "line")

    def polynomial(self, i: int, spec: PolynomialSpec) -> None:
        T = float(spec.duration)
        given = {"x": spec.coefficients.x, "y": spec.coefficients.y, "z": spec.coefficients.z}
        degree = (
            max(len(c) for c in given.values() if c is not None) if any(c is not None for c in given.values()) else 0
        )
        coeffs = np.zeros((degree + 1, 3))
        for axis, name in enumerate("xyz"):
            values = given[name] if given[name] is not None else [self.p[axis]]
            coeffs[: len(values), axis] = values
        if spec.parameter == "time":
            coeffs_u = coeffs * (T ** np.arange(degree + 1))[:, None]
            geometry = PolyGeometry(coeffs_u)
            path = PolyPath(coeffs_u, T)
            law: TimeLaw = UnitTime(T)
        else:
            geometry = PolyGeometry(coeffs)
            law = SmoothTime(T)
            path = ComposedPath(geometry, law)
        yaw = self.yaw(i, spec.yaw, T, _Motion("table", geometry=geometry, law=law), self.psi)
        self.add(i, path, yaw, T, "polynomial")

    def sinusoid(self, i: int, spec: SinusoidSpec) -> None:
        T = float(spec.duration)
        geometry = SineGeometry(
            centre=np.array(spec.centre, float),
            amplitude=np.array(spec.amplitude, float),
            omega=2.0 * math.pi * np.array(spec.frequency, float),
            phase=np.array(spec.phase, float),
        )
        law: TimeLaw = RampedTime(T, float(spec.ramp)) if spec.ramp > 0 else LinearTime(T)
        yaw = self.yaw(i, spec.yaw, T, _Motion("table", geometry=geometry, law=law), self.psi)
        self.add(i, ComposedPath(geometry, law), yaw, T, "sinusoid")

    def square(self, i: int, spec: SquareSpec) -> None:
        a, b = (float(spec.side), float(spec.side)) if isinstance(spec.side, float) else map(float, spec.side)
        r = float(spec.corner_radius)
        s = 1.0 if spec.direction == "ccw" else -1.0
        parts = []  # (kind, length, data)
        for _ in range(spec.laps):
            for k in range(4):
                h = float(spec.heading) + s * k * math.pi / 2.0
                straight = (a if k % 2 == 0 else b) - 2.0 * r
                if straight > 1e-9:
                    parts.append(("leg", straight, h))
                if r > 0.0:
                    parts.append(("arc", r * math.pi / 2.0, h))
        lap_length = sum(length for _, length, _ in parts) / spec.laps
        speed = (
            float(spec.speed) if spec.speed is not None else SMOOTHERSTEP_PEAK_RATE * lap_length / float(spec.duration)
        )
        durations = [SMOOTHERSTEP_PEAK_RATE * length / speed for _, length, _ in parts]
        T_segment = sum(durations)
        psi_segment = self.psi
        clock = 0.0
        n_legs = sum(1 for kind, _, _ in parts if kind == "leg")
        n_arcs = len(parts) - n_legs
        leg = arc = 0
        for (kind, length, h), T in zip(parts, durations, strict=False):
            p = self.p
            direction = np.array([math.cos(h), math.sin(h), 0.0])
            if kind == "leg":
                leg += 1
                path = PolyPath(line_coefficients(p, p + length * direction), T)
                motion = _Motion("const", heading=h)
                label = f"square leg {leg} of {n_legs}"
            else:
                arc += 1
                normal = np.array([math.cos(h + s * math.pi / 2.0), math.sin(h + s * math.pi / 2.0), 0.0])
                centre = p + r * normal
                path = ComposedPath(ArcGeometry(centre, r, h - s * math.pi / 2.0, s * math.pi / 2.0), SmoothTime(T))
                motion = _Motion("arc", heading=h, sweep=s * math.pi / 2.0)
                label = f"square corner {arc} of {n_arcs}"
            yaw = self.yaw(i, spec.yaw, T_segment, motion, psi_segment, offset=clock, T_piece=T)
            self.add(i, path, yaw, T, label)
            clock += T  # a yaw ramp spans the pieces through its clock offset

    def finish(self, last: int) -> Reference:
        moving = [k for k in (1, 2, 3) if np.max(np.abs(self.p_end[k])) > 1e-6]
        if moving:
            k = moving[0]
            self.fail(
                last,
                "",
                f"the last segment must end at rest (the reference holds its last point afterwards), but its {_NAMES[k]} is {_fmt(self.p_end[k])} {_UNITS[k]}",
            )
        if np.max(np.abs(self.psi_end[1:4])) > 1e-6:
            self.fail(last, "yaw", "the yaw must end at rest (the reference holds its last value afterwards)")
        return Reference(tuple(self.pieces), self.tracks)

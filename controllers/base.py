"""The controller interface every controller of the project implements, and what it reports.

A controller is stepped every `period_s` seconds:

    controller.reset(measurement, reference)        before the first step
    command = controller.update(t, measurement, reference)
    controller.prepare()                            # optional: after the command is sent

`measurement` is a `plant.sensors.Measurement` (noisy states in both perspectives, rope length in
use); `reference` follows `controllers.reference.ReferenceLike` (position and yaw with derivatives
up to the 4th, one sample or a vectorised window). `Command.u` is [f_R, f_L, tau_alpha_R,
tau_alpha_L] (N, N, N m, N m); `Command.diagnostics` says how it was obtained.

The diagnostics are the one typed contract between the controllers and the rest of the project
(flight loops, telemetry, reports, benchmarks): every field another package reads is a typed field
with its shape and units here; `Diagnostics.extra` is private (only the controller itself and its
tests read it). World coordinates are the thesis's inertial frame (x east, y north, z up) [m].

A controller never raises in flight because a solver failed: it falls back (documented per
controller), says so with `Status.FALLBACK`, counts the failure in `solver_failures`, and returns a
command. `Status.ERROR` is only set by a flight loop, for a step where the controller raised.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # annotations only
    from controllers.reference import ReferenceLike
    from plant.sensors import Measurement


class Status(enum.Enum):
    """How a controller step went."""

    OPTIMAL = "optimal"  # the solver (or the explicit law) gave the command
    FALLBACK = "fallback"  # the solver failed; the controller's documented fallback gave the command
    ERROR = "error"  # the controller raised; set by the flight loop, which held the previous command


class Point(enum.Enum):
    """Which point of the vehicle a prediction or a tube is of."""

    AIRCRAFT = "aircraft"  # point B, the aircraft's geometric centre (A.1)
    LOAD = "load"  # the load's centre of mass


def _points(name: str, value, n_cols: int = 3) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim != 2 or array.shape[1] != n_cols:
        raise ValueError(f"{name} must have shape (N, {n_cols}), got {array.shape}")
    return array


class Prediction:
    """A controller's predicted path of one point over its horizon (immutable).

    points: (N, 3) world positions [m]; points[i] is the position at t + (i + 1) dt_s, t the time
    of the `update` that made it. point: which point (`Point`). dt_s: time between points [s]
    (the controller's period; the outer period for the cascades).

    `points` may be given as a zero-argument callable that returns them: it is called when `points`
    is first read, once (a controller whose world positions cost a reference window of the whole
    horizon, e.g. the chapter 3 MPCs' N_p = 100, pays for them only when someone looks).
    """

    __slots__ = ("_points", "_make", "point", "dt_s")

    def __init__(self, points: np.ndarray | Callable[[], np.ndarray], point: Point, dt_s: float):
        make = points if callable(points) else None
        setattr_ = object.__setattr__
        setattr_(self, "_make", make)
        setattr_(self, "_points", None if make is not None else _points("Prediction.points", points))
        setattr_(self, "point", point)
        setattr_(self, "dt_s", float(dt_s))

    @property
    def points(self) -> np.ndarray:
        if self._points is None:
            object.__setattr__(self, "_points", _points("Prediction.points", self._make()))
            object.__setattr__(self, "_make", None)
        return self._points

    def __setattr__(self, name, value):
        raise dataclasses.FrozenInstanceError(f"cannot assign to field {name!r}")

    def __repr__(self) -> str:
        shape = "lazy" if self._points is None else self._points.shape
        return f"Prediction(points={shape}, point={self.point}, dt_s={self.dt_s})"


@dataclasses.dataclass(frozen=True)
class Tube:
    """The tube of a robust MPC over its horizon, in world coordinates.

    centres: (N, 3) centres of the cross-sections [m], half_widths: (N, 3) half-widths of the axis
    boxes that bound them [m] (>= 0; 0 along an axis the tube does not bound, e.g. z of the planar
    outer loop), generators: (N, 3, g) the cross-sections as zonotopes {centres[i] + G_i xi :
    |xi|_inf <= 1} when known, else None. Step i is at t + (i + 1) dt_s [s], like `Prediction`.
    """

    centres: np.ndarray
    half_widths: np.ndarray
    generators: np.ndarray | None
    point: Point
    dt_s: float

    def __post_init__(self) -> None:
        centres = _points("Tube.centres", self.centres)
        half = _points("Tube.half_widths", self.half_widths)
        if half.shape != centres.shape:
            raise ValueError(f"Tube.half_widths {half.shape} and Tube.centres {centres.shape} differ")
        object.__setattr__(self, "centres", centres)
        object.__setattr__(self, "half_widths", half)
        if self.generators is not None:
            G = np.asarray(self.generators, dtype=float)
            if G.ndim != 3 or G.shape[:2] != centres.shape:
                raise ValueError(f"Tube.generators must have shape ({len(centres)}, 3, g), got {G.shape}")
            object.__setattr__(self, "generators", G)
        object.__setattr__(self, "dt_s", float(self.dt_s))


@dataclasses.dataclass(frozen=True)
class LoopTimes:
    """Step times of a cascade's loops [s]: wall clock and CPU time of this thread (on a shared
    machine, the part of the wall time that is computation). The outer loop's only at the outer
    steps (None otherwise); its diagnostics-only parts (the flight tube's LP) are not in it."""

    inner_s: float
    inner_cpu_s: float
    outer_s: float | None = None
    outer_cpu_s: float | None = None


@dataclasses.dataclass(frozen=True)
class TubeCheck:
    """The tube MPCs' flight-tube verdicts at an outer step (`controllers.tube.flight_tube`).

    in_reachable_set: the mismatch error e_k lay in the reachable set R_k of (4.43) along the flight
        (R_0 = {0}; = `Diagnostics.in_tube`); in_first_section: e_k lay in R_1 = W, the cross-section
        the previous step's tightening (4.46) assumed (the error starting at zero each step);
        disturbance_in_W: the one-step residual e_k - A_K e_{k-1} lay in W (None at the first step).
    """

    in_reachable_set: bool
    in_first_section: bool
    disturbance_in_W: bool | None = None


NOT_SATURATED = (False, False, False, False)


class LazyExtra(dict):
    """`Diagnostics.extra` whose entries in `lazy` (name -> zero-argument callable) are computed when
    first read, once (e.g. the chapter 3 MPCs' predicted states, a product of the whole horizon that
    only their tests read). Reading an entry, `get`, `items`, `values`, `copy`, `dict(extra)`,
    `update` and pickling all see the computed values."""

    __slots__ = ("_lazy",)

    def __init__(self, values: dict | None = None, lazy: dict[str, Callable[[], Any]] | None = None):
        super().__init__(values or {})
        self._lazy = dict(lazy or {})
        for key in self._lazy:
            super().__setitem__(key, None)

    def _force(self, key):
        make = self._lazy.pop(key, None)
        if make is not None:
            super().__setitem__(key, make())

    def __getitem__(self, key):
        if self._lazy:
            self._force(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        return self[key] if key in self else default

    def __iter__(self):  # a dict subclass with its own iterator: `dict(extra)` and `update` read __getitem__
        return iter(list(self.keys()))

    def _force_all(self) -> None:
        for key in list(self._lazy):
            self._force(key)

    def items(self):
        self._force_all()
        return super().items()

    def values(self):
        self._force_all()
        return super().values()

    def __repr__(self) -> str:
        self._force_all()
        return super().__repr__()

    def __eq__(self, other):
        self._force_all()
        return super().__eq__(other)

    def copy(self) -> dict:
        self._force_all()
        return dict(self)

    def __reduce__(self):  # pickled as the plain dict of its computed values
        return (dict, (self.copy(),))

    __hash__ = None


@dataclasses.dataclass(frozen=True)
class Diagnostics:
    """How a command was obtained (see the module docstring).

    status, detail: `Status` and a human-readable detail (the solver's status text of a fallback,
        the exception of an error; "" when there is nothing to say).
    iterations: solver iterations of this step; step_time_s: wall-clock time of `update` [s];
    solve_time_s: time inside the QP/NLP solver this step [s] (None: the controller has no solver);
    solve_cpu_s: this thread's CPU time (`time.thread_time`) over the same spans as solve_time_s [s]
        (None: not measured); unlike the wall clock it leaves out other processes' time slices;
    active_constraints: rows of the controller's QP (or of the NLP's last QP) active at its solution
        this step, counted as the solver reports them (None: not known, or no solver this step);
        a soft constraint whose slack is positive counts as active. `bench` reports the share of
        steps with at least one.
    solver_failures: failed solves (fallbacks) since `reset`.
    prediction: the predicted path (`Prediction`) or None; tube: the robust MPCs' tube or None;
    goal: xi^goal of the economic MPCs as world positions [m], (3,) or (N, 3) with goal[0] the goal
        now (xi^goal_k) and goal[i] at t + i prediction.dt_s; None for the others.
    loops: the loops' step times of a cascade (`LoopTimes`), None for single-loop controllers.
    saturated: per actuator [f_R, f_L, tau_alpha_R, tau_alpha_L], the command is at (or beyond)
        its limit after the controller's own clipping.
    raw_limit_violation: the controller's raw request left the actuator limits before its own
        clipping (None: the controller does not clip, its command is its request).
    in_tube: the tube MPCs' mismatch error e_k lay in the flight's reachable set (outer steps only;
        None otherwise); tube_check: the flight tube's three verdicts (`TubeCheck`) at those steps.
    extra: private values of the controller (read only by itself and its tests).
    """

    status: Status = Status.OPTIMAL
    detail: str = ""
    iterations: int = 0
    step_time_s: float = 0.0
    solve_time_s: float | None = None
    solve_cpu_s: float | None = None
    active_constraints: int | None = None
    solver_failures: int = 0
    prediction: Prediction | None = None
    tube: Tube | None = None
    goal: np.ndarray | None = None
    loops: LoopTimes | None = None
    saturated: tuple[bool, bool, bool, bool] = NOT_SATURATED
    raw_limit_violation: bool | None = None
    in_tube: bool | None = None
    tube_check: TubeCheck | None = None
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def status_text(self) -> str:
        """The status with its detail, e.g. "fallback (iteration_limit)" or "optimal"."""
        return f"{self.status.value} ({self.detail})" if self.detail else self.status.value


@dataclasses.dataclass(frozen=True)
class Preparation:
    """What `Controller.prepare` did: its wall time and, of that, the time inside the solver [s]
    (e.g. the QP solver's factorisation of the next step's matrices), and the thread CPU time of
    that solver part (None: not measured)."""

    time_s: float
    solve_time_s: float = 0.0
    solve_cpu_s: float | None = 0.0


@dataclasses.dataclass(frozen=True)
class Command:
    """Actuator setpoints u = [f_R, f_L, tau_alpha_R, tau_alpha_L] (N, N, N m, N m) and diagnostics."""

    u: np.ndarray
    diagnostics: Diagnostics = dataclasses.field(default_factory=Diagnostics)


def saturation(u: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, tol: float = 1e-6) -> tuple[bool, ...]:
    """`Diagnostics.saturated` of a command u (4,): each actuator at or beyond its limit (within tol).
    (Plain floats: for four numbers this is several times cheaper than numpy's elementwise calls.)"""
    values, lows, highs = np.asarray(u).tolist(), np.asarray(u_min).tolist(), np.asarray(u_max).tolist()
    return tuple([a <= lo + tol or a >= hi - tol for a, lo, hi in zip(values, lows, highs, strict=True)])


def outside(u: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> bool:
    """`Diagnostics.raw_limit_violation` of a raw request u (4,): any entry strictly outside its limits."""
    u = np.asarray(u, dtype=float)
    return bool(np.any(u < np.asarray(u_min, dtype=float)) or np.any(u > np.asarray(u_max, dtype=float)))


class Controller(abc.ABC):
    """A discrete-time controller with sampling period `period_s` [s]."""

    name: str = "controller"
    period_s: float = 0.012

    @abc.abstractmethod
    def reset(self, measurement: Measurement, reference: ReferenceLike) -> None:
        """Prepare for a flight starting from `measurement` along `reference`."""

    @abc.abstractmethod
    def update(self, t: float, measurement: Measurement, reference: ReferenceLike) -> Command:
        """The command to hold over [t, t + period_s)."""

    def prepare(self) -> Preparation | None:
        """The preparation phase of the next step (real-time iteration): everything that does not
        depend on the next measurement, computed after this step's command was sent.

        Call it after `update` and after sending the command; it is optional: `update` does any
        preparation that was not done (and then its step time includes it). Controllers without a
        preparation/feedback split return None.
        """
        return None

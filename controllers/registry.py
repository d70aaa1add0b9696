"""Controllers by name, as missions and the command line name them.

`make_controller(name, vehicle, overrides=None, obstacles=())` builds a fresh controller; `overrides`
are plain values that replace the thesis defaults of the controller's tuning (for the chapter 3 MPCs
the fields of `controllers.tracking.tuning.Chapter3Tuning`: N_p, N_c, backend, prestabilize, ...; for
the EMPC those of `controllers.economic.tuning.EmpcTuning`); `obstacles` are the mission's
(`missions.obstacles`). Every registered factory has the one signature
`factory(vehicle, overrides, obstacles)`; the controllers that do not avoid obstacles
(`ControllerInfo.avoids_obstacles` False) ignore them.

The factories import their controller's module when called, not when this module is imported:
every command imports the registry (for the names), and importing every controller (the set
computations bring scipy.optimize and scipy.stats) cost about 1 s of start-up per process.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from controllers.base import Controller
from plant.vehicle import Vehicle


@dataclasses.dataclass(frozen=True)
class ControllerInfo:
    """A registered controller: its one-line description and factory.

    factory(vehicle, overrides, obstacles) -> Controller (overrides: a mapping of plain values,
    obstacles: a tuple of `missions.obstacles`). avoids_obstacles: True when the controller uses
    the obstacles (keeps its aircraft and load out of them); False when it ignores them.
    tracks_position: True when it tracks the reference's horizontal position; False when x, y are
    not controlled (the inner loop alone: they drift), so it cannot fly a path that moves sideways.
    yaw_range_rad: the largest |psi| of a reference it can fly [rad] (the LTI-MPCs are linearised
    at one hover with psi = 0, section 3.1: their x, y model does not turn with the yaw; a 90 degree
    head-on square leaves the state bounds while turns up to 1.2 rad still complete, so pi/4 is
    the documented limit); inf for the others.
    """

    name: str
    description: str
    factory: Callable[[Vehicle, Mapping[str, Any], tuple], Controller]
    avoids_obstacles: bool = False
    tracks_position: bool = True
    yaw_range_rad: float = math.inf


def _tuning(base, overrides: Mapping[str, Any]):
    fields = {f.name for f in dataclasses.fields(type(base))}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown controller override {unknown[0]!r}; known: {', '.join(sorted(fields))}")
    values = dict(overrides)
    if "delta_u_max" in values:
        values["delta_u_max"] = tuple(values["delta_u_max"])
    return dataclasses.replace(base, **values)


CASCADE_FIELDS = ("filter_bandwidth", "estimator_gain")
LTI_YAW_RANGE_RAD = math.pi / 4  # the yaw range of the LTI-MPCs (ControllerInfo.yaw_range_rad) [rad]


def _cascade(kind: str, vehicle: Vehicle, overrides: Mapping[str, Any], obstacles: Sequence = ()) -> Controller:
    """The cascade of Appendix B.4 with the RMPC ("rmpc") or the REMPC ("rempc") as outer loop.

    overrides: fields of `TubeTuning` / `RempcTuning` (N_p, N_c, W_half, ...), the cascade's
    `filter_bandwidth` [rad/s] and `estimator_gain` [-], and `inner` (a mapping of
    `InnerLoopTuning` overrides).
    """
    from controllers.cascade import CascadeController
    from controllers.inner.alone import inner_tuning_from
    from controllers.inner.loop import InnerLoop
    from controllers.tube.design import TubeTuning
    from controllers.tube.rempc import Rempc, RempcTuning
    from controllers.tube.rmpc import Rmpc

    values = dict(overrides)
    inner = InnerLoop(vehicle, inner_tuning_from(values.pop("inner", {})))
    cascade = {k: float(values.pop(k)) for k in CASCADE_FIELDS if k in values}
    for key in ("q_diag", "Upsilon_max", "E_half", "W_half", "Upsilon_eq"):
        if key in values:
            values[key] = tuple(float(v) for v in values[key])
    if kind == "rmpc":
        outer = Rmpc(vehicle, _tuning(TubeTuning(), values))
    else:
        outer = Rempc(vehicle, _tuning(RempcTuning(), values), obstacles=obstacles)
    return CascadeController(inner, outer, vehicle, name=kind, **cascade)


def _stabiliser(vehicle: Vehicle, overrides: Mapping[str, Any]) -> Controller:
    from controllers.stabiliser import Stabiliser, StabiliserTuning

    fields = {f.name for f in dataclasses.fields(StabiliserTuning)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown controller override {unknown[0]!r}; known: {', '.join(sorted(fields))}")
    return Stabiliser(vehicle, dataclasses.replace(StabiliserTuning(), **overrides))


def _chapter3(kind: str, vehicle: Vehicle, overrides: Mapping[str, Any], name: str, **defaults) -> Controller:
    """A chapter 3 MPC ("lti" or "ltv") with the thesis tuning, `defaults` and `overrides` on it."""
    from controllers.tracking.mpc import LtiMpc, LtvMpc
    from controllers.tracking.tuning import Chapter3Tuning

    cls = LtiMpc if kind == "lti" else LtvMpc
    return cls(vehicle, _tuning(Chapter3Tuning(**defaults), overrides), name=name)


def _empc(vehicle: Vehicle, overrides: Mapping[str, Any], obstacles: Sequence) -> Controller:
    from controllers.economic.empc import Empc
    from controllers.economic.tuning import EmpcTuning

    return Empc(vehicle, _tuning(EmpcTuning(), overrides), obstacles=obstacles)


def _inner_loop(vehicle: Vehicle, overrides: Mapping[str, Any]) -> Controller:
    from controllers.inner.alone import InnerLoopAlone, inner_tuning_from

    return InnerLoopAlone(vehicle, inner_tuning_from(overrides))


REGISTRY: dict[str, ControllerInfo] = {
    info.name: info
    for info in (
        ControllerInfo(
            "lti-mpc",
            "LTI-MPC of section 3.1 (N_p = 100, N_c = 10), load perspective",
            lambda v, o, _obs: _chapter3("lti", v, o, "lti-mpc"),
            yaw_range_rad=LTI_YAW_RANGE_RAD,
        ),
        ControllerInfo(
            "lti-mpc-short",
            "LTI-MPC with N_p = 2, N_c = 1 and terminal ingredients (scenario 3)",
            lambda v, o, _obs: _chapter3("lti", v, o, "lti-mpc-short", N_p=2, N_c=1),
            yaw_range_rad=LTI_YAW_RANGE_RAD,
        ),
        ControllerInfo(
            "ltv-mpc",
            "LTV-MPC of section 3.2 (N_p = 100, N_c = 10), linearised along the reference",
            lambda v, o, _obs: _chapter3("ltv", v, o, "ltv-mpc"),
        ),
        ControllerInfo(
            "empc",
            "whole-body economic MPC of section 4.1 (N_p = 10, N_c = 5), UAV perspective, "
            "potentials and 3-D no-fly zones",
            lambda v, o, obs: _empc(v, o, obs),
            avoids_obstacles=True,
        ),
        ControllerInfo(
            "inner-loop",
            "Appendix B inner loop alone (IOFL + mixed H2/H-inf): z, psi tracked, phi, theta held at trim, x, y drift",
            lambda v, o, _obs: _inner_loop(v, o),
            tracks_position=False,
        ),
        ControllerInfo(
            "rmpc",
            "tube-based RMPC of section 4.2 (N_p = 5, N_c = 2) as outer loop over the "
            "Appendix B inner loop: x, y, load angles every 120 ms; z, psi at 12 ms",
            lambda v, o, _obs: _cascade("rmpc", v, o),
        ),
        ControllerInfo(
            "rempc",
            "tube-based economic MPC of section 4.3 (N_p = 10, N_c = 5) as outer loop over the "
            "inner loop: planar obstacle avoidance",
            lambda v, o, obs: _cascade("rempc", v, o, obs),
            avoids_obstacles=True,
        ),
        ControllerInfo(
            "stabiliser",
            "the autopilot's built-in LQR + integral about the hover trim, UAV perspective",
            lambda v, o, _obs: _stabiliser(v, o),
        ),
    )
}


def controller_names() -> tuple[str, ...]:
    """Names of the controllers that can be built today."""
    return tuple(REGISTRY)


def make_controller(
    name: str, vehicle: Vehicle, overrides: Mapping[str, Any] | None = None, obstacles: Sequence = ()
) -> Controller:
    """A fresh controller `name` for `vehicle`; ValueError for an unknown name or override.

    obstacles (missions.obstacles) go to every factory; the controllers that do not avoid them
    (`ControllerInfo.avoids_obstacles` False) ignore them.
    """
    try:
        info = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; available: {', '.join(REGISTRY)}") from None
    return info.factory(vehicle, overrides or {}, tuple(obstacles))


def avoids_obstacles(name: str) -> bool:
    """Whether registered controller `name` keeps out of the mission's obstacles (ValueError if unknown)."""
    try:
        return REGISTRY[name].avoids_obstacles
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; available: {', '.join(REGISTRY)}") from None


def tracks_position(name: str) -> bool:
    """Whether registered controller `name` tracks the horizontal position (ValueError if unknown)."""
    try:
        return REGISTRY[name].tracks_position
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; available: {', '.join(REGISTRY)}") from None


def yaw_range(name: str) -> float:
    """The largest |psi| [rad] of a reference registered controller `name` can fly (ValueError if unknown)."""
    try:
        return REGISTRY[name].yaw_range_rad
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; available: {', '.join(REGISTRY)}") from None


def with_obstacles(
    name: str, controller: Controller, vehicle: Vehicle, overrides: Mapping[str, Any] | None, obstacles: Sequence
) -> Controller:
    """Registered controller `name` for other obstacles: `controller.with_obstacles(obstacles)` when it
    can (the REMPC cascade reuses its inner loop and tube design: about a millisecond instead of
    seconds), else a fresh `make_controller(name, vehicle, overrides, obstacles)`."""
    rebuild = getattr(controller, "with_obstacles", None)
    new = rebuild(tuple(obstacles)) if rebuild is not None else None
    return new if new is not None else make_controller(name, vehicle, overrides, obstacles)

"""What the outer-loop policies (RMPC, REMPC) share: their inputs, outputs and the flight tube.

An outer policy (`OuterPolicy`) runs every T_s = 120 ms inside `controllers.cascade.CascadeController`:

    policy.reset(state, reference)
    command = policy.update(state, reference)      # -> OuterCommand(Upsilon [N], diagnostics, plan)

The outer loop is planar: its plan (`OuterPlan`: the nominal positions of B, the tube's
cross-sections, the economic goal) has world x, y only; the cascade, which holds the altitude with
the inner loop, lifts it to the 3-D `controllers.base.Prediction`, `Tube` and goal.

`OuterState` is the outer-loop measurement (q2, q2_dot) of `controllers.tube.outer_model.OuterModel.measure`
at time t. `outer_reference` reads the planar reference of B (x, y with derivatives) from any
`controllers.reference.ReferenceLike`. `FlightTube` (`controllers.tube.flight_tube`) follows the
reachable set of the mismatch error along the flight, R_0 = {0}, R_{k+1} = A_K,k R_k ⊕ W (4.43) with
the model used at each step, and says whether the true mismatch error e_k lies in it (the
`tube_containment` of the flight summary), in the first cross-section W, and whether the one-step
residual lay in W.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np

from controllers.base import Diagnostics
from controllers.reference import ReferenceLike
from controllers.tube.flight_tube import FlightTube, zonotope_contains
from controllers.tube.outer_model import OuterModel

__all__ = [
    "FlightTube",
    "OuterCommand",
    "OuterPlan",
    "OuterPolicy",
    "OuterState",
    "outer_reference",
    "zonotope_contains",
]


@dataclasses.dataclass(frozen=True)
class OuterState:
    """Outer-loop measurement at time t [s]: q2 = [x, y, gamma_1, gamma_2] [m, rad] and its rates."""

    t: float
    q2: np.ndarray
    q2_dot: np.ndarray


@dataclasses.dataclass(frozen=True)
class OuterPlan:
    """An outer policy's plan over its horizon, planar, world frame; row i is at t + (i + 1) T_s.

    nominal_xy: (N_p, 2) x, y of B's nominal [m]; tube_half_widths_xy: (N_p, 2) half-widths of the
    boxes bounding the reachable sets R_i (4.43) the constraints were tightened with, in x and y [m];
    tube_centres_xy: (N_p, 2) their centres (the nominal plus the centre of R_i) [m];
    tube_generators_xy: (N_p, 2, g) the x, y rows of R_i's generators [m] (None if unknown);
    goal_xy: (N_p + 1, 2) xi^goal_k .. xi^goal_{k+N_p} of the economic policy [m] (row 0 now), None
    for the others.
    """

    nominal_xy: np.ndarray
    tube_centres_xy: np.ndarray
    tube_half_widths_xy: np.ndarray
    tube_generators_xy: np.ndarray | None = None
    goal_xy: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class OuterCommand:
    """The intermediary input Upsilon = [Upsilon_1, Upsilon_2] [N] (B.29) and how it was obtained.

    diagnostics: status, solve time, failures, `in_tube`, and `raw_limit_violation` (Delta Upsilon
    was clipped to V (4.114)); plan: the planar plan (`OuterPlan`); check_time_s, check_cpu_s: wall
    and CPU time [s] of the flight tube's containment LP, a diagnostic that is not part of the
    control law (the cascade does not count it in the outer loop's step time).
    """

    Upsilon: np.ndarray
    diagnostics: Diagnostics
    plan: OuterPlan | None = None
    check_time_s: float = 0.0
    check_cpu_s: float = 0.0


class OuterPolicy(Protocol):
    """What `controllers.cascade.CascadeController` calls on its outer loop (the RMPC, the REMPC).

    model: the outer model (B.24)-(B.30) the cascade measures with and turns Upsilon into attitude
    references with; period_s: the outer period T_s [s], a multiple of the inner loop's.
    """

    name: str
    period_s: float
    model: OuterModel

    def reset(self, state: OuterState, reference: ReferenceLike) -> None: ...

    def update(self, state: OuterState, reference: ReferenceLike) -> OuterCommand: ...


def outer_reference(reference, t: float, period_s: float, n: int) -> np.ndarray:
    """(n, 3, 2): x, y of B with velocity and acceleration at t, t + period_s, ... [m, m/s, m/s^2].

    A load reference (tracks "load") is that of a load hanging plumb below B: same x, y.
    """
    window = reference.window(t, period_s, n)
    return np.asarray(window.p_d, dtype=float)[:, :3, :2]

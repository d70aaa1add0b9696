"""The controller interface every controller of the project implements.

A controller is stepped every `period_s` seconds:

    controller.reset(measurement, reference)        before the first step
    command = controller.update(t, measurement, reference)
    controller.prepare()                            # optional: after the command is sent

`measurement` is a `plant.sensors.Measurement` (noisy states in both perspectives, rope length in
use); `reference` follows `controllers.reference.ReferenceLike` (position and yaw with derivatives
up to the 4th, one sample or a vectorised window). `Command.u` is [f_R, f_L, tau_alpha_R,
tau_alpha_L] (N, N, N m, N m); `Command.diagnostics` says how it was obtained.

A controller never raises in flight because a solver failed: it falls back (documented per
controller), counts the failure in the diagnostics, and returns a command.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True)
class Diagnostics:
    """How a command was obtained.

    status: "optimal", "fallback" (solver failed; the shifted previous plan was used), ...;
    iterations: solver iterations; step_time_s: wall-clock time of `update` [s];
    solve_time_s: of which inside the QP/NLP solver [s] (None: no solver);
    active_constraints: rows of the controller's QP active at its solution (None: not known);
    solver_failures: failures since `reset`; predicted: predicted states (N x n) or None;
    extra: controller-specific values (tube, xi_goal, ...).
    """

    status: str = "optimal"
    iterations: int = 0
    step_time_s: float = 0.0
    solve_time_s: float | None = None  # time inside the QP/NLP solver during this call [s]
    active_constraints: int | None = None  # constraint rows active at the solution (None: not known)
    solver_failures: int = 0
    predicted: np.ndarray | None = None
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Preparation:
    """What `Controller.prepare` did: its wall time and, of that, the time inside the solver [s]
    (e.g. the QP solver's factorisation of the next step's matrices)."""

    time_s: float
    solve_time_s: float = 0.0


@dataclasses.dataclass(frozen=True)
class Command:
    """Actuator setpoints u = [f_R, f_L, tau_alpha_R, tau_alpha_L] (N, N, N m, N m) and diagnostics."""

    u: np.ndarray
    diagnostics: Diagnostics = dataclasses.field(default_factory=Diagnostics)


class Controller(abc.ABC):
    """A discrete-time controller with sampling period `period_s` [s]."""

    name: str = "controller"
    period_s: float = 0.012

    @abc.abstractmethod
    def reset(self, measurement, reference) -> None:
        """Prepare for a flight starting from `measurement` along `reference`."""

    @abc.abstractmethod
    def update(self, t: float, measurement, reference) -> Command:
        """The command to hold over [t, t + period_s)."""

    def prepare(self) -> Preparation | None:
        """The preparation phase of the next step (real-time iteration): everything that does not
        depend on the next measurement, computed after this step's command was sent.

        Call it after `update` and after sending the command; it is optional: `update` does any
        preparation that was not done (and then its step time includes it). Controllers without a
        preparation/feedback split return None.
        """
        return None

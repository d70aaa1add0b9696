"""The inner loop flown alone, as a `controllers.base.Controller` (`--controller inner-loop`).

It tracks the mission reference's altitude and yaw with `controllers.inner.loop.InnerLoop` and holds
the roll and pitch references at the hover trim (4.86): there is no outer loop, so x and y are not
controlled and drift. For benchmarks and for testing the inner loop on the full plant; the
cascades (`rmpc`, `rempc`) give the inner loop its phi_r, theta_r instead.

z_r is the reference of B; a reference of the load (`tracks: load`) is lifted by the rope length.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from controllers.base import Command, Controller
from controllers.inner.loop import InnerLoop, InnerTargets
from controllers.inner.tuning import InnerLoopTuning
from plant.coordinates import UAV
from plant.model import Model
from plant.trim import hover_trim


def inner_tuning_from(overrides: Mapping[str, Any]) -> InnerLoopTuning:
    """InnerLoopTuning with plain overrides, e.g. {"theta": {"bandwidth": 12.0}, "period_s": 0.012}."""
    fields = {f.name for f in dataclasses.fields(InnerLoopTuning)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown controller override {unknown[0]!r}; known: {', '.join(sorted(fields))}")
    values = {}
    for key, value in overrides.items():
        if key in ("z", "phi", "theta", "psi"):
            if not isinstance(value, Mapping):
                raise ValueError(f"controller override {key!r} must be a mapping of ChannelTuning fields")
            value = dict(value)
            if "weights" in value:
                value["weights"] = tuple(value["weights"])
            values[key] = dataclasses.replace(getattr(InnerLoopTuning(), key), **value)
        else:
            values[key] = value
    return InnerLoopTuning(**values)


class InnerLoopAlone(Controller):
    """z and psi from the reference, phi and theta held at the hover trim (see module docstring)."""

    name = "inner-loop"

    def __init__(self, vehicle, tuning: InnerLoopTuning | None = None):
        self.vehicle = vehicle
        self.inner = InnerLoop(vehicle, tuning)
        self.period_s = self.inner.period_s
        trim = hover_trim(Model(vehicle, UAV))
        self._phi_eq = float(trim.q[UAV.q("phi")])
        self._theta_eq = float(trim.q[UAV.q("theta")])

    def _targets(self, reference, t: float) -> InnerTargets:
        sample = reference.at(t)
        z = np.array(sample.p_d, dtype=float)[:, 2].copy()
        if reference.tracks == "load":
            z[0] += self.vehicle.l
        return InnerTargets(
            z=z,
            phi=np.array([self._phi_eq, 0, 0, 0, 0.0]),
            theta=np.array([self._theta_eq, 0, 0, 0, 0.0]),
            psi=np.array(sample.psi_d, dtype=float).copy(),
        )

    def reset(self, measurement, reference) -> None:
        self.inner.reset(measurement)

    def update(self, t: float, measurement, reference) -> Command:
        t0 = time.perf_counter()
        command = self.inner.update(t, measurement, self._targets(reference, t))
        diagnostics = dataclasses.replace(command.diagnostics, step_time_s=time.perf_counter() - t0)
        return Command(u=command.u, diagnostics=diagnostics)

"""The validated mission handed to the simulator and the controller: plain, immutable data.

Built by `missions.load_mission` from a mission YAML file. Nothing here knows the plant or the
controllers; the simulator reads `initial`, `disturbance` (a callable d(t)), `noise`, `seed` and the
vehicle file path, and the controller reads `reference` (and `obstacles` for the EMPC/REMPC).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from missions.disturbance import DisturbanceProfile
from missions.geodesy import LocalFrame
from missions.obstacles import Obstacle
from missions.reference import Reference, Tracks
from missions.turbulence import Turbulence
from plant.sensors import SensorNoise


class FrozenMapping(Mapping):
    """A read-only mapping (unlike types.MappingProxyType it pickles, so missions can be sent to
    worker processes for Monte-Carlo runs)."""

    __slots__ = ("_data",)

    def __init__(self, data: Mapping[str, Any] | None = None):
        object.__setattr__(self, "_data", dict(data or {}))

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __repr__(self) -> str:
        return f"FrozenMapping({self._data!r})"

    def __reduce__(self):
        return (FrozenMapping, (self._data,))


@dataclasses.dataclass(frozen=True, eq=False)
class Initial:
    """Where the flight starts. The trim (hover) or resting state is computed by the plant.

    state: "ground" (aircraft on its gear, B at the gear clearance above z = 0, load resting on the
    ground below B, rope slack) or "hover" (load hanging the rope length l below B);
    psi: yaw [rad]; uav_position: B (3,) [m]; load_position: the load's centre (3,) [m];
    tracks: which of the two the reference starts from.
    """

    state: Literal["ground", "hover"]
    psi: float
    uav_position: np.ndarray
    load_position: np.ndarray
    tracks: Tracks

    @property
    def on_ground(self) -> bool:
        return self.state == "ground"

    @property
    def position(self) -> np.ndarray:
        """Initial position of the tracked point (3,) [m]."""
        return self.load_position if self.tracks == "load" else self.uav_position


@dataclasses.dataclass(frozen=True, eq=False)
class Mission:
    """A validated mission.

    name, description (one line); source: the mission file; vehicle: the vehicle YAML file;
    rope_length: override of the vehicle's rope length l [m] (None: the vehicle's);
    initial: `Initial`; duration: simulated time [s]; reference: `Reference`; tracks: "load" or
    "uav" (which point the reference positions are of); obstacles: spheres, cylinders, prisms;
    disturbance: d(t) = [d_B, d_L] [N]; wind: mean wind and Dryden turbulence (`Turbulence`, realised
    per flight from its seed; None: still air, no drag); noise: `plant.sensors.SensorNoise` (the flight
    loop measures with it as is); controller: registry name;
    controller_overrides: read-only mapping of plain values; seed: of the run's random generator;
    origin: geodetic origin of the local ENU frame (None if the mission gives none and has no .plan);
    plan: the .plan file the reference came from, if any; segment_origins: for each segment index
    of `reference.pieces`, where it was written ("reference.segments[3]", "sample.plan: mission.items[4]").
    """

    name: str
    description: str
    source: Path
    vehicle: Path
    rope_length: float | None
    initial: Initial
    duration: float
    reference: Reference
    tracks: Tracks
    obstacles: tuple[Obstacle, ...]
    disturbance: DisturbanceProfile
    noise: SensorNoise
    controller: str
    controller_overrides: Mapping[str, Any] = dataclasses.field(default_factory=FrozenMapping)
    seed: int = 0
    wind: Turbulence | None = None
    origin: LocalFrame | None = None
    plan: Path | None = None
    segment_origins: tuple[str, ...] = ()

    def rng(self) -> np.random.Generator:
        """A fresh random generator seeded with `seed` (the caller owns it)."""
        return np.random.default_rng(self.seed)

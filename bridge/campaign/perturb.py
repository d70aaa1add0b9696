"""The perturbations of a flight: named numbers that change the mission or the flown plant.

One table (`PERTURBATIONS`) serves the campaign files (`perturbations:`), the Parquet columns
(`perturbation.NAME`) and `tiltrotor fly --set NAME=VALUE`, so a campaign row re-flies alone:

  rope_length [m]              the plant's rope length l (the controller keeps the mission's)
  load_mass [kg]               the plant's load mass m_L (its inertia scaled alike)
  aircraft_mass_scale [-]      factor on the plant's m_1, m_2, m_3
  aircraft_inertia_scale [-]   factor on the plant's I_1, I_2, I_3
  noise_scale [-]              measurement noise: the mission's 3-sigma values (also when its noise is
                               off) times the value; 0 is no noise
  turbulence_intensity [m/s]   W_20 of the low-altitude Dryden model (MIL-HDBK-1797) at the mission's
                               altitude; adds a turbulence entry to a mission without one
  mean_wind_speed [m/s]        horizontal mean wind speed (keeps the mission's vertical mean wind)
  mean_wind_direction_deg [deg] where the mean wind blows to, counter-clockwise from +x (east)
  gust_scale [-]               factor on every force of the mission's disturbance (constant, ramp, gust)
  obstacle.K.dx, obstacle.K.dy [m]  horizontal shift of the mission's obstacle K (campaign files draw
                               them for every obstacle from one `obstacle_jitter` distribution)

Plant perturbations (rope, masses, inertias) change the flown plant only: the controller is designed
for the mission's vehicle, so the spread is a model mismatch the controller must be robust to. The
mission perturbations (noise, wind, gusts, obstacles) change the mission, which the controller sees
as it is (the avoiding controllers get the shifted obstacles: they are the scenario, not an error of
a map). See docs/campaigns.md.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping

import numpy as np

from bridge.flight import PlantVariation, mission_vehicle
from missions.disturbance import DisturbanceProfile
from missions.turbulence import Turbulence
from plant.vehicle import MassScales

OBSTACLE_JITTER = "obstacle_jitter"
_OBSTACLE = re.compile(r"^obstacle\.(\d+)\.(dx|dy)$")


@dataclasses.dataclass(frozen=True)
class PerturbationKind:
    """One perturbation: its unit, its domain (`positive`, `non_negative` or `real`) and what it does."""

    name: str
    unit: str
    domain: str
    description: str


PERTURBATIONS = {
    p.name: p
    for p in (
        PerturbationKind("rope_length", "m", "positive", "the plant's rope length l"),
        PerturbationKind("load_mass", "kg", "positive", "the plant's load mass m_L"),
        PerturbationKind("aircraft_mass_scale", "-", "positive", "factor on the plant's aircraft masses"),
        PerturbationKind("aircraft_inertia_scale", "-", "positive", "factor on the plant's aircraft inertias"),
        PerturbationKind("noise_scale", "-", "non_negative", "factor on the mission's measurement noise"),
        PerturbationKind("turbulence_intensity", "m/s", "non_negative", "W_20 of the low-altitude Dryden model"),
        PerturbationKind("mean_wind_speed", "m/s", "non_negative", "horizontal mean wind speed"),
        PerturbationKind("mean_wind_direction_deg", "deg", "real", "where the mean wind blows to, from +x"),
        PerturbationKind("gust_scale", "-", "non_negative", "factor on the mission's disturbance forces"),
        PerturbationKind(OBSTACLE_JITTER, "m", "real", "horizontal shift of every obstacle (dx, dy each drawn)"),
    )
}
OBSTACLE_SHIFT = PerturbationKind("obstacle.K.dx / obstacle.K.dy", "m", "real", "horizontal shift of obstacle K")


def names_for_fly() -> list[str]:
    """The names `tiltrotor fly --set` takes."""
    return [n for n in PERTURBATIONS if n != OBSTACLE_JITTER] + ["obstacle.K.dx", "obstacle.K.dy"]


def kind_of(name: str) -> PerturbationKind | None:
    """The perturbation a flight-level name belongs to (None: unknown)."""
    if name in PERTURBATIONS and name != OBSTACLE_JITTER:
        return PERTURBATIONS[name]
    return OBSTACLE_SHIFT if _OBSTACLE.match(name) else None


def domain_problem(domain: str, value: float) -> str | None:
    """Why `value` is outside `domain`, or None."""
    if not math.isfinite(value):
        return "must be a finite number"
    if domain == "positive" and value <= 0:
        return "must be positive"
    if domain == "non_negative" and value < 0:
        return "must not be negative"
    return None


def check_values(values: Mapping[str, float], n_obstacles: int) -> str | None:
    """Why a set of flight-level values cannot be applied (unknown name, out of domain, no such
    obstacle), as `NAME: problem`, or None."""
    for name, value in values.items():
        kind = kind_of(name)
        if kind is None:
            return f"{name}: unknown perturbation (known: {', '.join(names_for_fly())})"
        problem = domain_problem(kind.domain, float(value))
        if problem:
            return f"{name}: {problem}, got {value!r}"
        match = _OBSTACLE.match(name)
        if match and int(match.group(1)) >= n_obstacles:
            return f"{name}: the mission has {n_obstacles} obstacle(s) (numbered from 0)"
    return None


def apply(mission, values: Mapping[str, float]):
    """(mission, PlantVariation): the mission with its perturbations applied and the plant's variation.

    values: flight-level names (see module docstring) -> numbers. Raises ValueError naming the value.
    """
    problem = check_values(values, len(mission.obstacles))
    if problem:
        raise ValueError(problem)
    v = {k: float(x) for k, x in values.items()}
    vehicle = mission_vehicle(mission)
    scales = MassScales(
        aircraft_mass=v.get("aircraft_mass_scale", 1.0),
        aircraft_inertia=v.get("aircraft_inertia_scale", 1.0),
        load_mass=v["load_mass"] / vehicle.load.mass if "load_mass" in v else 1.0,
    )
    plant = PlantVariation(rope_length=v.get("rope_length"), mass_scales=scales)
    changes = {}
    if "noise_scale" in v:
        s, noise = v["noise_scale"], mission.noise
        changes["noise"] = dataclasses.replace(
            noise,
            enabled=s > 0.0,
            position_3sigma=noise.position_3sigma * s,
            angle_3sigma=noise.angle_3sigma * s,
            velocity_3sigma=noise.velocity_3sigma * s,
            angular_rate_3sigma=noise.angular_rate_3sigma * s,
        )
    if "gust_scale" in v:
        changes["disturbance"] = _scaled_disturbance(mission.disturbance, v["gust_scale"])
    wind = _wind(mission, v)
    if wind is not mission.wind:
        changes["wind"] = wind
    shifts = {}
    for name, value in v.items():
        match = _OBSTACLE.match(name)
        if match:
            k = int(match.group(1))
            dx, dy = shifts.get(k, (0.0, 0.0))
            shifts[k] = (value, dy) if match.group(2) == "dx" else (dx, value)
    if shifts:
        changes["obstacles"] = tuple(
            ob.translated(*shifts[k]) if k in shifts else ob for k, ob in enumerate(mission.obstacles)
        )
    return (dataclasses.replace(mission, **changes) if changes else mission), plant


def _scaled_disturbance(profile: DisturbanceProfile, scale: float) -> DisturbanceProfile:
    pieces = []
    for piece in profile.pieces:
        force = piece.force * scale
        force.setflags(write=False)
        pieces.append(dataclasses.replace(piece, force=force))
    return DisturbanceProfile(tuple(pieces))


def _wind(mission, v: dict[str, float]) -> Turbulence | None:
    """The mission's wind with the wind perturbations applied (the same object when there are none)."""
    keys = ("turbulence_intensity", "mean_wind_speed", "mean_wind_direction_deg")
    if not any(k in v for k in keys):
        return mission.wind
    from missions.loader import mean_reference_height

    base = mission.wind
    mean = np.zeros(3) if base is None else np.array(base.mean_wind, dtype=float)
    speed = float(np.hypot(mean[0], mean[1]))
    heading = math.atan2(mean[1], mean[0]) if speed > 0 else 0.0
    speed = v.get("mean_wind_speed", speed)
    heading = math.radians(v["mean_wind_direction_deg"]) if "mean_wind_direction_deg" in v else heading
    mean = np.array([speed * math.cos(heading), speed * math.sin(heading), mean[2]])
    mean.setflags(write=False)
    explicit_airspeed = base is not None and base.airspeed != Turbulence.default_airspeed(base.mean_wind)
    airspeed = base.airspeed if explicit_airspeed else Turbulence.default_airspeed(mean)
    if "turbulence_intensity" in v:
        altitude = base.altitude if base is not None and base.altitude is not None else None
        altitude = mean_reference_height(mission.reference) if altitude is None else altitude
        return Turbulence.low_altitude(v["turbulence_intensity"], altitude, mean, airspeed)
    if base is None:
        return Turbulence(mean, np.zeros(3), np.ones(3), airspeed)
    return dataclasses.replace(base, mean_wind=mean, airspeed=airspeed)

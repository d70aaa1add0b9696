"""The mission file format: pydantic models of the YAML, validated field by field.

Only the shape, types and ranges of fields are checked here (unknown keys, wrong types, NaN/inf,
non-positive durations/speeds/radii, either-or choices). What needs the whole mission (segments
joining, starts inside obstacles, the vehicle file, the controller name, referenced files) is
checked by `missions.loader` and `missions.segments`. docs/missions/ documents the format (its schema
reference is generated from these models, with the comments beside the fields).

Units: SI, angles in radians, times in seconds. Tags of the discriminated unions are the `kind`
field; no field is named like a tag, so error paths can drop the tags (see `loader`).
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    Tag,
    create_model,
    field_validator,
    model_validator,
)

from plant.sensors import SensorNoise

Num = Annotated[float, Strict()]
Positive = Annotated[float, Strict(), Field(gt=0)]
NonNegative = Annotated[float, Strict(), Field(ge=0)]
Vec2 = tuple[Num, Num]
Vec3 = tuple[Num, Num, Num]
Count = Annotated[int, Strict(), Field(ge=1)]
Body = Literal["uav", "load"]
Flag = Annotated[bool, Strict()]


class Model(BaseModel):
    """Base of every model: unknown keys refused, NaN/inf refused, immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=False)


def _one_of(model: BaseModel, *names: str, required: bool = True) -> None:
    given = [name for name in names if getattr(model, name) is not None]
    if len(given) > 1:
        raise ValueError(f"give only one of {', '.join(names)} (got {', '.join(given)})")
    if required and not given:
        raise ValueError(f"give one of {', '.join(names)}")


# ------------------------------------------------------------------------------------------------ yaw
class YawConstantSpec(Model):
    """psi [rad] held over the segment (default: the yaw at the segment's start)."""

    kind: Literal["constant"]
    psi: Num | None = None
    shortest: Flag = False  # take psi modulo 2 pi nearest the current yaw


class YawRampSpec(Model):
    """Smooth (smootherstep) change to `target` [rad] over `duration` [s] (default: the segment's)."""

    kind: Literal["ramp"]
    target: Num
    duration: Positive | None = None
    shortest: Flag = False


class YawHeadOnSpec(Model):
    """Yaw follows the heading of the horizontal path tangent, plus `offset` [rad]."""

    kind: Literal["head_on"]
    offset: Num = 0.0


def _yaw_shorthand(value: Any) -> Any:
    return {"kind": value} if isinstance(value, str) else value


YawSpec = Annotated[
    Annotated[YawConstantSpec | YawRampSpec | YawHeadOnSpec, Field(discriminator="kind")],
    BeforeValidator(_yaw_shorthand),
]


# ------------------------------------------------------------------------------------------- segments
class SegmentBase(Model):
    """Fields common to all segments: an optional start check and an optional yaw profile."""

    start: Vec3 | None = None  # [m] if given, must equal where the previous segment ends
    yaw: YawSpec | None = None


class _Timed(SegmentBase):
    duration: Positive | None = None  # [s]
    speed: Positive | None = None  # peak speed [m/s]

    @model_validator(mode="after")
    def _duration_or_speed(self):
        _one_of(self, "duration", "speed")
        return self


class HoldSpec(SegmentBase):
    kind: Literal["hold"]
    duration: Positive  # [s]


class TakeoffSpec(_Timed):
    kind: Literal["takeoff"]
    altitude: Num  # [m] of the tracked point


class LandSpec(_Timed):
    kind: Literal["land"]


class LineSpec(_Timed):
    kind: Literal["line"]
    to: Vec3 | None = None  # [m]
    by: Vec3 | None = None  # [m] displacement

    @model_validator(mode="after")
    def _to_or_by(self):
        _one_of(self, "to", "by")
        return self


class PolynomialCoefficients(Model):
    x: list[Num] | None = Field(default=None, min_length=1, max_length=16)  # ascending powers [m]
    y: list[Num] | None = Field(default=None, min_length=1, max_length=16)  # ascending powers [m]
    z: list[Num] | None = Field(default=None, min_length=1, max_length=16)  # ascending powers [m]


class PolynomialSpec(SegmentBase):
    kind: Literal["polynomial"]
    duration: Positive  # [s]
    parameter: Literal["time", "normalised"] = "time"  # powers of t [s] or of s in [0, 1] (rest to rest)
    coefficients: PolynomialCoefficients


class SinusoidSpec(SegmentBase):
    kind: Literal["sinusoid"]
    centre: Vec3  # [m]
    amplitude: Vec3  # [m]
    frequency: tuple[NonNegative, NonNegative, NonNegative]  # [Hz]
    phase: Vec3 = (0.0, 0.0, 0.0)  # [rad]
    duration: Positive  # [s]
    ramp: NonNegative = 0.0  # [s]

    @model_validator(mode="after")
    def _ramp_fits(self):
        if self.ramp > self.duration / 2.0:
            raise ValueError(f"ramp ({self.ramp:g} s) must be at most half the duration ({self.duration:g} s)")
        return self


class SquareSpec(SegmentBase):
    kind: Literal["square"]
    side: Positive | tuple[Positive, Positive]  # [m]
    corner_radius: NonNegative = 0.0  # [m]
    direction: Literal["ccw", "cw"] = "ccw"  # seen from above
    heading: Num = 0.0  # direction of the first leg [rad]
    laps: Count = 1  # [-]
    duration: Positive | None = None  # [s] per lap
    speed: Positive | None = None  # peak speed [m/s]

    @model_validator(mode="after")
    def _checks(self):
        _one_of(self, "duration", "speed")
        a, b = (self.side, self.side) if isinstance(self.side, float) else self.side
        if self.corner_radius > min(a, b) / 2.0:
            raise ValueError(
                f"corner_radius ({self.corner_radius:g} m) must be at most half the shorter side ({min(a, b):g} m)"
            )
        return self


SEGMENT_KINDS = ("hold", "takeoff", "land", "line", "polynomial", "sinusoid", "square")
SegmentSpec = Annotated[
    HoldSpec | TakeoffSpec | LandSpec | LineSpec | PolynomialSpec | SinusoidSpec | SquareSpec,
    Field(discriminator="kind"),
]


# ------------------------------------------------------------------------------------------ reference
class SegmentsReferenceSpec(Model):
    """A reference written as segments."""

    yaw: YawSpec = YawConstantSpec(kind="constant")
    turn_rate: Positive = 1.0  # peak yaw rate of the turns inserted at yaw jumps [rad/s]
    segments: list[SegmentSpec] = Field(min_length=1)


class PlanReferenceSpec(Model):
    """A reference read from a QGroundControl .plan file."""

    plan: str = Field(min_length=1)  # .plan file, relative to the mission file
    cruise_speed: Positive = 1.0  # [m/s] peak horizontal speed (until a DO_CHANGE_SPEED)
    climb_speed: Positive = 0.5  # [m/s]
    descent_speed: Positive = 0.3  # [m/s]
    yaw: YawSpec = YawHeadOnSpec(kind="head_on")
    turn_rate: Positive = 1.0  # [rad/s]
    fence_d_star: Positive = 0.5  # [m] safe distance of the fence obstacles


def _reference_tag(value: Any) -> str:
    return "plan-reference" if isinstance(value, dict) and "plan" in value else "segments-reference"


ReferenceSpec = Annotated[
    Annotated[PlanReferenceSpec, Tag("plan-reference")] | Annotated[SegmentsReferenceSpec, Tag("segments-reference")],
    Discriminator(_reference_tag),
]


# ------------------------------------------------------------------------------------------ obstacles
class SphereSpec(Model):
    kind: Literal["sphere"]
    centre: Vec3  # [m]
    radius: Positive  # [m]
    d_star: Positive = 0.5  # safe distance d* of the repulsive potential (4.7) [m]


class CylinderSpec(Model):
    kind: Literal["cylinder"]
    centre: Vec2  # [x, y] of the axis [m]
    radius: Positive  # [m]
    z_min: Num | None = None  # [m]; none: unbounded below
    z_max: Num | None = None  # [m]; none: unbounded above
    d_star: Positive = 0.5  # safe distance d* [m]

    @model_validator(mode="after")
    def _z(self):
        _z_order(self.z_min, self.z_max)
        return self


class PrismSpec(Model):
    kind: Literal["prism"]
    vertices: list[Vec2] = Field(min_length=3)  # [x, y] corners of the footprint [m]
    z_min: Num | None = None  # [m]; none: unbounded below
    z_max: Num | None = None  # [m]; none: unbounded above
    d_star: Positive = 0.5  # safe distance d* [m]

    @model_validator(mode="after")
    def _z(self):
        _z_order(self.z_min, self.z_max)
        return self


def _z_order(z_min: float | None, z_max: float | None) -> None:
    if z_min is not None and z_max is not None and z_min >= z_max:
        raise ValueError(f"z_min ({z_min:g} m) must be below z_max ({z_max:g} m)")


ObstacleSpec = Annotated[SphereSpec | CylinderSpec | PrismSpec, Field(discriminator="kind")]


# ---------------------------------------------------------------------------------------- disturbance
class ConstantForceSpec(Model):
    kind: Literal["constant"]
    body: Body  # where the force acts: B (uav) or the load's centre
    force: Vec3  # [N]
    start: Num = 0.0  # [s]
    end: Num | None = None  # [s]; none: held to the end

    @model_validator(mode="after")
    def _order(self):
        if self.end is not None and self.end <= self.start:
            raise ValueError(f"end ({self.end:g} s) must be after start ({self.start:g} s)")
        return self


class RampForceSpec(Model):
    kind: Literal["ramp"]
    body: Body  # where the force acts: B (uav) or the load's centre
    force: Vec3  # inertial frame [N]
    start: Num = 0.0  # [s]
    duration: Positive  # of the ramp from 0 to force [s]
    end: Num | None = None  # [s]; none: held to the end

    @model_validator(mode="after")
    def _order(self):
        if self.end is not None and self.end < self.start + self.duration:
            raise ValueError(
                f"end ({self.end:g} s) must not come before the ramp is complete ({self.start + self.duration:g} s)"
            )
        return self


class GustForceSpec(Model):
    kind: Literal["gust"]
    body: Body  # where the force acts: B (uav) or the load's centre
    force: Vec3  # inertial frame [N]
    start: Num = 0.0  # [s]
    rise: Positive  # [s]
    hold: NonNegative = 0.0  # [s]
    fall: Positive | None = None  # [s]; none: as rise


class TurbulenceSpec(Model):
    """Mean wind plus Dryden turbulence (`missions.turbulence`): forces on both bodies through the drag
    areas of the vehicle file. Intensity: one of `intensity` (MIL-HDBK-1797 low altitude: light,
    moderate, severe), `wind_speed_20ft` (W_20 [m/s] of the low-altitude model) or `sigma` [m/s]
    (with `scale_lengths` [m], default those of the low-altitude model); none: the mean wind alone."""

    kind: Literal["turbulence"]
    mean_wind: Vec3 = (0.0, 0.0, 0.0)  # [m/s] inertial, the direction the air moves to
    intensity: Literal["light", "moderate", "severe"] | None = None
    wind_speed_20ft: NonNegative | None = None  # W_20 [m/s]
    sigma: tuple[NonNegative, NonNegative, NonNegative] | None = None  # [u, v, w] [m/s]
    scale_lengths: tuple[Positive, Positive, Positive] | None = None  # [L_u, L_v, L_w] [m]
    altitude: Positive | None = None  # h of the low-altitude model [m] (default: the reference's mean height)
    airspeed: Positive | None = None  # V [m/s] (default: |mean_wind|, at least 1 m/s)

    @model_validator(mode="after")
    def _one_intensity(self):
        _one_of(self, "intensity", "wind_speed_20ft", "sigma", required=False)
        return self


DisturbanceSpec = Annotated[
    ConstantForceSpec | RampForceSpec | GustForceSpec | TurbulenceSpec, Field(discriminator="kind")
]


# --------------------------------------------------------------------------------------- the rest
def _noise_fields() -> dict[str, Any]:
    """The `noise` block's fields: those of `plant.sensors.SensorNoise` (the one definition of the
    noise parameters, units and thesis defaults there), a flag strict true/false and the 3-sigma
    bounds strict non-negative numbers; a mission measures exactly unless it enables the noise."""
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(SensorNoise):
        kind = Flag if f.type in (bool, "bool") else NonNegative
        fields[f.name] = (kind, False if f.name == "enabled" else f.default)
    return fields


#: The `noise` block of a mission file, validated into a `plant.sensors.SensorNoise` by the loader.
NoiseFileSpec = create_model(
    "NoiseFileSpec",
    __base__=Model,
    __doc__="Measurement noise: the fields of `plant.sensors.SensorNoise`; off unless `enabled: true`.",
    **_noise_fields(),
)


class GroundStartSpec(Model):
    x: Num = 0.0  # [m]
    y: Num = 0.0  # [m]
    psi: Num = 0.0  # [rad]


class HoverStartSpec(Model):
    position: Vec3  # of the tracked point [m]
    psi: Num = 0.0  # [rad]


class InitialSpec(Model):
    ground: GroundStartSpec | None = None  # resting on the gear, the load on the ground
    hover: HoverStartSpec | None = None  # hovering in trim

    @model_validator(mode="after")
    def _one(self):
        _one_of(self, "ground", "hover")
        return self


class OriginSpec(Model):
    lat: Annotated[float, Strict(), Field(ge=-90, le=90)]  # [deg]
    lon: Annotated[float, Strict(), Field(ge=-180, le=180)]  # [deg]
    alt: Num = 0.0  # [m]


def _one_line(value: str) -> str:
    if "\n" in value.strip() or "\r" in value:
        raise ValueError("must be one line")
    if not value.strip():
        raise ValueError("must not be empty")
    return value.strip()


class MissionFile(Model):
    """The top level of a mission YAML file."""

    version: Literal[1] = 1  # format version
    name: Annotated[str, Strict()]  # short name
    description: Annotated[str, Strict()]  # one line, shown by `missions list`
    vehicle: str | None = None  # vehicle file, relative to the mission file; none: the shipped one
    rope_length: Positive | None = None  # override of the vehicle's rope length l [m]
    origin: OriginSpec | None = None  # geodetic origin of the local ENU frame
    initial: InitialSpec | None = None  # none: on the ground at (0, 0), or at a plan's home
    duration: Positive | None = None  # simulated time [s]; none: the end of the reference
    tracks: Literal["load", "uav"]  # the point the reference is for: the load's centre or B
    reference: ReferenceSpec
    obstacles: list[ObstacleSpec] = []  # no-fly zones
    disturbance: list[DisturbanceSpec] = []  # external forces, summed
    noise: NoiseFileSpec = NoiseFileSpec()  # measurement noise
    controller: Annotated[str, Strict()]  # a registered controller name
    controller_overrides: dict[str, Any] = {}  # plain values replacing the controller's tuning defaults
    seed: Annotated[int, Strict(), Field(ge=0)] = 0  # seed of the run's random generator

    @field_validator("name", "description")
    @classmethod
    def _texts(cls, value: str) -> str:
        return _one_line(value)


#: Every tag of a discriminated union (dropped from error paths).
UNION_TAGS = frozenset(
    {
        "constant",
        "ramp",
        "head_on",
        *SEGMENT_KINDS,
        "plan-reference",
        "segments-reference",
        "sphere",
        "cylinder",
        "prism",
        "gust",
        "turbulence",
    }
)

"""`load_mission`: read a mission YAML file, validate it completely, build the `Mission`.

Every problem is one `MissionError` line `<file>: <field.path>: <problem>`: YAML syntax, unknown
keys, wrong types, NaN/inf, non-positive durations/speeds/radii (all by the pydantic models of
`missions.schema`), then what needs the whole mission: the vehicle file (loaded with
`plant.vehicle.load_vehicle`), the controller name, `controller_overrides` being plain values, a
referenced .plan, obstacle polygons, the initial position (the load above the ground; neither the
UAV nor the load inside an obstacle - inside the obstacle itself, the safe distance d* does not
count, since the thesis's scenarios start and fly within d* of obstacles on purpose) and the
segments (joining smoothly, above the ground; see `missions.segments`).

Relative paths in a mission file (vehicle, reference.plan) are relative to the mission file.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Collection
from pathlib import Path
from types import MappingProxyType
from typing import Annotated, Any, Union, get_args, get_origin

import numpy as np
import pydantic
from pydantic import BaseModel, TypeAdapter

from missions import schema
from missions.disturbance import ConstantForce, DisturbanceProfile, GustForce, RampForce
from missions.errors import MissionError, join_path
from missions.geodesy import LocalFrame
from missions.mission import FrozenMapping, Initial, Mission
from missions.obstacles import Cylinder, Prism, Sphere, counter_clockwise, polygon_problem
from missions.qgc import load_plan
from missions.segments import build_reference
from missions.turbulence import W20_BY_INTENSITY, Turbulence, low_altitude_parameters
from missions.yamlio import read_yaml
from plant.sensors import SensorNoise
from plant.vehicle import VehicleFileError, default_vehicle_path, load_vehicle

_SEGMENT_LIST = list[schema.SegmentSpec]
_SEGMENTS = TypeAdapter(_SEGMENT_LIST)


def load_mission(path: str | Path, known_controllers: Collection[str] | None = None) -> Mission:
    """Load and validate the mission file at `path`.

    known_controllers: accepted `controller` names. The names live in `controllers.registry`, a
    floor above this one, so the loader keeps no list of its own: the bridge passes the registry's
    (`bridge.mission_files.load_mission_file`); None accepts any name (it is checked where the
    controller is built).
    Raises MissionError (a ValueError) with one line `<file>: <field.path>: <problem>`.
    """
    path = Path(path)
    return mission_from_data(read_yaml(path), path, known_controllers)


def mission_from_data(data: Any, path: str | Path, known_controllers: Collection[str] | None = None) -> Mission:
    """A mission from the parsed content of a mission file (e.g. `missions.qgc.mission_dict`);
    `path` names it in errors and anchors its relative paths."""
    path = Path(path)
    source = str(path)
    if not isinstance(data, dict):
        raise MissionError(source, "(top level)", f"expected a mapping of fields, got {_kind(data)}")
    spec = validate(schema.MissionFile, data, source)
    return _Assembler(path, spec, known_controllers).mission()


def validate(model: type[BaseModel] | TypeAdapter, data: Any, source: str, prefix: tuple = ()) -> Any:
    """Validate data against a model, turning the first pydantic error into a MissionError."""
    try:
        if isinstance(model, TypeAdapter):
            return model.validate_python(data)
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        errors = exc.errors(include_url=False)
        first = errors[0]
        loc = prefix + tuple(first["loc"])
        if first["type"] == "missing" and loc and isinstance(loc[-1], int) and isinstance(first.get("input"), list):
            # a tuple too short: pydantic reports each absent position; report the tuple itself
            absent = [e for e in errors if e["type"] == "missing" and tuple(e["loc"])[:-1] == tuple(first["loc"])[:-1]]
            expected = len(first["input"]) + len(absent)
            raise MissionError(
                source, _path(loc[:-1]), f"expected {expected} numbers, got {len(first['input'])}"
            ) from None
        problem = _problem(first, loc, model)
        if len(errors) > 1:
            problem += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
        raise MissionError(source, _path(loc) or "(top level)", problem) from None


# ----------------------------------------------------------------------------------- error wording
def _path(loc: tuple) -> str:
    return join_path(*(part for part in loc if not (isinstance(part, str) and part in schema.UNION_TAGS)))


_TAG_CHOICES = MappingProxyType(
    {
        "segments": schema.SEGMENT_KINDS,
        "yaw": ("constant", "ramp", "head_on"),
        "obstacles": ("sphere", "cylinder", "prism"),
        "disturbance": ("constant", "ramp", "gust", "turbulence"),
    }
)


def _problem(error: dict, loc: tuple, model) -> str:
    kind = error["type"]
    ctx = error.get("ctx") or {}
    value = error.get("input")
    got = f", got {value!r}" if "input" in error and not isinstance(value, (dict, list)) else ""
    if kind == "extra_forbidden":
        allowed = _allowed_fields(model, loc[:-1])
        return "unknown field" + (f" (allowed: {', '.join(allowed)})" if allowed else "")
    if kind == "missing":
        return "missing (required)"
    if kind in ("union_tag_not_found", "union_tag_invalid"):
        names = [part for part in loc if isinstance(part, str) and part in _TAG_CHOICES]
        choices = _TAG_CHOICES.get(names[-1]) if names else None
        listed = f" (one of: {', '.join(choices)})" if choices else ""
        if kind == "union_tag_not_found":
            return f"missing `kind`{listed}"
        return f"unknown kind {ctx.get('tag')!r}{listed}"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        words = {
            "greater_than": "greater than",
            "greater_than_equal": "at least",
            "less_than": "less than",
            "less_than_equal": "at most",
        }
        bound = next(iter(ctx.values())) if ctx else "?"
        return (
            f"must be {words[kind]} {bound:g}{got}"
            if isinstance(bound, (int, float))
            else f"must be {words[kind]} {bound}{got}"
        )
    if kind == "finite_number":
        return f"must be a finite number{got}"
    if kind in ("float_type", "float_parsing"):
        return f"expected a number{got}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"expected an integer{got}"
    if kind in ("bool_type", "bool_parsing"):
        return f"expected true or false{got}"
    if kind == "string_type":
        return f"expected a text{got}"
    if kind in ("tuple_type", "list_type"):
        return f"expected a list{got}"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return f"expected a mapping of fields, got {_kind(value)}"
    if kind in ("too_short", "too_long"):
        actual = ctx.get("actual_length")
        if ctx.get("field_type") == "Tuple":
            expected = ctx.get("min_length", ctx.get("max_length"))
            return (
                f"expected {expected} numbers, got {actual}"
                if kind == "too_short"
                else f"expected at most {expected} numbers, got {actual}"
            )
        if kind == "too_short":
            return f"needs at least {ctx.get('min_length')} item(s), got {actual}"
        return f"takes at most {ctx.get('max_length')} item(s), got {actual}"
    if kind == "literal_error":
        return f"must be {ctx.get('expected', '?')}{got}"
    if kind == "value_error":
        return str(error["msg"]).removeprefix("Value error, ")
    message = str(error["msg"])
    return message[:1].lower() + message[1:] + got


def _allowed_fields(model, loc: tuple) -> list[str]:
    """Field names of the model found at `loc` (best effort: [] if it cannot be resolved)."""
    tp: Any = _SEGMENT_LIST if isinstance(model, TypeAdapter) else model
    for part in loc:
        tp = _strip(tp)
        if isinstance(part, int):
            args = get_args(tp)
            tp = args[0] if args else None
        elif isinstance(tp, type) and issubclass(tp, BaseModel) and part in tp.model_fields:
            tp = tp.model_fields[part].annotation
        elif part in schema.UNION_TAGS:
            tp = _union_member(tp, part)
        else:
            return []
        if tp is None:
            return []
    tp = _strip(tp)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return list(tp.model_fields)
    return []


def _strip(tp: Any) -> Any:
    """tp without Annotated wrappers and without an Optional's None."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
            continue
        if origin in (Union, types.UnionType):
            args = [a for a in get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
                continue
        return tp


def _union_member(tp: Any, tag: str) -> Any:
    for member in get_args(tp):
        for meta in getattr(member, "__metadata__", ()):
            if getattr(meta, "tag", None) == tag:
                return _strip(member)
        inner = _strip(member)
        if isinstance(inner, type) and issubclass(inner, BaseModel) and "kind" in inner.model_fields:
            if tag in get_args(inner.model_fields["kind"].annotation):
                return inner
    return None


def _kind(value: Any) -> str:
    return {type(None): "nothing", dict: "a mapping", list: "a list", str: "a text"}.get(
        type(value), type(value).__name__
    )


# -------------------------------------------------------------------------------------- assembling
class _Assembler:
    def __init__(self, path: Path, spec: schema.MissionFile, known_controllers: Collection[str] | None):
        self.path = path
        self.source = str(path)
        self.spec = spec
        self.known = tuple(known_controllers) if known_controllers is not None else None

    def fail(self, field: str, problem: str):
        raise MissionError(self.source, field, problem)

    def relative(self, name: str) -> Path:
        candidate = Path(name).expanduser()
        return candidate if candidate.is_absolute() else self.path.parent / candidate

    def mission(self) -> Mission:
        spec = self.spec
        if self.known is not None and spec.controller not in self.known:
            self.fail("controller", f"unknown controller {spec.controller!r} (known: {', '.join(self.known)})")
        overrides = _plain(spec.controller_overrides, "controller_overrides", self.fail)
        vehicle_path = self.relative(spec.vehicle) if spec.vehicle is not None else default_vehicle_path()
        if not vehicle_path.is_file():
            self.fail("vehicle", f"file not found: {vehicle_path}")
        try:
            vehicle = load_vehicle(vehicle_path)
        except VehicleFileError as exc:
            self.fail("vehicle", f"invalid vehicle file ({exc})")
        l = float(spec.rope_length) if spec.rope_length is not None else float(vehicle.l)
        clearance = float(vehicle.ground.clearance)
        z_ground = 0.0 if spec.tracks == "load" else clearance

        origin = LocalFrame(spec.origin.lat, spec.origin.lon, spec.origin.alt) if spec.origin is not None else None
        plan = plan_path = None
        if isinstance(spec.reference, schema.PlanReferenceSpec):
            plan_path = self.relative(spec.reference.plan)
            if not plan_path.is_file():
                self.fail("reference.plan", f"file not found: {plan_path}")
            plan = load_plan(plan_path)
            origin = origin or plan.home_frame()

        initial = self.initial(l, clearance, origin, plan)
        obstacles = self.obstacles()
        if plan is not None:
            obstacles += plan.obstacles(origin, spec.reference.fence_d_star)
        self.check_start(initial, obstacles, plan_path, vehicle.body)

        ref_spec = spec.reference
        if plan is None:
            segments = ref_spec.segments
            locate = lambda i: (self.source, f"reference.segments[{i}]")  # noqa: E731
            segment_origins = tuple(f"reference.segments[{i}]" for i in range(len(segments)))
        else:
            raw, origins = plan.segments(
                origin,
                start=initial.position,
                z_ground=z_ground,
                cruise_speed=ref_spec.cruise_speed,
                climb_speed=ref_spec.climb_speed,
                descent_speed=ref_spec.descent_speed,
            )
            segments = validate(_SEGMENTS, raw, str(plan_path))
            locate = lambda i: (str(plan_path), f"mission.items[{origins[i]}]")  # noqa: E731
            segment_origins = tuple(f"{plan_path.name}: mission.items[{k}]" for k in origins)
        reference = build_reference(
            segments,
            tracks=spec.tracks,
            start=initial.position,
            psi0=initial.psi,
            z_ground=z_ground,
            default_yaw=ref_spec.yaw,
            turn_rate=ref_spec.turn_rate,
            locate=locate,
        )
        return Mission(
            name=spec.name,
            description=spec.description,
            source=self.path,
            vehicle=vehicle_path,
            rope_length=spec.rope_length,
            initial=initial,
            duration=float(spec.duration) if spec.duration is not None else reference.duration,
            reference=reference,
            tracks=spec.tracks,
            obstacles=obstacles,
            disturbance=self.disturbance(),
            wind=self.wind(reference, vehicle),
            noise=SensorNoise(**spec.noise.model_dump()),
            controller=spec.controller,
            controller_overrides=overrides,
            seed=spec.seed,
            origin=origin,
            plan=plan_path,
            segment_origins=segment_origins,
        )

    def initial(self, l: float, clearance: float, origin: LocalFrame | None, plan) -> Initial:
        spec = self.spec.initial
        if spec is None:
            home = np.zeros(2)
            if plan is not None:
                x, y, _ = origin.to_local(plan.home[0], plan.home[1], origin.alt0)
                home = np.array([float(x), float(y)])
            spec = schema.InitialSpec(ground=schema.GroundStartSpec(x=float(home[0]), y=float(home[1])))
        if spec.ground is not None:
            g = spec.ground
            return Initial(
                "ground", float(g.psi), np.array([g.x, g.y, clearance]), np.array([g.x, g.y, 0.0]), self.spec.tracks
            )
        h = spec.hover
        p = np.array(h.position, dtype=float)
        hang = np.array([0.0, 0.0, l])
        uav, load = (p + hang, p) if self.spec.tracks == "load" else (p, p - hang)
        if load[2] < 0.0:
            self.fail(
                "initial.hover.position",
                f"hovering there puts the load below the ground (z = {load[2]:.4g} m with rope length {l:g} m)",
            )
        return Initial("hover", float(h.psi), uav, load, self.spec.tracks)

    def obstacles(self) -> tuple:
        out = []
        for k, o in enumerate(self.spec.obstacles):
            if isinstance(o, schema.SphereSpec):
                out.append(Sphere(_frozen(o.centre), float(o.radius), float(o.d_star)))
            elif isinstance(o, schema.CylinderSpec):
                out.append(
                    Cylinder(
                        _frozen(o.centre),
                        float(o.radius),
                        _z(o.z_min, -math.inf),
                        _z(o.z_max, math.inf),
                        float(o.d_star),
                    )
                )
            else:
                vertices = np.array(o.vertices, dtype=float)
                problem = polygon_problem(vertices)
                if problem:
                    self.fail(f"obstacles[{k}].vertices", problem)
                v = counter_clockwise(vertices)
                v.setflags(write=False)
                out.append(Prism(v, _z(o.z_min, -math.inf), _z(o.z_max, math.inf), float(o.d_star)))
        return tuple(out)

    def check_start(self, initial: Initial, obstacles: tuple, plan_path: Path | None, body) -> None:
        """Refuse a start with a ball of the vehicle's body (`Vehicle.body`: B, the rotors, ... at level
        attitude and the initial yaw) or of the load in an obstacle (obstacles are solid)."""
        n_own = len(self.spec.obstacles)
        c, s = math.cos(initial.psi), math.sin(initial.psi)
        yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        balls = [(f"UAV's {p.name}", initial.uav_position + yaw @ p.position_B, p.radius) for p in body.points]
        balls.append(("load", initial.load_position, body.load_radius))
        for k, obstacle in enumerate(obstacles):
            for who, point, radius in balls:
                if obstacle.distance(point) <= radius:
                    where = f"obstacles[{k}]" if k < n_own else f"a fence of {plan_path}"
                    ball = f" (its ball of {radius:g} m)" if radius > 0 else ""
                    self.fail(
                        "initial", f"the {who} starts at {_fmt(point)} m{ball}, inside {where} ({obstacle.describe()})"
                    )

    def wind(self, reference, vehicle) -> Turbulence | None:
        """The mission's wind (at most one `turbulence` entry), or None."""
        entries = [(k, d) for k, d in enumerate(self.spec.disturbance) if isinstance(d, schema.TurbulenceSpec)]
        if len(entries) > 1:
            self.fail(f"disturbance[{entries[1][0]}]", "only one turbulence entry per mission")
        if not entries:
            return None
        k, spec = entries[0]
        if vehicle.aerodynamics is None:
            self.fail(
                f"disturbance[{k}]", f"the vehicle file {vehicle.source} has no aerodynamics section (drag areas)"
            )
        return turbulence_from_spec(spec, mean_reference_height(reference) if spec.altitude is None else spec.altitude)

    def disturbance(self) -> DisturbanceProfile:
        pieces = []
        for d in self.spec.disturbance:
            if isinstance(d, schema.TurbulenceSpec):
                continue
            force = _frozen(d.force)
            if isinstance(d, schema.ConstantForceSpec):
                pieces.append(ConstantForce(d.body, force, float(d.start), _z(d.end, math.inf)))
            elif isinstance(d, schema.RampForceSpec):
                pieces.append(RampForce(d.body, force, float(d.start), float(d.duration), _z(d.end, math.inf)))
            else:
                pieces.append(
                    GustForce(
                        d.body,
                        force,
                        float(d.start),
                        float(d.rise),
                        float(d.hold),
                        None if d.fall is None else float(d.fall),
                    )
                )
        return DisturbanceProfile(tuple(pieces))


def mean_reference_height(reference) -> float:
    """Mean height of the reference's tracked point over its duration, sampled every second [m]
    (the default altitude of the low-altitude turbulence model)."""
    times = np.linspace(0.0, reference.duration, max(2, int(reference.duration) + 1))
    return float(np.mean([reference.at(float(t)).p_d[0][2] for t in times]))


def turbulence_from_spec(spec: schema.TurbulenceSpec, altitude: float) -> Turbulence:
    """The `Turbulence` of a validated `turbulence` entry, at `altitude` [m] when it has none of its own."""
    mean = _frozen(spec.mean_wind)
    airspeed = None if spec.airspeed is None else float(spec.airspeed)
    if spec.sigma is not None:
        _, lengths = low_altitude_parameters(0.0, altitude)
        if spec.scale_lengths is not None:
            lengths = np.array(spec.scale_lengths, dtype=float)
        V = Turbulence.default_airspeed(mean) if airspeed is None else airspeed
        return Turbulence(mean, _frozen(spec.sigma), _frozen(lengths), V, altitude=float(altitude))
    if spec.intensity is not None:
        w20 = W20_BY_INTENSITY[spec.intensity]
    else:
        w20 = 0.0 if spec.wind_speed_20ft is None else float(spec.wind_speed_20ft)
    turbulence = Turbulence.low_altitude(w20, altitude, mean, airspeed)
    if spec.scale_lengths is not None:
        turbulence = dataclasses.replace(turbulence, scale_lengths=_frozen(spec.scale_lengths))
    return turbulence


def _frozen(values) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    return arr


def _z(value: float | None, default: float) -> float:
    return default if value is None else float(value)


def _fmt(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


def _plain(value: Any, field: str, fail) -> Any:
    """A read-only copy of plain YAML values (numbers, texts, booleans, lists, mappings)."""
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                fail(field, f"keys must be texts, got {key!r}")
            out[key] = _plain(item, f"{field}.{key}", fail)
        return FrozenMapping(out)
    if isinstance(value, (list, tuple)):
        return tuple(_plain(item, f"{field}[{k}]", fail) for k, item in enumerate(value))
    if isinstance(value, bool) or isinstance(value, (int, str)) or value is None:
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            fail(field, f"must be a finite number, got {value!r}")
        return value
    fail(field, f"must be a plain value (number, text, boolean, list or mapping), got {type(value).__name__}")

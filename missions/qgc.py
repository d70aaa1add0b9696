"""QGroundControl `.plan` files: read, validate, and turn into reference segments and obstacles.

A .plan is JSON (fileType "Plan"): `mission.items` (SimpleItems with a MAV_CMD `command`, a MAV_FRAME
`frame` and 7 `params`), `mission.plannedHomePosition` [lat deg, lon deg, alt m AMSL] and
`geoFence` (`circles` [{"circle": {"center": [lat, lon], "radius": r}, "inclusion": bool}],
`polygons` [{"polygon": [[lat, lon], ...], "inclusion": bool}]).

Supported items and their meaning here (positions are of the tracked point, `tracks`):
- MAV_CMD_NAV_TAKEOFF (22): vertical climb at the current position to param7 [m]; if its lat/lon
  differ from the current position, then a line there. param4 yaw [deg, compass] if not null.
- MAV_CMD_NAV_WAYPOINT (16): a line to (param5 lat, param6 lon, param7 alt); param1 hold time [s]
  afterwards; param4 yaw [deg] (null/NaN: the reference's yaw mode, head-on by default). On the
  ground, a waypoint first climbs vertically to its altitude (as PX4 does).
- MAV_CMD_NAV_LOITER_TIME (19): a line to the point, then hold param1 [s].
- MAV_CMD_NAV_LAND (21): a line at the current altitude to above (param5, param6) if they differ,
  then a vertical descent to the ground.
- MAV_CMD_DO_CHANGE_SPEED (178): param1 speed type (0 airspeed, 1 ground speed: cruise; 2 climb;
  3 descent), param2 speed [m/s] (-1: unchanged, -2: back to the default).
Lines are timed rest-to-rest with the peak speed min(cruise |d| / |d_xy|, climb-or-descent
|d| / |d_z|), so neither the horizontal nor the vertical speed exceeds its limit.
Altitude frames: GLOBAL (0) / GLOBAL_INT (5) are AMSL, GLOBAL_RELATIVE_ALT (3) / _INT (6) are above
home; terrain frames (10, 11) are refused. Exclusion circles become vertical `Cylinder`s and
exclusion polygons `Prism`s, unbounded in z; inclusion fences are not obstacles and are ignored.
Complex items (surveys, ...) and other commands are refused with the item named.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from missions.errors import MissionError
from missions.geodesy import LocalFrame, check_geodetic, heading_to_psi
from missions.obstacles import Cylinder, Prism, counter_clockwise, polygon_problem

log = logging.getLogger(__name__)

NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
SUPPORTED = MappingProxyType(
    {
        NAV_WAYPOINT: "NAV_WAYPOINT",
        NAV_LOITER_TIME: "NAV_LOITER_TIME",
        NAV_LAND: "NAV_LAND",
        NAV_TAKEOFF: "NAV_TAKEOFF",
        DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
    }
)
FRAMES_AMSL = frozenset({0, 5})
FRAMES_RELATIVE = frozenset({3, 6})
FRAMES_TERRAIN = frozenset({10, 11})
MAX_DISTANCE = 20_000.0  # [m] a point farther from home is taken for a mistake


@dataclasses.dataclass(frozen=True)
class PlanItem:
    """One SimpleItem: index in mission.items, MAV_CMD command, MAV_FRAME frame, params (7, None = null)."""

    index: int
    command: int
    frame: int
    params: tuple[float | None, ...]

    def param(self, k: int) -> float | None:
        """params[k] (0-based) or None if null or NaN."""
        value = self.params[k]
        return None if value is None or math.isnan(value) else value


@dataclasses.dataclass(frozen=True)
class FenceCircle:
    """Circular fence: centre (lat, lon) [deg], radius [m]; inclusion: keep-in (True) or keep-out."""

    centre: tuple[float, float]
    radius: float
    inclusion: bool


@dataclasses.dataclass(frozen=True)
class FencePolygon:
    """Polygonal fence: vertices ((lat, lon), ...) [deg]; inclusion as for circles."""

    vertices: tuple[tuple[float, float], ...]
    inclusion: bool


@dataclasses.dataclass(frozen=True)
class PlanMission:
    """A validated .plan: home [lat deg, lon deg, alt m AMSL], items, fences, the planned speeds [m/s]."""

    source: Path
    home: tuple[float, float, float]
    items: tuple[PlanItem, ...]
    circles: tuple[FenceCircle, ...]
    polygons: tuple[FencePolygon, ...]
    cruise_speed: float | None = None
    hover_speed: float | None = None

    def home_frame(self) -> LocalFrame:
        """The ENU frame at home (the default origin of a plan's mission)."""
        return LocalFrame(*self.home)

    def obstacles(self, frame: LocalFrame, d_star: float) -> tuple[Cylinder | Prism, ...]:
        """Keep-out fences as obstacles in `frame`, with safe distance d_star [m]."""
        out: list[Cylinder | Prism] = []
        for k, circle in enumerate(self.circles):
            if circle.inclusion:
                log.warning("%s: geoFence.circles[%d] is an inclusion fence; not an obstacle, ignored", self.source, k)
                continue
            x, y, _ = frame.to_local(circle.centre[0], circle.centre[1], frame.alt0)
            out.append(Cylinder(np.array([float(x), float(y)]), circle.radius, -math.inf, math.inf, d_star))
        for k, polygon in enumerate(self.polygons):
            if polygon.inclusion:
                log.warning("%s: geoFence.polygons[%d] is an inclusion fence; not an obstacle, ignored", self.source, k)
                continue
            lat = np.array([v[0] for v in polygon.vertices])
            lon = np.array([v[1] for v in polygon.vertices])
            x, y, _ = frame.to_local(lat, lon, np.full(lat.shape, frame.alt0))
            vertices = np.column_stack([x, y])
            problem = polygon_problem(vertices)
            if problem:
                raise MissionError(str(self.source), f"geoFence.polygons[{k}].polygon", problem)
            out.append(Prism(counter_clockwise(vertices), -math.inf, math.inf, d_star))
        return tuple(out)

    def segments(
        self,
        frame: LocalFrame,
        *,
        start: np.ndarray,
        z_ground: float,
        cruise_speed: float,
        climb_speed: float,
        descent_speed: float,
    ) -> tuple[list[dict[str, Any]], list[int]]:
        """Segment specs (dicts in the mission YAML form, local ENU coordinates) and, for each, the
        index of the plan item it came from. start: initial position of the tracked point [m];
        z_ground: its ground height [m]."""
        return _Converter(
            self, frame, np.asarray(start, float), z_ground, cruise_speed, climb_speed, descent_speed
        ).run()


class _Converter:
    def __init__(self, plan, frame, start, z_ground, cruise, climb, descent):
        self.plan, self.frame = plan, frame
        self.p = start.copy()
        self.z_ground = z_ground
        self.defaults = (cruise, climb, descent)
        self.cruise, self.climb, self.descent = cruise, climb, descent
        self.out: list[dict[str, Any]] = []
        self.origin: list[int] = []

    def fail(self, item: PlanItem, field: str, problem: str):
        raise MissionError(str(self.plan.source), f"mission.items[{item.index}]{field}", problem)

    def emit(self, item: PlanItem, spec: dict[str, Any]) -> None:
        self.out.append(spec)
        self.origin.append(item.index)

    def run(self):
        for item in self.plan.items:
            if item.command == DO_CHANGE_SPEED:
                self.change_speed(item)
            elif item.command == NAV_TAKEOFF:
                self.takeoff(item)
            elif item.command in (NAV_WAYPOINT, NAV_LOITER_TIME):
                self.waypoint(item)
            elif item.command == NAV_LAND:
                self.land(item)
        if not self.out:
            raise MissionError(
                str(self.plan.source),
                "mission.items",
                "no item moves the vehicle (need NAV_TAKEOFF, NAV_WAYPOINT, NAV_LOITER_TIME or NAV_LAND)",
            )
        return self.out, self.origin

    # ---------------------------------------------------------------------------------- helpers
    def target(self, item: PlanItem) -> np.ndarray:
        lat, lon, alt = item.param(4), item.param(5), item.param(6)
        point = self.p.copy()
        if lat is not None and lon is not None:
            x, y, _ = self.frame.to_local(lat, lon, self.frame.alt0)
            point[0], point[1] = float(x), float(y)
        if alt is not None:
            amsl = alt if item.frame in FRAMES_AMSL else alt + self.plan.home[2]
            point[2] = amsl - self.frame.alt0
        if np.hypot(point[0], point[1]) > MAX_DISTANCE:
            self.fail(
                item,
                ".params",
                f"the point is {np.hypot(point[0], point[1]) / 1000:.1f} km from the origin; is it a mistake?",
            )
        return point

    def yaw(self, item: PlanItem) -> dict[str, Any] | None:
        heading = item.param(3)
        if heading is None:
            return None
        return {"kind": "ramp", "target": round(heading_to_psi(heading), 9), "shortest": True}

    def with_yaw(self, spec: dict[str, Any], yaw: dict[str, Any] | None) -> dict[str, Any]:
        if yaw is not None:
            spec["yaw"] = yaw
        return spec

    def line(self, item: PlanItem, target: np.ndarray, yaw=None) -> bool:
        """Emit a line to target unless it is closer than 1 mm; True if emitted."""
        d = target - self.p
        length = float(np.linalg.norm(d))
        if length < 1e-3:
            return False
        horizontal = float(np.hypot(d[0], d[1]))
        vertical_limit = self.climb if d[2] > 0 else self.descent
        speed = min(
            self.cruise * length / horizontal if horizontal > 1e-9 else math.inf,
            vertical_limit * length / abs(d[2]) if abs(d[2]) > 1e-9 else math.inf,
        )
        self.emit(item, self.with_yaw({"kind": "line", "to": [_r(v) for v in target], "speed": _r(speed)}, yaw))
        self.p = np.array([_r(v) for v in target])
        return True

    def climb_to(self, item: PlanItem, z: float, yaw=None) -> None:
        self.emit(item, self.with_yaw({"kind": "takeoff", "altitude": _r(z), "speed": _r(self.climb)}, yaw))
        self.p[2] = _r(z)

    # ---------------------------------------------------------------------------------- commands
    def change_speed(self, item: PlanItem) -> None:
        kind, speed = item.param(0), item.param(1)
        if speed is None or speed == -1:
            return
        index = {0.0: 0, 1.0: 0, 2.0: 1, 3.0: 2}.get(kind if kind is not None else 1.0)
        if index is None:
            self.fail(
                item, ".params[0]", f"unknown speed type {kind!r} (0 airspeed, 1 ground speed, 2 climb, 3 descent)"
            )
        if speed == -2:
            value = self.defaults[index]
        elif speed > 0:
            value = speed
        else:
            self.fail(item, ".params[1]", f"speed must be positive, -1 (unchanged) or -2 (default), got {speed!r}")
        speeds = [self.cruise, self.climb, self.descent]
        speeds[index] = value
        self.cruise, self.climb, self.descent = speeds

    def takeoff(self, item: PlanItem) -> None:
        target = self.target(item)
        if target[2] <= self.p[2] + 1e-6:
            self.fail(
                item,
                ".params[6]",
                f"take-off altitude {target[2]:.6g} m (local) is not above the current {self.p[2]:.6g} m",
            )
        self.climb_to(item, float(target[2]), self.yaw(item))
        if np.hypot(*(target[:2] - self.p[:2])) > 0.05:
            self.line(item, target)

    def waypoint(self, item: PlanItem) -> None:
        target = self.target(item)
        if self.p[2] <= self.z_ground + 1e-6 and target[2] > self.p[2] + 1e-6:
            self.climb_to(item, float(target[2]))
        yaw = self.yaw(item)
        moved = self.line(item, target, yaw)
        hold = item.param(0) or 0.0
        if hold < 0:
            self.fail(item, ".params[0]", f"hold time must not be negative, got {hold!r} s")
        if not moved and yaw is not None:  # turn in place (the builder inserts the turn)
            turn = {"kind": "constant", "psi": yaw["target"], "shortest": True}
            self.emit(item, {"kind": "hold", "duration": _r(hold if hold > 0 else 0.5), "yaw": turn})
        elif hold > 0:
            self.emit(item, {"kind": "hold", "duration": _r(hold)})

    def land(self, item: PlanItem) -> None:
        target = self.target(item)
        above = np.array([target[0], target[1], self.p[2]])
        self.line(item, above)
        if self.p[2] <= self.z_ground + 1e-6:
            self.fail(item, "", "NAV_LAND while already on the ground")
        self.emit(item, self.with_yaw({"kind": "land", "speed": _r(self.descent)}, self.yaw(item)))
        self.p[2] = self.z_ground


def _r(value: float) -> float:
    """Rounded to a micrometre / micro-unit, for readable YAML without changing the flight."""
    return float(round(float(value), 6)) + 0.0  # + 0.0 turns -0.0 into 0.0


# ------------------------------------------------------------------------------------------ reading
def load_plan(path: str | Path) -> PlanMission:
    """Read and validate a QGroundControl .plan file; MissionError names the JSON field at fault."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(source, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError(source, "", f"cannot read the file ({getattr(exc, 'strerror', None) or exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionError(source, f"line {exc.lineno}", f"not valid JSON: {exc.msg}") from None
    reader = _JsonReader(source)
    reader.mapping(data, "(top level)")
    if data.get("fileType") != "Plan":
        reader.fail("fileType", f'expected "Plan", got {data.get("fileType")!r}')
    mission = reader.mapping(data.get("mission"), "mission")
    home = reader.numbers(mission.get("plannedHomePosition"), "mission.plannedHomePosition", 3)
    try:
        check_geodetic(*home)
    except ValueError as exc:
        reader.fail("mission.plannedHomePosition", str(exc))
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        reader.fail("mission.items", "expected a list of mission items")
    items = tuple(reader.item(raw, k) for k, raw in enumerate(raw_items))
    fence = data.get("geoFence", {}) or {}
    reader.mapping(fence, "geoFence")
    circles = tuple(
        reader.circle(raw, k) for k, raw in enumerate(reader.list(fence.get("circles", []), "geoFence.circles"))
    )
    polygons = tuple(
        reader.polygon(raw, k) for k, raw in enumerate(reader.list(fence.get("polygons", []), "geoFence.polygons"))
    )
    return PlanMission(
        source=path,
        home=(home[0], home[1], home[2]),
        items=items,
        circles=circles,
        polygons=polygons,
        cruise_speed=reader.optional_speed(mission.get("cruiseSpeed"), "mission.cruiseSpeed"),
        hover_speed=reader.optional_speed(mission.get("hoverSpeed"), "mission.hoverSpeed"),
    )


class _JsonReader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, problem: str):
        raise MissionError(self.source, field, problem)

    def mapping(self, value: Any, field: str) -> dict:
        if not isinstance(value, dict):
            self.fail(field, f"expected an object, got {_kind(value)}")
        return value

    def list(self, value: Any, field: str) -> list:
        if not isinstance(value, list):
            self.fail(field, f"expected a list, got {_kind(value)}")
        return value

    def number(self, value: Any, field: str, allow_null: bool = False) -> float | None:
        if value is None and allow_null:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(field, f"expected a number{' or null' if allow_null else ''}, got {value!r}")
        if not math.isfinite(value):
            self.fail(field, f"expected a finite number, got {value!r}")
        return float(value)

    def numbers(self, value: Any, field: str, n: int) -> list[float]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(field, f"expected {n} numbers, got {value!r}")
        return [self.number(v, f"{field}[{k}]") for k, v in enumerate(value)]

    def optional_speed(self, value: Any, field: str) -> float | None:
        if value is None:
            return None
        speed = self.number(value, field)
        return speed if speed > 0 else None

    def item(self, raw: Any, k: int) -> PlanItem:
        field = f"mission.items[{k}]"
        self.mapping(raw, field)
        if raw.get("type") != "SimpleItem":
            kind = raw.get("complexItemType", raw.get("type"))
            self.fail(
                f"{field}.type",
                f"only SimpleItems are supported, got {kind!r} (complex items such as surveys must be converted to waypoints in QGroundControl)",
            )
        command = raw.get("command")
        if isinstance(command, bool) or not isinstance(command, int):
            self.fail(f"{field}.command", f"expected an integer MAV_CMD, got {command!r}")
        if command not in SUPPORTED:
            names = ", ".join(f"{c} {n}" for c, n in SUPPORTED.items())
            self.fail(f"{field}.command", f"unsupported command {command} (supported: {names})")
        frame = raw.get("frame")
        if isinstance(frame, bool) or not isinstance(frame, int):
            self.fail(f"{field}.frame", f"expected an integer MAV_FRAME, got {frame!r}")
        params_raw = raw.get("params")
        if not isinstance(params_raw, list) or len(params_raw) != 7:
            self.fail(f"{field}.params", f"expected 7 numbers or nulls, got {params_raw!r}")
        params = []
        for j, value in enumerate(params_raw):
            if value is None:
                params.append(None)
            elif isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(f"{field}.params[{j}]", f"expected a number or null, got {value!r}")
            elif math.isinf(value):
                self.fail(f"{field}.params[{j}]", f"expected a finite number, got {value!r}")
            else:
                params.append(float(value))
        item = PlanItem(index=k, command=command, frame=frame, params=tuple(params))
        check_item(item, field, self.fail)
        return item

    def circle(self, raw: Any, k: int) -> FenceCircle:
        field = f"geoFence.circles[{k}]"
        self.mapping(raw, field)
        circle = self.mapping(raw.get("circle"), f"{field}.circle")
        centre = self.numbers(circle.get("center"), f"{field}.circle.center", 2)
        try:
            check_geodetic(centre[0], centre[1], 0.0)
        except ValueError as exc:
            self.fail(f"{field}.circle.center", str(exc))
        radius = self.number(circle.get("radius"), f"{field}.circle.radius")
        if radius <= 0:
            self.fail(f"{field}.circle.radius", f"must be positive, got {radius!r}")
        return FenceCircle((centre[0], centre[1]), radius, self.inclusion(raw, field))

    def polygon(self, raw: Any, k: int) -> FencePolygon:
        field = f"geoFence.polygons[{k}]"
        self.mapping(raw, field)
        vertices_raw = self.list(raw.get("polygon"), f"{field}.polygon")
        if len(vertices_raw) < 3:
            self.fail(f"{field}.polygon", f"a polygon needs at least 3 vertices, got {len(vertices_raw)}")
        vertices = []
        for j, v in enumerate(vertices_raw):
            lat, lon = self.numbers(v, f"{field}.polygon[{j}]", 2)
            try:
                check_geodetic(lat, lon, 0.0)
            except ValueError as exc:
                self.fail(f"{field}.polygon[{j}]", str(exc))
            vertices.append((lat, lon))
        return FencePolygon(tuple(vertices), self.inclusion(raw, field))

    def inclusion(self, raw: dict, field: str) -> bool:
        value = raw.get("inclusion", True)
        if not isinstance(value, bool):
            self.fail(f"{field}.inclusion", f"expected true or false, got {value!r}")
        return value


def check_item(item: PlanItem, field: str, fail) -> None:
    """The checks every mission item passes, from a .plan or from MISSION_ITEM_INT: a supported
    command, a supported altitude frame, lat/lon both given and valid, a take-off altitude.
    `fail(field, problem)` raises; `field` names the item (e.g. "mission.items[3]")."""
    if item.command not in SUPPORTED:
        names = ", ".join(f"{c} {n}" for c, n in SUPPORTED.items())
        fail(f"{field}.command", f"unsupported command {item.command} (supported: {names})")
    command, frame = item.command, item.frame
    if command == DO_CHANGE_SPEED:
        return
    if frame in FRAMES_TERRAIN:
        fail(
            f"{field}.frame",
            f"terrain-relative altitude (MAV_FRAME {frame}) is not supported; use relative (3) or AMSL (0) altitudes",
        )
    if frame not in FRAMES_AMSL | FRAMES_RELATIVE:
        fail(
            f"{field}.frame",
            f"unsupported MAV_FRAME {frame} for a navigation item (supported: 0, 5 AMSL; 3, 6 above home)",
        )
    lat, lon = item.param(4), item.param(5)
    if (lat is None) != (lon is None):
        fail(f"{field}.params", "latitude and longitude must both be given or both be null")
    if lat is not None:
        try:
            check_geodetic(lat, lon, 0.0)
        except ValueError as exc:
            fail(f"{field}.params", str(exc))
    if command == NAV_TAKEOFF and item.param(6) is None:
        fail(f"{field}.params[6]", "a take-off needs an altitude")


def _kind(value: Any) -> str:
    return "nothing" if value is None else type(value).__name__


def mission_dict(
    plan: PlanMission,
    *,
    name: str,
    tracks: str,
    z_ground: float,
    controller: str,
    cruise_speed: float = 1.0,
    climb_speed: float = 0.5,
    descent_speed: float = 0.3,
    fence_d_star: float = 0.5,
    turn_rate: float = 1.0,
    start: tuple[float, float, float] | None = None,
    psi0: float = 0.0,
    on_ground: bool = True,
) -> dict[str, Any]:
    """A self-contained mission (as the dict of its YAML) equivalent to the plan: explicit
    segments and obstacles in the ENU frame at the plan's home, with the home as `origin`.
    Starts at `start` (the tracked point [m], default home on the ground) with yaw `psi0` [rad]:
    on the ground (`on_ground`, start[2] is then z_ground) or hovering there."""
    frame = plan.home_frame()
    start = np.array([0.0, 0.0, z_ground] if start is None else start, dtype=float)
    if on_ground:
        start[2] = z_ground
        initial = {"ground": {"x": _r(start[0]), "y": _r(start[1]), "psi": _r(psi0)}}
    else:
        initial = {"hover": {"position": [_r(v) for v in start], "psi": _r(psi0)}}
    segments, _ = plan.segments(
        frame,
        start=start,
        z_ground=z_ground,
        cruise_speed=cruise_speed,
        climb_speed=climb_speed,
        descent_speed=descent_speed,
    )
    obstacles = []
    for obstacle in plan.obstacles(frame, fence_d_star):
        if isinstance(obstacle, Cylinder):
            obstacles.append(
                {
                    "kind": "cylinder",
                    "centre": [_r(v) for v in obstacle.centre_xy],
                    "radius": _r(obstacle.radius),
                    "d_star": _r(fence_d_star),
                }
            )
        else:
            obstacles.append(
                {
                    "kind": "prism",
                    "vertices": [[_r(x), _r(y)] for x, y in obstacle.vertices_xy],
                    "d_star": _r(fence_d_star),
                }
            )
    return {
        "version": 1,
        "name": name,
        "description": f"Imported from {plan.source.name}: {len(plan.items)} plan items, {len(obstacles)} exclusion fences",
        "tracks": tracks,
        "origin": {"lat": plan.home[0], "lon": plan.home[1], "alt": plan.home[2]},
        "initial": initial,
        "reference": {"yaw": {"kind": "head_on"}, "turn_rate": turn_rate, "segments": segments},
        "obstacles": obstacles,
        "disturbance": [],
        "noise": {"enabled": False},
        "controller": controller,
        "controller_overrides": {},
        "seed": 0,
    }

"""MISSION_ITEM_INT lists (mission and geofence) -> `missions.Mission`, the one conversion both SITL
processes use (the autopilot for an uploaded mission, the companion for the downloaded one).

The items go through the same conversion as a QGroundControl `.plan` (`missions.qgc`): they become
`PlanItem`s (checked by `missions.qgc.check_item`) and fences, then `missions.qgc.mission_dict`
gives the segments and obstacles and `missions.loader.mission_from_data` the Mission. So a `.plan`
file and the items QGroundControl would upload from it fly the same reference (to the 1e-7 degree
quantisation of MISSION_ITEM_INT, about 1 cm).

Item conventions (MAVLink mission protocol, PX4 semantics):
- `x`, `y` are latitude and longitude in 1e-7 degrees, `z` the altitude [m] (frame 6
  GLOBAL_RELATIVE_ALT_INT: above home; 5 GLOBAL_INT: AMSL). x = y = 0 means "no position" (the
  current position; PX4 does the same for take-off and land), as does a NaN param (yaw: none).
- Fence items (mission_type 1): MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION/EXCLUSION (5001/5002),
  param1 = vertex count, that many consecutive items form one polygon; ..._CIRCLE_INCLUSION /
  EXCLUSION (5003/5004), param1 = radius [m]. Exclusions become vertical obstacles (Cylinder,
  Prism) with safe distance `fence_d_star`; inclusions are ignored (as for a .plan).
- Positions are of B (`tracks = "uav"`): a MAVLink mission flies the aircraft.

The mission's start (decision): MISSION mode may start on the ground or in the air, and in the air
while the vehicle still moves, so the reference starts where the vehicle is at mission time 0 and
as it moves, `moving_start(x_uav)`: B's position rounded to `START_QUANTUM_M`, its velocity to
`START_QUANTUM_M_S`, the yaw to `START_QUANTUM_RAD` and the yaw rate to `START_QUANTUM_RAD_S`, on
the ground (at rest) if B is within `ON_GROUND_MARGIN_M` of its gear height. A moving start begins
with the brake of `missions.transition` (from the velocity to rest, peak deceleration
`BRAKE_ACCELERATION`), and the items are flown from where it stops. Both processes build the
reference from the same numbers: the companion from the state frame of the first MISSION period,
the autopilot from that frame as the companion decodes it (`bridge.sitl.protocol.as_received`);
the rounding keeps the numbers short.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from missions.errors import MissionError
from missions.geodesy import check_geodetic
from missions.loader import mission_from_data
from missions.mission import Mission
from missions.qgc import (
    SUPPORTED,
    FenceCircle,
    FencePolygon,
    PlanItem,
    PlanMission,
    check_item,
    load_plan,
    mission_dict,
)
from missions.transition import MovingStart, brake_piece, prepend, stop_point
from plant.coordinates import LOAD, UAV
from plant.rotations import wrap_angle
from plant.vehicle import Vehicle, load_vehicle

MISSION_TYPE_MISSION = 0
MISSION_TYPE_FENCE = 1
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
DEG_E7 = 1e7  # MISSION_ITEM_INT x, y units per degree

DEFAULT_CRUISE_SPEED = 0.6  # [m/s], as the shipped sample plan mission
DEFAULT_CLIMB_SPEED = 0.4  # [m/s]
DEFAULT_DESCENT_SPEED = 0.3  # [m/s]
DEFAULT_TURN_RATE = 0.8  # [rad/s]
DEFAULT_FENCE_D_STAR = 0.5  # [m]
START_QUANTUM_M = 0.01
START_QUANTUM_M_S = 0.01
START_QUANTUM_RAD = 0.01
START_QUANTUM_RAD_S = 0.01
ON_GROUND_MARGIN_M = 0.05


@dataclasses.dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT: the fields of the message that matter here (units as on the wire)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    x: int = 0  # latitude [1e-7 deg]
    y: int = 0  # longitude [1e-7 deg]
    z: float = 0.0  # altitude [m]
    mission_type: int = MISSION_TYPE_MISSION
    autocontinue: int = 1
    current: int = 0

    @classmethod
    def of(cls, item: Any) -> MissionItem:
        """From a pymavlink MISSION_ITEM_INT (or legacy MISSION_ITEM, float lat/lon [deg]), a MissionItem,
        or a tuple in field order."""
        if isinstance(item, MissionItem):
            return item
        if isinstance(item, (tuple, list)):
            return cls(*item)
        if item.get_type() == "MISSION_ITEM":
            x, y = int(round(item.x * DEG_E7)), int(round(item.y * DEG_E7))
        else:
            x, y = int(item.x), int(item.y)
        return cls(
            int(item.seq),
            int(item.frame),
            int(item.command),
            float(item.param1),
            float(item.param2),
            float(item.param3),
            float(item.param4),
            x,
            y,
            float(item.z),
            int(getattr(item, "mission_type", MISSION_TYPE_MISSION)),
            int(getattr(item, "autocontinue", 1)),
            int(getattr(item, "current", 0)),
        )

    @property
    def lat(self) -> float:
        """Latitude [deg]."""
        return self.x / DEG_E7

    @property
    def lon(self) -> float:
        """Longitude [deg]."""
        return self.y / DEG_E7

    @property
    def lat_lon(self) -> tuple[float, float] | None:
        """(lat, lon) [deg], None when x = y = 0 (no position)."""
        if self.x == 0 and self.y == 0:
            return None
        return self.x / DEG_E7, self.y / DEG_E7

    def plan_item(self) -> PlanItem:
        """The `.plan` form of this item (index = seq, params[4..6] = lat, lon, alt, NaN -> null)."""

        def value(v: float) -> float | None:
            return None if not math.isfinite(v) else float(v)

        lat_lon = self.lat_lon
        lat, lon = (None, None) if lat_lon is None else lat_lon
        params = (
            value(self.param1),
            value(self.param2),
            value(self.param3),
            value(self.param4),
            lat,
            lon,
            value(self.z),
        )
        return PlanItem(index=self.seq, command=self.command, frame=self.frame, params=params)

    def encode(self, mav, target_system: int = 1, target_component: int = 1, legacy: bool = False):
        """The MISSION_ITEM_INT message of this item (MISSION_ITEM with float lat/lon [deg] if `legacy`)."""
        args = (
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
        )
        if legacy:
            return mav.mission_item_encode(*args, self.x / DEG_E7, self.y / DEG_E7, self.z, self.mission_type)
        return mav.mission_item_int_encode(*args, self.x, self.y, self.z, self.mission_type)


def items_of(items: Iterable[Any]) -> list[MissionItem]:
    """`MissionItem.of` for each."""
    return [MissionItem.of(i) for i in items]


def fences_from_items(
    items: Sequence[Any], source: str = "uploaded fence"
) -> tuple[tuple[FenceCircle, ...], tuple[FencePolygon, ...]]:
    """(circles, polygons) of a fence item list; MissionError names the item at fault."""
    items = items_of(items)
    circles: list[FenceCircle] = []
    polygons: list[FencePolygon] = []
    k = 0
    while k < len(items):
        item = items[k]
        field = f"fence item {item.seq}"
        where = item.lat_lon
        if where is None:
            raise MissionError(source, field, "a fence item needs a latitude and longitude")
        try:
            check_geodetic(where[0], where[1], 0.0)
        except ValueError as exc:
            raise MissionError(source, field, str(exc)) from None
        if item.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            if not (math.isfinite(item.param1) and item.param1 > 0):
                raise MissionError(source, f"{field}.param1", f"circle radius must be positive, got {item.param1!r}")
            circles.append(FenceCircle(where, float(item.param1), item.command == FENCE_CIRCLE_INCLUSION))
            k += 1
        elif item.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            n = int(item.param1) if math.isfinite(item.param1) else 0
            if n < 3 or k + n > len(items):
                raise MissionError(
                    source,
                    f"{field}.param1",
                    f"polygon vertex count {item.param1!r} needs at least 3 vertices, {len(items) - k} items left",
                )
            vertices = []
            for vertex in items[k : k + n]:
                if vertex.command != item.command or vertex.lat_lon is None:
                    raise MissionError(
                        source,
                        f"fence item {vertex.seq}",
                        f"vertex {len(vertices) + 1} of {n} of the polygon starting at item {item.seq} "
                        f"must be command {item.command} with a position",
                    )
                vertices.append(vertex.lat_lon)
            polygons.append(FencePolygon(tuple(vertices), item.command == FENCE_POLYGON_INCLUSION))
            k += n
        else:
            raise MissionError(
                source,
                f"{field}.command",
                f"unsupported fence command {item.command} (supported: 5001-5004 polygon/circle inclusion/exclusion)",
            )
    return tuple(circles), tuple(polygons)


def plan_from_items(
    mission_items: Sequence[Any],
    fence_items: Sequence[Any] = (),
    *,
    home: tuple[float, float, float],
    source: str = "uploaded mission",
) -> PlanMission:
    """The `PlanMission` of MISSION_ITEM_INT lists, checked like a .plan's items.

    home: (lat deg, lon deg, alt m AMSL) of the autopilot (HOME_POSITION), the origin of the ENU frame.
    """
    try:
        check_geodetic(*home)
    except ValueError as exc:
        raise MissionError(source, "home", str(exc)) from None

    def fail(field: str, problem: str):
        raise MissionError(source, field, problem)

    plan_items = []
    for item in items_of(mission_items):
        plan_item = item.plan_item()
        check_item(plan_item, f"mission item {item.seq}", fail)
        plan_items.append(plan_item)
    circles, polygons = fences_from_items(fence_items, source)
    return PlanMission(
        source=Path(source),
        home=tuple(float(v) for v in home),
        items=tuple(plan_items),
        circles=circles,
        polygons=polygons,
    )


def mission_start(
    x_uav, vehicle: Vehicle, ground_height: float = 0.0
) -> tuple[tuple[float, float, float], float, bool]:
    """(start position of B [m], yaw [rad], on the ground) of a reference starting at state x_uav,
    quantised (module docstring) so both processes agree."""
    x_uav = np.asarray(x_uav, dtype=float)
    p = x_uav[UAV.qs("x", "y", "z")]
    psi = float(x_uav[UAV.q("psi")])
    z_gear = ground_height + vehicle.ground.clearance
    on_ground = bool(p[2] <= z_gear + ON_GROUND_MARGIN_M)
    q = START_QUANTUM_M
    start = (round(p[0] / q) * q, round(p[1] / q) * q, z_gear if on_ground else round(p[2] / q) * q)
    psi_q = round(wrap_angle(psi) / START_QUANTUM_RAD) * START_QUANTUM_RAD
    return tuple(float(v) for v in start), float(psi_q), on_ground


def _quantised(value: float, quantum: float) -> float:
    return float(round(float(value) / quantum) * quantum) + 0.0  # + 0.0: no -0.0


def moving_start(
    x_uav, vehicle: Vehicle, ground_height: float = 0.0, x_load=None, tracks: str = "uav"
) -> tuple[MovingStart, bool]:
    """(the start of a reference of the tracked point at state x_uav (and x_load (A.31) for a load
    reference), quantised; on the ground) - see the module docstring. On the ground the start is at
    rest at B's gear height (a load reference: the load's position, at rest)."""
    x_uav = np.asarray(x_uav, dtype=float)
    start, psi, on_ground = mission_start(x_uav, vehicle, ground_height)
    if tracks == "load":
        if x_load is None:
            raise ValueError("a load reference needs the load-perspective state x_load")
        x_load = np.asarray(x_load, dtype=float)
        p = tuple(_quantised(v, START_QUANTUM_M) for v in x_load[LOAD.qs("x_L", "y_L", "z_L")])
        v = tuple(_quantised(v, START_QUANTUM_M_S) for v in x_load[LOAD.qdots("x_L", "y_L", "z_L")])
        psi = _quantised(wrap_angle(float(x_load[LOAD.q("psi_L")])), START_QUANTUM_RAD)
        r = _quantised(float(x_load[LOAD.qdot("psi_L")]), START_QUANTUM_RAD_S)
        return MovingStart(p, (0.0, 0.0, 0.0) if on_ground else v, psi, 0.0 if on_ground else r), on_ground
    if on_ground:
        return MovingStart(start, (0.0, 0.0, 0.0), psi, 0.0), True
    v = tuple(_quantised(v, START_QUANTUM_M_S) for v in x_uav[UAV.qdots("x", "y", "z")])
    r = _quantised(float(x_uav[UAV.qdot("psi")]), START_QUANTUM_RAD_S)
    return MovingStart(start, v, psi, r), False


def mission_from_items(
    mission_items: Sequence[Any],
    fence_items: Sequence[Any] = (),
    *,
    home: tuple[float, float, float],
    start: tuple[float, float, float] | None = None,
    psi0: float = 0.0,
    on_ground: bool = True,
    velocity: Sequence[float] = (0.0, 0.0, 0.0),
    yaw_rate: float = 0.0,
    vehicle: Vehicle | None = None,
    name: str = "uploaded",
    controller: str = "ltv-mpc",
    seed: int = 0,
    noise: dict | None = None,
    cruise_speed: float = DEFAULT_CRUISE_SPEED,
    climb_speed: float = DEFAULT_CLIMB_SPEED,
    descent_speed: float = DEFAULT_DESCENT_SPEED,
    turn_rate: float = DEFAULT_TURN_RATE,
    fence_d_star: float = DEFAULT_FENCE_D_STAR,
    source: str = "uploaded mission",
) -> Mission:
    """The Mission of MISSION_ITEM_INT lists: the reference of B from `start` (default home on the
    ground; see `moving_start`), exclusion fences as obstacles. In the air with a `velocity` [m/s] or
    `yaw_rate` [rad/s] it begins with the brake of `missions.transition` and the items are flown from
    where the brake stops (rounded to 1e-6 m, rad). MissionError names the bad item."""
    vehicle = vehicle or load_vehicle()
    plan = plan_from_items(mission_items, fence_items, home=home, source=source)
    z_ground = float(vehicle.ground.clearance)
    brake = None
    if not on_ground and start is not None:
        moving = MovingStart(tuple(float(v) for v in start), tuple(float(v) for v in velocity), psi0, yaw_rate)
        if moving.moving:
            p_stop, psi_stop = stop_point(moving)
            start = tuple(round(float(v), 6) + 0.0 for v in p_stop)
            psi0 = round(psi_stop, 6) + 0.0
            brake = brake_piece(moving, (np.array(start), psi0))
    data = mission_dict(
        plan,
        name=name,
        tracks="uav",
        z_ground=z_ground,
        controller=controller,
        cruise_speed=cruise_speed,
        climb_speed=climb_speed,
        descent_speed=descent_speed,
        fence_d_star=fence_d_star,
        turn_rate=turn_rate,
        start=start,
        psi0=psi0,
        on_ground=on_ground,
    )
    data["seed"] = int(seed)
    if noise is not None:
        data["noise"] = dict(noise)
    from controllers.registry import controller_names

    mission = mission_from_data(data, Path(source), known_controllers=controller_names())
    _, origins = plan.segments(  # the item each segment came from (the same conversion mission_dict made)
        plan.home_frame(),
        start=np.array(data_start(data, z_ground), dtype=float),
        z_ground=z_ground,
        cruise_speed=cruise_speed,
        climb_speed=climb_speed,
        descent_speed=descent_speed,
    )
    reference = mission.reference if brake is None else prepend([brake], mission.reference)
    return dataclasses.replace(
        mission,
        reference=reference,
        duration=reference.duration,
        segment_origins=tuple(f"{source}: mission.items[{k}]" for k in origins),
    )


def data_start(data: dict, z_ground: float) -> tuple[float, float, float]:
    """The start of the tracked point written in a mission dict's `initial` (ground: at z_ground)."""
    initial = data["initial"]
    if "ground" in initial:
        return (float(initial["ground"]["x"]), float(initial["ground"]["y"]), float(z_ground))
    return tuple(float(v) for v in initial["hover"]["position"])


def items_from_plan(plan: PlanMission) -> tuple[list[MissionItem], list[MissionItem]]:
    """(mission items, fence items) a ground station would upload for a .plan (lat/lon to 1e-7 deg,
    relative altitudes in frame 6, AMSL in 5; fences in frame 5)."""
    mission: list[MissionItem] = []
    for seq, item in enumerate(plan.items):
        p = [math.nan if v is None else float(v) for v in item.params]
        lat, lon, alt = p[4], p[5], p[6]
        x, y = (0, 0) if math.isnan(lat) else (round(lat * DEG_E7), round(lon * DEG_E7))
        frame = {0: FRAME_GLOBAL_INT, 3: FRAME_GLOBAL_RELATIVE_ALT_INT}.get(item.frame, item.frame)
        mission.append(
            MissionItem(seq, frame, item.command, p[0], p[1], p[2], p[3], x, y, 0.0 if math.isnan(alt) else alt)
        )
    fence: list[MissionItem] = []
    for circle in plan.circles:
        command = FENCE_CIRCLE_INCLUSION if circle.inclusion else FENCE_CIRCLE_EXCLUSION
        fence.append(
            MissionItem(
                len(fence),
                FRAME_GLOBAL_INT,
                command,
                circle.radius,
                0,
                0,
                0,
                round(circle.centre[0] * DEG_E7),
                round(circle.centre[1] * DEG_E7),
                0.0,
                MISSION_TYPE_FENCE,
            )
        )
    for polygon in plan.polygons:
        command = FENCE_POLYGON_INCLUSION if polygon.inclusion else FENCE_POLYGON_EXCLUSION
        for lat, lon in polygon.vertices:
            fence.append(
                MissionItem(
                    len(fence),
                    FRAME_GLOBAL_INT,
                    command,
                    len(polygon.vertices),
                    0,
                    0,
                    0,
                    round(lat * DEG_E7),
                    round(lon * DEG_E7),
                    0.0,
                    MISSION_TYPE_FENCE,
                )
            )
    return mission, fence


def items_from_plan_file(path: str | Path) -> tuple[list[MissionItem], list[MissionItem], tuple[float, float, float]]:
    """(mission items, fence items, home) of a .plan file."""
    plan = load_plan(path)
    mission, fence = items_from_plan(plan)
    return mission, fence, plan.home


__all__ = [
    "SUPPORTED",
    "MissionItem",
    "fences_from_items",
    "items_from_plan",
    "items_from_plan_file",
    "mission_from_items",
    "mission_start",
    "moving_start",
    "plan_from_items",
]

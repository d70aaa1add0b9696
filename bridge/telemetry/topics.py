"""The ONE table of telemetry topics, used by Zenoh publishing, MCAP recording, replay and reports.

Every topic has a key expression template (`{vehicle}` and `{controller}` are filled in per
vehicle / controller), a schema (the JSON Schema file under `bridge/telemetry/schemas/`, named as
the schema's `title`), a publishing period in SIMULATED seconds (None: on events), the process that
publishes it in SITL (`autopilot` owns the plant, `companion` owns the controller; the in-process
`tiltrotor fly` publishes all of them) and a description.

Payloads are UTF-8 JSON objects. Every payload has `timestamp` {sec, nsec} (the publisher's
clock: its epoch plus the simulated time, see `publisher.TelemetryPublisher`); the project's own
schemas (`tiltrotor.*`) also carry `t`, the simulated time [s]. Foxglove well-known schemas
(`foxglove.*`) are used where they fit, so that Foxglove shows the 3-D scene of a recording: the
frame `world` is the thesis's inertial frame (x east, y north, z up, metres), the frames `uav` and
`load` are the bodies' frames (x forward, y left, z up). For a map, `location/*` (foxglove.LocationFix)
and `geo/world` (foxglove.GeoJSON) place the aircraft, the load and the obstacles on the WGS-84
ellipsoid around the mission's geodetic origin (`missions.geodesy.LocalFrame`; a mission without
one is placed at the autopilot's default home, `bridge.sitl.autopilot.DEFAULT_HOME`).

Periods: the control period T_s = 0.012 s (83.3 Hz) is the base; slower topics are published at
multiples of it. A periodic topic is published at the first control step at or after each multiple
of its period, so a flight of duration D has ceil(D / period) messages of it (D a multiple of T_s).
"""

from __future__ import annotations

import dataclasses
import fnmatch
import json
from functools import cache
from importlib import resources

CONTROL_PERIOD_S = 0.012
ROOT = "tiltrotor"


@dataclasses.dataclass(frozen=True)
class Topic:
    """One row of the topic table.

    name: short identifier used in code (`publisher.publish(...)` picks topics by it);
    key: key expression template; schema: schema name (= the JSON Schema's title and file stem);
    period_s: publishing period in simulated seconds (None: on events / when the source has data);
    publisher: "autopilot", "companion" (in SITL) — `fly` publishes every topic;
    conditional: True when the topic is published only if its source has data (a controller without
    a tube publishes no tube), description: one line for people.
    """

    name: str
    key: str
    schema: str
    period_s: float | None
    publisher: str
    description: str
    conditional: bool = False

    def key_for(self, vehicle: str, controller: str = "controller") -> str:
        """The concrete key expression for a vehicle (and controller)."""
        return self.key.format(vehicle=vehicle, controller=controller)

    @property
    def rate_hz(self) -> float | None:
        return None if self.period_s is None else 1.0 / self.period_s

    @property
    def schema_file(self) -> str:
        return f"{self.schema}.json"


T = CONTROL_PERIOD_S

TOPICS: tuple[Topic, ...] = (
    Topic(
        "state_uav",
        ROOT + "/{vehicle}/state/uav",
        "tiltrotor.UavState",
        T,
        "autopilot",
        "true plant state in UAV coordinates (A.11): q_B and its rates, contact mode, rope length and tension",
    ),
    Topic(
        "state_load",
        ROOT + "/{vehicle}/state/load",
        "tiltrotor.LoadState",
        T,
        "autopilot",
        "true plant state in load coordinates (A.31): q_L and its rates",
    ),
    Topic(
        "pose_uav",
        ROOT + "/{vehicle}/pose/uav",
        "foxglove.PoseInFrame",
        2 * T,
        "autopilot",
        "pose of the aircraft (point B, attitude of B) in frame world",
    ),
    Topic(
        "pose_load",
        ROOT + "/{vehicle}/pose/load",
        "foxglove.PoseInFrame",
        2 * T,
        "autopilot",
        "pose of the load (centre of mass, attitude of the load) in frame world",
    ),
    Topic(
        "tf",
        ROOT + "/{vehicle}/tf",
        "foxglove.FrameTransforms",
        2 * T,
        "autopilot",
        "frame transforms world -> uav and world -> load",
    ),
    Topic(
        "scene_vehicle",
        ROOT + "/{vehicle}/scene/vehicle",
        "foxglove.SceneUpdate",
        4 * T,
        "autopilot",
        "3-D drawing of the aircraft, the rope and the load",
    ),
    Topic(
        "location_uav",
        ROOT + "/{vehicle}/location/uav",
        "foxglove.LocationFix",
        8 * T,
        "autopilot",
        "geodetic position of the aircraft's point B (WGS-84, from the mission's origin) for a map",
    ),
    Topic(
        "location_load",
        ROOT + "/{vehicle}/location/load",
        "foxglove.LocationFix",
        8 * T,
        "autopilot",
        "geodetic position of the load's centre (WGS-84, from the mission's origin) for a map",
    ),
    Topic(
        "mode",
        ROOT + "/{vehicle}/mode",
        "tiltrotor.FlightMode",
        1.0,
        "autopilot",
        "the autopilot's flight mode and arming state, on every change and repeated (`fly`: MISSION, armed)",
    ),
    Topic(
        "reference",
        ROOT + "/{vehicle}/reference",
        "tiltrotor.Reference",
        T,
        "companion",
        "the reference of the tracked point (load or B): position, yaw and their first derivatives",
    ),
    Topic(
        "setpoint",
        ROOT + "/{vehicle}/setpoint/actuators",
        "tiltrotor.ActuatorSetpoint",
        T,
        "companion",
        "commanded u = [f_R, f_L, tau_alpha_R, tau_alpha_L] and u saturated to the vehicle's limits",
    ),
    Topic(
        "prediction",
        ROOT + "/{vehicle}/controller/{controller}/prediction",
        "tiltrotor.ControllerPrediction",
        10 * T,
        "companion",
        "predicted path of the controlled point over the horizon (world frame)",
        True,
    ),
    Topic(
        "tube",
        ROOT + "/{vehicle}/controller/tube",
        "tiltrotor.ControllerTube",
        10 * T,
        "companion",
        "tube of the robust MPCs: box half-widths around the nominal predicted positions",
        True,
    ),
    Topic(
        "goal",
        ROOT + "/{vehicle}/controller/goal",
        "tiltrotor.ControllerGoal",
        10 * T,
        "companion",
        "the economic MPCs' goal point xi^goal (world frame)",
        True,
    ),
    Topic(
        "stats",
        ROOT + "/{vehicle}/controller/stats",
        "tiltrotor.ControllerStats",
        T,
        "companion",
        "solver status, iterations, step time and failures of every controller step",
    ),
    Topic(
        "scene_controller",
        ROOT + "/{vehicle}/scene/controller",
        "foxglove.SceneUpdate",
        10 * T,
        "companion",
        "3-D drawing of the predicted path, the tube and the goal",
        True,
    ),
    Topic(
        "scene_world",
        ROOT + "/{vehicle}/scene/world",
        "foxglove.SceneUpdate",
        1.0,
        "companion",
        "3-D drawing of the obstacles, their safe zones (radius + d*) and the reference path",
    ),
    Topic(
        "geo_world",
        ROOT + "/{vehicle}/geo/world",
        "foxglove.GeoJSON",
        1.0,
        "companion",
        "GeoJSON of the obstacles and geofences and their safe zones (radius + d*) for a map",
    ),
    Topic(
        "mission",
        ROOT + "/{vehicle}/mission",
        "tiltrotor.Mission",
        1.0,
        "companion",
        "the flight's mission, controller, seed, obstacles and actuator limits (what reports need)",
    ),
    Topic(
        "status",
        ROOT + "/{vehicle}/status",
        "foxglove.Log",
        None,
        "autopilot",
        "events: flight start and end, controller errors, solver fallbacks, mode changes",
    ),
)

BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}


def topic(name: str) -> Topic:
    """The topic called `name` (KeyError with the known names otherwise)."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"no telemetry topic {name!r}; known: {', '.join(BY_NAME)}") from None


def topic_for_key(key: str) -> Topic | None:
    """The table row whose template matches a concrete key expression (None if none does)."""
    parts = key.split("/")
    for t in TOPICS:
        tpl = t.key.split("/")
        if len(tpl) == len(parts) and all(a.startswith("{") or a == b for a, b in zip(tpl, parts, strict=False)):
            return t
    return None


def vehicle_of_key(key: str) -> str | None:
    """The `{vehicle}` chunk of a concrete key of the table."""
    parts = key.split("/")
    return parts[1] if len(parts) > 2 and parts[0] == ROOT else None


@cache
def schema_text(schema: str) -> str:
    """The JSON Schema (text) of a schema name, from the package data."""
    return resources.files("bridge.telemetry").joinpath("schemas", f"{schema}.json").read_text()


def schema_json(schema: str) -> dict:
    return json.loads(schema_text(schema))


def key_matches(expr: str, key: str) -> bool:
    """Zenoh-style matching of a concrete key against EXPR (`*` one chunk, `**` any chunks)."""
    e, k = expr.split("/"), key.split("/")

    def match(i: int, j: int) -> bool:
        if i == len(e):
            return j == len(k)
        if e[i] == "**":
            return any(match(i + 1, jj) for jj in range(j, len(k) + 1))
        return j < len(k) and fnmatch.fnmatchcase(k[j], e[i].replace("[", "[[]")) and match(i + 1, j + 1)

    return match(0, 0)


def markdown_table() -> str:
    """The topic table as Markdown (README, `tiltrotor record --list-topics`)."""
    rows = ["| key expression | schema | rate | publisher (SITL) | description |", "|---|---|---|---|---|"]
    for t in TOPICS:
        rate = "on events" if t.period_s is None else f"{t.rate_hz:.3g} Hz"
        if t.conditional:
            rate += " (when available)"
        rows.append(f"| `{t.key}` | `{t.schema}` | {rate} | {t.publisher} | {t.description} |")
    return "\n".join(rows)

"""Payload builders: plain Python dicts for every schema of the topic table (JSON-ready).

Pure functions of their arguments (no I/O, no clocks): the publisher adds the timestamp and
serialises. Units: metres, seconds, radians, newtons; frames: `world` = the thesis's inertial frame
(x east, y north, z up), body frames FLU (x forward, y left, z up) — the same axes Foxglove uses,
so no conversion is needed here (MAVLink's NED/FRD lives in `bridge.frames` only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from plant.coordinates import INPUT_NAMES, LOAD, UAV

WORLD = "world"
LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

UAV_Q_DOT = tuple(f"{n}_dot" for n in UAV.q_names)
LOAD_Q_DOT = tuple(f"{n}_dot" for n in LOAD.q_names)

# colours of the 3-D scene (RGBA, 0..1)
OBSTACLE = {"r": 0.12, "g": 0.47, "b": 0.71, "a": 0.8}
SAFE_ZONE = {"r": 0.09, "g": 0.75, "b": 0.81, "a": 0.15}
REFERENCE = {"r": 0.17, "g": 0.63, "b": 0.17, "a": 1.0}
PREDICTION = {"r": 1.0, "g": 0.5, "b": 0.05, "a": 1.0}
TUBE = {"r": 1.0, "g": 0.5, "b": 0.05, "a": 0.12}
GOAL = {"r": 0.84, "g": 0.15, "b": 0.16, "a": 0.9}
BODY = {"r": 0.3, "g": 0.3, "b": 0.3, "a": 1.0}
LOAD_COLOUR = {"r": 0.55, "g": 0.34, "b": 0.29, "a": 1.0}
ROPE = {"r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0}

BODY_SIZE = {"x": 0.5, "y": 0.7, "z": 0.08}  # drawing of the aircraft [m] (arms span y)
LOAD_DIAMETER = 0.12  # drawing of the load [m]
UNBOUNDED_Z = (0.0, 10.0)  # where an obstacle unbounded in z is drawn [m]


def stamp(time_ns: int) -> dict:
    """{sec, nsec} of a time in nanoseconds."""
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def quaternion_zyx(phi: float, theta: float, psi: float) -> dict:
    """{x, y, z, w} of R = Rz(psi) Ry(theta) Rx(phi) (the thesis's (A.12) attitude), w >= 0."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    s = -1.0 if w < 0 else 1.0
    return {"x": s * x, "y": s * y, "z": s * z, "w": s * w}


def _xyz(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _points(points) -> list[dict]:
    """[{x, y, z}, ...] of an (n, 3) array (fast path for long paths)."""
    return [{"x": a, "y": b, "z": c} for a, b, c in np.asarray(points, dtype=float).tolist()]


def _pose(p, q=None) -> dict:
    return {"position": _xyz(p), "orientation": q or {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _named(names: Sequence[str], values) -> dict:
    return dict(zip(names, np.asarray(values, dtype=float).tolist(), strict=False))


def uav_pose(x_uav: np.ndarray) -> tuple[list, dict]:
    """(position of B, quaternion of B) from a UAV-perspective state."""
    i = UAV.q
    return x_uav[UAV.qs("x", "y", "z")].tolist(), quaternion_zyx(x_uav[i("phi")], x_uav[i("theta")], x_uav[i("psi")])


def load_pose(x_load: np.ndarray) -> tuple[list, dict]:
    """(position of the load, its quaternion) from a load-perspective state."""
    i = LOAD.q
    return (
        x_load[LOAD.qs("x_L", "y_L", "z_L")].tolist(),
        quaternion_zyx(x_load[i("phi_L")], x_load[i("theta_L")], x_load[i("psi_L")]),
    )


# ------------------------------------------------------------------------------- plant (autopilot)
def uav_state(t: float, state) -> dict:
    """tiltrotor.UavState of a `plant.simulator.State`."""
    x = np.asarray(state.x_uav, dtype=float)
    d = np.asarray(state.d, dtype=float).tolist()
    return {
        "t": float(t),
        "q": _named(UAV.q_names, x[: UAV.n_q]),
        "q_dot": _named(UAV_Q_DOT, x[UAV.n_q :]),
        "mode": state.mode.value,
        "uav_on_ground": bool(state.uav_on_ground),
        "load_on_ground": bool(state.load_on_ground),
        "rope_length": float(state.rope_length),
        "rope_tension": float(state.rope_tension),
        "d_B": d[:3],
        "d_L": d[3:6],
    }


def load_state(t: float, state) -> dict:
    """tiltrotor.LoadState of a `plant.simulator.State`."""
    x = np.asarray(state.x_load, dtype=float)
    return {"t": float(t), "q": _named(LOAD.q_names, x[: LOAD.n_q]), "q_dot": _named(LOAD_Q_DOT, x[LOAD.n_q :])}


def pose_in_frame(position, orientation: dict) -> dict:
    """foxglove.PoseInFrame in `world`."""
    return {"frame_id": WORLD, "pose": _pose(position, orientation)}


def frame_transforms(ts: dict, uav: tuple, load: tuple) -> dict:
    """foxglove.FrameTransforms world -> uav, world -> load."""
    return {
        "transforms": [
            {
                "timestamp": ts,
                "parent_frame_id": WORLD,
                "child_frame_id": "uav",
                "translation": _xyz(uav[0]),
                "rotation": uav[1],
            },
            {
                "timestamp": ts,
                "parent_frame_id": WORLD,
                "child_frame_id": "load",
                "translation": _xyz(load[0]),
                "rotation": load[1],
            },
        ]
    }


def _entity(ts: dict, entity_id: str, **primitives) -> dict:
    return {
        "timestamp": ts,
        "frame_id": WORLD,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
        **primitives,
    }


def vehicle_scene(ts: dict, uav: tuple, load: tuple) -> dict:
    """foxglove.SceneUpdate: the aircraft (a flat box at B), the rope (B to the load) and the load (a ball)."""
    return {
        "deletions": [],
        "entities": [
            _entity(ts, "vehicle/uav", cubes=[{"pose": _pose(uav[0], uav[1]), "size": BODY_SIZE, "color": BODY}]),
            _entity(
                ts,
                "vehicle/rope",
                lines=[
                    {
                        "type": 0,
                        "pose": _pose((0, 0, 0)),
                        "thickness": 0.01,
                        "scale_invariant": False,
                        "points": [_xyz(uav[0]), _xyz(load[0])],
                        "color": ROPE,
                        "colors": [],
                        "indices": [],
                    }
                ],
            ),
            _entity(
                ts,
                "vehicle/load",
                spheres=[
                    {
                        "pose": _pose(load[0], load[1]),
                        "size": {"x": LOAD_DIAMETER, "y": LOAD_DIAMETER, "z": LOAD_DIAMETER},
                        "color": LOAD_COLOUR,
                    }
                ],
            ),
        ],
    }


# ------------------------------------------------------------------------------- controller (companion)
def reference(t: float, sample, tracks: str) -> dict:
    """tiltrotor.Reference of a reference sample (`reference.at(t)`: p_d (n_der, 3), psi_d (n_der,))."""
    p_d = np.asarray(sample.p_d, dtype=float)
    psi_d = np.asarray(sample.psi_d, dtype=float)
    return {
        "t": float(t),
        "tracks": tracks,
        "position": p_d[0].tolist(),
        "velocity": p_d[1].tolist() if len(p_d) > 1 else [0.0] * 3,
        "psi": float(psi_d[0]),
        "psi_rate": float(psi_d[1]) if len(psi_d) > 1 else 0.0,
    }


def setpoint(t: float, u_cmd, u_min, u_max) -> dict:
    """tiltrotor.ActuatorSetpoint: the command and its saturation (the plant's `Simulator.saturate`).
    u_min, u_max: sequences of 4 floats."""
    u = np.asarray(u_cmd, dtype=float).tolist()
    applied = [min(max(v, lo), hi) for v, lo, hi in zip(u, u_min, u_max, strict=False)]
    return {
        "t": float(t),
        "commanded": dict(zip(INPUT_NAMES, u, strict=False)),
        "applied": dict(zip(INPUT_NAMES, applied, strict=False)),
        "saturated": applied != u,
    }


def controller_stats(t: float, controller: str, diagnostics, error: bool = False) -> dict:
    """tiltrotor.ControllerStats of a `controllers.base.Diagnostics` (None: the controller raised)."""
    if diagnostics is None:
        return {
            "t": float(t),
            "controller": controller,
            "status": "error",
            "detail": "",
            "iterations": 0,
            "step_time_ms": 0.0,
            "qp_time_ms": None,
            "solver_failures": 0,
            "error": True,
        }
    solve = diagnostics.solve_time_s
    loops = diagnostics.loops
    out = {
        "t": float(t),
        "controller": controller,
        "status": diagnostics.status.value,
        "detail": str(diagnostics.detail),
        "iterations": int(diagnostics.iterations),
        "step_time_ms": 1e3 * float(diagnostics.step_time_s),
        "qp_time_ms": None if solve is None else 1e3 * float(solve),
        "solver_failures": int(diagnostics.solver_failures),
        "error": bool(error),
        "saturated": [bool(s) for s in diagnostics.saturated],
        "raw_limit_violation": diagnostics.raw_limit_violation,
        "in_tube": diagnostics.in_tube,
    }
    check = diagnostics.tube_check
    if check is not None:
        out["tube_in_first_section"] = bool(check.in_first_section)
        out["tube_disturbance_in_W"] = check.disturbance_in_W
    if loops is not None:
        out["inner_ms"] = 1e3 * float(loops.inner_s)
        out["outer_ms"] = None if loops.outer_s is None else 1e3 * float(loops.outer_s)
    return out


def prediction(t: float, controller: str, positions: np.ndarray, dt: float, point: str) -> dict:
    """tiltrotor.ControllerPrediction; point: a `controllers.base.Point` value ("aircraft", "load")."""
    return {
        "t": float(t),
        "controller": controller,
        "point": point,
        "dt": float(dt),
        "positions": np.asarray(positions, dtype=float).round(5).tolist(),
    }


def tube(t: float, controller: str, centres: np.ndarray, half_widths: np.ndarray, dt: float, point: str) -> dict:
    """tiltrotor.ControllerTube: the boxes of a `controllers.base.Tube`."""
    return {
        "t": float(t),
        "controller": controller,
        "point": point,
        "dt": float(dt),
        "centres": np.asarray(centres, dtype=float).round(5).tolist(),
        "half_widths": np.asarray(half_widths, dtype=float).round(5).tolist(),
    }


def goal(t: float, controller: str, position, plan=None) -> dict:
    """tiltrotor.ControllerGoal: xi^goal now (3,) [m] and, when known, over the horizon (n, 3) [m]."""
    out = {"t": float(t), "controller": controller, "position": np.asarray(position, dtype=float).tolist()}
    if plan is not None and len(plan):
        out["plan"] = np.asarray(plan, dtype=float).round(5).tolist()
    return out


def controller_scene(ts: dict, positions=None, tube_boxes=None, goal_position=None) -> dict:
    """foxglove.SceneUpdate: the predicted path (line strip), the tube (translucent boxes), the goal (ball)."""
    entities = []
    if positions is not None and len(positions):
        entities.append(
            _entity(
                ts,
                "controller/prediction",
                lines=[
                    {
                        "type": 0,
                        "pose": _pose((0, 0, 0)),
                        "thickness": 0.02,
                        "scale_invariant": False,
                        "points": _points(positions),
                        "color": PREDICTION,
                        "colors": [],
                        "indices": [],
                    }
                ],
            )
        )
    if tube_boxes is not None:
        centres, half = tube_boxes
        entities.append(
            _entity(
                ts,
                "controller/tube",
                cubes=[
                    {"pose": _pose(c), "size": _xyz(2 * np.asarray(h)), "color": TUBE}
                    for c, h in zip(centres, half, strict=False)
                ],
            )
        )
    if goal_position is not None:
        goals = np.atleast_2d(np.asarray(goal_position, dtype=float))  # one goal (3,) or one per step (N, 3)
        entities.append(
            _entity(
                ts,
                "controller/goal",
                spheres=[
                    {"pose": _pose(g), "size": {"x": 0.15, "y": 0.15, "z": 0.15}, "color": GOAL} for g in goals.tolist()
                ],
            )
        )
    return {"deletions": [], "entities": entities}


def status(message: str, level: str = "info", name: str = "tiltrotor") -> dict:
    """foxglove.Log (the publisher adds the timestamp)."""
    return {"level": LOG_LEVELS[level], "message": str(message), "name": name, "file": "", "line": 0}


# ------------------------------------------------------------------------------- mission and world
def _finite_or_none(z: float):
    return float(z) if math.isfinite(z) else None


def obstacle_record(o) -> dict:
    """One obstacle of `missions.obstacles` as a tiltrotor.Mission obstacle."""
    if o.kind == "sphere":
        return {
            "kind": "sphere",
            "centre": np.asarray(o.centre, dtype=float).tolist(),
            "radius": float(o.radius),
            "d_star": float(o.d_star),
        }
    if o.kind == "cylinder":
        return {
            "kind": "cylinder",
            "centre_xy": np.asarray(o.centre_xy, dtype=float).tolist(),
            "radius": float(o.radius),
            "z_min": _finite_or_none(o.z_min),
            "z_max": _finite_or_none(o.z_max),
            "d_star": float(o.d_star),
        }
    return {
        "kind": "prism",
        "vertices_xy": np.asarray(o.vertices_xy, dtype=float).tolist(),
        "z_min": _finite_or_none(o.z_min),
        "z_max": _finite_or_none(o.z_max),
        "d_star": float(o.d_star),
    }


def mission_record(mission, vehicle, controller: str, seed: int, period_s: float) -> dict:
    """tiltrotor.Mission of a `missions.Mission` flown by `controller` on `vehicle`."""
    return {
        "t": 0.0,
        "name": mission.name,
        "description": mission.description,
        "mission_file": str(mission.source),
        "vehicle": str(mission.vehicle),
        "controller": controller,
        "seed": int(seed),
        "tracks": mission.tracks,
        "duration_s": float(mission.duration),
        "period_s": float(period_s),
        "rope_length_m": float(vehicle.l),
        "input_names": list(INPUT_NAMES),
        "u_min": np.asarray(vehicle.limits.u_min, dtype=float).tolist(),
        "u_max": np.asarray(vehicle.limits.u_max, dtype=float).tolist(),
        "obstacles": [obstacle_record(o) for o in mission.obstacles],
        "origin": None
        if mission.origin is None
        else {
            "lat0": float(mission.origin.lat0),
            "lon0": float(mission.origin.lon0),
            "alt0": float(mission.origin.alt0),
        },
    }


def reference_path(mission, dt: float = 0.1) -> np.ndarray:
    """Positions (n, 3) [m] of the mission's reference every dt [s]."""
    n = int(math.floor(float(mission.duration) / dt + 1e-9)) + 1
    return np.asarray(mission.reference.window(0.0, dt, n).p, dtype=float)


def _z_range(rec: dict) -> tuple[float, float]:
    lo = rec["z_min"] if rec.get("z_min") is not None else UNBOUNDED_Z[0]
    hi = rec["z_max"] if rec.get("z_max") is not None else UNBOUNDED_Z[1]
    return lo, hi


def _prism_walls(vertices, z0: float, z1: float, grow: float = 0.0) -> list:
    v = np.asarray(vertices, dtype=float)
    if grow:
        centre = v.mean(axis=0)
        v = v + grow * (v - centre) / np.maximum(np.linalg.norm(v - centre, axis=1, keepdims=True), 1e-9)
    points = []
    for k in range(len(v)):
        a, b = v[k], v[(k + 1) % len(v)]
        quad = [(a[0], a[1], z0), (b[0], b[1], z0), (b[0], b[1], z1), (a[0], a[1], z1)]
        points += [quad[0], quad[1], quad[2], quad[0], quad[2], quad[3]]
    return [_xyz(p) for p in points]


def world_scene(ts: dict, obstacles: list[dict], path: np.ndarray | None) -> dict:
    """foxglove.SceneUpdate: obstacles (opaque), their safe zones (radius + d*, translucent), the reference path."""
    entities = []
    for k, o in enumerate(obstacles):
        d = o["d_star"]
        if o["kind"] == "sphere":
            prims = {
                "spheres": [
                    {"pose": _pose(o["centre"]), "size": _xyz([2 * (o["radius"] + g)] * 3), "color": c}
                    for g, c in ((0.0, OBSTACLE), (d, SAFE_ZONE))
                ]
            }
        elif o["kind"] == "cylinder":
            z0, z1 = _z_range(o)
            prims = {
                "cylinders": [
                    {
                        "pose": _pose([*o["centre_xy"], (z0 + z1) / 2]),
                        "bottom_scale": 1.0,
                        "top_scale": 1.0,
                        "size": _xyz(
                            [
                                2 * (o["radius"] + g),
                                2 * (o["radius"] + g),
                                z1 - z0 + (2 * g if o.get("z_max") is not None else 0),
                            ]
                        ),
                        "color": c,
                    }
                    for g, c in ((0.0, OBSTACLE), (d, SAFE_ZONE))
                ]
            }
        else:
            z0, z1 = _z_range(o)
            prims = {
                "triangles": [
                    {
                        "pose": _pose((0, 0, 0)),
                        "points": _prism_walls(o["vertices_xy"], z0, z1, g),
                        "color": c,
                        "colors": [],
                        "indices": [],
                    }
                    for g, c in ((0.0, OBSTACLE), (d, SAFE_ZONE))
                ]
            }
        entities.append(_entity(ts, f"world/obstacle/{k}", **prims))
    if path is not None and len(path):
        entities.append(
            _entity(
                ts,
                "world/reference",
                lines=[
                    {
                        "type": 0,
                        "pose": _pose((0, 0, 0)),
                        "thickness": 0.015,
                        "scale_invariant": False,
                        "points": _points(path),
                        "color": REFERENCE,
                        "colors": [],
                        "indices": [],
                    }
                ],
            )
        )
    return {"deletions": [], "entities": entities}


# ------------------------------------------------------------------------------- map (geodetic)
UAV_MAP_COLOUR = {"r": 0.2, "g": 0.2, "b": 0.9, "a": 1.0}
LOAD_MAP_COLOUR = LOAD_COLOUR
CIRCLE_SIDES = 48  # polygon sides of a circular obstacle or safe zone on the map
ZERO_COVARIANCE = [0.0] * 9


def location_fix(origin, position, frame_id: str, colour: dict | None = None) -> dict:
    """foxglove.LocationFix of a world position (x east, y north, z up) [m] around `origin`
    (`missions.geodesy.LocalFrame`): latitude, longitude [deg] and altitude alt0 + z [m]. The plant
    state is exact, so the covariance is zero with type 0 (unknown) (the publisher adds the timestamp)."""
    lat, lon, alt = origin.to_geodetic(float(position[0]), float(position[1]), float(position[2]))
    out = {
        "frame_id": frame_id,
        "latitude": float(lat),
        "longitude": float(lon),
        "altitude": float(alt),
        "position_covariance": ZERO_COVARIANCE,
        "position_covariance_type": 0,
    }
    if colour is not None:
        out["color"] = colour
    return out


def _hex(colour: dict) -> str:
    return "#" + "".join(f"{round(255 * colour[c]):02x}" for c in "rgb")


def _ring(origin, xy: np.ndarray) -> list[list[float]]:
    """A closed GeoJSON linear ring [[lon, lat], ...] of local points xy (n, 2) [m], counter-clockwise
    (RFC 7946 section 3.1.6: exterior rings are counter-clockwise)."""
    xy = np.asarray(xy, dtype=float)
    area2 = float(np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]))
    if area2 < 0:
        xy = xy[::-1]
    lat, lon, _ = origin.to_geodetic(xy[:, 0], xy[:, 1], np.zeros(len(xy)))
    ring = [[float(a), float(b)] for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat), strict=True)]
    return ring + [ring[0]]


def _circle(centre_xy, radius: float) -> np.ndarray:
    angle = np.linspace(0.0, 2 * np.pi, CIRCLE_SIDES, endpoint=False)
    return np.column_stack([centre_xy[0] + radius * np.cos(angle), centre_xy[1] + radius * np.sin(angle)])


def _grown_polygon(vertices, grow: float) -> np.ndarray:
    """The prism's footprint pushed out by `grow` [m] along each vertex's direction from the centroid
    (the drawing of the safe zone; the same construction as the 3-D scene's walls)."""
    v = np.asarray(vertices, dtype=float)
    if not grow:
        return v
    centre = v.mean(axis=0)
    return v + grow * (v - centre) / np.maximum(np.linalg.norm(v - centre, axis=1, keepdims=True), 1e-9)


def _z_extent(o: dict) -> tuple[float | None, float | None]:
    """(z_min, z_max) [m] of an obstacle record (None: unbounded)."""
    if o["kind"] == "sphere":
        return o["centre"][2] - o["radius"], o["centre"][2] + o["radius"]
    return o.get("z_min"), o.get("z_max")


def _footprint(o: dict, grow: float) -> np.ndarray:
    """The horizontal outline (n, 2) [m] of an obstacle record grown by `grow` [m]."""
    if o["kind"] == "sphere":
        return _circle(o["centre"][:2], o["radius"] + grow)
    if o["kind"] == "cylinder":
        return _circle(o["centre_xy"], o["radius"] + grow)
    return _grown_polygon(o["vertices_xy"], grow)


def obstacles_geojson(origin, obstacles: list[dict]) -> dict:
    """foxglove.GeoJSON: a FeatureCollection of the obstacles' footprints (tiltrotor.Mission obstacle
    records) and of their safe zones (footprint grown by d*), [lon, lat] around `origin`.

    Footprints: a sphere's horizontal great circle (radius r), a cylinder's circle, a prism's
    polygon. Vertically unbounded cylinders and prisms are the geofences (an uploaded exclusion fence
    becomes one); `properties.fence` says so. Each feature's properties: name, kind, role
    ("obstacle" or "safe zone"), d_star, z_min/z_max [m] (null: unbounded), and Leaflet-style
    `style` hints (color, fillColor, fillOpacity) a map viewer may use."""
    features = []
    for k, o in enumerate(obstacles):
        z_min, z_max = _z_extent(o)
        fence = o["kind"] != "sphere" and (z_min is None or z_max is None)
        for role, grow, colour in (("safe zone", o["d_star"], SAFE_ZONE), ("obstacle", 0.0, OBSTACLE)):
            if role == "safe zone" and not o["d_star"]:
                continue
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Polygon", "coordinates": [_ring(origin, _footprint(o, grow))]},
                    "properties": {
                        "name": f"{'geofence' if fence else o['kind']} {k}" + (" safe zone" if grow else ""),
                        "kind": o["kind"],
                        "role": role,
                        "fence": fence,
                        "obstacle": k,
                        "d_star": float(o["d_star"]),
                        "z_min": z_min,
                        "z_max": z_max,
                        "style": {"color": _hex(colour), "fillColor": _hex(colour), "fillOpacity": colour["a"]},
                    },
                }
            )
    return {"geojson": _dumps({"type": "FeatureCollection", "features": features})}


def _dumps(value) -> str:
    import json

    return json.dumps(value, separators=(",", ":"))


def flight_mode(t: float, mode: str, armed: bool) -> dict:
    """tiltrotor.FlightMode."""
    return {"t": float(t), "mode": str(mode), "armed": bool(armed)}

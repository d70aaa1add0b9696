"""A recording (MCAP of the topic table) as a PX4 ULog file: `tiltrotor export IN.mcap --ulog OUT.ulg`.

PX4 users' tools (Flight Review, PlotJuggler's ULog loader, pyulog) read our flights through the
uORB topics they know, with PX4's field names and types (PX4-Autopilot `msg/`, the versioned
messages of 2025) and PX4's frames (local NED, body FRD, through `bridge.frames`):

| ULog topic | from | fields |
|---|---|---|
| vehicle_local_position | state/uav (B) | x, y, z [m] NED, vx, vy, vz, z_deriv [m/s], ax, ay, az [m/s^2] (differences of the recorded velocities), heading [rad], ref_lat, ref_lon [deg], ref_alt [m] (the mission's geodetic origin), dist_bottom (height of B above the ground) |
| vehicle_attitude | state/uav | q = [w, x, y, z] of R_FRD^NED |
| vehicle_angular_velocity | state/uav | xyz: body rates [rad/s] FRD (W_eta (A.17) of the Euler rates) |
| vehicle_global_position | state/uav | lat, lon [deg] (double), alt [m] (the origin's datum + z) |
| trajectory_setpoint, vehicle_local_position_setpoint | reference | the reference of B [m, m/s, rad] in NED: the tracked point's reference, lifted by the rope length l when the mission tracks the load (the chapter 3 convention (3.57)) |
| actuator_outputs | setpoint/actuators | output[0..3] = applied f_R, f_L [N], tau_alpha_R, tau_alpha_L [N m] (natural units), noutputs 4 |
| actuator_motors | setpoint/actuators | control[0], control[1] = f_R / f_R,max, f_L / f_L,max (the rest NaN: no motor) |
| actuator_servos | setpoint/actuators | control[0], control[1] = tau_alpha / tau_alpha,max (servo TORQUE commands, normalised to [-1, 1]; PX4's servos are positions) |
| vehicle_status | mode (SITL; `fly`: MISSION, armed) | nav_state (PX4 NAVIGATION_STATE_*), arming_state (1 disarmed, 2 armed), vehicle_type 1 (rotary wing), system_type 21 (MAV_TYPE_VTOL_TILTROTOR) |
| tiltrotor_load | state/uav, state/load | the load: position x, y, z NED [m], velocity, rope angles gamma_1, gamma_2 [rad], tilt angles alpha_R, alpha_L [rad], rope tension [N], rope length in use [m], swing angle from the vertical [rad], contact mode (0 carried, 1 tethered, 2 slack) |
| logged messages | status (foxglove.Log) | the status lines with their levels |

Timestamps [us] are the simulated time t of each message (boot time = the flight's t = 0); status
lines are placed by their publisher stamps, mapped onto t with the median offset between the
states' stamps and their t. Info: sys_name "tiltrotor-sitl", ver_hw "SITL", the vehicle and
mission names; parameter MAV_TYPE = 21. Only the first vehicle of a recording is exported
(`vehicle` selects another).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bridge import frames
from bridge.telemetry.mcap_io import open_messages
from bridge.telemetry.topics import topic_for_key, vehicle_of_key
from bridge.telemetry.ulog import ULogWriter
from controllers.load_metrics import swing
from plant.coordinates import INPUT_NAMES, LOAD, UAV

MAV_TYPE_VTOL_TILTROTOR = 21
VEHICLE_TYPE_ROTARY_WING = 1
ARMING_STATE = {False: 1, True: 2}
NAV_STATE = {  # our FlightMode -> PX4 vehicle_status NAVIGATION_STATE_*
    "READY": 4,  # PX4 AUTO.READY has no nav_state of its own; AUTO_LOITER is what PX4 reports on the ground
    "TAKEOFF": 17,
    "HOLD": 4,
    "MISSION": 3,
    "LAND": 18,
    "RTL": 5,
    "OFFBOARD": 14,
}
CONTACT = {"carried": 0, "tethered": 1, "slack": 2}
SYSLOG = {0: 6, 1: 7, 2: 6, 3: 4, 4: 3, 5: 0}  # foxglove.Log level -> syslog level of a ULog 'L' message
NAN = float("nan")

LOCAL_POSITION = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("bool", "xy_valid"),
    ("bool", "z_valid"),
    ("bool", "v_xy_valid"),
    ("bool", "v_z_valid"),
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("float", "z_deriv"),
    ("float", "ax"),
    ("float", "ay"),
    ("float", "az"),
    ("float", "heading"),
    ("bool", "xy_global"),
    ("bool", "z_global"),
    ("uint64_t", "ref_timestamp"),
    ("double", "ref_lat"),
    ("double", "ref_lon"),
    ("float", "ref_alt"),
    ("bool", "dist_bottom_valid"),
    ("float", "dist_bottom"),
    ("float", "eph"),
    ("float", "epv"),
    ("float", "evh"),
    ("float", "evv"),
)
ATTITUDE = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("float[4]", "q"),
    ("float[4]", "delta_q_reset"),
    ("uint8_t", "quat_reset_counter"),
)
ANGULAR_VELOCITY = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("float[3]", "xyz"),
    ("float[3]", "xyz_derivative"),
)
GLOBAL_POSITION = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("double", "lat"),
    ("double", "lon"),
    ("float", "alt"),
    ("bool", "lat_lon_valid"),
    ("bool", "alt_valid"),
    ("float", "eph"),
    ("float", "epv"),
    ("bool", "dead_reckoning"),
)
TRAJECTORY_SETPOINT = (
    ("uint64_t", "timestamp"),
    ("float[3]", "position"),
    ("float[3]", "velocity"),
    ("float[3]", "acceleration"),
    ("float[3]", "jerk"),
    ("float", "yaw"),
    ("float", "yawspeed"),
)
LOCAL_POSITION_SETPOINT = (
    ("uint64_t", "timestamp"),
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "yaw"),
    ("float", "yawspeed"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("float[3]", "acceleration"),
    ("float[3]", "jerk"),
    ("float[3]", "thrust"),
)
ACTUATOR_OUTPUTS = (("uint64_t", "timestamp"), ("uint32_t", "noutputs"), ("float[16]", "output"))
ACTUATOR_MOTORS = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint16_t", "reversible_flags"),
    ("float[12]", "control"),
)
ACTUATOR_SERVOS = (("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[8]", "control"))
VEHICLE_STATUS = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "armed_time"),
    ("uint64_t", "takeoff_time"),
    ("uint8_t", "arming_state"),
    ("uint64_t", "nav_state_timestamp"),
    ("uint8_t", "nav_state_user_intention"),
    ("uint8_t", "nav_state"),
    ("uint8_t", "vehicle_type"),
    ("bool", "failsafe"),
    ("bool", "is_vtol"),
    ("uint8_t", "system_type"),
    ("uint8_t", "system_id"),
    ("uint8_t", "component_id"),
)
TILTROTOR_LOAD = (
    ("uint64_t", "timestamp"),
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("float", "gamma_1"),
    ("float", "gamma_2"),
    ("float", "alpha_R"),
    ("float", "alpha_L"),
    ("float", "rope_tension"),
    ("float", "rope_length"),
    ("float", "swing_angle"),
    ("uint8_t", "contact_mode"),
)


def _us(t: float) -> int:
    return max(0, int(round(float(t) * 1e6)))


def _stamp_ns(message: dict) -> int:
    ts = message.get("timestamp") or {}
    return int(ts.get("sec", 0)) * 10**9 + int(ts.get("nsec", 0))


def _vector(message: dict, key: str, names) -> np.ndarray:
    return np.array([message[key][n] for n in names], dtype=float)


def read_flight(path: str | Path, vehicle: str | None = None) -> tuple[str, dict[str, list[dict]]]:
    """(vehicle, {topic name: [payloads in log-time order]}) of one vehicle of a recording
    (ValueError naming the file when it has no tiltrotor telemetry or no plant state)."""
    records = open_messages(path)
    vehicles = sorted({vehicle_of_key(r.key) for r in records if topic_for_key(r.key)} - {None})
    if not vehicles:
        raise ValueError(f"{path}: no tiltrotor telemetry in this recording")
    vehicle = vehicle or vehicles[0]
    if vehicle not in vehicles:
        raise ValueError(f"{path}: no vehicle {vehicle!r}; the recording has {', '.join(vehicles)}")
    by_topic: dict[str, list[dict]] = {}
    for r in records:
        row = topic_for_key(r.key)
        if row is not None and vehicle_of_key(r.key) == vehicle:
            by_topic.setdefault(row.name, []).append(json.loads(r.data))
    if not by_topic.get("state_uav"):
        raise ValueError(f"{path}: vehicle {vehicle!r} has no state/uav messages to export")
    return vehicle, by_topic


def export_ulog(path: str | Path, out: str | Path, vehicle: str | None = None) -> dict:
    """Write the ULog file of a recording; returns {topic: samples written}."""
    from missions.geodesy import LocalFrame

    vehicle, by_topic = read_flight(path, vehicle)
    mission = (by_topic.get("mission") or [{}])[0]
    if mission.get("origin"):
        o = mission["origin"]
        origin = LocalFrame(o["lat0"], o["lon0"], o["alt0"])
    else:
        from bridge.sitl.autopilot import DEFAULT_HOME

        origin = LocalFrame(*DEFAULT_HOME)
    rope_length = float(mission.get("rope_length_m", 1.0))
    tracks = mission.get("tracks", "load")
    u_max = np.abs(np.asarray(mission.get("u_max", [15.0, 15.0, 2.0, 2.0]), dtype=float))
    w = ULogWriter()
    w.info("sys_name", "tiltrotor-sitl")
    w.info("ver_hw", "SITL")
    w.info("ver_sw", "tiltrotor-sitl")
    w.info(
        "tiltrotor_flight",
        f"vehicle {vehicle}, mission {mission.get('name', '?')}, controller {mission.get('controller', '?')}",
    )
    w.parameter("MAV_TYPE", MAV_TYPE_VTOL_TILTROTOR)
    counts: dict[str, int] = {}

    def put(topic, *values) -> None:
        w.data(topic, *values)
        counts[topic.name] = counts.get(topic.name, 0) + 1

    _states(w, put, by_topic, origin, rope_length)
    _references(w, put, by_topic.get("reference", []), tracks, rope_length)
    _setpoints(w, put, by_topic.get("setpoint", []), u_max)
    _status(w, put, by_topic)
    w.write(out)
    return counts


def _states(w: ULogWriter, put, by_topic: dict, origin, rope_length: float) -> None:
    local = w.topic("vehicle_local_position", LOCAL_POSITION)
    attitude = w.topic("vehicle_attitude", ATTITUDE)
    rates = w.topic("vehicle_angular_velocity", ANGULAR_VELOCITY)
    glob = w.topic("vehicle_global_position", GLOBAL_POSITION)
    load_topic = w.topic("tiltrotor_load", TILTROTOR_LOAD)
    loads = {round(float(m["t"]), 6): m for m in by_topic.get("state_load", [])}
    states = sorted(by_topic["state_uav"], key=lambda m: m["t"])
    previous = None
    for m in states:
        t, us = float(m["t"]), _us(m["t"])
        q = _vector(m, "q", UAV.q_names)
        q_dot = _vector(m, "q_dot", [f"{n}_dot" for n in UAV.q_names])
        xi, v = q[UAV.qs("x", "y", "z")], q_dot[UAV.qs("x", "y", "z")]
        phi, theta, psi = q[UAV.qs("phi", "theta", "psi")]
        p_ned, v_ned = frames.enu_to_ned(xi), frames.enu_to_ned(v)
        a_ned = np.zeros(3) if previous is None or t <= previous[0] else (v_ned - previous[1]) / (t - previous[0])
        previous = (t, v_ned)
        put(
            local,
            us,
            us,
            True,
            True,
            True,
            True,
            *p_ned,
            *v_ned,
            v_ned[2],
            *a_ned,
            frames.yaw_ned_from_psi(psi),
            True,
            True,
            0,
            origin.lat0,
            origin.lon0,
            origin.alt0,
            True,
            float(xi[2]),
            0.0,
            0.0,
            0.0,
            0.0,
        )
        put(attitude, us, us, frames.quaternion_ned(phi, theta, psi).tolist(), [1.0, 0.0, 0.0, 0.0], 0)
        body_rates = frames.body_rates_from_euler_rates(phi, theta, q_dot[UAV.qs("phi", "theta", "psi")])
        put(rates, us, us, body_rates.tolist(), [0.0, 0.0, 0.0])
        lat, lon, alt = origin.to_geodetic(*xi)
        put(glob, us, us, float(lat), float(lon), float(alt), True, True, 0.0, 0.0, False)
        load = loads.get(round(t, 6))
        if load is not None:
            ql = _vector(load, "q", LOAD.q_names)
            ql_dot = _vector(load, "q_dot", [f"{n}_dot" for n in LOAD.q_names])
            x_uav, x_load = np.r_[q, q_dot][None, :], np.r_[ql, ql_dot][None, :]
            swing_angle = float(swing(x_uav, x_load)[0][0])
            put(
                load_topic,
                us,
                *frames.enu_to_ned(ql[LOAD.qs("x_L", "y_L", "z_L")]),
                *frames.enu_to_ned(ql_dot[LOAD.qs("x_L", "y_L", "z_L")]),
                *q[UAV.qs("gamma_1", "gamma_2", "alpha_R", "alpha_L")],
                float(m["rope_tension"]),
                float(m["rope_length"]),
                swing_angle,
                CONTACT.get(m.get("mode"), 255),
            )


def _references(w: ULogWriter, put, references: list[dict], tracks: str, rope_length: float) -> None:
    if not references:
        return
    trajectory = w.topic("trajectory_setpoint", TRAJECTORY_SETPOINT)
    local = w.topic("vehicle_local_position_setpoint", LOCAL_POSITION_SETPOINT)
    lift = np.array([0.0, 0.0, rope_length if tracks == "load" else 0.0])
    for m in sorted(references, key=lambda m: m["t"]):
        us = _us(m["t"])
        p = frames.enu_to_ned(np.asarray(m["position"], dtype=float) + lift)
        v = frames.enu_to_ned(np.asarray(m["velocity"], dtype=float))
        yaw, yawspeed = frames.yaw_ned_from_psi(float(m["psi"])), -float(m["psi_rate"])
        nan3 = [NAN] * 3
        put(trajectory, us, p.tolist(), v.tolist(), nan3, nan3, yaw, yawspeed)
        put(local, us, *p, yaw, yawspeed, *v, nan3, nan3, nan3)


def _setpoints(w: ULogWriter, put, setpoints: list[dict], u_max: np.ndarray) -> None:
    if not setpoints:
        return
    outputs = w.topic("actuator_outputs", ACTUATOR_OUTPUTS)
    motors = w.topic("actuator_motors", ACTUATOR_MOTORS)
    servos = w.topic("actuator_servos", ACTUATOR_SERVOS)
    for m in sorted(setpoints, key=lambda m: m["t"]):
        us = _us(m["t"])
        u = np.array([m["applied"][n] for n in INPUT_NAMES], dtype=float)
        put(outputs, us, 4, [*u, *([0.0] * 12)])
        put(motors, us, us, 0, [*(u[:2] / u_max[:2]), *([NAN] * 10)])
        put(servos, us, us, [*(u[2:] / u_max[2:]), *([NAN] * 6)])


def _status(w: ULogWriter, put, by_topic: dict) -> None:
    status = w.topic("vehicle_status", VEHICLE_STATUS)
    states = by_topic["state_uav"]
    offsets = [_stamp_ns(m) - _us(m["t"]) * 1000 for m in states]
    offset_ns = int(np.median(offsets))
    modes = sorted(by_topic.get("mode", []), key=lambda m: m["t"]) or [
        {"t": float(states[0]["t"]), "mode": "MISSION", "armed": True}
    ]
    armed_since = nav_since = 0
    last = None
    for m in modes:
        key = (m["mode"], bool(m["armed"]))
        us = _us(m["t"])
        if last is not None and key == last:
            continue  # the latched repeats of the same mode
        if last is None or key[1] != last[1]:
            armed_since = us if key[1] else 0
        if last is None or key[0] != last[0]:
            nav_since = us
        last = key
        nav = NAV_STATE.get(m["mode"], 4)
        put(
            status,
            us,
            armed_since,
            0,
            ARMING_STATE[key[1]],
            nav_since,
            nav,
            nav,
            VEHICLE_TYPE_ROTARY_WING,
            False,
            False,
            MAV_TYPE_VTOL_TILTROTOR,
            1,
            1,
        )
    for m in by_topic.get("status", []):
        us = max(0, (_stamp_ns(m) - offset_ns) // 1000)
        w.log(SYSLOG.get(int(m.get("level", 2)), 6), us, str(m.get("message", "")))

"""Telemetry: pure functions from the plant's state and the autopilot's status to pymavlink messages.

Every conversion of frames goes through `bridge.frames` (thesis ENU/FLU -> NED/FRD); geodetic
positions through `missions.geodesy.LocalFrame` at home. Times are simulated: time_boot_ms =
t [ms] since the autopilot started. The messages and default rates per link follow PX4
(`DEFAULT_RATES_HZ`); SET_MESSAGE_INTERVAL changes them per link (`StreamSchedule`).

Battery (not in the thesis): a 4S pack drained linearly over `BATTERY_ENDURANCE_S` of armed time,
enough to show in ground stations; it never triggers a failsafe.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from types import MappingProxyType

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.frames import attitude_to_ned, body_rates_from_euler_rates, enu_to_ned, quaternion_ned
from bridge.sitl.protocol import VEHICLE_TYPE, FlightMode, custom_mode, odometry_fields
from missions.geodesy import LocalFrame, psi_to_heading
from plant.coordinates import UAV

M = mavlink2
BATTERY_ENDURANCE_S = 1200.0
BATTERY_CELLS = 4
CELL_FULL_V, CELL_EMPTY_V = 4.2, 3.5

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)

# PX4's default stream rates [Hz]: "onboard" on the API link (14540), "normal" on the GCS link (14550).
# Rates above the plant's 83 Hz (T_s = 12 ms) are sent once per control period.
DEFAULT_RATES_HZ = MappingProxyType(
    {
        "api": MappingProxyType(
            {
                "ATTITUDE": 100.0,
                "ATTITUDE_QUATERNION": 50.0,
                "GLOBAL_POSITION_INT": 50.0,
                "LOCAL_POSITION_NED": 30.0,
                "ODOMETRY": 30.0,
                "SYS_STATUS": 5.0,
                "EXTENDED_SYS_STATE": 5.0,
                "HOME_POSITION": 0.5,
                "GPS_RAW_INT": 5.0,
                "BATTERY_STATUS": 0.5,
                "VFR_HUD": 10.0,
                "MISSION_CURRENT": 1.0,
            }
        ),
        "gcs": MappingProxyType(
            {
                "ATTITUDE": 15.0,
                "ATTITUDE_QUATERNION": 1.0,
                "GLOBAL_POSITION_INT": 5.0,
                "LOCAL_POSITION_NED": 1.0,
                "ODOMETRY": 1.0,
                "SYS_STATUS": 1.0,
                "EXTENDED_SYS_STATE": 1.0,
                "HOME_POSITION": 0.5,
                "GPS_RAW_INT": 1.0,
                "BATTERY_STATUS": 0.5,
                "VFR_HUD": 4.0,
                "MISSION_CURRENT": 1.0,
            }
        ),
        "companion": MappingProxyType(
            {"SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 0.5, "MISSION_CURRENT": 1.0}
        ),
    }
)
STREAM_IDS = MappingProxyType({name: getattr(M, f"MAVLINK_MSG_ID_{name}") for name in DEFAULT_RATES_HZ["api"]})


class GeodeticConverter:
    """Local ENU [m] at `home` -> (lat [deg], lon [deg], alt [m]) on WGS-84, as
    `missions.geodesy.LocalFrame.to_geodetic` (pymap3d) computes it, in plain floats: ENU -> ECEF is
    a rotation about the home's ECEF point, ECEF -> geodetic is Bowring's fixed-point iteration
    (6 rounds: below 1e-9 deg and 1e-6 m near the ground, tested against pymap3d). About 100x faster
    than pymap3d's numpy path, which took ~1-2 ms per call here (telemetry needs it at 50 Hz)."""

    A = 6378137.0
    F = 1.0 / 298.257223563
    E2 = F * (2.0 - F)

    def __init__(self, home: LocalFrame):
        lat0, lon0 = math.radians(home.lat0), math.radians(home.lon0)
        self._sl, self._cl = math.sin(lat0), math.cos(lat0)
        self._so, self._co = math.sin(lon0), math.cos(lon0)
        n0 = self.A / math.sqrt(1.0 - self.E2 * self._sl**2)
        h0 = float(home.alt0)
        self._x0 = (n0 + h0) * self._cl * self._co
        self._y0 = (n0 + h0) * self._cl * self._so
        self._z0 = (n0 * (1.0 - self.E2) + h0) * self._sl

    def to_geodetic(self, east: float, north: float, up: float) -> tuple[float, float, float]:
        sl, cl, so, co = self._sl, self._cl, self._so, self._co
        x = self._x0 - so * east - sl * co * north + cl * co * up
        y = self._y0 + co * east - sl * so * north + cl * so * up
        z = self._z0 + cl * north + sl * up
        p = math.hypot(x, y)
        lon = math.atan2(y, x)
        lat = math.atan2(z, p * (1.0 - self.E2))
        h = 0.0
        for _ in range(6):
            n = self.A / math.sqrt(1.0 - self.E2 * math.sin(lat) ** 2)
            h = p / math.cos(lat) - n
            lat = math.atan2(z, p * (1.0 - self.E2 * n / (n + h)))
        return math.degrees(lat), math.degrees(lon), h


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """What the telemetry shows at one instant."""

    state: object  # plant.simulator.State
    mode: FlightMode
    armed: bool
    landed_state: int  # MAV_LANDED_STATE_*
    home: LocalFrame  # geodetic origin of the thesis's ENU frame (home, at the ground)
    geodesy: GeodeticConverter  # of `home`
    prearm_ok: bool
    armed_time_s: float  # simulated time spent armed [s]
    thrust_fraction: float  # (f_R + f_L) / (f_R,max + f_L,max) [-]

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.state.t * 1000.0)) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return int(round(self.state.t * 1e6))

    @functools.cached_property
    def geodetic(self) -> tuple[float, float, float]:
        """(lat [deg], lon [deg], alt [m AMSL]) of B, computed once per snapshot."""
        x, y, z = (float(v) for v in self.state.x_uav[UAV.qs("x", "y", "z")])
        return self.geodesy.to_geodetic(x, y, z)


def heartbeat(mav, mode: FlightMode, armed: bool, landed: bool, emergency: bool = False):
    """HEARTBEAT of the autopilot: PX4 autopilot, tilt-rotor, custom mode, SAFETY_ARMED when armed;
    system_status ACTIVE armed, STANDBY disarmed, EMERGENCY after a crash (`bridge.sitl.crash`)."""
    base = (
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        | M.MAV_MODE_FLAG_GUIDED_ENABLED
        | M.MAV_MODE_FLAG_AUTO_ENABLED
    )
    if armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    status = M.MAV_STATE_EMERGENCY if emergency else M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
    return mav.heartbeat_encode(VEHICLE_TYPE, M.MAV_AUTOPILOT_PX4, base, custom_mode(mode), status)


def _velocity_ned(x_uav) -> np.ndarray:
    return enu_to_ned(x_uav[UAV.qdots("x", "y", "z")])


def _attitude(x_uav):
    phi, theta, psi = x_uav[UAV.qs("phi", "theta", "psi")]
    return phi, theta, psi


def attitude(mav, snap: Snapshot):
    x = snap.state.x_uav
    phi, theta, psi = _attitude(x)
    roll, pitch, yaw = attitude_to_ned(phi, theta, psi)
    p, q, r = body_rates_from_euler_rates(phi, theta, x[UAV.qdots("phi", "theta", "psi")])
    return mav.attitude_encode(snap.time_boot_ms, roll, pitch, yaw, p, q, r)


def attitude_quaternion(mav, snap: Snapshot):
    x = snap.state.x_uav
    phi, theta, psi = _attitude(x)
    p, q, r = body_rates_from_euler_rates(phi, theta, x[UAV.qdots("phi", "theta", "psi")])
    return mav.attitude_quaternion_encode(snap.time_boot_ms, *map(float, quaternion_ned(phi, theta, psi)), p, q, r)


def local_position_ned(mav, snap: Snapshot):
    x = snap.state.x_uav
    n, e, d = enu_to_ned(x[UAV.qs("x", "y", "z")])
    vn, ve, vd = _velocity_ned(x)
    return mav.local_position_ned_encode(snap.time_boot_ms, n, e, d, vn, ve, vd)


def geodetic(snap: Snapshot) -> tuple[float, float, float]:
    """(lat [deg], lon [deg], alt [m AMSL]) of B."""
    return snap.geodetic


def global_position_int(mav, snap: Snapshot):
    x = snap.state.x_uav
    lat, lon, alt = geodetic(snap)
    vn, ve, vd = _velocity_ned(x)
    heading = psi_to_heading(float(x[UAV.q("psi")]))
    return mav.global_position_int_encode(
        snap.time_boot_ms,
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1000)),
        int(round(x[UAV.q("z")] * 1000)),
        _cm(vn),
        _cm(ve),
        _cm(vd),
        int(round(heading * 100)) % 36000,
    )


def _cm(v: float) -> int:
    return int(max(-32767, min(32767, round(v * 100))))


def odometry(mav, snap: Snapshot):
    f = odometry_fields(snap.state.x_uav)
    nan21 = [math.nan] * 21
    return mav.odometry_encode(
        snap.time_usec,
        M.MAV_FRAME_LOCAL_NED,
        M.MAV_FRAME_BODY_FRD,
        *map(float, f["position_ned"]),
        [float(v) for v in f["q"]],
        *map(float, f["velocity_frd"]),
        *map(float, f["rates_frd"]),
        nan21,
        nan21,
        0,
        M.MAV_ESTIMATOR_TYPE_NAIVE,
        100,
    )


def home_position(mav, snap: Snapshot):
    home = snap.home
    return mav.home_position_encode(
        int(round(home.lat0 * 1e7)),
        int(round(home.lon0 * 1e7)),
        int(round(home.alt0 * 1000)),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        snap.time_usec,
    )


def gps_raw_int(mav, snap: Snapshot):
    lat, lon, alt = geodetic(snap)
    vn, ve, _ = _velocity_ned(snap.state.x_uav)
    speed = math.hypot(vn, ve)
    cog = (math.degrees(math.atan2(ve, vn)) % 360.0) if speed > 0.05 else 0.0
    return mav.gps_raw_int_encode(
        snap.time_usec,
        M.GPS_FIX_TYPE_3D_FIX,
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1000)),
        80,
        120,
        int(round(speed * 100)),
        int(round(cog * 100)) % 36000,
        14,
    )


def battery_fraction(snap: Snapshot) -> float:
    return max(0.0, 1.0 - snap.armed_time_s / BATTERY_ENDURANCE_S)


def battery_status(mav, snap: Snapshot):
    frac = battery_fraction(snap)
    cell_mv = int(1000 * (CELL_EMPTY_V + frac * (CELL_FULL_V - CELL_EMPTY_V)))
    voltages = [cell_mv] * BATTERY_CELLS + [65535] * (10 - BATTERY_CELLS)
    current_ca = int(round(100 * 20.0 * snap.thrust_fraction)) if snap.armed else 0
    return mav.battery_status_encode(
        0,
        M.MAV_BATTERY_FUNCTION_ALL,
        M.MAV_BATTERY_TYPE_LIPO,
        2500,
        voltages,
        current_ca,
        -1,
        -1,
        int(round(100 * frac)),
    )


def sys_status(mav, snap: Snapshot):
    health = SENSORS if snap.prearm_ok else SENSORS & ~M.MAV_SYS_STATUS_PREARM_CHECK
    frac = battery_fraction(snap)
    voltage_mv = int(1000 * BATTERY_CELLS * (CELL_EMPTY_V + frac * (CELL_FULL_V - CELL_EMPTY_V)))
    return mav.sys_status_encode(
        SENSORS, SENSORS, health, 100, voltage_mv, -1, int(round(100 * frac)), 0, 0, 0, 0, 0, 0
    )


def extended_sys_state(mav, snap: Snapshot):
    return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_MC, snap.landed_state)


def vfr_hud(mav, snap: Snapshot):
    x = snap.state.x_uav
    vn, ve, vd = _velocity_ned(x)
    ground = math.hypot(vn, ve)
    _, _, alt = geodetic(snap)
    heading = int(round(psi_to_heading(float(x[UAV.q("psi")])))) % 360
    return mav.vfr_hud_encode(ground, ground, heading, int(round(100 * snap.thrust_fraction)), alt, -vd)


BUILDERS = MappingProxyType(
    {
        "ATTITUDE": attitude,
        "ATTITUDE_QUATERNION": attitude_quaternion,
        "GLOBAL_POSITION_INT": global_position_int,
        "LOCAL_POSITION_NED": local_position_ned,
        "ODOMETRY": odometry,
        "SYS_STATUS": sys_status,
        "EXTENDED_SYS_STATE": extended_sys_state,
        "HOME_POSITION": home_position,
        "GPS_RAW_INT": gps_raw_int,
        "BATTERY_STATUS": battery_status,
        "VFR_HUD": vfr_hud,
    }
)
BUILDER_BY_ID = MappingProxyType({STREAM_IDS[name]: builder for name, builder in BUILDERS.items()})


class StreamSchedule:
    """Intervals [simulated s] of the streamed messages of one link, and when each is due next.

    `set_interval(msg_id, interval_us)` follows SET_MESSAGE_INTERVAL: -1 disables, 0 restores the
    default, > 0 sets the interval [us]. Returns False for a message this autopilot cannot stream.
    """

    def __init__(self, link_kind: str):
        self._defaults = {STREAM_IDS[n]: 1.0 / hz for n, hz in DEFAULT_RATES_HZ[link_kind].items() if hz > 0}
        self.intervals: dict[int, float] = dict(self._defaults)
        self._due: dict[int, float] = {}

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        if msg_id not in STREAM_IDS.values():
            return False
        if interval_us < 0:
            self.intervals.pop(msg_id, None)
        elif interval_us == 0:
            if msg_id in self._defaults:
                self.intervals[msg_id] = self._defaults[msg_id]
            else:
                self.intervals.pop(msg_id, None)
        else:
            self.intervals[msg_id] = interval_us * 1e-6
        self._due.pop(msg_id, None)
        return True

    def restart(self) -> None:
        """After a reboot (simulated time starts again at 0): every stream due at once, intervals kept."""
        self._due.clear()

    def interval_us(self, msg_id: int) -> int:
        """Current interval [us], -1 when not streamed."""
        value = self.intervals.get(msg_id)
        return -1 if value is None else int(round(value * 1e6))

    def due(self, t: float) -> list[int]:
        """The ids due at simulated time t [s] (each then scheduled one interval later)."""
        out = []
        for msg_id, interval in self.intervals.items():
            next_t = self._due.get(msg_id)
            if next_t is None or t + 1e-9 >= next_t:
                out.append(msg_id)
                # keep the phase unless we fell behind by more than one interval
                base = t if next_t is None or t - next_t > interval else next_t
                self._due[msg_id] = base + interval
        return out

"""The SITL wire contract: identities, ports, PX4 modes and the companion-link messages.

Shared by the autopilot (`bridge.sitl.autopilot`, owns the Simulator) and the companion
(`bridge.sitl.companion`, owns a controller). MAVLink 2, `pymavlink.dialects.v20.common`.

Identity (PX4's multi-vehicle convention, `ROMFS/px4fmu_common/init.d-posix/rcS`:
`param set MAV_SYS_ID $((px4_instance+1))`)
    autopilot: system MAV_SYS_ID = 1 + I for instance I (`system_id_for_instance`; `--sys-id`
    overrides it), component 1 (MAV_COMP_ID_AUTOPILOT1), HEARTBEAT with MAV_AUTOPILOT_PX4,
    MAV_TYPE_VTOL_TILTROTOR, PX4 custom mode (`custom_mode`). Companion: the same system,
    component 191 (MAV_COMP_ID_ONBOARD_COMPUTER), MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
    1 Hz; it adopts the system id of the autopilot's first HEARTBEAT.

Ports of instance I (`Ports.for_instance`), PX4's layout (`ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`),
all configurable:
    GCS link:       autopilot sends to 127.0.0.1:14550 (the SAME port for every instance, `gcs_port`)
                    from local port 18570+I, so one ground station sees every vehicle
    API link:       autopilot sends to 127.0.0.1:(14540+I) from local port 14580+I; instances above 9
                    all send to 14549 (as PX4 does, "to avoid port overlaps": 14540+10 would be the
                    GCS port). MAVSDK: `udpin://0.0.0.0:14540+I`
    companion link: autopilot listens on 127.0.0.1:(14600+I); the companion connects with
                    `udpout:127.0.0.1:14600+I` and speaks first (its HEARTBEAT). PX4 has no such
                    lockstep link; it keeps this project's port (decision in docs/decisions.md).
    The autopilot answers HEARTBEAT, missions, parameters and commands on every link.
    `check_ports` refuses a set of instances whose bound ports meet (instances I and I+20 would:
    API local 14580+I+20 = companion 14600+I).

State frame (autopilot -> companion, every control period T_s = 0.012 s of simulated time)
    Two messages with the same `time_usec` = simulated time [us] (`time_usec_of`):
    1. ODOMETRY: frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD; x, y, z = B in NED
       [m]; q = [w, x, y, z] of R_FRD^NED; vx, vy, vz = velocity of B in body FRD [m/s];
       rollspeed, pitchspeed, yawspeed = body FRD rates [rad/s]; covariances NaN; reset_counter 0.
    2. DEBUG_FLOAT_ARRAY: name "TR_STATE", array_id 1, data indexed by `TrState`:
       alpha_R, alpha_L, gamma_1, gamma_2 [rad], their rates [rad/s], rope length in use [m], rope
       tension [N], contact mode code (`CONTACT_MODE_CODES`), flight mode code (`FlightMode`),
       mission time [s] (NaN when no mission runs, i.e. not in MISSION or disarmed; 0 at the
       period MISSION starts), then (an addition to the first contract) the
       load-perspective state x_load (A.31) in full, 20 floats from `TrState.X_LOAD`, so that the
       companion needs no perspective map while the rope is slack; then (a second addition) the
       plan stamp (`PlanStamp`): the revision of the autopilot's plan (mission and fence), the
       source of its mission and of its obstacles (`PlanSource`: none, the --mission file, an
       upload), the file's id (`plan_file_id`, 0 without a file) and the plan time the flown
       mission joins the plan at (`from_time_s`, 0 from the first item); the rest zero.
    `decode_state_frame` gives back a `StateFrame` with `x_uav()` in the thesis's order (A.11)
    (frames converted with `bridge.frames`, Euler rates from body rates via W_eta (A.17)).
    Float32 rounding of the wire is accepted (positions ~1e-7 relative).

Setpoint (companion -> autopilot, once per state frame)
    SET_ACTUATOR_CONTROL_TARGET: time_usec = that of the state frame it answers, group_mlx 0,
    target 1/1, controls = u / `actuator_scale(vehicle)`: f_R/f_max, f_L/f_max in 0..1 and
    tau_alpha_R/tau_max, tau_alpha_L/tau_max in -1..1 (f_max, tau_max the vehicle's upper limits
    by magnitude); controls[4..7] = 0. Values outside the range are not clipped by the encoding
    (the plant saturates). Non-finite values: `BadPacket` (the autopilot ignores and counts it).

Stepping (the autopilot's side, see `bridge.sitl.autopilot`): in lockstep each frame waits for its
setpoint (LOCKSTEP_TIMEOUT_S), in real time for at most 3/4 of the period; an answer that comes
later is held for the following periods while younger than COM_OF_LOSS_T.

Decisions (engineer's):
    - time_usec is round(t * 1e6): the control period 12 ms is a whole number of microseconds so
      the k-th frame carries exactly 12000 k.
    - Ports bind to 127.0.0.1 by default; `--gcs-url`/`--api-url`/`--companion-url` change them
      (`tiltrotor sitl --gcs-port/--api-port`).
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.frames import (
    body_rates_from_euler_rates,
    enu_to_ned,
    euler_rates_from_body_rates,
    ned_to_enu,
    quaternion_ned,
    quaternion_to_attitude,
    velocity_enu_to_frd,
    velocity_frd_to_enu,
)
from plant.coordinates import LOAD, UAV

SYSTEM_ID = 1  # the system id of instance 0 (and the default of encoders that are not told another)
MAX_SYSTEM_ID = 250  # PX4's MAV_SYS_ID maximum; ground stations use 255 and up
MAX_INSTANCE = 9999
AUTOPILOT_COMPONENT_ID = mavlink2.MAV_COMP_ID_AUTOPILOT1  # 1
COMPANION_COMPONENT_ID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
VEHICLE_TYPE = mavlink2.MAV_TYPE_VTOL_TILTROTOR
CONTROL_PERIOD_S = 0.012  # T_s of the inner loop [s]
COMPANION_TIMEOUT_S = 3.0  # a companion is connected while its HEARTBEAT is this fresh [wall s]
LOCKSTEP_TIMEOUT_S = 0.5  # default wait for the setpoint of a state frame [wall s]
STATE_ARRAY_NAME = "TR_STATE"
STATE_ARRAY_ID = 1
SETPOINT_GROUP = 0

GCS_REMOTE_PORT = 14550
GCS_LOCAL_PORT = 18570
API_REMOTE_PORT = 14540
API_LOCAL_PORT = 14580
COMPANION_PORT = 14600
API_SHARED_PORT = 14549  # PX4: every instance above 9 sends its API link here
LAST_OWN_API_INSTANCE = 9


def system_id_for_instance(instance: int) -> int:
    """MAV_SYS_ID of instance I: 1 + I (PX4's rcS). System ids stop at MAX_SYSTEM_ID, so instances from
    250 on wrap (1 + I mod 250; decision in docs/decisions.md): instance 0 is system 1, 249 is 250, 250 is 1."""
    return 1 + int(instance) % MAX_SYSTEM_ID


def new_mavlink(component_id: int = AUTOPILOT_COMPONENT_ID, system_id: int = SYSTEM_ID) -> mavlink2.MAVLink:
    """A MAVLink 2 encoder/decoder (common dialect) with no file behind it (use `.pack` / `.parse_buffer`)."""
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


# ---------------------------------------------------------------------------------------- ports
@dataclasses.dataclass(frozen=True)
class Endpoint:
    """A UDP address."""

    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


@dataclasses.dataclass(frozen=True)
class Ports:
    """The UDP addresses of one autopilot instance (see module docstring)."""

    gcs_remote: Endpoint
    gcs_local: Endpoint
    api_remote: Endpoint
    api_local: Endpoint
    companion: Endpoint

    @classmethod
    def for_instance(cls, instance: int = 0, host: str = "127.0.0.1", gcs_port: int = GCS_REMOTE_PORT) -> Ports:
        """PX4's ports of instance I (module docstring): the GCS remote is `gcs_port` for every instance."""
        i = int(instance)
        api = API_REMOTE_PORT + i if i <= LAST_OWN_API_INSTANCE else API_SHARED_PORT
        return cls(
            Endpoint(host, int(gcs_port)),
            Endpoint(host, GCS_LOCAL_PORT + i),
            Endpoint(host, api),
            Endpoint(host, API_LOCAL_PORT + i),
            Endpoint(host, COMPANION_PORT + i),
        )

    def bound(self) -> tuple[Endpoint, ...]:
        """The addresses this instance binds (its local ports)."""
        return (self.gcs_local, self.api_local, self.companion)

    def connection_strings(self) -> dict[str, str]:
        """What a user types to connect (MAVSDK, QGC/MAVProxy, companion)."""
        return {
            "api (MAVSDK)": f"udpin://0.0.0.0:{self.api_remote.port}",
            "gcs (QGroundControl, MAVProxy)": f"udpin:{self.gcs_remote.host}:{self.gcs_remote.port}",
            "companion": f"udpout:{self.companion.host}:{self.companion.port}",
        }


def check_ports(group: dict[str, Ports]) -> str | None:
    """Why the instances of `group` (label -> Ports) cannot run side by side, None if they can: a port
    bound twice, or a remote that is another instance's bound port (its traffic would land there)."""
    owner: dict[int, str] = {}
    for label, ports in group.items():
        for endpoint in ports.bound():
            if endpoint.port in owner:
                return f"{label} and {owner[endpoint.port]} both listen on port {endpoint.port}"
            owner[endpoint.port] = label
    for label, ports in group.items():
        for remote in (ports.gcs_remote, ports.api_remote):
            if remote.port in owner:
                return f"{label} sends to port {remote.port}, where {owner[remote.port]} listens"
    return None


# ---------------------------------------------------------------------------------------- modes
class Px4MainMode(enum.IntEnum):
    """PX4 main modes (custom_mode bits 16..23)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class Px4AutoSubMode(enum.IntEnum):
    """PX4 AUTO sub modes (custom_mode bits 24..31)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


class FlightMode(enum.IntEnum):
    """The autopilot's modes; the value is the `flight_mode_code` of the state frame."""

    READY = 0  # on the ground, waiting (PX4 AUTO.READY)
    TAKEOFF = 1
    HOLD = 2  # PX4 AUTO.LOITER
    MISSION = 3
    LAND = 4
    RTL = 5
    OFFBOARD = 6
    POSCTL = 7  # PX4 Position: sticks are velocity setpoints, centred sticks hold the position
    ALTCTL = 8  # PX4 Altitude: sticks are velocity setpoints, the altitude is held, the position is not

    @property
    def px4(self) -> tuple[int, int]:
        """(main, sub) PX4 mode of this mode."""
        return _PX4_OF_MODE[self]

    @property
    def flown_by_companion(self) -> bool:
        """MISSION and OFFBOARD are flown by the companion's setpoints when fresh."""
        return self in (FlightMode.MISSION, FlightMode.OFFBOARD)

    @property
    def manual(self) -> bool:
        """POSCTL and ALTCTL are flown from MANUAL_CONTROL sticks (`bridge.sitl.manual_control`)."""
        return self in (FlightMode.POSCTL, FlightMode.ALTCTL)


_PX4_OF_MODE = {
    FlightMode.READY: (Px4MainMode.AUTO, Px4AutoSubMode.READY),
    FlightMode.TAKEOFF: (Px4MainMode.AUTO, Px4AutoSubMode.TAKEOFF),
    FlightMode.HOLD: (Px4MainMode.AUTO, Px4AutoSubMode.LOITER),
    FlightMode.MISSION: (Px4MainMode.AUTO, Px4AutoSubMode.MISSION),
    FlightMode.LAND: (Px4MainMode.AUTO, Px4AutoSubMode.LAND),
    FlightMode.RTL: (Px4MainMode.AUTO, Px4AutoSubMode.RTL),
    FlightMode.OFFBOARD: (Px4MainMode.OFFBOARD, 0),
    FlightMode.POSCTL: (Px4MainMode.POSCTL, 0),  # PX4 sub mode POSCTL_POSCTL = 0
    FlightMode.ALTCTL: (Px4MainMode.ALTCTL, 0),
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode: main << 16 | sub << 24."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def custom_mode(mode: FlightMode) -> int:
    """The HEARTBEAT custom_mode of `mode`."""
    return px4_custom_mode(*mode.px4)


def decode_custom_mode(value: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (int(value) >> 16) & 0xFF, (int(value) >> 24) & 0xFF


def flight_mode_of_px4(main: int, sub: int) -> FlightMode | None:
    """The autopilot mode a PX4 (main, sub) request names, None when not supported here.
    AUTO with sub 0 (no sub mode) means MISSION, as in PX4 (DO_SET_MODE(…, 4, 0))."""
    main, sub = int(main), int(sub)
    if main == Px4MainMode.OFFBOARD:
        return FlightMode.OFFBOARD
    if main == Px4MainMode.POSCTL and sub == 0:
        return FlightMode.POSCTL
    if main == Px4MainMode.ALTCTL:
        return FlightMode.ALTCTL
    if main == Px4MainMode.AUTO:
        if sub == 0:
            return FlightMode.MISSION
        for mode, px4 in _PX4_OF_MODE.items():
            if px4 == (main, sub):
                return mode
    return None


# ---------------------------------------------------------------------------------------- state frame
class TrState(enum.IntEnum):
    """Indices of DEBUG_FLOAT_ARRAY "TR_STATE" data."""

    ALPHA_R = 0
    ALPHA_L = 1
    GAMMA_1 = 2
    GAMMA_2 = 3
    DALPHA_R = 4
    DALPHA_L = 5
    DGAMMA_1 = 6
    DGAMMA_2 = 7
    ROPE_LENGTH = 8
    ROPE_TENSION = 9
    CONTACT_MODE = 10
    FLIGHT_MODE = 11
    MISSION_TIME = 12
    X_LOAD = 13  # first of the 20 entries of x_load (A.31), in LOAD order
    PLAN_REVISION = 33  # the plan stamp (`PlanStamp`), after the 20 of x_load
    MISSION_SOURCE = 34
    FENCE_SOURCE = 35
    PLAN_FILE_ID = 36
    MISSION_FROM_TIME = 37


STATE_ARRAY_SIZE = 58
CONTACT_MODE_CODES = {"carried": 0, "tethered": 1, "slack": 2}  # ContactMode.value -> code
CONTACT_MODE_NAMES = {code: name for name, code in CONTACT_MODE_CODES.items()}

_ANGLES = ("alpha_R", "alpha_L", "gamma_1", "gamma_2")
_ANGLE_INDICES = (TrState.ALPHA_R, TrState.ALPHA_L, TrState.GAMMA_1, TrState.GAMMA_2)
_RATE_INDICES = (TrState.DALPHA_R, TrState.DALPHA_L, TrState.DGAMMA_1, TrState.DGAMMA_2)


class PlanSource(enum.IntEnum):
    """Where the autopilot's mission (the reference) or its obstacles come from."""

    NONE = 0  # no mission (no obstacles)
    FILE = 1  # the --mission file's reference (its obstacles)
    UPLOAD = 2  # the uploaded mission items (the uploaded fence's exclusions)


PLAN_FILE_ID_BITS = 24  # a float32 carries integers up to 2^24 exactly


@dataclasses.dataclass(frozen=True)
class PlanStamp:
    """Which plan the autopilot holds (see `bridge.sitl.mission_owner`): revision (0 at start, +1 per
    accepted change of the mission or fence list), the sources of the reference and of the obstacles,
    the --mission file's id (`plan_file_id`, 0 none) and from_time_s [s], the plan time at which the
    mission flown since the last MISSION start joins the plan (0: from its first item)."""

    revision: int = 0
    mission_source: PlanSource = PlanSource.NONE
    fence_source: PlanSource = PlanSource.NONE
    file_id: int = 0
    from_time_s: float = 0.0


def plan_file_id(path) -> int:
    """The id of a mission file both processes compute alike: CRC-32 of its bytes (of its name for
    a mission built in memory, whose `source` names no file), folded to PLAN_FILE_ID_BITS bits,
    never 0 (0 means no file)."""
    import zlib
    from pathlib import Path

    try:
        data = Path(path).read_bytes()
    except OSError:
        data = str(path).encode()
    crc = zlib.crc32(data)
    folded = (crc ^ (crc >> PLAN_FILE_ID_BITS)) & ((1 << PLAN_FILE_ID_BITS) - 1)
    return folded or 1


class BadPacket(ValueError):
    """A message that does not follow this contract (non-finite setpoint, wrong array ...)."""


def time_usec_of(t: float) -> int:
    """Simulated time t [s] as the integer microseconds of the wire."""
    return int(round(float(t) * 1e6))


@dataclasses.dataclass(frozen=True)
class StateFrame:
    """One state frame in thesis terms (SI units, thesis frames)."""

    time_usec: int
    x_uav: np.ndarray  # UAV-perspective state (A.11), 20
    x_load: np.ndarray  # load-perspective state (A.31), 20
    rope_length: float  # [m]
    rope_tension: float  # [N]
    contact_mode: str  # ContactMode value: "carried", "tethered", "slack"
    flight_mode: FlightMode
    mission_time_s: float  # NaN when no mission runs
    plan: PlanStamp = PlanStamp()

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self.time_usec * 1e-6


def state_frame(
    state, flight_mode: FlightMode, mission_time_s: float = math.nan, plan: PlanStamp = PlanStamp()
) -> StateFrame:
    """The frame of a `plant.simulator.State`."""
    return StateFrame(
        time_usec_of(state.t),
        np.asarray(state.x_uav, dtype=float).copy(),
        np.asarray(state.x_load, dtype=float).copy(),
        float(state.rope_length),
        float(state.rope_tension),
        state.mode.value,
        FlightMode(flight_mode),
        float(mission_time_s),
        plan,
    )


def odometry_fields(x_uav) -> dict:
    """ODOMETRY pose and twist of the aircraft from x_uav (A.11): NED position, quaternion, FRD velocity, FRD rates."""
    x_uav = np.asarray(x_uav, dtype=float)
    phi, theta, psi = x_uav[UAV.qs("phi", "theta", "psi")]
    position = enu_to_ned(x_uav[UAV.qs("x", "y", "z")])
    velocity = velocity_enu_to_frd(phi, theta, psi, x_uav[UAV.qdots("x", "y", "z")])
    rates = body_rates_from_euler_rates(phi, theta, x_uav[UAV.qdots("phi", "theta", "psi")])
    return {
        "position_ned": position,
        "q": quaternion_ned(phi, theta, psi),
        "velocity_frd": velocity,
        "rates_frd": rates,
    }


def encode_state_frame(mav: mavlink2.MAVLink, frame: StateFrame):
    """(ODOMETRY, DEBUG_FLOAT_ARRAY) messages of a frame (pack them with `mav`)."""
    f = odometry_fields(frame.x_uav)
    nan21 = [math.nan] * 21
    odometry = mav.odometry_encode(
        frame.time_usec,
        mavlink2.MAV_FRAME_LOCAL_NED,
        mavlink2.MAV_FRAME_BODY_FRD,
        *map(float, f["position_ned"]),
        [float(v) for v in f["q"]],
        *map(float, f["velocity_frd"]),
        *map(float, f["rates_frd"]),
        nan21,
        nan21,
        0,
    )
    data = np.zeros(STATE_ARRAY_SIZE)
    for name, i, j in zip(_ANGLES, _ANGLE_INDICES, _RATE_INDICES, strict=False):
        data[i] = frame.x_uav[UAV.q(name)]
        data[j] = frame.x_uav[UAV.qdot(name)]
    data[TrState.ROPE_LENGTH] = frame.rope_length
    data[TrState.ROPE_TENSION] = frame.rope_tension
    data[TrState.CONTACT_MODE] = CONTACT_MODE_CODES[frame.contact_mode]
    data[TrState.FLIGHT_MODE] = int(frame.flight_mode)
    data[TrState.MISSION_TIME] = frame.mission_time_s
    data[TrState.X_LOAD : TrState.X_LOAD + LOAD.n_x] = frame.x_load
    data[TrState.PLAN_REVISION] = frame.plan.revision
    data[TrState.MISSION_SOURCE] = int(frame.plan.mission_source)
    data[TrState.FENCE_SOURCE] = int(frame.plan.fence_source)
    data[TrState.PLAN_FILE_ID] = frame.plan.file_id
    data[TrState.MISSION_FROM_TIME] = frame.plan.from_time_s
    debug = mav.debug_float_array_encode(
        frame.time_usec, STATE_ARRAY_NAME.encode(), STATE_ARRAY_ID, [float(v) for v in data]
    )
    return odometry, debug


def is_state_array(msg) -> bool:
    """Whether a DEBUG_FLOAT_ARRAY is the TR_STATE half of a state frame."""
    name = msg.name.decode(errors="replace") if isinstance(msg.name, bytes) else str(msg.name)
    return name.rstrip("\x00") == STATE_ARRAY_NAME and msg.array_id == STATE_ARRAY_ID


def decode_state_frame(odometry, debug) -> StateFrame:
    """The `StateFrame` of an ODOMETRY and a TR_STATE DEBUG_FLOAT_ARRAY of the same time_usec."""
    if odometry.time_usec != debug.time_usec:
        raise BadPacket(
            f"state frame halves disagree: ODOMETRY at {odometry.time_usec} us, TR_STATE at {debug.time_usec} us"
        )
    if not is_state_array(debug):
        raise BadPacket(f"DEBUG_FLOAT_ARRAY {debug.name!r} id {debug.array_id} is not {STATE_ARRAY_NAME}")
    data = np.asarray(debug.data, dtype=float)
    phi, theta, psi = quaternion_to_attitude(odometry.q)
    x_uav = np.zeros(UAV.n_x)
    x_uav[UAV.qs("x", "y", "z")] = ned_to_enu([odometry.x, odometry.y, odometry.z])
    x_uav[UAV.qs("phi", "theta", "psi")] = [phi, theta, psi]
    x_uav[UAV.qdots("x", "y", "z")] = velocity_frd_to_enu(phi, theta, psi, [odometry.vx, odometry.vy, odometry.vz])
    x_uav[UAV.qdots("phi", "theta", "psi")] = euler_rates_from_body_rates(
        phi, theta, [odometry.rollspeed, odometry.pitchspeed, odometry.yawspeed]
    )
    for name, i, j in zip(_ANGLES, _ANGLE_INDICES, _RATE_INDICES, strict=False):
        x_uav[UAV.q(name)] = data[i]
        x_uav[UAV.qdot(name)] = data[j]
    code = int(data[TrState.CONTACT_MODE])
    if code not in CONTACT_MODE_NAMES:
        raise BadPacket(f"TR_STATE contact mode code {data[TrState.CONTACT_MODE]!r} is unknown")
    try:
        flight_mode = FlightMode(int(data[TrState.FLIGHT_MODE]))
    except ValueError:
        raise BadPacket(f"TR_STATE flight mode code {data[TrState.FLIGHT_MODE]!r} is unknown") from None
    try:
        plan = PlanStamp(
            int(data[TrState.PLAN_REVISION]),
            PlanSource(int(data[TrState.MISSION_SOURCE])),
            PlanSource(int(data[TrState.FENCE_SOURCE])),
            int(data[TrState.PLAN_FILE_ID]),
            float(data[TrState.MISSION_FROM_TIME]),
        )
    except ValueError:
        raise BadPacket(
            f"TR_STATE plan stamp {data[TrState.PLAN_REVISION : TrState.MISSION_FROM_TIME + 1]} is not one"
        ) from None
    return StateFrame(
        int(odometry.time_usec),
        x_uav,
        data[TrState.X_LOAD : TrState.X_LOAD + LOAD.n_x].copy(),
        float(data[TrState.ROPE_LENGTH]),
        float(data[TrState.ROPE_TENSION]),
        CONTACT_MODE_NAMES[code],
        flight_mode,
        float(data[TrState.MISSION_TIME]),
        plan,
    )


def as_received(frame: StateFrame) -> StateFrame:
    """`frame` as the companion decodes it from the wire (float32 rounding and the frame conversions
    included): the autopilot builds a mission from this, so both processes start it from the same
    numbers."""
    mav = new_mavlink()
    odometry, debug = encode_state_frame(mav, frame)
    return decode_state_frame(mav.decode(bytearray(odometry.pack(mav))), mav.decode(bytearray(debug.pack(mav))))


# ---------------------------------------------------------------------------------------- setpoint
def actuator_scale(vehicle) -> np.ndarray:
    """[f_max, f_max, tau_max, tau_max] per channel: the largest magnitude of each actuator's range."""
    lo, hi = vehicle.limits.u_min, vehicle.limits.u_max
    scale = np.maximum(np.abs(lo), np.abs(hi))
    if np.any(scale <= 0):
        raise ValueError(f"actuator limits {lo} .. {hi} leave a channel without range")
    return scale


def encode_setpoint(mav: mavlink2.MAVLink, time_usec: int, u, vehicle, target_system: int = SYSTEM_ID):
    """SET_ACTUATOR_CONTROL_TARGET of u = [f_R, f_L, tau_alpha_R, tau_alpha_L] (N, N, N m, N m) for the
    autopilot of `target_system`."""
    controls = np.zeros(8)
    controls[:4] = np.asarray(u, dtype=float) / actuator_scale(vehicle)
    return mav.set_actuator_control_target_encode(
        int(time_usec), SETPOINT_GROUP, int(target_system), AUTOPILOT_COMPONENT_ID, [float(c) for c in controls]
    )


def decode_setpoint(msg, vehicle) -> np.ndarray:
    """u [N, N, N m, N m] of a SET_ACTUATOR_CONTROL_TARGET; `BadPacket` if not finite or not group 0."""
    if msg.group_mlx != SETPOINT_GROUP:
        raise BadPacket(f"SET_ACTUATOR_CONTROL_TARGET group {msg.group_mlx}, expected {SETPOINT_GROUP}")
    controls = np.asarray(msg.controls[:4], dtype=float)
    if not np.all(np.isfinite(controls)):
        raise BadPacket(f"SET_ACTUATOR_CONTROL_TARGET with non-finite controls {controls}")
    return controls * actuator_scale(vehicle)

"""The autopilot process: owns the plant (`plant.simulator.Simulator`), speaks MAVLink on three links.

One loop, one control period T_s = 12 ms of simulated time per iteration:

    poll links -> (companion connected?) send state frame(t) -> [lockstep: wait for its setpoint]
    -> link-loss failsafes (`bridge.sitl.failsafes`) -> FlightLogic.decide -> u (companion |
    built-in stabiliser, on a target, the mission reference or the sticks' reference | motors off)
    -> Simulator.step
    -> STATUSTEXT / MISSION_ITEM_REACHED events -> telemetry due per link -> heartbeat -> pacing

Stepping (`bridge.sitl.protocol` docstring has the contract):
- --autostart (lockstep and realtime): the plant waits at t = 0 until the companion is connected (at most
  AUTOSTART_WAIT_S of wall time), so the whole mission is flown by it, as `tiltrotor fly` flies it.
- lockstep: while a companion is connected (its HEARTBEAT, component 191, within
  COMPANION_TIMEOUT_S of wall time), each state frame waits for the setpoint with the same
  time_usec (wall time-out `lockstep_timeout_s`); no pacing, the plant runs as fast as the
  companion answers. After a time-out the last setpoint is held for that period and the loop paces
  in real time until a setpoint answers a frame again. Without a companion: real time.
- realtime: paced by the wall clock; each state frame gives the companion 3/4 of the period to
  answer it (so a fast companion's command is applied without a period of delay), else the latest
  setpoint is held. The same holds in lockstep after a time-out.
- realtime with --autostart: the first state frame (the MISSION start, where the companion resets
  its controller; the LTV-MPC builds its whole window: 140-240 ms measured on the loaded 2-core
  machine) waits for its answer like a lockstep frame, and the pacing's wall clock starts when
  that answer arrives. Before, the first 5-20 frames of every run were answered late.
Deterministic for a seed in lockstep when nothing times out: the plant has no randomness of its own
(the companion applies the measurement noise), the disturbance is a function of simulated time.

Every time-based behaviour counts simulated time; HEARTBEAT also goes out at least once per wall
second on every link (MAVSDK drops a system after 3 s of silence).

Identity: system MAV_SYS_ID (1 + instance, `--sys-id`); every handler obeys only messages for its
own system (or all systems): on PX4's shared GCS port a ground station writes every vehicle's
messages to every vehicle. MANUAL_CONTROL feeds `bridge.sitl.manual_control`, a HEARTBEAT of
MAV_TYPE_GCS the data-link-loss failsafe.

A bad packet never stops the loop: undecodable datagrams are counted per link, non-finite
setpoints are counted and announced once (STATUSTEXT), both logged at most once per second with
the count; a handler that raises is counted and the first is logged with its traceback. The peer
of each link follows `bridge.sitl.links` (GCS, API: the last good sender; companion: kept).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import select
import struct
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.failures import FailureLog, RateLimitedLog
from bridge.flight import mission_simulator, mission_vehicle, reset_to_initial
from bridge.frames import ned_to_enu, psi_from_yaw_ned
from bridge.sitl import crash, streams
from bridge.sitl.commands import CommandHandler, autopilot_version
from bridge.sitl.failsafes import LinkFailsafes
from bridge.sitl.geofence import GEOFENCE_PARAMS, Geofence
from bridge.sitl.links import Link
from bridge.sitl.manual_control import ManualControl
from bridge.sitl.mission_owner import CONTROLLER_VALUE_NAME, PLAN_VALUE_NAME, MissionOwner
from bridge.sitl.mission_protocol import MissionItem, MissionServer
from bridge.sitl.modes import Decision, FlightLogic, Source
from bridge.sitl.params import ParamStore, autopilot_params, decode_value, param_name
from bridge.sitl.protocol import (
    COMPANION_COMPONENT_ID,
    COMPANION_TIMEOUT_S,
    CONTROL_PERIOD_S,
    LOCKSTEP_TIMEOUT_S,
    MAX_SYSTEM_ID,
    BadPacket,
    Endpoint,
    FlightMode,
    Ports,
    decode_setpoint,
    encode_state_frame,
    plan_file_id,
    state_frame,
    system_id_for_instance,
    time_usec_of,
)
from bridge.sitl.px4_params import px4_parameters
from missions.geodesy import LocalFrame, psi_to_heading
from plant.coordinates import UAV
from plant.sensors import SensorNoise, measure
from plant.simulator import Simulator
from plant.vehicle import load_vehicle

LOG = logging.getLogger(__name__)
M = mavlink2
DEFAULT_HOME = (-19.8697, -43.9640, 800.0)  # UFMG campus, Belo Horizonte [deg, deg, m AMSL]
NO_NOISE = SensorNoise(enabled=False)
FTP_NAK = 129  # MAVLink FTP: 128 is ACK, 129 NAK (MAVProxy reads a 128 as success)
FTP_ERROR_FILE_NOT_FOUND = 10
AUTOSTART_WAIT_S = 120.0  # --autostart: wait this long [wall s] at t = 0 for the companion
REALTIME_SLACK_S = 0.25  # real time: behind the wall clock by more than this [s], re-anchor instead of rushing
REALTIME_ANSWER_FRACTION = 0.75  # real time: the share of a period the companion has to answer its frame
LATE_RUNS_KEPT = 12  # real time: the runs of late frames whose simulated times the stop line names
# what changes the autopilot's state is handled at a period boundary (`Autopilot.poll`, defer)
DEFERRED = frozenset(
    {
        "COMMAND_LONG",
        "COMMAND_INT",
        "SET_MODE",
        "SET_POSITION_TARGET_LOCAL_NED",
        "MANUAL_CONTROL",
        "PARAM_SET",
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ITEM",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
    }
)
READ_ONLY_COMMANDS = frozenset(
    {
        M.MAV_CMD_REQUEST_MESSAGE,
        M.MAV_CMD_GET_HOME_POSITION,
        M.MAV_CMD_GET_MESSAGE_INTERVAL,
        M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    }
)


def deferred(msg) -> bool:
    """Whether `msg` changes the autopilot's state (then it waits for the next period boundary)."""
    kind = msg.get_type()
    if kind in ("COMMAND_LONG", "COMMAND_INT"):
        return msg.command not in READ_ONLY_COMMANDS
    return kind in DEFERRED


@dataclasses.dataclass(frozen=True)
class AutopilotConfig:
    """How to run the autopilot (the `tiltrotor autopilot` options)."""

    mission: object | None = None  # missions.Mission from --mission FILE
    lockstep: bool = True
    instance: int = 0
    system_id: int | None = None  # MAV_SYS_ID; default 1 + instance (`system_id_for_instance`)
    home: tuple[float, float, float] | None = None  # default: the mission's origin, else DEFAULT_HOME
    gcs_remote: Endpoint | None = None
    gcs_local: Endpoint | None = None
    api_remote: Endpoint | None = None
    api_local: Endpoint | None = None
    companion: Endpoint | None = None
    autostart: bool = False
    seed: int | None = None
    lockstep_timeout_s: float = LOCKSTEP_TIMEOUT_S
    signing_key: bytes | None = None  # MAVLink 2 signing secret (32 bytes) for `signed_links`
    signed_links: tuple[str, ...] = ("gcs",)

    def ports(self) -> Ports:
        p = Ports.for_instance(self.instance)
        return Ports(
            self.gcs_remote or p.gcs_remote,
            self.gcs_local or p.gcs_local,
            self.api_remote or p.api_remote,
            self.api_local or p.api_local,
            self.companion or p.companion,
        )


@dataclasses.dataclass
class AutopilotStats:
    """Counters of a run."""

    steps: int = 0
    lockstep_steps: int = 0
    lockstep_timeouts: int = 0
    realtime_frames: int = 0  # real-time periods that sent the companion a state frame
    realtime_answered: int = 0  # real-time periods whose own frame was answered in time
    late_runs: list = dataclasses.field(default_factory=list)  # [t_first, t_last, frames] of late frames in a row
    _late_run_open: bool = dataclasses.field(default=False, repr=False)  # the last frame was late and kept

    def count_realtime_frame(self, t: float, answered: bool) -> None:
        """One real-time frame at simulated time t [s], answered within its share of the period or
        late. Late frames in a row make one run [t_first, t_last, count]; the first LATE_RUNS_KEPT
        runs are kept (where they fall tells a slow start from pauses or scheduling later)."""
        self.realtime_frames += 1
        self.realtime_answered += int(answered)
        if answered:
            self._late_run_open = False
        elif self._late_run_open:
            self.late_runs[-1][1] = t
            self.late_runs[-1][2] += 1
        elif len(self.late_runs) < LATE_RUNS_KEPT:
            self.late_runs.append([t, t, 1])
            self._late_run_open = True

    @property
    def realtime_late(self) -> int:
        """Real-time periods whose frame the companion did not answer within its share of the period."""
        return self.realtime_frames - self.realtime_answered

    companion_steps: int = 0
    bad_setpoints: int = 0
    handler_errors: int = 0
    reboots: int = 0

    def bad_packets(self, links) -> int:
        return self.bad_setpoints + sum(link.bad_packets for link in links)


class Autopilot:
    """The autopilot process (module docstring). `run(stop)` until `stop` is set."""

    def __init__(self, config: AutopilotConfig):
        self.config = config
        self.mission = config.mission
        if self.mission is not None:
            self.vehicle = mission_vehicle(self.mission)
        else:
            self.vehicle = load_vehicle()
        self.simulator = self._build_simulator(self.vehicle)
        self._solids_of = None  # the plan whose obstacles the simulator holds as solids (`_sync_solids`)
        if config.home is not None:
            self.home = LocalFrame(*config.home)
        elif self.mission is not None and self.mission.origin is not None:
            self.home = self.mission.origin
        else:
            self.home = LocalFrame(*DEFAULT_HOME)
        self._geodesy = streams.GeodeticConverter(self.home)
        from controllers.registry import controller_names

        self.system_id = (
            int(config.system_id) if config.system_id is not None else system_id_for_instance(config.instance)
        )
        if not 1 <= self.system_id <= MAX_SYSTEM_ID:
            raise ValueError(f"system id {self.system_id} outside 1..{MAX_SYSTEM_ID}")
        self.params = ParamStore(
            autopilot_params(
                self.vehicle, controller_names(), self.mission.controller if self.mission is not None else None
            )
            + px4_parameters(self.system_id)
            + GEOFENCE_PARAMS,
            on_change={
                "TR_ROPE_LEN": self._set_rope_length,
                "MPC_LAND_SPEED": self._set_land_speed,
                "MAV_SYS_ID": lambda value: "MAV_SYS_ID is fixed at start (tiltrotor autopilot --sys-id N)",
            },
        )
        self.geofence = Geofence(self.params, reach_m=self.vehicle.body.bounding_radius)
        self.manual = ManualControl(self.params, self.system_id)
        self._manual_refusal_announced = False
        self._companion_wall = -math.inf  # wall time of the companion's last HEARTBEAT
        self._deferred: list[tuple[Link, object]] = []  # messages that arrived while a frame waited for its setpoint
        self._companion_texts = StatusTextAssembler()
        self._bad_setpoint_log = RateLimitedLog(LOG, "bad setpoint")  # one line per second with the count
        self._handler_failures = FailureLog(LOG, "a message handler")  # the first with its traceback
        self.missions = MissionServer(
            system_id=self.system_id,
            validate=self._validate_upload,
            on_set_current=lambda seq: self.logic.set_current(seq),
            on_rejected=lambda text: self.logic.say(text, M.MAV_SEVERITY_WARNING),
            mission_state=lambda: self.logic.mission_state,
        )
        self.commands = CommandHandler(self)
        self.stats = AutopilotStats()
        self.ports = config.ports()
        self.links: list[Link] = []
        file_items = yaml_mission_items(self.mission, self.home) if self.mission is not None else ()
        file_id = plan_file_id(self.mission.source) if self.mission is not None else 0
        self.owner = MissionOwner(self, self.mission, file_items, file_id)  # the one plan (bridge.sitl.mission_owner)
        self._last_heartbeat_wall = -math.inf
        self._bad_setpoint_announced = False
        self.telemetry = None  # bridge.telemetry.sitl.AutopilotTelemetry (tiltrotor autopilot --zenoh / --record)
        self._statustext_id = 0
        self._reboot_requested = False
        self._rally_points: tuple[tuple[float, float], ...] = ()  # kept across reboots
        self.mode_changes: list[tuple[float, FlightMode, bool]] = []
        self._boot()

    def _boot(self) -> None:
        """What starts anew at every boot (launch and MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, `bridge.sitl.crash`):
        the plant at its initial state at t = 0, the stabiliser, the flight logic, the exchange with
        the companion. Parameters, links and the plan (mission, fence, rally lists) are kept."""
        self.simulator = self._build_simulator(self.vehicle)
        self._solids_of = None
        self.stabiliser = self._build_stabiliser(self.vehicle)
        self.logic = FlightLogic(self.params)
        self.logic.manual = self.manual
        self.logic.stick_floor_m = float(self.stabiliser.landing_setpoint(0.0, 0.0, 0.0).position[2])
        self.failsafes = LinkFailsafes(self.params, self.logic, self.manual)
        self.state = self._initial_state()
        self.logic.observe(self.state)
        self.logic.rally_points = self._rally_points
        self.owner.install()
        self._u_companion: np.ndarray | None = None  # the latest companion/offboard setpoint
        self._u_companion_usec = -1
        self._degraded = False  # lockstep fell back to real-time pacing after a time-out
        self._source = Source.IDLE
        self._last_heartbeat_sim = -math.inf
        self._anchor: tuple[float, float] | None = None  # (wall, simulated) of the real-time pacing
        # realtime --autostart: the first frame waits for its answer (module docstring)
        self._start_frame_pending = self.config.autostart and not self.config.lockstep
        self._outcome_announced = False
        self._deferred = []
        for link in self.links:
            link.schedule.restart()
        self._start_autostart()
        self.mode_changes.append((self.state.t, self.logic.mode, self.logic.armed))

    @property
    def crashed(self) -> bool:
        """The plant run ended (`bridge.sitl.crash`): nothing flies until a reboot."""
        return self.state.outcome is not None

    def request_reboot(self, params) -> tuple[int, str]:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (`bridge.sitl.crash.reboot_problem`): the reboot happens at
        the next period boundary, after the ACK."""
        problem = crash.reboot_problem(params, self.logic.armed, self.crashed)
        if problem is not None:
            return problem
        self._reboot_requested = True
        return M.MAV_RESULT_ACCEPTED, ""

    def reboot(self) -> None:
        """Restart the simulation (`bridge.sitl.crash`, module docstring)."""
        self._reboot_requested = False
        self.stats.reboots += 1
        t_end = self.state.t
        self._boot()
        LOG.warning(
            "rebooted at t = %.3f s: the plant restarts at its initial state (reboot %d)", t_end, self.stats.reboots
        )
        self.logic.say(
            f"Rebooted: the simulation restarts at t = 0 (reboot {self.stats.reboots})", M.MAV_SEVERITY_NOTICE
        )
        self._last_heartbeat_wall = -math.inf  # a heartbeat at once, with the new state

    # ------------------------------------------------------------------ construction
    def _build_simulator(self, vehicle) -> Simulator:
        if self.mission is not None:
            return mission_simulator(self.mission, vehicle, CONTROL_PERIOD_S)
        return Simulator(vehicle, period_s=CONTROL_PERIOD_S)

    def _build_stabiliser(self, vehicle):
        from controllers.stabiliser import Stabiliser, StabiliserTuning

        tuning = dataclasses.replace(StabiliserTuning(), v_down_max=float(self.params["MPC_LAND_SPEED"]))
        return Stabiliser(vehicle, tuning)

    def _initial_state(self):
        if self.mission is not None:
            return reset_to_initial(self.simulator, self.mission)
        return self.simulator.reset_on_ground(0.0, 0.0, 0.0)

    def _start_autostart(self) -> None:
        """--autostart: armed, MISSION at t = 0. Without it, a hover start holds armed (a disarmed
        aircraft cannot stay in the air) and a ground start waits disarmed."""
        if self.config.autostart:
            if self.logic.plan is None:
                raise ValueError("--autostart needs a mission (--mission FILE)")
            self.logic.start_armed(FlightMode.MISSION)
        elif not self.state.uav_on_ground:
            self.logic.start_armed(FlightMode.HOLD)
        self.logic.events.clear()

    def open_links(self) -> None:
        """Bind the three UDP links (UserError naming the address if one cannot be bound)."""
        p = self.ports
        try:
            self.links.append(Link("gcs", p.gcs_local, p.gcs_remote, "--gcs-local", self.system_id))
            self.links.append(Link("api", p.api_local, p.api_remote, "--api-local", self.system_id))
            self.links.append(Link("companion", p.companion, None, "--companion-url", self.system_id, keep_peer=True))
        except Exception:
            self.close()
            raise
        for link_id, link in enumerate(self.links):
            link.schedule = streams.StreamSchedule(link.kind)
            if self.config.signing_key is not None and link.kind in self.config.signed_links:
                link.enable_signing(self.config.signing_key, link_id)

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.links = []

    @property
    def companion_link(self) -> Link | None:
        return next((link for link in self.links if link.kind == "companion"), None)

    # ------------------------------------------------------------------ missions
    def seed(self) -> int:
        """The seed of the run (--seed, else the mission's, else 0)."""
        if self.config.seed is not None:
            return int(self.config.seed)
        return int(self.mission.seed) if self.mission is not None else 0

    def _validate_upload(self, mission_type: int, items: tuple[MissionItem, ...]) -> str | None:
        """Rally points become RTL destinations; a mission or fence replaces the plan
        (`bridge.sitl.mission_owner.MissionOwner.validate_upload`), or is refused with the reason."""
        if mission_type == M.MAV_MISSION_TYPE_RALLY:
            return self._set_rally(items)
        return self.owner.validate_upload(mission_type, items)

    def _set_rally(self, items: tuple[MissionItem, ...]) -> str | None:
        """Rally points (NAV_RALLY_POINT in a global frame) become RTL destinations."""
        points = []
        for item in items:
            if item.command != M.MAV_CMD_NAV_RALLY_POINT:
                return f"rally item {item.seq}: command {item.command} is not NAV_RALLY_POINT (5100)"
            if item.x == 0 and item.y == 0:
                return f"rally item {item.seq}: no position"
            if item.frame not in (
                M.MAV_FRAME_GLOBAL,
                M.MAV_FRAME_GLOBAL_INT,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ):
                return f"rally item {item.seq}: frame {item.frame} is not a global frame"
            east, north, _ = self.home.to_local(item.lat, item.lon, self.home.alt0)
            if math.hypot(float(east), float(north)) > 20_000:
                return f"rally item {item.seq}: {math.hypot(float(east), float(north)) / 1000:.1f} km from home"
            points.append((float(east), float(north)))
        self._rally_points = tuple(points)
        self.logic.rally_points = self._rally_points
        return None

    def mission_start(self, first: int):
        if self.logic.plan is None:
            return M.MAV_RESULT_DENIED, "no mission"
        if first > 0:
            self.set_current(first)
        return self.logic.set_mode(FlightMode.MISSION)

    def set_current(self, seq: int) -> bool:
        if not self.logic.set_current(seq):
            return False
        self.missions.current = seq
        return True

    @property
    def obstacles(self) -> tuple:
        """The obstacles of the plan (the uploaded fence's exclusions, or the file's)."""
        return self.owner.content.obstacles

    def _sync_solids(self) -> None:
        """The plant's solid obstacles are the plan's (`obstacles`: the file's, or an accepted upload's
        exclusion fences, which are solid too, docs/obstacles.md)."""
        content = self.owner.content
        if content is not self._solids_of:
            self._solids_of = content
            self.simulator.set_solids(content.obstacles)

    # ------------------------------------------------------------------ parameters with effect
    def _set_rope_length(self, value: float) -> str | None:
        if not self.state.uav_on_ground:
            return "TR_ROPE_LEN: the aircraft must rest on the ground (the plant restarts there)"
        vehicle = self.vehicle.with_rope_length(value)
        x, y, _, psi = (float(self.state.x_uav[UAV.q(n)]) for n in ("x", "y", "z", "psi"))
        simulator = self._build_simulator(vehicle)
        t = self.state.t
        self.vehicle, self.simulator = vehicle, simulator
        self._solids_of = None
        self.state = simulator.reset_on_ground(x, y, psi, t0=t)
        self.stabiliser = self._build_stabiliser(vehicle)
        self.logic.say(f"Rope length set to {value:.3f} m: plant and stabiliser rebuilt")
        return None

    def _set_land_speed(self, value: float) -> str | None:
        self.stabiliser.tuning = dataclasses.replace(self.stabiliser.tuning, v_down_max=float(value))
        return None

    # ------------------------------------------------------------------ messages
    def handle(self, link: Link, msg) -> None:
        kind = msg.get_type()
        try:
            if kind == "HEARTBEAT":
                if msg.get_srcComponent() == COMPANION_COMPONENT_ID:
                    self._companion_wall = time.monotonic()
                elif msg.type == M.MAV_TYPE_GCS:
                    self.failsafes.gcs_heartbeat(self.state.t)
            elif kind == "MANUAL_CONTROL":
                self._manual_control(msg)
            elif kind == "NAMED_VALUE_INT" and msg.get_srcComponent() == COMPANION_COMPONENT_ID:
                if param_name(msg.name) == PLAN_VALUE_NAME:
                    self.owner.companion_announced(int(msg.value))
                elif param_name(msg.name) == CONTROLLER_VALUE_NAME:
                    self.owner.companion_controller = int(msg.value)
            elif kind == "STATUSTEXT" and msg.get_srcComponent() == COMPANION_COMPONENT_ID:
                text = self._companion_texts.add(msg)
                if text is not None:  # routed to the ground stations, as PX4's MAVLink router does
                    self.logic.say(f"Companion: {text}", int(msg.severity))
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.commands.handle(link, msg)
            elif kind == "SET_ACTUATOR_CONTROL_TARGET":
                self._setpoint(link, msg)
            elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                self._position_target(link, msg)
            elif kind == "SET_MODE":
                self._set_mode_message(msg)
            elif kind.startswith("MISSION_"):
                self.missions.handle(link, msg)
            elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET") and not self._addressed(msg):
                pass  # another vehicle's (a ground station on the shared port writes to every vehicle)
            elif kind == "PARAM_REQUEST_LIST":
                for spec in self.params.specs:
                    link.send(self.params.param_value(link.mav, spec.name))
            elif kind == "PARAM_REQUEST_READ":
                self._param_read(link, msg)
            elif kind == "PARAM_SET":
                self._param_set(link, msg)
            elif kind == "TIMESYNC":
                if msg.tc1 == 0:
                    link.send(link.mav.timesync_encode(time.monotonic_ns(), msg.ts1))
            elif kind == "PING":
                if msg.target_system == 0:
                    link.send(link.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
            elif kind == "FILE_TRANSFER_PROTOCOL":
                if msg.target_system in (0, self.system_id) and msg.target_component in (0, 1):
                    self._ftp_nak(link, msg)
        except Exception as exc:  # noqa: BLE001 - one bad message must not end the flight
            self.stats.handler_errors += 1
            self._handler_failures.record(exc, f"handling {kind} from the {link.kind} link")

    def _addressed(self, msg) -> bool:
        """The message names this autopilot (its system or all systems, component 1 or all)."""
        return msg.target_system in (0, self.system_id) and msg.target_component in (0, 1)

    def _manual_control(self, msg) -> None:
        """MANUAL_CONTROL: sticks for POSCTL/ALTCTL (bridge.sitl.manual_control); a refusal is announced once."""
        reason = self.manual.receive(msg, self.state.t)
        if reason is not None and msg.target in (0, self.system_id) and not self._manual_refusal_announced:
            self._manual_refusal_announced = True
            self.logic.say(f"Manual control ignored: {reason}", M.MAV_SEVERITY_WARNING)

    def _setpoint(self, link: Link, msg) -> None:
        if msg.target_system not in (0, self.system_id):
            return
        try:
            u = decode_setpoint(msg, self.vehicle)
        except BadPacket as exc:
            self.stats.bad_setpoints += 1
            self._bad_setpoint_log.event(f"on the {link.kind} link: {exc}")
            if not self._bad_setpoint_announced:
                self._bad_setpoint_announced = True
                self.logic.say(f"Bad setpoint ignored: {exc}", M.MAV_SEVERITY_WARNING)
            return
        self._u_companion = u
        now_usec = time_usec_of(self.state.t)  # a time stamp from the future would keep a setpoint fresh forever
        self._u_companion_usec = min(int(msg.time_usec), now_usec) if link.kind == "companion" else now_usec
        self.logic.setpoint_received(self._u_companion_usec * 1e-6)

    def _position_target(self, link: Link, msg) -> None:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED: a position (and yaw) setpoint of B; a
        velocity-only setpoint becomes a point 1 s ahead at that velocity (decision: the stabiliser
        tracks positions). Anything else (accelerations only, other frames) is ignored and counted."""
        if msg.target_system not in (0, self.system_id):
            return  # another vehicle's (a shared GCS port)
        if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            self.stats.bad_setpoints += 1
            return
        mask = msg.type_mask
        position_given = not mask & (
            M.POSITION_TARGET_TYPEMASK_X_IGNORE
            | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
        )
        velocity_given = not mask & (
            M.POSITION_TARGET_TYPEMASK_VX_IGNORE
            | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
            | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
        )
        values = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw], dtype=float)
        if not np.all(np.isfinite(values[:6][[position_given] * 3 + [velocity_given] * 3])):
            self.stats.bad_setpoints += 1
            return
        if position_given:
            target = ned_to_enu([msg.x, msg.y, msg.z])
        elif velocity_given:
            target = self.state.xi_B + ned_to_enu([msg.vx, msg.vy, msg.vz]) * 1.0
        else:
            self.stats.bad_setpoints += 1
            return
        psi = float(self.state.x_uav[UAV.q("psi")])
        if not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE and math.isfinite(msg.yaw):
            psi = psi_from_yaw_ned(float(msg.yaw))
        self.logic.position_setpoint((*target, psi), self.state.t)

    def _set_mode_message(self, msg) -> None:
        """The legacy SET_MODE message (no ACK): PX4 custom modes only."""
        if msg.target_system not in (0, self.system_id) or not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return
        from bridge.sitl.protocol import decode_custom_mode, flight_mode_of_px4

        mode = flight_mode_of_px4(*decode_custom_mode(msg.custom_mode))
        if mode is None:
            self.logic.say("SET_MODE: mode not supported", M.MAV_SEVERITY_WARNING)
        else:
            self.logic.set_mode(mode)

    def _param_read(self, link: Link, msg) -> None:
        name = self.params.name_at(msg.param_index) if msg.param_index >= 0 else param_name(msg.param_id)
        if name is None or name not in self.params:
            LOG.debug(
                "%s link: PARAM_REQUEST_READ of unknown %r / %d", link.kind, param_name(msg.param_id), msg.param_index
            )
            return
        link.send(self.params.param_value(link.mav, name))

    def _param_set(self, link: Link, msg) -> None:
        name = param_name(msg.param_id)
        if name not in self.params:
            self.logic.say(f"Parameter {name} unknown", M.MAV_SEVERITY_WARNING)
            return
        spec = self.params.spec(name)
        value = decode_value(msg.param_value, spec.param_type)
        ok, reason = self.params.set(name, value, armed=self.logic.armed)
        if not ok:
            self.logic.say(f"Parameter refused: {reason}", M.MAV_SEVERITY_WARNING)
        for out in self.links:  # PX4 broadcasts the (new or unchanged) value
            out.send(self.params.param_value(out.mav, name))

    def _ftp_nak(self, link: Link, msg) -> None:
        payload = bytes(msg.payload)
        seq, session, opcode = struct.unpack_from("<HBB", payload, 0)
        reply = bytearray(251)
        struct.pack_into("<HBBBBBBI", reply, 0, (seq + 1) & 0xFFFF, session, FTP_NAK, 1, opcode, 0, 0, 0)
        reply[12] = FTP_ERROR_FILE_NOT_FOUND
        link.send(link.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)))

    def message_for(self, link: Link, msg_id: int):
        """One message on request (REQUEST_MESSAGE), None if not available."""
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return autopilot_version(link.mav)
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.missions.mission_current(link.mav, self.logic.mission_state)
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat(link)
        builder = streams.BUILDER_BY_ID.get(msg_id)
        return None if builder is None else builder(link.mav, self._snapshot())

    # ------------------------------------------------------------------ telemetry
    def _snapshot(self) -> streams.Snapshot:
        u = self.state.u
        f_max = self.vehicle.limits.u_max[:2].sum()
        return streams.Snapshot(
            self.state,
            self.logic.mode,
            self.logic.armed,
            crash.landed_state(self.state) if self.crashed else self.logic.landed_state(self.state),
            self.home,
            self._geodesy,
            self.logic.prearm_problem(self.state) is None,
            self.logic.armed_time_s,
            float(np.clip((u[0] + u[1]) / f_max, 0, 1)),
        )

    def _heartbeat(self, link: Link):
        return streams.heartbeat(
            link.mav, self.logic.mode, self.logic.armed, self.state.uav_on_ground, emergency=self.crashed
        )

    def _publish(self) -> None:
        snap = None
        t = self.state.t
        wall = time.monotonic()
        beat = wall - self._last_heartbeat_wall >= 1.0 or t - self._last_heartbeat_sim >= 1.0
        if beat:
            self._last_heartbeat_wall, self._last_heartbeat_sim = wall, t
        if self.telemetry is not None:  # the plant's topics of the telemetry table; never raises
            self.telemetry.step(t, self.state, self.logic.mode.name, self.logic.armed)
        for kind, *rest in self.logic.events:
            if kind == "statustext":
                self._statustext_id = self._statustext_id % 0xFFFF + 1
                if self.telemetry is not None:
                    self.telemetry.status(t, *rest)
            for link in self.links:
                if kind == "statustext":
                    for msg in statustext_chunks(link.mav, *rest, self._statustext_id):
                        link.send(msg)
                elif kind == "reached":
                    link.send(link.mav.mission_item_reached_encode(rest[0]))
                    link.send(self.missions.mission_current(link.mav, self.logic.mission_state))
        self.logic.events.clear()
        self.missions.current = self.logic.current_item if self.logic.plan is not None else self.missions.current
        for link in self.links:
            if beat:
                link.send(self._heartbeat(link))
                if self.crashed and link.remote is not None:  # sim time stopped: the status at 1 Hz wall
                    snap = snap or self._snapshot()
                    link.send(streams.sys_status(link.mav, snap))
                    link.send(streams.extended_sys_state(link.mav, snap))
            if link.remote is None:
                continue
            self.missions.poll(link)
            for msg_id in link.schedule.due(t):
                if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
                    link.send(self.missions.mission_current(link.mav, self.logic.mission_state))
                    continue
                snap = snap or self._snapshot()
                link.send(streams.BUILDER_BY_ID[msg_id](link.mav, snap))

    # ------------------------------------------------------------------ the loop
    def companion_connected(self) -> bool:
        return time.monotonic() - self._companion_wall <= COMPANION_TIMEOUT_S

    def poll(self, timeout: float = 0.0, defer: bool = False) -> None:
        """Handle every waiting message; wait up to `timeout` [wall s] for the first.

        defer: the state frame of this period is out and waits for its setpoint; what changes the
        autopilot's state (commands, mode and parameter changes, uploads: `deferred`) is handled at
        the start of the next period, so a mode change always takes effect at a period boundary,
        before the frame that shows it (the companion then starts a mission from the same state as
        the autopilot); setpoints, heartbeats and requests that only read are handled now."""
        if timeout > 0:
            try:
                select.select(self.links, [], [], timeout)
            except (OSError, ValueError):
                pass
        for link in self.links:
            for msg in link.receive():
                if defer and deferred(msg):
                    self._deferred.append((link, msg))
                else:
                    self.handle(link, msg)

    def _handle_deferred(self) -> None:
        deferred, self._deferred = self._deferred, []
        for link, msg in deferred:
            self.handle(link, msg)

    def _exchange(self) -> bool:
        """Send the state frame at t to the companion and (lockstep) wait for its answer.
        Returns whether a setpoint applies to this period."""
        link = self.companion_link
        t_usec = time_usec_of(self.state.t)
        connected = link is not None and link.remote is not None and self.companion_connected()
        if connected:
            frame = state_frame(self.state, self.logic.mode, self.logic.mission_time_s, self.owner.stamp())
            for msg in encode_state_frame(link.mav, frame):
                link.send(msg)
        if not connected:
            self._degraded = False
            return self._held_setpoint_fresh()
        if self._start_frame_pending:
            self._start_frame_pending = False
            return self._start_frame(t_usec) or self._held_setpoint_fresh()
        if not self.config.lockstep or self._degraded:
            # real-time pacing: give the companion part of this period to answer this frame (else the
            # setpoint of the previous frame would always be applied one period late), then hold
            answered = self._wait_setpoint(t_usec, REALTIME_ANSWER_FRACTION * CONTROL_PERIOD_S)
            self.stats.count_realtime_frame(self.state.t, answered)
            if answered and self._degraded:
                self._degraded = False
                LOG.info("lockstep resumed at t = %.3f s", self.state.t)
            return answered or self._held_setpoint_fresh()
        deadline = time.monotonic() + self.config.lockstep_timeout_s
        while self._u_companion_usec != t_usec:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.stats.lockstep_timeouts += 1
                self._degraded = True
                self._anchor = None
                LOG.warning(
                    "lockstep: no setpoint for t = %.3f s within %.2f s; pacing in real time",
                    self.state.t,
                    self.config.lockstep_timeout_s,
                )
                return self._held_setpoint_fresh()
            self.poll(remaining, defer=True)
        self.stats.lockstep_steps += 1
        return True

    def _start_frame(self, t_usec: int) -> bool:
        """Realtime --autostart: the first frame waits for its answer up to the lockstep time-out
        (the companion's controller reset), then the wall clock of the pacing starts at the answer."""
        answered = self._wait_setpoint(t_usec, self.config.lockstep_timeout_s)
        self.stats.count_realtime_frame(self.state.t, answered)
        if answered:
            self._anchor = (time.monotonic(), self.state.t)
            LOG.info("real time starts at t = %.3f s, the companion having answered its first frame", self.state.t)
        return answered

    def _wait_setpoint(self, t_usec: int, timeout_s: float) -> bool:
        """Handle messages until the setpoint answering the frame of t_usec arrived (or `timeout_s`)."""
        deadline = time.monotonic() + timeout_s
        self.poll(defer=True)
        while self._u_companion_usec != t_usec:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.poll(remaining, defer=True)
        return True

    def _held_setpoint_fresh(self) -> bool:
        """The last setpoint is held while younger than COM_OF_LOSS_T (simulated)."""
        return self._u_companion is not None and self.state.t - self._u_companion_usec * 1e-6 <= float(
            self.params["COM_OF_LOSS_T"]
        )

    def step(self) -> None:
        """One control period (module docstring)."""
        self._handle_deferred()
        self.poll()
        fresh = self._exchange()
        self.failsafes.update(self.state.t)
        decision = self.logic.decide(self.state, fresh)
        u = self._command(decision)
        if self.state.outcome is None:
            self._sync_solids()
            self.state = self.simulator.step(u)
        self.stats.steps += 1
        if self.state.outcome is not None and not self._outcome_announced:
            self._outcome_announced = True
            LOG.warning(
                "plant run ended at t = %.3f s: %s (%s)", self.state.t, self.state.outcome.value, self.state.detail
            )
            crash.announce(self.logic, self.state)
        self.geofence.check(self.state, self.logic)
        self.logic.observe(self.state)
        if self.mode_changes[-1][1:] != (self.logic.mode, self.logic.armed):
            self.mode_changes.append((self.state.t, self.logic.mode, self.logic.armed))
            LOG.info(
                "t = %.3f s: %s, %s", self.state.t, self.logic.mode.name, "armed" if self.logic.armed else "disarmed"
            )
        self._publish()

    def _command(self, decision: Decision) -> np.ndarray:
        source = decision.source
        if source is Source.COMPANION:
            self.stats.companion_steps += 1
            self._source = source
            return self._u_companion
        if source is Source.IDLE:
            self._source = source
            return np.zeros(4)
        meas = measure(self.state, NO_NOISE, None)
        if self._source is not Source.STABILISER:
            self.stabiliser.reset(meas)
        self._source = source
        if decision.reference is not None:  # the stick reference of POSCTL/ALTCTL, at the plant time
            command = self.stabiliser.update(self.state.t, meas, decision.reference)
        elif decision.follow_reference:
            command = self.stabiliser.update(decision.mission_time_s, meas, self.logic.plan.mission.reference)
        else:
            from controllers.stabiliser import Setpoint

            x, y, z, psi = decision.target
            setpoint = self.stabiliser.landing_setpoint(x, y, psi) if decision.landing else Setpoint((x, y, z), psi)
            self.stabiliser.set_setpoint(setpoint)
            command = self.stabiliser.update(self.state.t, meas)
        u = np.asarray(command.u, dtype=float)
        return u if np.all(np.isfinite(u)) else np.zeros(4)

    def _pace(self) -> None:
        """Real-time pacing (realtime mode, lockstep without companion or after a time-out)."""
        lockstepping = (
            self.config.lockstep
            and not self._degraded
            and self.companion_connected()
            and self.companion_link is not None
            and self.companion_link.remote is not None
        )
        if lockstepping:
            self._anchor = None
            return
        now = time.monotonic()
        if self._anchor is None:
            self._anchor = (now, self.state.t)
            return
        wall_target = self._anchor[0] + (self.state.t - self._anchor[1])
        if now - wall_target > REALTIME_SLACK_S:
            self._anchor = (now, self.state.t)
            return
        while True:
            remaining = wall_target - time.monotonic()
            if remaining <= 0:
                break
            self.poll(remaining)

    def _await_companion(self, stop: threading.Event, timeout_s: float) -> bool:
        """Hold the plant at t = 0 until a companion is connected (autostart: the mission is then
        flown by the companion from its first period, as `fly` flies it)."""
        deadline = time.monotonic() + timeout_s
        link = self.companion_link
        while not stop.is_set() and time.monotonic() < deadline:
            if self.companion_connected() and link is not None and link.remote is not None:
                return True
            self.poll(0.1)
            self._publish()
        LOG.warning("no companion within %.0f s: the mission starts with the built-in stabiliser", timeout_s)
        return False

    def run(self, stop: threading.Event, until_t: float | None = None) -> AutopilotStats:
        """Step until `stop` is set (or simulated time `until_t`, or, with `until_t`, the plant run ends).
        Without `until_t` the autopilot stays up after a crash, so ground stations see it."""
        from threadpoolctl import threadpool_limits

        if not self.links:
            self.open_links()
        with threadpool_limits(limits=1):
            self._publish()
            if self.config.autostart and not self._await_companion(stop, AUTOSTART_WAIT_S):
                self._start_frame_pending = False  # no companion at the start: real time as it comes
            while not stop.is_set() and (
                until_t is None or (self.state.t < until_t - 1e-9 and self.state.outcome is None)
            ):
                if self._reboot_requested:
                    self.reboot()
                if self.crashed:
                    self.idle()
                    continue
                self.step()
                self._pace()
        return self.stats

    def idle(self) -> None:
        """After a crash (`bridge.sitl.crash`): no plant step, no state frame; sleep in select() until
        a message or the next 1 Hz heartbeat, answer, publish."""
        self._handle_deferred()
        self._anchor = None
        next_beat = self._last_heartbeat_wall + 1.0 - time.monotonic()
        self.poll(min(crash.IDLE_POLL_S, max(next_beat, 0.0)))
        self._publish()


class StatusTextAssembler:
    """Joins the chunks of a MAVLink 2 STATUSTEXT (same id, chunk_seq 0, 1, ...; the last chunk
    shorter than 50 bytes); `add(msg)` returns the whole text once complete, else None."""

    def __init__(self):
        self._parts: dict[int, list[str]] = {}

    def add(self, msg) -> str | None:
        raw = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", errors="replace")
        chunk = raw.split("\x00", 1)[0]
        text_id = int(getattr(msg, "id", 0) or 0)
        if text_id == 0:
            return chunk
        parts = self._parts.setdefault(text_id, [])
        if int(getattr(msg, "chunk_seq", 0)) == 0:
            parts.clear()
        parts.append(chunk)
        if len(chunk.encode("utf-8")) < 50:
            return "".join(self._parts.pop(text_id))
        return None


def statustext_chunks(mav, severity: int, text: str, text_id: int) -> list:
    """STATUSTEXT messages of `text`: one if it fits in 50 bytes, else MAVLink 2 chunks (same id,
    chunk_seq 0, 1, ...; the last one shorter than 50 bytes, empty if the text fills the chunks)."""
    data = text.encode("utf-8", errors="replace")
    if len(data) <= 50:
        return [mav.statustext_encode(severity, data)]
    chunks = [data[k : k + 50] for k in range(0, len(data), 50)]
    if len(chunks[-1]) == 50:
        chunks.append(b"")
    return [mav.statustext_encode(severity, chunk, text_id, seq) for seq, chunk in enumerate(chunks)]


def yaml_mission_items(mission, home: LocalFrame) -> tuple[MissionItem, ...]:
    """Mission items describing a YAML mission for download: one per reference segment, at the
    segment's end point (of the tracked point): NAV_TAKEOFF for a take-off, NAV_LAND for a landing,
    NAV_WAYPOINT otherwise; altitudes above home (frame GLOBAL_RELATIVE_ALT_INT)."""
    ends: dict[int, tuple[float, str]] = {}
    for piece in mission.reference.pieces:
        if piece.segment is not None:
            ends[piece.segment] = (piece.t0 + piece.T, piece.label)
    items = []
    for seq, segment in enumerate(sorted(ends)):
        t_end, label = ends[segment]
        sample = mission.reference.at(t_end)
        x, y, z = (float(v) for v in sample.p)
        lat, lon, _ = home.to_geodetic(x, y, z)
        command = {"takeoff": M.MAV_CMD_NAV_TAKEOFF, "land": M.MAV_CMD_NAV_LAND}.get(label, M.MAV_CMD_NAV_WAYPOINT)
        yaw = psi_to_heading(float(sample.psi_d[0]))  # param4: compass heading [deg], as in a .plan
        items.append(
            MissionItem(
                seq,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command,
                param4=yaw,
                x=int(round(float(lat) * 1e7)),
                y=int(round(float(lon) * 1e7)),
                z=z,
                mission_type=M.MAV_MISSION_TYPE_MISSION,
            )
        )
    return tuple(items)

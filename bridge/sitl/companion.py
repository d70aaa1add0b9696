"""The companion computer: a `controllers.registry` controller flying the autopilot over MAVLink.

    tiltrotor companion [--mission FILE] [--controller NAME] [--connect udpout:127.0.0.1:14600]

It speaks first on the companion link (`bridge.sitl.protocol`): HEARTBEAT as
MAV_TYPE_ONBOARD_CONTROLLER, component 191 of its system (`--sys-id`, default 1 + instance; it
adopts the system id of the autopilot's first HEARTBEAT and addresses everything to it), at 1 Hz (wall clock; at 10 Hz until the first state
frame arrives, so a lockstep autopilot starting after it finds it within 0.1 s). It answers EVERY state frame
(ODOMETRY + DEBUG_FLOAT_ARRAY "TR_STATE" of one time_usec) with one SET_ACTUATOR_CONTROL_TARGET of
the same time_usec, so a lockstep autopilot never waits for it:

- MISSION mode: the controller's command along the mission's reference at the frame's mission time
  (`mission_time_s`), the controller run every `period_s` (held in between). The companion flies
  the autopilot's plan, never its own idea of it (`bridge.sitl.mission_owner` has the rule): it
  keeps a copy (`bridge.sitl.mission_sync`), loaded whenever the plan stamp of the state frames
  changes (the `--mission` file's reference and obstacles, or the uploaded mission and fence,
  downloaded with the mission protocol, home from HOME_POSITION), and at the first MISSION frame
  builds the mission flown from it and that frame's state (`bridge.sitl.flown_mission`: from the
  vehicle's position and velocity), as the autopilot does. Exclusion fences are obstacles: a
  controller that avoids obstacles (EMPC, REMPC) is rebuilt for new ones in the background,
  before the autopilot lets the mission start.
- OFFBOARD mode: the controller holds the position and yaw where OFFBOARD started (a constant
  reference of B), its time counted from then.
- any other mode: the hover trim input (the autopilot's built-in stabiliser flies; the answer only
  keeps the lockstep going).

Controller parameters: the companion runs `--controller` (else the mission's, else ltv-mpc) and sets
the autopilot's TR_CTRL to it when it first sees that parameter. A later change of TR_CTRL or of
TR_MPC_NP/NC/POS_ERR/ANG_ERR (e.g. from QGroundControl; the autopilot broadcasts PARAM_VALUE on
every link) rebuilds the controller the next time the companion is not flying: TR_CTRL indexes
`controllers.registry.controller_names()`, and TR_MPC_* values different from their defaults
override the chapter 3 MPC's tuning (`bridge.sitl.params.controller_overrides`: N_p, N_c, the
error bounds (3.48), the position and input weight scales). TR_ROPE_LEN different
from the model's rope length rebuilds the controller for the plant's rope (the autopilot takes
it only on the ground).

Measurement noise: the frame is the truth; the companion corrupts it with the mission's noise
(`plant.sensors.SensorNoise`) drawn from `numpy.random.default_rng(seed)`, in the order `fly` draws
(one measurement for `reset`, then one per control step), so `tiltrotor sitl --lockstep
--autostart` and `tiltrotor fly` with the same seed see the same noise. A downloaded mission has no
noise spec: measured exactly.

Robustness: a packet that does not decode, a frame that breaks the contract (`BadPacket`), a failed
download or a controller that raises never stops it: it is counted and logged, the previous command
(or the trim) is sent, and it goes on.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl import protocol
from bridge.sitl.flown_mission import flown_mission
from bridge.sitl.links import Link, parse_address
from bridge.sitl.mission_reference import MissionItem
from bridge.sitl.mission_sync import MissionSync
from bridge.sitl.params import CONTROLLER_OVERRIDES, controller_overrides
from bridge.sitl.protocol import Endpoint
from controllers.metrics import DiagnosticsRecord
from controllers.registry import make_controller
from missions.reference import ConstantReference
from plant.coordinates import LOAD, UAV, Perspective
from plant.rotations import wrap_angle
from plant.sensors import Measurement, SensorNoise

LOG = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 1.0  # [wall s]
HELLO_PERIOD_S = 0.1  # heartbeat period until the first state frame arrives [wall s]
REQUEST_TIMEOUT_S = 0.5  # mission protocol step time-out [wall s]
REQUEST_RETRIES = 4
DEFAULT_CONTROLLER = "ltv-mpc"
ROPE_PARAM = "TR_ROPE_LEN"  # rope length l [m]: the companion's model follows the plant's
# the autopilot's controller parameters: TR_CTRL, the chapter 3 MPC overrides
# (`bridge.sitl.params.CONTROLLER_OVERRIDES`) and the rope length
CONTROLLER_PARAMS = ("TR_CTRL", *CONTROLLER_OVERRIDES, ROPE_PARAM)
CHAPTER3_MPCS = ("lti-mpc", "lti-mpc-short", "ltv-mpc")


def companion_link(url: str, system_id: int = protocol.SYSTEM_ID) -> Link:
    """The companion's link to the autopilot's companion port `url` (udpout:HOST:PORT, or any form
    `bridge.sitl.links.parse_address` takes), from any free local port, as component 191 of
    `system_id` (the autopilot's MAV_SYS_ID);
    `UserError` naming --connect when the address is not one."""
    return Link(
        "autopilot",
        Endpoint("0.0.0.0", 0),
        parse_address(url, "--connect"),
        "--connect",
        system_id,
        component_id=protocol.COMPANION_COMPONENT_ID,
        connected=True,
    )


@dataclasses.dataclass
class CompanionStats:
    """What the companion did (logged at exit, returned by `run`)."""

    frames: int = 0
    setpoints: int = 0
    bad_frames: int = 0
    controller_errors: int = 0
    downloads: int = 0
    download_failures: int = 0
    step_times_s: list = dataclasses.field(default_factory=list)  # controller.update [s]
    preparation_times_s: list = dataclasses.field(default_factory=list)  # controller.prepare, after the setpoint [s]
    frame_times_s: list = dataclasses.field(default_factory=list)  # decode -> setpoint sent [s]
    tracked: list = dataclasses.field(default_factory=list)  # MISSION frames: [x, y, z, psi] of the tracked point
    reference: list = dataclasses.field(default_factory=list)  # the reference at their mission times
    # the controller's steps (limits, saturation, tube checks): `controllers.metrics.DiagnosticsRecord`
    control: DiagnosticsRecord | None = None

    def summary(self, bad_packets: int = 0) -> dict:
        from controllers.metrics import mse

        times = np.asarray(self.step_times_s) * 1e3
        frames = np.asarray(self.frame_times_s) * 1e3
        return {
            "mse": mse(np.array(self.tracked), np.array(self.reference)) if self.tracked else {},
            "mission_frames": len(self.tracked),
            "frames": self.frames,
            "setpoints": self.setpoints,
            "bad_frames": self.bad_frames,
            "bad_packets": bad_packets,
            "controller_errors": self.controller_errors,
            "downloads": self.downloads,
            "download_failures": self.download_failures,
            "controller_steps": int(times.size),
            "step_time_ms_p50": float(np.median(times)) if times.size else None,
            "step_time_ms_p99": float(np.percentile(times, 99)) if times.size else None,
            "preparation_time_ms_p99": (
                float(np.percentile(np.asarray(self.preparation_times_s) * 1e3, 99))
                if self.preparation_times_s
                else None
            ),
            "frame_time_ms_p50": float(np.median(frames)) if frames.size else None,
            "frame_time_ms_p99": float(np.percentile(frames, 99)) if frames.size else None,
            **(self.control.summary() if self.control is not None and self.control.u_cmd else {}),
        }


class Companion:
    """The companion's state machine, fed messages by `run` (module docstring)."""

    def __init__(
        self,
        link: Link,
        *,
        controller_name: str | None = None,
        mission=None,
        seed: int | None = None,
        overrides: dict | None = None,
        vehicle=None,
    ):
        from bridge.flight import mission_vehicle
        from plant.model import Model
        from plant.trim import hover_trim
        from plant.vehicle import load_vehicle

        self.link = link
        self.mission = mission
        self.vehicle = vehicle or (mission_vehicle(mission) if mission is not None else load_vehicle())
        self.controller_name = controller_name or (mission.controller if mission is not None else DEFAULT_CONTROLLER)
        if overrides is None and mission is not None and self.controller_name == mission.controller:
            overrides = mission.controller_overrides
        self._overrides = dict(overrides or {})
        self._explicit_controller = controller_name is not None
        self._obstacles: tuple = tuple(mission.obstacles) if mission is not None else ()
        self.controller = make_controller(self.controller_name, self.vehicle, self._overrides, self._obstacles)
        self.params: dict[str, float] = {}  # the autopilot's TR_* controller parameters, as last seen
        self._params_requested = False
        self._rebuild: tuple[str, dict] | None = None
        self._rope_l: float | None = None  # a new rope length to rebuild with
        self._announced: int | None = None
        self.seed = int(seed if seed is not None else (mission.seed if mission is not None else 0))
        self.noise = mission.noise if mission is not None else SensorNoise(enabled=False)
        self.rng = np.random.default_rng(self.seed)
        self.trim_u = hover_trim(Model(self.vehicle, Perspective.UAV), (0.0, 0.0, 0.0), 0.0).u.copy()
        self.stats = CompanionStats()
        self.home: tuple[float, float, float] | None = None
        self.autopilot_seen = False
        self.target_system = int(link.mav.srcSystem)  # the autopilot's system id (adopted from its HEARTBEAT)
        self._odometry: dict[int, Any] = {}
        self._active: protocol.FlightMode | None = None
        self._reference = None
        self._t_start = 0.0
        self._u = self.trim_u.copy()
        self._next_update_t = 0.0
        self._steps_per_update = max(1, round(self.controller.period_s / protocol.CONTROL_PERIOD_S))
        self._frames_since_update = 0
        self._on_frame_hooks: list[Callable] = []
        self.telemetry = None  # bridge.telemetry.sitl.CompanionTelemetry (tiltrotor companion --zenoh / --record)
        self._flown_mission = None  # the Mission of the reference flown (file or download), for telemetry
        self._command_obj = None  # the controller's Command of this frame (None: no update, True: it raised)
        self._command_prepared = True  # no controller step is waiting for its preparation
        self._last_time_usec = -1  # of the last state frame (a smaller one: the autopilot restarted)
        self._inbox: collections.deque = collections.deque()  # messages `_await` left for `receive`
        self._psi_measured: float | None = None  # the last measured yaw, continuous [rad]
        self.plan_revision_seen: int | None = None  # the plan revision of the latest state frame
        self.restarts = 0
        self.sync = MissionSync(self)

    # ------------------------------------------------------------------ messages
    def heartbeat(self) -> None:
        self.link.send(
            self.link.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE
            )
        )
        self.sync.announce()  # the plan revision it holds, with every heartbeat

    @property
    def flying(self) -> bool:
        """Whether it flies the vehicle now (MISSION or OFFBOARD started)."""
        return self._active is not None

    def use_controller(self, controller, obstacles: tuple) -> None:
        """Fly with `controller` (built for `obstacles`) from the next MISSION or OFFBOARD start."""
        self.controller, self._obstacles = controller, tuple(obstacles)
        self._steps_per_update = max(1, round(controller.period_s / protocol.CONTROL_PERIOD_S))

    def handle(self, msg) -> None:
        """Act on one message from the autopilot."""
        kind = msg.get_type()
        if kind == "ODOMETRY":
            self._odometry = {msg.time_usec: msg}
        elif kind == "DEBUG_FLOAT_ARRAY":
            odometry = self._odometry.pop(msg.time_usec, None)
            if odometry is None or not protocol.is_state_array(msg):
                return
            start = time.perf_counter()
            try:
                frame = protocol.decode_state_frame(odometry, msg)
                if not (np.all(np.isfinite(frame.x_uav)) and np.all(np.isfinite(frame.x_load))):
                    raise protocol.BadPacket("state frame with non-finite states")
            except (protocol.BadPacket, ValueError) as exc:
                self.stats.bad_frames += 1
                LOG.warning("bad state frame at %d us: %s", msg.time_usec, exc)
                return
            self.on_frame(frame)
            self.stats.frame_times_s.append(time.perf_counter() - start)
            self._prepare_next()
        elif kind == "HOME_POSITION":
            self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == protocol.AUTOPILOT_COMPONENT_ID:
            self.autopilot_seen = True
            if msg.get_srcSystem() != self.target_system:
                LOG.info("the autopilot is system %d: the companion joins it", msg.get_srcSystem())
                self.target_system = msg.get_srcSystem()
                self.link.mav.srcSystem = self.target_system
            if not self._params_requested:
                self._params_requested = True
                for name in CONTROLLER_PARAMS:
                    self.link.send(
                        self.link.mav.param_request_read_encode(
                            self.target_system, protocol.AUTOPILOT_COMPONENT_ID, name.encode(), -1
                        )
                    )
        elif kind == "PARAM_VALUE" and msg.get_srcComponent() == protocol.AUTOPILOT_COMPONENT_ID:
            self._param_value(msg)

    # ------------------------------------------------------------------ controller parameters
    def _param_value(self, msg) -> None:
        """Follow the autopilot's TR_CTRL / TR_MPC_* (PARAM_VALUE answers and broadcasts after a set).

        The first values seen are a baseline (the companion's controller comes from --controller or
        the mission; it sets TR_CTRL to it, `_announce_controller`); a later change takes effect,
        rebuilt the next time the companion is not flying (never mid-mission)."""
        from bridge.sitl.params import decode_value, param_name

        name = param_name(msg.param_id)
        if name not in CONTROLLER_PARAMS:
            return
        value = decode_value(msg.param_value, msg.param_type)
        first = name not in self.params
        changed = not first and self.params[name] != value
        self.params[name] = value
        if name == "TR_CTRL" and self._announced is not None:
            announced, self._announced = self._announced, None
            if value != announced:  # the autopilot refused our TR_CTRL (armed): nothing to rebuild
                LOG.info("the autopilot kept TR_CTRL = %s (this companion runs %s)", value, self.controller_name)
            return
        if name == ROPE_PARAM:
            if not math.isclose(float(value), self.vehicle.l, rel_tol=1e-6):
                self._rope_l = float(value)
                LOG.info("the plant's rope is %.3f m (model %.3f m); rebuilt when not flying", value, self.vehicle.l)
            return
        if first and name == "TR_CTRL":
            self._announce_controller(int(value), msg.param_type)
        if changed:
            desired = self.desired_controller()
            if desired is not None and desired != (self.controller_name, self._overrides):
                self._rebuild = desired
                LOG.info("controller parameters ask for %s %s; rebuilt when not flying", *desired)

    def _announce_controller(self, index: int, param_type: int) -> None:
        """Make the autopilot's TR_CTRL name the controller this companion runs (PARAM_SET)."""
        from bridge.sitl.params import encode_value
        from controllers.registry import controller_names

        names = controller_names()
        if self.controller_name not in names or names.index(self.controller_name) == index:
            return
        mine = names.index(self.controller_name)
        self.link.send(
            self.link.mav.param_set_encode(
                self.target_system,
                protocol.AUTOPILOT_COMPONENT_ID,
                b"TR_CTRL",
                encode_value(mine, param_type),
                param_type,
            )
        )
        self.params["TR_CTRL"] = mine
        self._announced = mine  # its PARAM_VALUE echo is no change, or a refusal

    def desired_controller(self) -> tuple[str, dict] | None:
        """(name, overrides) the TR_* parameters ask for (TR_CTRL indexes `controller_names()`; TR_MPC_*
        different from their defaults override the chapter 3 MPC tuning); None if TR_CTRL is unknown."""
        from controllers.registry import controller_names

        names = controller_names()
        index = self.params.get("TR_CTRL")
        if index is None or not 0 <= int(index) < len(names):
            return None
        name = names[int(index)]
        overrides = {}
        if name in CHAPTER3_MPCS:
            overrides = controller_overrides(self.params, self._param_defaults())
        return name, overrides

    def _param_defaults(self) -> dict:
        """The autopilot's parameter defaults as the float32 wire carries them (so a default reads as one)."""
        from bridge.sitl.params import REAL32, autopilot_params
        from controllers.registry import controller_names

        specs = autopilot_params(self.vehicle, controller_names(), None)
        return {
            spec.name: float(np.float32(spec.default)) if spec.param_type == REAL32 else spec.default for spec in specs
        }

    def _apply_rebuild(self) -> None:
        from plant.model import Model
        from plant.trim import hover_trim

        name, overrides = self._rebuild or (self.controller_name, self._overrides)
        vehicle = self.vehicle if self._rope_l is None else self.vehicle.with_rope_length(self._rope_l)
        self._rebuild = self._rope_l = None
        try:
            controller = make_controller(name, vehicle, overrides, self._obstacles)
            trim_u = hover_trim(Model(vehicle, Perspective.UAV), (0.0, 0.0, 0.0), 0.0).u.copy()
        except Exception as exc:  # noqa: BLE001 - a bad parameter combination keeps the old controller
            LOG.warning("cannot build controller %s %s (%s); keeping %s", name, overrides, exc, self.controller_name)
            return
        self.controller, self.controller_name, self._overrides = controller, name, dict(overrides)
        self.sync.announce()  # the autopilot checks missions against the controller that flies them
        self.vehicle, self.trim_u = vehicle, trim_u
        self._steps_per_update = max(1, round(controller.period_s / protocol.CONTROL_PERIOD_S))
        LOG.info("controller now %s %s, rope %.3f m", name, overrides, vehicle.l)

    # ------------------------------------------------------------------ the control loop
    def on_frame(self, frame: protocol.StateFrame) -> None:
        """Answer one state frame with one setpoint."""
        self.stats.frames += 1
        if frame.time_usec < self._last_time_usec:
            self._autopilot_restarted(frame)
        self._last_time_usec = frame.time_usec
        self.plan_revision_seen = frame.plan.revision
        self.sync.poll()  # a controller built for a new plan in the background
        mode = frame.flight_mode
        if (self._rebuild is not None or self._rope_l is not None) and not mode.flown_by_companion:
            self._apply_rebuild()
        if mode.flown_by_companion:
            if self._active is not mode:
                self._start(mode, frame)
            if mode is protocol.FlightMode.MISSION:
                self._record(frame)
            u = self._command(frame)
        else:
            if self._active is not None:
                LOG.info("%s ended at t = %.3f s (now %s)", self._active.name, frame.t, mode.name)
            self._active = None
            u = self.trim_u
        self.link.send(protocol.encode_setpoint(self.link.mav, frame.time_usec, u, self.vehicle, self.target_system))
        self.stats.setpoints += 1
        if self.telemetry is not None and mode.flown_by_companion:  # never raises
            updated, self._command_obj = self._command_obj, None
            self.telemetry.step(
                frame.t,
                self._reference,
                self._time(frame),
                getattr(self._reference, "tracks", "uav"),
                u,
                updated if updated is not True else None,
                error=updated is True,
            )
        for hook in self._on_frame_hooks:
            hook(frame, u)
        self.sync.on_frame(frame)  # after the answer: a lockstep autopilot goes on meanwhile

    def _record(self, frame: protocol.StateFrame) -> None:
        """The tracked point and its reference at this MISSION frame, for the MSE (3.67) of `fly`."""
        t = self._time(frame)
        duration = getattr(self._reference, "duration", math.inf)
        if not (math.isfinite(t) and t <= duration + 1e-9):
            return
        sample = self._reference.at(t)
        if self._reference.tracks == "load":
            actual = np.r_[frame.x_load[LOAD.qs("x_L", "y_L", "z_L")], frame.x_load[LOAD.q("psi_L")]]
        else:
            actual = np.r_[frame.x_uav[UAV.qs("x", "y", "z")], frame.x_uav[UAV.q("psi")]]
        self.stats.tracked.append(actual)
        self.stats.reference.append(np.r_[np.asarray(sample.p_d[0], dtype=float), float(sample.psi_d[0])])

    def _time(self, frame: protocol.StateFrame) -> float:
        if self._active is protocol.FlightMode.MISSION and math.isfinite(frame.mission_time_s):
            return frame.mission_time_s
        return frame.t - self._t_start

    def _measure(self, frame: protocol.StateFrame, t: float) -> Measurement:
        """The controller's measurement of a frame: the yaw made continuous (the wire's quaternion
        gives it wrapped to (-pi, pi]; the plant's, and so `tiltrotor fly`'s, is continuous, and a
        controller filtering the coordinates would see a 2 pi step at every crossing of pi), then the
        mission's noise."""
        x_uav = frame.x_uav.copy()
        i_psi = UAV.q("psi")
        if self._psi_measured is not None:
            x_uav[i_psi] = self._psi_measured + wrap_angle(float(x_uav[i_psi]) - self._psi_measured)
        self._psi_measured = float(x_uav[i_psi])
        return Measurement(
            t=t,
            x_uav=self.noise.corrupt(x_uav, UAV, self.rng),
            x_load=self.noise.corrupt(frame.x_load, LOAD, self.rng),
            rope_length=frame.rope_length,
        )

    def _start(self, mode: protocol.FlightMode, frame: protocol.StateFrame) -> None:
        """Entering MISSION or OFFBOARD: build the reference and reset the controller."""
        self._active = mode
        self._t_start = frame.t
        position = frame.x_uav[UAV.qs("x", "y", "z")]
        psi = float(frame.x_uav[UAV.q("psi")])
        if mode is protocol.FlightMode.MISSION:
            self._reference = self._mission_reference(frame)
        else:
            self._reference = None
        if self._reference is None:
            self._reference = ConstantReference(position, psi)
        t = self._time(frame)
        try:
            self.controller.reset(self._measure(frame, t), self._reference)
        except Exception as exc:  # noqa: BLE001
            self.stats.controller_errors += 1
            LOG.warning("controller %s reset failed: %s", self.controller_name, exc)
        self._next_update_t = -math.inf
        self._frames_since_update = self._steps_per_update
        LOG.info("%s started at t = %.3f s (%s reference)", mode.name, frame.t, type(self._reference).__name__)
        if self.telemetry is not None:
            mission = self._flown_mission if mode is protocol.FlightMode.MISSION else None
            self.telemetry.started(frame.t, mission, self.controller_name, self.seed, self.controller.period_s)

    def _command(self, frame: protocol.StateFrame) -> np.ndarray:
        if self._frames_since_update < self._steps_per_update:
            self._frames_since_update += 1
            return self._u
        self._frames_since_update = 1
        self._command_prepared = False
        t = self._time(frame)
        measurement = self._measure(frame, t)
        start = time.perf_counter()
        try:
            command = self.controller.update(t, measurement, self._reference)
            u = np.asarray(command.u, dtype=float)
            if u.shape != (4,) or not np.all(np.isfinite(u)):
                raise FloatingPointError(f"non-finite command {u}")
            self._u = u
            self._command_obj = command
            self._control_record().record(command.diagnostics, u)
        except Exception as exc:  # noqa: BLE001 - a failed controller never stops the companion
            self._command_obj = True  # telemetry: the controller raised this frame
            self.stats.controller_errors += 1
            LOG.warning("t=%.3f controller %s failed (%s); holding the previous command", t, self.controller_name, exc)
            self._control_record().record(None, self._u, raised=True)
        self.stats.step_times_s.append(time.perf_counter() - start)
        return self._u

    def _control_record(self) -> DiagnosticsRecord:
        """The stats' record of controller steps (made with the vehicle's actuator limits)."""
        if self.stats.control is None:
            self.stats.control = DiagnosticsRecord(self.vehicle.limits.u_min, self.vehicle.limits.u_max)
        return self.stats.control

    def _prepare_next(self) -> None:
        """The controller's preparation of its next step (`Controller.prepare`), after the setpoint
        of a frame that ran the controller was sent; a failure is counted, never raised."""
        if self._command_prepared or self._active is None:
            return
        self._command_prepared = True
        try:
            preparation = self.controller.prepare()
        except Exception as exc:  # noqa: BLE001 - update() prepares again if this failed
            self.stats.controller_errors += 1
            LOG.warning("controller %s preparation failed: %s", self.controller_name, exc)
            return
        if preparation is not None:
            self.stats.preparation_times_s.append(preparation.time_s)

    # ------------------------------------------------------------------ the plan
    def _mission_reference(self, frame: protocol.StateFrame):
        """The reference of the mission flown from this first MISSION frame: the autopilot's plan
        (loaded now if the stamp is newer than the copy held) from this frame's state."""
        if frame.plan.revision != self.sync.revision and not self.sync.load(frame.plan, wait=True):
            self.stats.download_failures += 1
            LOG.warning("no mission reference (plan revision %d not loaded); holding position", frame.plan.revision)
            return None
        try:
            mission = flown_mission(
                self.sync.content,
                frame.x_uav,
                frame.x_load,
                self.vehicle,
                from_time_s=frame.plan.from_time_s,
                controller=self.controller_name,
                seed=self.seed,
            )
        except Exception as exc:  # noqa: BLE001 - a mission that does not build is a hold, not a crash
            self.stats.download_failures += 1
            LOG.warning("no mission reference (%s); holding position", exc)
            return None
        if mission is None:
            LOG.warning("the autopilot holds no mission; holding position")
            return None
        LOG.info(
            "flying plan revision %d: %s, %.1f s of reference from (%s)",
            self.sync.revision,
            self.sync.content.describe(),
            mission.reference.duration,
            ", ".join(f"{v:.2f}" for v in mission.reference.at(0.0).p),
        )
        self._flown_mission = mission
        return mission.reference

    def _autopilot_restarted(self, frame: protocol.StateFrame) -> None:
        """The autopilot's time went back (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN restarted its plant): start
        over as this process did (noise generator reseeded, no mode active, the trim held)."""
        self.restarts += 1
        LOG.warning(
            "the autopilot restarted (time %.3f s -> %.3f s): starting over", self._last_time_usec * 1e-6, frame.t
        )
        self._active = None
        self.rng = np.random.default_rng(self.seed)
        self._u = self.trim_u.copy()
        self._odometry = {}
        self._psi_measured = None

    def receive(self, timeout: float = 0.0) -> list:
        """The messages to handle: those left over by `_await`, else what arrives within `timeout` [s]."""
        if self._inbox:
            out, self._inbox = list(self._inbox), collections.deque()
            return out
        return self.link.receive(timeout)

    def _await(self, match: Callable[[Any], bool], timeout: float):
        """The first message `match` accepts within `timeout` [wall s]; others are handled as usual
        (state frames arriving meanwhile are answered with the previous command); the messages that
        came with it stay queued for `receive`."""
        deadline = time.monotonic() + timeout
        while True:
            while self._inbox:
                msg = self._inbox.popleft()
                if match(msg):
                    return msg
                if msg.get_type() in ("ODOMETRY", "DEBUG_FLOAT_ARRAY"):
                    self._answer_holding(msg)
                else:
                    self.handle(msg)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._inbox.extend(self.link.receive(min(remaining, 0.05)))

    def _answer_holding(self, msg) -> None:
        if msg.get_type() == "ODOMETRY":
            self._odometry = {msg.time_usec: msg}
        elif msg.time_usec in self._odometry and protocol.is_state_array(msg):
            self.plan_revision_seen = int(msg.data[protocol.TrState.PLAN_REVISION])
            self._odometry.pop(msg.time_usec)
            self.stats.frames += 1
            self.link.send(
                protocol.encode_setpoint(self.link.mav, msg.time_usec, self._u, self.vehicle, self.target_system)
            )
            self.stats.setpoints += 1

    def _request(self, send: Callable[[], None], match: Callable[[Any], bool], what: str):
        for _ in range(REQUEST_RETRIES):
            send()
            msg = self._await(match, REQUEST_TIMEOUT_S)
            if msg is not None:
                return msg
        raise TimeoutError(f"no answer to {what} from the autopilot")

    def download(self, mission_type: int) -> list[MissionItem]:
        """The items of `mission_type` (0 mission, 1 fence) by the mission protocol (download)."""
        mav = self.link.mav
        target = (self.target_system, protocol.AUTOPILOT_COMPONENT_ID)
        count = self._request(
            lambda: self.link.send(mav.mission_request_list_encode(*target, mission_type)),
            lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == mission_type,
            f"MISSION_REQUEST_LIST (type {mission_type})",
        ).count
        items = []
        for seq in range(count):
            msg = self._request(
                lambda seq=seq: self.link.send(mav.mission_request_int_encode(*target, seq, mission_type)),
                lambda m, seq=seq: (
                    m.get_type() == "MISSION_ITEM_INT" and m.seq == seq and m.mission_type == mission_type
                ),
                f"MISSION_REQUEST_INT {seq} (type {mission_type})",
            )
            items.append(MissionItem.of(msg))
        self.link.send(mav.mission_ack_encode(*target, mavlink2.MAV_MISSION_ACCEPTED, mission_type))
        return items

    def request_home(self) -> tuple[float, float, float]:
        """The autopilot's home (lat deg, lon deg, alt m AMSL), asked with REQUEST_MESSAGE(HOME_POSITION)."""
        if self.home is not None:
            return self.home
        mav = self.link.mav
        msg = self._request(
            lambda: self.link.send(
                mav.command_long_encode(
                    self.target_system,
                    protocol.AUTOPILOT_COMPONENT_ID,
                    mavlink2.MAV_CMD_REQUEST_MESSAGE,
                    0,
                    mavlink2.MAVLINK_MSG_ID_HOME_POSITION,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            ),
            lambda m: m.get_type() == "HOME_POSITION",
            "REQUEST_MESSAGE(HOME_POSITION)",
        )
        self.handle(msg)
        return self.home


def run(companion: Companion, stop: threading.Event, max_frames: int | None = None) -> CompanionStats:
    """Serve the link until `stop` is set (or `max_frames` frames were answered)."""
    last_heartbeat = -math.inf
    while not stop.is_set():
        now = time.monotonic()
        period = HEARTBEAT_PERIOD_S if companion.stats.frames else HELLO_PERIOD_S
        if now - last_heartbeat >= period:
            companion.heartbeat()
            last_heartbeat = now
        for msg in companion.receive(0.05):
            try:
                companion.handle(msg)
            except Exception as exc:  # noqa: BLE001 - nothing a peer sends stops the companion
                companion.stats.bad_frames += 1
                LOG.warning("could not handle %s: %s", msg.get_type(), exc)
        if max_frames is not None and companion.stats.frames >= max_frames:
            break
    return companion.stats

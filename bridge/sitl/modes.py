"""Modes, arming, pre-arm checks, mission sequencing and failsafes of the autopilot.

`FlightLogic` is the autopilot's brain without I/O: commands and mode requests go in, and once
per control period `decide(state, setpoint_fresh)` says who flies the next period:

- `Source.IDLE`: disarmed, or armed and resting on the ground in HOLD/READY: u = 0 (motors off).
- `Source.STABILISER`: the built-in stabiliser (`controllers.stabiliser.Stabiliser`) flies
  TAKEOFF, HOLD, LAND, RTL, and MISSION when no companion is flying it (then it follows the
  mission's reference, lifted by the rope length if the mission tracks the load).
- `Source.COMPANION`: the companion's setpoint, in MISSION and OFFBOARD when fresh.

Mode behaviour (PX4's, simplified; B's position, thesis ENU, home at the origin on the ground):
- TAKEOFF: climbs at the current (x, y, psi) to MIS_TAKEOFF_ALT (or the command's altitude), then
  HOLD there (PX4 does the same).
- HOLD (AUTO.LOITER): holds the position at entry; on the ground it idles.
- LAND: descends at MPC_LAND_SPEED below the position at entry (load set down first).
- RTL: climbs to RTL_RETURN_ALT if lower, flies above the closest of home and the rally points
  (PX4's RTL_TYPE 0), then lands there.
- MISSION: mission time 0 is when MISSION starts armed (selected while disarmed, it starts at
  arming; the mission time is NaN while disarmed). Every start rebuilds the mission flown from
  where the vehicle is and how it moves (`plan_factory`: `bridge.sitl.mission_owner`; a file's
  mission resumes at the current item, an uploaded one starts at item 0, as the companion builds
  it the same way), and may be refused first by `mission_gate` (the companion has not loaded the
  plan yet); items are reached at their end times; when the reference ends the mission is
  COMPLETE and the mode becomes HOLD unless the last item is a landing (then it lands).
- OFFBOARD: only entered with fresh setpoints (as PX4 refuses it otherwise): the companion's
  actuator setpoints, or position setpoints (SET_POSITION_TARGET_LOCAL_NED, e.g. MAVSDK's
  Offboard `set_position_ned`) that the stabiliser flies.
- POSCTL, ALTCTL (PX4 Position, Altitude): the stabiliser follows the stick reference of
  `bridge.sitl.manual_control` (sticks as velocity setpoints); entered only while MANUAL_CONTROL
  is fresh (PX4 refuses a mode that needs manual control without it). Stale sticks read as centred
  (hold); the RC-loss failsafe (`bridge.sitl.failsafes`) decides what happens next. On the ground,
  with the stick reference not asking to climb, the motors are off.
- Offboard loss: in MISSION/OFFBOARD, once the companion flew this mode, no fresh setpoint for
  COM_OF_LOSS_T simulated seconds -> HOLD (STATUSTEXT), then after COM_OBL_HOLD_T the action of
  COM_OBL_RC_ACT (PX4 values: 0 position/5 hold: stay; 3 return; 4 land).
- Link-loss failsafes (RC loss, ground-station loss): `bridge.sitl.failsafes` switches modes through
  `failsafe_mode`; `mode_serial` counts every mode entry so it can tell a user's mode change.
- TAKEOFF while disarmed on the ground is accepted and waits for arming (PX4: QGroundControl's
  take-off sends NAV_TAKEOFF, then arms once it is accepted).
- Landed detection: the plant's `uav_on_ground`; after touching down from flight the vehicle
  disarms after COM_DISARM_LAND.
Disarming in the air is refused unless forced (param2 = 21196, as PX4).

Every time here is simulated time [s].
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
import re

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl.manual_control import StickReference, Sticks
from bridge.sitl.params import OBL_HOLD, OBL_LAND, OBL_POSITION, OBL_RETURN, ParamStore
from bridge.sitl.protocol import CONTROL_PERIOD_S, FlightMode
from plant.coordinates import UAV

LOG = logging.getLogger(__name__)
M = mavlink2
FORCE_DISARM = 21196
TAKEOFF_TOLERANCE_M = 0.15  # altitude error at which a take-off is complete [m]
RTL_TOLERANCE_M = 0.3  # horizontal error at which RTL starts landing [m]


class Source(enum.Enum):
    """Who flies the next control period."""

    IDLE = "idle"
    STABILISER = "stabiliser"
    COMPANION = "companion"


class RtlPhase(enum.Enum):
    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


@dataclasses.dataclass(frozen=True)
class Decision:
    """The outcome of `FlightLogic.decide`: source, the stabiliser's target (position ENU [m], psi
    [rad]) or the mission reference it follows at `mission_time_s`."""

    source: Source
    target: tuple[float, float, float, float] | None = None  # x, y, z, psi (stabiliser setpoint)
    landing: bool = False  # target is a landing setpoint (descend through the ground)
    follow_reference: bool = False  # stabiliser follows the mission reference at mission_time_s
    mission_time_s: float = math.nan
    reference: object | None = None  # stabiliser follows this reference at the plant time (sticks)


@dataclasses.dataclass(frozen=True)
class MissionPlan:
    """A mission as the logic needs it: the `missions.Mission`, when each item is reached (end time
    [s] of its last reference piece; NaN for items without a piece) and whether it ends landing."""

    mission: object
    item_end_times: tuple[float, ...]
    ends_landing: bool
    first_item: int = 0  # the item the mission flown from this plan starts at (earlier ones were reached)

    @property
    def duration(self) -> float:
        return float(self.mission.reference.duration)

    def start_time(self, seq: int) -> float:
        """Mission time at which item `seq` starts: the end of the latest earlier item."""
        earlier = [t for t in self.item_end_times[:seq] if math.isfinite(t)]
        return max(earlier) if earlier else 0.0


_ITEM_INDEX = re.compile(r"\[(\d+)\]\s*$")


def item_end_times(mission, n_items: int) -> tuple[float, ...]:
    """For each item k (0 .. n_items-1) the end time of the last reference piece whose segment
    came from item k, read from `mission.segment_origins` ("...mission.items[k]" or
    "reference.segments[k]"); NaN where no piece came from an item."""
    ends = [math.nan] * n_items
    origins = getattr(mission, "segment_origins", ()) or ()
    for piece in mission.reference.pieces:
        if piece.segment is None or piece.segment >= len(origins):
            continue
        match = _ITEM_INDEX.search(origins[piece.segment])
        if match is None:
            continue
        k = int(match.group(1))
        if 0 <= k < n_items:
            end = piece.t0 + piece.T
            ends[k] = end if math.isnan(ends[k]) else max(ends[k], end)
    return tuple(ends)


class FlightLogic:
    """The autopilot's state machine (module docstring). `events` collects what to announce:
    ("statustext", severity, text) and ("reached", seq)."""

    def __init__(self, params: ParamStore, ground_height: float = 0.0):
        self.params = params
        self.ground_height = float(ground_height)
        self.armed = False
        self.mode = FlightMode.READY
        self.plan: MissionPlan | None = None
        self.plan_factory = None  # state -> MissionPlan: the mission flown from where MISSION starts
        self.mission_gate = None  # () -> (MAV_RESULT, reason) | None: may MISSION start now (the companion's plan)
        self.events: list[tuple] = []
        self.mission_state = M.MISSION_STATE_NO_MISSION
        self.current_item = 0
        self._mission_t0 = 0.0  # simulated time at which mission time was `_mission_offset`
        self._mission_offset = 0.0
        self._reached: set[int] = set()
        self._target: tuple[float, float, float, float] | None = None
        self._landing = False
        self._rtl_phase = RtlPhase.CLIMB
        self._rtl_xy = (0.0, 0.0)
        self.rally_points: tuple[tuple[float, float], ...] = ()  # (x, y) [m] of the uploaded rally points
        self._companion_flew = False
        self._last_setpoint_t = -math.inf
        self._position_target: tuple[float, float, float, float] | None = None  # OFFBOARD position setpoint
        self._position_t = -math.inf
        self._mode_entered_t = 0.0
        self._failsafe_hold_t: float | None = None
        self._airborne = False
        self._landed_since: float | None = None
        self._t = 0.0
        self._state = None
        self.armed_time_s = 0.0
        self.manual = None  # bridge.sitl.manual_control.ManualControl (set by the autopilot)
        self.stick_floor_m = ground_height - 0.2  # lowest stick reference of B [m] (the landing setpoint)
        self._stick_reference = None
        self.mode_serial = 0  # counts mode entries (failsafes tell a user's mode change by it)

    # ------------------------------------------------------------------ helpers
    def say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        LOG.info("%s", text)
        self.events.append(("statustext", severity, text))

    def _pose(self, state) -> tuple[float, float, float, float]:
        x = state.x_uav
        return (float(x[UAV.q("x")]), float(x[UAV.q("y")]), float(x[UAV.q("z")]), float(x[UAV.q("psi")]))

    @property
    def mission_time_s(self) -> float:
        """Mission time [s] while MISSION runs (NaN otherwise)."""
        if self.mode is not FlightMode.MISSION or self.plan is None or not self.armed:
            return math.nan
        return self._mission_offset + (self._t - self._mission_t0)

    def landed_state(self, state) -> int:
        if state.uav_on_ground and not (self.armed and self.mode is FlightMode.TAKEOFF):
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.mode is FlightMode.LAND or (self.mode is FlightMode.RTL and self._rtl_phase is RtlPhase.LAND):
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def prearm_problem(self, state) -> str | None:
        """Why the vehicle may not arm now (None: it may)."""
        if state is None:
            return "no plant state yet"
        if state.outcome is not None:
            return f"the plant run ended ({state.outcome.value}: {state.detail}); reboot to fly again"
        if not np.all(np.isfinite(state.x_uav)):
            return "state estimate not finite"
        if self.mode is FlightMode.MISSION and self.plan is None:
            return "MISSION mode without a mission"
        if self.mode is FlightMode.OFFBOARD and not self._setpoint_fresh():
            return "OFFBOARD mode without offboard setpoints"
        return None

    def _setpoint_fresh(self) -> bool:
        return self._t - self._last_setpoint_t <= float(self.params["COM_OF_LOSS_T"])

    # ------------------------------------------------------------------ commands
    def arm(self) -> tuple[int, str]:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED, ""
        problem = self.prearm_problem(self._state)
        if problem:
            self.say(f"Arming denied: {problem}", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_DENIED, problem
        self.armed = True
        self._airborne = not self._state.uav_on_ground
        self._landed_since = None
        if self.mode is FlightMode.READY:
            self.mode = FlightMode.HOLD
            self._hold_here()
        self.say("Armed")
        if self.mode is FlightMode.MISSION:  # armed in MISSION (PX4: the mission starts now): time 0 now
            if self._gate() is None and self._rebuild_plan() is None:
                self._start_mission()
            else:
                self._enter(FlightMode.HOLD)
                self._hold_here()
        return M.MAV_RESULT_ACCEPTED, ""

    def disarm(self, force: bool = False) -> tuple[int, str]:
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED, ""
        if self._state is not None and not self._state.uav_on_ground and not force:
            self.say("Disarming denied: not landed", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_DENIED, "not landed"
        self._disarm("Disarmed")
        return M.MAV_RESULT_ACCEPTED, ""

    def start_armed(self, mode: FlightMode) -> tuple[int, str]:
        """Start armed in `mode` without pre-arm checks (--autostart, hover starts), before the first period."""
        self.armed = True
        self._airborne = not self._state.uav_on_ground
        self._landed_since = None
        return self.set_mode(mode)

    def force_disarm(self, text: str) -> None:
        """Disarm whatever the state (the plant run ended)."""
        if self.armed:
            self._disarm(text)

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.mode = FlightMode.READY
        self._target = None
        self._failsafe_hold_t = None
        self._companion_flew = False
        self.say(text)

    def takeoff(self, altitude_amsl: float | None, home_alt: float) -> tuple[int, str]:
        """NAV_TAKEOFF: param7 AMSL altitude, NaN -> MIS_TAKEOFF_ALT above home. Disarmed it is
        accepted on the ground only and waits for arming (PX4)."""
        if not self.armed and not (self._state is not None and self._state.uav_on_ground):
            self.say("Takeoff denied: disarmed", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED, "disarmed"
        z = (
            float(self.params["MIS_TAKEOFF_ALT"])
            if altitude_amsl is None or not math.isfinite(altitude_amsl)
            else float(altitude_amsl) - home_alt
        )
        if z <= self.ground_height + 0.2:
            return M.MAV_RESULT_DENIED, f"take-off altitude {z:.2f} m above home is too low"
        x, y, _, psi = self._pose(self._state)
        self._enter(FlightMode.TAKEOFF)
        self._target = (x, y, self.ground_height + z, psi)
        self._landing = False
        self.say(f"Takeoff to {z:.2f} m" + ("" if self.armed else " once armed"))
        return M.MAV_RESULT_ACCEPTED, ""

    def set_mode(self, mode: FlightMode) -> tuple[int, str]:
        """A mode request (DO_SET_MODE, NAV_LAND, NAV_RETURN_TO_LAUNCH, MISSION_START)."""
        if mode is self.mode and mode is not FlightMode.MISSION:
            return M.MAV_RESULT_ACCEPTED, ""
        if mode is FlightMode.TAKEOFF:
            return self.takeoff(None, 0.0)
        if mode is FlightMode.MISSION and self.plan is None:
            self.say("Mission mode denied: no mission", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED, "no mission"
        if mode is FlightMode.MISSION:
            refusal = self._gate()
            if refusal:
                return refusal
            problem = self._rebuild_plan()
            if problem:
                return M.MAV_RESULT_DENIED, problem
        if mode is FlightMode.OFFBOARD and not self._setpoint_fresh():
            self.say("Offboard denied: no offboard setpoints", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED, "no setpoints"
        if mode.manual and not (self.manual is not None and self.manual.fresh(self._t)):
            self.say(f"{mode.name} denied: no manual control input", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED, "no manual control input"
        if mode in (FlightMode.LAND, FlightMode.RTL) and not self.armed:
            return M.MAV_RESULT_DENIED, "disarmed"
        if mode is FlightMode.READY:
            mode = FlightMode.HOLD
        self._enter_from_here(mode)
        if mode is FlightMode.MISSION:
            self._start_mission()
        return M.MAV_RESULT_ACCEPTED, ""

    def _gate(self) -> tuple[int, str] | None:
        """The mission gate's refusal of a MISSION start now (announced), None if it may start."""
        refusal = self.mission_gate() if self.mission_gate is not None else None
        if refusal:
            self.say(f"Mission start refused: {refusal[1]}", M.MAV_SEVERITY_WARNING)
        return refusal

    def _rebuild_plan(self) -> str | None:
        """The mission flown starts where the vehicle is, as it moves (`bridge.sitl.flown_mission`): rebuild it."""
        if self.plan_factory is None:
            return None
        try:
            plan = self.plan_factory(self._state)
        except Exception as exc:  # noqa: BLE001 - a mission that does not convert is refused
            self.say(f"Mission denied: {exc}", M.MAV_SEVERITY_WARNING)
            return str(exc)
        self.plan = plan
        self.current_item = plan.first_item
        self._reached = set(range(plan.first_item))
        self.mission_state = M.MISSION_STATE_NOT_STARTED
        return None

    def _enter(self, mode: FlightMode) -> None:
        if (
            self.mode is FlightMode.MISSION
            and mode is not FlightMode.MISSION
            and self.mission_state == M.MISSION_STATE_ACTIVE
        ):
            self.mission_state = M.MISSION_STATE_PAUSED
        self.mode = mode
        self.mode_serial += 1
        self._mode_entered_t = self._t
        self._companion_flew = False
        self._stick_reference = None  # a manual mode starts its stick reference where the aircraft is
        if mode is not FlightMode.HOLD:
            self._failsafe_hold_t = None

    def failsafe_mode(self, mode: FlightMode) -> None:
        """Enter HOLD (here), RTL or LAND (here) for a link-loss failsafe (`bridge.sitl.failsafes`)."""
        if not self.armed:
            return
        self._enter_from_here(mode)

    def _enter_from_here(self, mode: FlightMode) -> None:
        """Enter `mode`; HOLD and LAND take their target here, RTL starts with its climb."""
        self._enter(mode)
        if mode is FlightMode.HOLD:
            self._hold_here()
        elif mode is FlightMode.LAND:
            self._land_here()
        elif mode is FlightMode.RTL:
            self._rtl_phase = RtlPhase.CLIMB
            self._rtl_targets()

    def hold_at(self, x: float, y: float, z: float, psi: float) -> tuple[int, str]:
        """HOLD at (x, y, z) [m] (B, thesis ENU) facing psi [rad] (MAV_CMD_DO_REPOSITION)."""
        if not self.armed:
            return M.MAV_RESULT_DENIED, "disarmed"
        self._enter(FlightMode.HOLD)
        self._target = (float(x), float(y), max(float(z), self.ground_height + 0.3), float(psi))
        self._landing = False
        return M.MAV_RESULT_ACCEPTED, ""

    def _hold_here(self) -> None:
        x, y, z, psi = self._pose(self._state)
        self._target = (x, y, z, psi)
        self._landing = False

    def _land_here(self) -> None:
        x, y, _, psi = self._pose(self._state)
        self._target = (x, y, self.ground_height, psi)
        self._landing = True

    def _rtl_targets(self) -> None:
        x, y, z, psi = self._pose(self._state)
        z_rtl = self.ground_height + float(self.params["RTL_RETURN_ALT"])
        if self._rtl_phase is RtlPhase.CLIMB:
            # the closest of home and the rally points (PX4's RTL_TYPE 0)
            options = [(0.0, 0.0), *self.rally_points]
            self._rtl_xy = min(options, key=lambda p: math.hypot(p[0] - x, p[1] - y))
            self._target, self._landing = (x, y, max(z, z_rtl), psi), False
        elif self._rtl_phase is RtlPhase.RETURN:
            self._target, self._landing = (*self._rtl_xy, max(z, z_rtl), psi), False
        else:
            self._target, self._landing = (*self._rtl_xy, self.ground_height, psi), True

    # ------------------------------------------------------------------ missions
    def set_plan(self, plan: MissionPlan | None) -> None:
        """A new mission (or none); a running mission is left for HOLD."""
        if self.mode is FlightMode.MISSION:
            self.say("Mission replaced: holding", M.MAV_SEVERITY_WARNING)
            self._enter(FlightMode.HOLD)
            self._hold_here()
        self.plan = plan
        self.plan_factory = None
        self.current_item = 0
        self._reached = set()
        self.mission_state = M.MISSION_STATE_NO_MISSION if plan is None else M.MISSION_STATE_NOT_STARTED

    def set_current(self, seq: int) -> bool:
        if self.plan is None or not 0 <= seq < len(self.plan.item_end_times):
            return False
        self.current_item = seq
        self._reached = {k for k in self._reached if k < seq}
        if self.mode is FlightMode.MISSION:
            self._mission_offset = self.plan.start_time(seq)
            self._mission_t0 = self._t
        elif self.mission_state == M.MISSION_STATE_COMPLETE:
            self.mission_state = M.MISSION_STATE_NOT_STARTED
        return True

    def _start_mission(self) -> None:
        if self.mission_state == M.MISSION_STATE_COMPLETE:
            self.current_item = 0
            self._reached = set()
        self._mission_offset = self.plan.start_time(self.current_item)
        self._mission_t0 = self._t
        self.mission_state = M.MISSION_STATE_ACTIVE
        self._target = None
        self.say(f"Mission started at item {self.current_item} (t = {self._mission_offset:.2f} s)")

    def _advance_mission(self) -> None:
        t_m = self.mission_time_s
        for k, end in enumerate(self.plan.item_end_times):
            if k in self._reached or not math.isfinite(end) or t_m + 1e-9 < end:
                continue
            self._reached.add(k)
            self.events.append(("reached", k))
        pending = [k for k, end in enumerate(self.plan.item_end_times) if k not in self._reached and math.isfinite(end)]
        n = len(self.plan.item_end_times)
        self.current_item = pending[0] if pending else n - 1
        if t_m + 1e-9 >= self.plan.duration:
            for k in range(n):
                if k not in self._reached:
                    self._reached.add(k)
                    self.events.append(("reached", k))
            self.mission_state = M.MISSION_STATE_COMPLETE
            self.current_item = n - 1
            if self.plan.ends_landing and self._state.uav_on_ground:
                self.say("Mission complete: landed")
                self._enter(FlightMode.LAND)
                self._land_here()
            elif self.plan.ends_landing:
                self.say("Mission complete: landing")
                self._enter(FlightMode.LAND)
                self._land_here()
            else:
                self.say("Mission complete: holding")
                self._enter(FlightMode.HOLD)
                self._hold_here()

    # ------------------------------------------------------------------ the period
    def setpoint_received(self, t: float) -> None:
        """A companion/offboard setpoint arrived for simulated time t."""
        self._last_setpoint_t = max(self._last_setpoint_t, t)

    def position_setpoint(self, target: tuple[float, float, float, float], t: float) -> None:
        """An OFFBOARD position setpoint (x, y, z of B [m], psi [rad], thesis ENU) at simulated time t
        (SET_POSITION_TARGET_LOCAL_NED from MAVSDK's Offboard plugin); the stabiliser flies it."""
        self._position_target = tuple(float(v) for v in target)
        self._position_t = t
        self.setpoint_received(t)

    def _position_fresh(self) -> bool:
        return self._position_target is not None and self._t - self._position_t <= float(self.params["COM_OF_LOSS_T"])

    def observe(self, state) -> None:
        """The plant state at the start of a period (before `decide`)."""
        if self._state is not None and self.armed:
            self.armed_time_s += max(0.0, state.t - self._t)
        self._state = state
        self._t = state.t

    def decide(self, state, setpoint_fresh: bool) -> Decision:
        """Who flies the next period (module docstring); updates modes, failsafes, mission progress.
        `setpoint_fresh`: a companion setpoint applies to this period."""
        self.observe(state)
        self._landed_logic(state)
        if not self.armed:
            return Decision(Source.IDLE)
        position_fresh = self.mode is FlightMode.OFFBOARD and self._position_fresh()
        if self.mode.flown_by_companion:
            if setpoint_fresh or position_fresh:
                self._companion_flew = True
            elif (self._companion_flew or self.mode is FlightMode.OFFBOARD) and state.t - max(
                self._last_setpoint_t, self._mode_entered_t
            ) > float(self.params["COM_OF_LOSS_T"]):
                self._offboard_lost()
        if (
            self.mode is FlightMode.HOLD
            and self._failsafe_hold_t is not None
            and state.t - self._failsafe_hold_t >= float(self.params["COM_OBL_HOLD_T"])
        ):
            self._failsafe_action()
        if self.mode is FlightMode.MISSION:
            self._advance_mission()
        if self.mode is FlightMode.TAKEOFF:
            x, y, z, psi = self._target
            if abs(state.x_uav[UAV.q("z")] - z) < TAKEOFF_TOLERANCE_M:
                self.say("Takeoff complete: holding")
                self._enter(FlightMode.HOLD)
                self._target = (x, y, z, psi)
        if self.mode is FlightMode.RTL:
            self._advance_rtl(state)
        if self.mode.flown_by_companion and setpoint_fresh:
            return Decision(Source.COMPANION, mission_time_s=self.mission_time_s)
        if self.mode is FlightMode.OFFBOARD and position_fresh:
            return Decision(Source.STABILISER, target=self._position_target)
        if self.mode.manual:
            return self._manual_decision(state)
        if (
            state.uav_on_ground
            and self.mode in (FlightMode.HOLD, FlightMode.READY, FlightMode.LAND)
            and not self._airborne_target()
        ):
            return Decision(Source.IDLE)
        if self.mode is FlightMode.MISSION:
            return Decision(Source.STABILISER, follow_reference=True, mission_time_s=self.mission_time_s)
        if self._target is None:
            self._hold_here()
        return Decision(Source.STABILISER, target=self._target, landing=self._landing)

    def _manual_decision(self, state) -> Decision:
        """POSCTL/ALTCTL: advance the stick reference by the sticks (centred when stale)."""
        if self._stick_reference is None:
            self._stick_reference = StickReference(
                state.x_uav, self.mode is FlightMode.POSCTL, self.stick_floor_m, CONTROL_PERIOD_S
            )
        fresh = self.manual is not None and self.manual.fresh(state.t)
        sticks = self.manual.shaped() if fresh else Sticks()
        self._stick_reference.advance(state.t, state.x_uav, sticks, self.params)
        if state.uav_on_ground and not self._stick_reference.airborne_target(self.ground_height):
            return Decision(Source.IDLE)
        return Decision(Source.STABILISER, reference=self._stick_reference)

    def _airborne_target(self) -> bool:
        return (
            self._target is not None
            and not self._landing
            and self._target[2] > self.ground_height + 0.3
            and self.mode is not FlightMode.LAND
        )

    def _advance_rtl(self, state) -> None:
        x, y, z, _ = self._pose(state)
        if self._rtl_phase is RtlPhase.CLIMB and abs(z - self._target[2]) < TAKEOFF_TOLERANCE_M:
            self._rtl_phase = RtlPhase.RETURN
            self._rtl_targets()
        elif (
            self._rtl_phase is RtlPhase.RETURN
            and math.hypot(x - self._rtl_xy[0], y - self._rtl_xy[1]) < RTL_TOLERANCE_M
        ):
            self._rtl_phase = RtlPhase.LAND
            where = "home" if self._rtl_xy == (0.0, 0.0) else "the rally point"
            self.say(f"RTL: landing at {where}")
            self._rtl_targets()

    def _offboard_lost(self) -> None:
        lost = self.mode.name.lower()
        self.say(
            f"Failsafe: companion setpoints lost for {float(self.params['COM_OF_LOSS_T']):.2f} s in {lost}: holding",
            M.MAV_SEVERITY_CRITICAL,
        )
        self._enter(FlightMode.HOLD)
        self._hold_here()
        self._failsafe_hold_t = self._t

    def _failsafe_action(self) -> None:
        action = int(self.params["COM_OBL_RC_ACT"])
        self._failsafe_hold_t = None
        if action == OBL_LAND:
            self.say("Failsafe: landing (COM_OBL_RC_ACT = 4)", M.MAV_SEVERITY_CRITICAL)
            self._enter(FlightMode.LAND)
            self._land_here()
        elif action == OBL_RETURN:
            self.say("Failsafe: returning (COM_OBL_RC_ACT = 3)", M.MAV_SEVERITY_CRITICAL)
            self._enter(FlightMode.RTL)
            self._rtl_phase = RtlPhase.CLIMB
            self._rtl_targets()
        elif action in (OBL_POSITION, OBL_HOLD):
            self.say(f"Failsafe: holding (COM_OBL_RC_ACT = {action})", M.MAV_SEVERITY_WARNING)

    def _landed_logic(self, state) -> None:
        if not state.uav_on_ground:
            self._airborne = True
            self._landed_since = None
            return
        if not self.armed:
            self._airborne = False
            return
        if self._airborne:
            if self._landed_since is None:
                self._landed_since = state.t
                self.say("Landing detected")
            elif state.t - self._landed_since >= float(self.params["COM_DISARM_LAND"]):
                self._airborne = False
                self._landed_since = None
                self._disarm("Disarmed after landing")

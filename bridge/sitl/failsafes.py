"""Link-loss failsafes of PX4: manual control (RC/joystick) loss and ground-station (data link) loss.

Conditions (PX4 commander; every time is simulated time, as the rest of the autopilot counts):
- manual control lost: sticks were received (`ManualControl.ever_received`) and none for more than
  COM_RC_LOSS_T. Not a failsafe while disarmed, with COM_RC_IN_MODE = 4 (disabled), or when the
  sticks were already missing at arming, until they come back (PX4 `Failsafe::updateArmingState`:
  `_manual_control_lost_at_arming`), nor in modes excepted by COM_RCL_EXCEPT.
- ground station lost: a HEARTBEAT of MAV_TYPE_GCS was received on any link (QGroundControl,
  MAVProxy and MAVSDK as a ground station send one at 1 Hz) and none for more than COM_DL_LOSS_T
  (PX4 `Commander::dataLinkCheck`). Not a failsafe while disarmed, in LAND (PX4 ignores the loss
  while landing), or in modes excepted by COM_DLL_EXCEPT.
The exception bits (PX4 `LinkLossExceptionBits`): 1 MISSION, 2 the auto modes (HOLD, TAKEOFF,
LAND, RTL), 4 OFFBOARD; POSCTL and ALTCTL are never excepted.

Actions (PX4 `Failsafe::fromNavDllOrRclActParam`) of NAV_RCL_ACT / NAV_DLL_ACT: 0 none, 1 HOLD,
2 RTL, 3 LAND (5 terminate and 6 lockdown are not offered: `bridge.sitl.px4_params` refuses
them). A return or a landing is delayed by COM_FAIL_ACT_T: the vehicle holds that long first (PX4's
failsafe framework), so the operator can take over. NAV_RCL_ACT = 0 in POSCTL/ALTCTL still holds:
those modes cannot run without sticks (PX4's mode fallback).

A failsafe triggers on the rising edge of its condition and is cleared by a mode change of the user
(`FlightLogic.mode_serial` moved by someone else) or by disarming (PX4 `ClearCondition::
OnModeChangeOrDisarm`); regaining the link does not undo it. STATUSTEXT: "Manual control lost",
"Manual control regained", "Connection to ground station lost", "Data link regained" (PX4's texts)
and "Failsafe: ..." naming the action.
"""

from __future__ import annotations

import dataclasses
import logging
import math

from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl.protocol import FlightMode
from bridge.sitl.px4_params import (
    EXCEPT_AUTO_MODES,
    EXCEPT_MISSION,
    EXCEPT_OFFBOARD,
    LINK_LOSS_DISABLED,
    LINK_LOSS_HOLD,
    LINK_LOSS_LAND,
    LINK_LOSS_RETURN,
    RC_IN_MODE_DISABLED,
)

LOG = logging.getLogger(__name__)
M = mavlink2
ACTION_MODES = {LINK_LOSS_HOLD: FlightMode.HOLD, LINK_LOSS_RETURN: FlightMode.RTL, LINK_LOSS_LAND: FlightMode.LAND}
ACTION_NAMES = {FlightMode.HOLD: "hold", FlightMode.RTL: "return", FlightMode.LAND: "land"}
AUTO_MODES = (FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RTL, FlightMode.READY)


def excepted(mode: FlightMode, mask: int) -> bool:
    """Whether COM_RCL_EXCEPT / COM_DLL_EXCEPT bits `mask` exempt `mode` from the failsafe."""
    mask = int(mask)
    if mode is FlightMode.MISSION:
        return bool(mask & EXCEPT_MISSION)
    if mode in AUTO_MODES:
        return bool(mask & EXCEPT_AUTO_MODES)
    if mode is FlightMode.OFFBOARD:
        return bool(mask & EXCEPT_OFFBOARD)
    return False


@dataclasses.dataclass
class _Pending:
    """A return or landing waiting COM_FAIL_ACT_T in HOLD."""

    mode: FlightMode
    due_t: float
    cause: str


@dataclasses.dataclass
class FailsafeEvent:
    """What a failsafe did at simulated time t [s] (kept in `LinkFailsafes.events` for tests and logs)."""

    t: float
    cause: str  # "manual control" or "ground station"
    action: str  # "hold", "return", "land", "delay" (hold before the action), "none"


class LinkFailsafes:
    """The two link-loss failsafes (module docstring). Call `update(t)` once per period before the
    flight logic decides; feed `gcs_heartbeat(t)` with every MAV_TYPE_GCS HEARTBEAT."""

    def __init__(self, params, logic, manual):
        self.params = params
        self.logic = logic
        self.manual = manual
        self.gcs_heartbeat_t = -math.inf
        self.gcs_seen = False
        self.events: list[FailsafeEvent] = []
        self._rc_lost = False
        self._gcs_lost = False
        self._rc_ignored = True  # sticks missing at arming: no RC-loss failsafe until they come back
        self._was_armed = False
        self._pending: _Pending | None = None
        self._serial: int | None = None  # logic.mode_serial after the failsafe's own mode change

    def gcs_heartbeat(self, t: float) -> None:
        """A HEARTBEAT of a ground station (MAV_TYPE_GCS) at simulated time t."""
        self.gcs_heartbeat_t = float(t)
        self.gcs_seen = True

    # ------------------------------------------------------------------ the period
    def update(self, t: float) -> None:
        logic = self.logic
        armed = logic.armed
        rc_fresh = self.manual.fresh(t)
        if armed and not self._was_armed:
            self._rc_ignored = not rc_fresh
        if rc_fresh:
            self._rc_ignored = False
        self._was_armed = armed
        if not armed or (self._serial is not None and logic.mode_serial != self._serial):
            self._pending, self._serial = None, None  # disarmed, or the user chose a mode: cleared
        rc_lost = self.manual.ever_received and not rc_fresh
        gcs_lost = self.gcs_seen and t - self.gcs_heartbeat_t > float(self.params["COM_DL_LOSS_T"])
        self._announce(rc_lost, self._rc_lost, "Manual control lost", "Manual control regained")
        self._announce(gcs_lost, self._gcs_lost, "Connection to ground station lost", "Data link regained")
        rc_rising, gcs_rising = rc_lost and not self._rc_lost, gcs_lost and not self._gcs_lost
        self._rc_lost, self._gcs_lost = rc_lost, gcs_lost
        if armed and rc_rising and self._rc_applies():
            action = int(self.params["NAV_RCL_ACT"])
            if action == LINK_LOSS_DISABLED and logic.mode.manual:
                action = LINK_LOSS_HOLD  # POSCTL/ALTCTL cannot run without sticks
            self._trigger(t, "manual control", action, float(self.params["COM_RC_LOSS_T"]))
        if armed and gcs_rising and self._gcs_applies():
            self._trigger(t, "ground station", int(self.params["NAV_DLL_ACT"]), float(self.params["COM_DL_LOSS_T"]))
        if self._pending is not None and t + 1e-9 >= self._pending.due_t:
            pending, self._pending = self._pending, None
            self._switch(t, pending.mode, pending.cause)

    def _announce(self, now: bool, before: bool, lost: str, regained: str) -> None:
        if now and not before:
            self.logic.say(lost, M.MAV_SEVERITY_CRITICAL)
        elif before and not now:
            self.logic.say(regained, M.MAV_SEVERITY_INFO)

    def _rc_applies(self) -> bool:
        if int(self.params["COM_RC_IN_MODE"]) == RC_IN_MODE_DISABLED or self._rc_ignored:
            return False
        return not excepted(self.logic.mode, self.params["COM_RCL_EXCEPT"])

    def _gcs_applies(self) -> bool:
        mode = self.logic.mode
        if mode is FlightMode.LAND:
            return False
        return not excepted(mode, self.params["COM_DLL_EXCEPT"])

    def _trigger(self, t: float, cause: str, action: int, loss_t: float) -> None:
        mode = ACTION_MODES.get(action)
        if mode is None:
            self.events.append(FailsafeEvent(t, cause, "none"))
            return
        delay = float(self.params["COM_FAIL_ACT_T"])
        if mode is FlightMode.HOLD or delay <= 0:
            self._switch(t, mode, cause, loss_t)
            return
        self.logic.say(
            f"Failsafe: {cause} lost for {loss_t:g} s: holding {delay:g} s, then {_verb(mode)}", M.MAV_SEVERITY_CRITICAL
        )
        self.logic.failsafe_mode(FlightMode.HOLD)
        self._serial = self.logic.mode_serial
        self._pending = _Pending(mode, t + delay, cause)
        self.events.append(FailsafeEvent(t, cause, "delay"))

    def _switch(self, t: float, mode: FlightMode, cause: str, loss_t: float | None = None) -> None:
        lost = f"{cause} lost" + (f" for {loss_t:g} s" if loss_t is not None else "")
        self.logic.say(f"Failsafe: {lost}: {_verb(mode)}", M.MAV_SEVERITY_CRITICAL)
        self.logic.failsafe_mode(mode)
        self._serial = self.logic.mode_serial
        self.events.append(FailsafeEvent(t, cause, ACTION_NAMES[mode]))
        LOG.warning("t = %.3f s: failsafe (%s): %s", t, cause, mode.name)


def _verb(mode: FlightMode) -> str:
    return {FlightMode.HOLD: "holding", FlightMode.RTL: "returning", FlightMode.LAND: "landing"}[mode]

"""COMMAND_LONG / COMMAND_INT handling: every command gets one COMMAND_ACK.

Supported (PX4 semantics):
- MAV_CMD_COMPONENT_ARM_DISARM (400): param1 1 arm (pre-arm checks), 0 disarm (param2 21196 forces).
- MAV_CMD_NAV_TAKEOFF (22): param7 AMSL altitude [m] (NaN: MIS_TAKEOFF_ALT above home).
- MAV_CMD_NAV_LAND (21), MAV_CMD_NAV_RETURN_TO_LAUNCH (20).
- MAV_CMD_DO_SET_MODE (176): param1 base mode (CUSTOM_MODE_ENABLED), param2 PX4 main, param3 sub
  (hold 4/3, mission 4/4, RTL 4/5, land 4/6, takeoff 4/2, offboard 6/0).
- MAV_CMD_MISSION_START (300): param1 first item. MAV_CMD_DO_SET_MISSION_CURRENT (224): param1 seq.
- MAV_CMD_REQUEST_MESSAGE (512): param1 message id (AUTOPILOT_VERSION, HOME_POSITION, any streamed
  message, PROTOCOL_VERSION is refused as MAVLink 2 only), answered after the ACK.
- MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id, param2 interval [us] (-1 off, 0 default).
- MAV_CMD_GET_MESSAGE_INTERVAL (510): answered with MESSAGE_INTERVAL.
- MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520): AUTOPILOT_VERSION; MAV_CMD_GET_HOME_POSITION (410):
  HOME_POSITION (older clients).
- MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (246): param1 1 reboots the autopilot (restarts the simulation,
  `bridge.sitl.crash`), when disarmed or crashed; 0 does nothing; others unsupported.
After a crash (the plant run ended) the commands that would fly (arm, take-off, land, RTL, mode
changes, mission start) are DENIED with the reason (`bridge.sitl.crash.flight_refusal`).

- MAV_CMD_DO_REPOSITION (192): hold at param5/6 (lat, lon; NaN: here), param7 (AMSL altitude; NaN:
  the current one), param4 (yaw [rad], NED; NaN: the current heading): QGroundControl's Pause,
  Go to location and Change altitude on PX4 (`PX4FirmwarePlugin::pauseVehicle`, ...). Armed only.
Everything else, including the requests QGroundControl expects to be refused (REQUEST_MESSAGE of
PROTOCOL_VERSION, COMPONENT_INFORMATION, COMPONENT_METADATA, AVAILABLE_MODES; see
docs/qgroundcontrol.md): MAV_RESULT_UNSUPPORTED, at once. A command for another system/component
is ignored (a ground station on the shared GCS port writes every vehicle's commands to every vehicle).
COMMAND_INT carries latitude and longitude in degE7 (x, y): they reach the handlers in degrees.

`CommandHandler(autopilot)` needs from the autopilot: `system_id`, `logic` (`modes.FlightLogic`),
`home` (`LocalFrame`), `state`, `mission_start(seq)`, `message_for(link, msg_id)` (one message or None).
"""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import common as mavlink2

from bridge.failures import FailureLog
from bridge.frames import psi_from_yaw_ned
from bridge.sitl import crash
from bridge.sitl.protocol import AUTOPILOT_COMPONENT_ID, FlightMode, flight_mode_of_px4
from bridge.sitl.streams import STREAM_IDS
from plant.coordinates import UAV

LOG = logging.getLogger(__name__)
M = mavlink2

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # reported like PX4 v1.15.0 release (MAVSDK parses it)


def autopilot_version(mav):
    """AUTOPILOT_VERSION with the capabilities MAVSDK and QGC check."""
    return mav.autopilot_version_encode(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x54494C54524F5452
    )  # uid: "TILTROTR"


class CommandHandler:
    """Dispatch of COMMAND_LONG/COMMAND_INT to the autopilot; see module docstring."""

    def __init__(self, autopilot):
        self.ap = autopilot
        self.failures = FailureLog(LOG, "a command handler")  # answered FAILED; the first logged with its traceback
        self._handlers = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            M.MAV_CMD_NAV_LAND: lambda link, p: self.ap.logic.set_mode(FlightMode.LAND),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda link, p: self.ap.logic.set_mode(FlightMode.RTL),
            M.MAV_CMD_DO_SET_MODE: self._set_mode,
            M.MAV_CMD_MISSION_START: self._mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_current,
            M.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._capabilities,
            M.MAV_CMD_DO_REPOSITION: self._reposition,
            M.MAV_CMD_GET_HOME_POSITION: lambda link, p: self._request_message(
                link, [M.MAVLINK_MSG_ID_HOME_POSITION] + p[1:]
            ),
            M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: lambda link, p: self.ap.request_reboot(p),
        }

    def handle(self, link, msg) -> None:
        """Answer a COMMAND_LONG or COMMAND_INT on `link` (ACK first, then any requested message)."""
        if msg.target_system not in (0, self.ap.system_id) or msg.target_component not in (0, AUTOPILOT_COMPONENT_ID):
            return
        if msg.get_type() == "COMMAND_INT":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z]
        else:
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        handler = self._handlers.get(msg.command)
        follow_up = []
        if getattr(self.ap, "crashed", False) and _would_fly(msg.command, params):
            result, reason = crash.flight_refusal(self.ap.state)
            self.ap.logic.say(f"Command {msg.command} denied: {reason}", M.MAV_SEVERITY_CRITICAL)
        elif handler is None:
            result, reason = M.MAV_RESULT_UNSUPPORTED, "unsupported"
        else:
            try:
                answer = handler(link, params)
            except Exception as exc:  # noqa: BLE001 - a command never crashes the autopilot
                self.failures.record(exc, f"on command {msg.command} from the {link.kind} link")
                answer = (M.MAV_RESULT_FAILED, str(exc))
            result, reason = answer[0], answer[1]
            follow_up = list(answer[2]) if len(answer) > 2 else []
        LOG.debug("%s link: command %d -> result %d %s", link.kind, msg.command, result, reason)
        link.send(link.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        for reply in follow_up:
            link.send(reply)

    # ------------------------------------------------------------------ handlers: (result, reason[, messages])
    def _arm_disarm(self, link, p):
        if p[0] == 1:
            return self.ap.logic.arm()
        if p[0] == 0:
            return self.ap.logic.disarm(force=int(p[1]) == 21196)
        return M.MAV_RESULT_DENIED, f"param1 {p[0]} is neither 0 nor 1"

    def _takeoff(self, link, p):
        altitude = p[6] if p[6] is not None and math.isfinite(p[6]) else None
        return self.ap.logic.takeoff(altitude, self.ap.home.alt0)

    def _set_mode(self, link, p):
        base = int(p[0]) if math.isfinite(p[0]) else 0
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_UNSUPPORTED, "only PX4 custom modes are supported"
        if not math.isfinite(p[1]):  # a fuzzer's NaN main mode raised here before
            return M.MAV_RESULT_DENIED, f"param2 (PX4 main mode) {p[1]} is not a number"
        sub = int(p[2]) if math.isfinite(p[2]) else 0
        mode = flight_mode_of_px4(int(p[1]), sub)
        if mode is None:
            self.ap.logic.say(
                f"Mode {int(p[1])}/{sub} not supported (hold, mission, offboard, land, RTL, takeoff)",
                M.MAV_SEVERITY_WARNING,
            )
            return M.MAV_RESULT_UNSUPPORTED, "mode not supported"
        return self.ap.logic.set_mode(mode)

    def _mission_start(self, link, p):
        first = int(p[0]) if math.isfinite(p[0]) else 0
        return self.ap.mission_start(first)

    def _set_current(self, link, p):
        seq = int(p[0]) if math.isfinite(p[0]) else -1
        if self.ap.set_current(seq):
            return M.MAV_RESULT_ACCEPTED, ""
        return M.MAV_RESULT_DENIED, f"no mission item {seq}"

    def _request_message(self, link, p):
        msg_id = int(p[0])
        reply = self.ap.message_for(link, msg_id)
        if reply is None:
            return M.MAV_RESULT_UNSUPPORTED, f"message {msg_id} not available"
        return M.MAV_RESULT_ACCEPTED, "", [reply]

    def _reposition(self, link, p):
        """DO_REPOSITION: HOLD at param5/6 (lat, lon [deg]), param7 (AMSL [m]), param4 (yaw [rad] NED);
        NaN (or lat = lon = 0) keeps the current value."""
        state = self.ap.state
        x, y, z = (float(v) for v in state.xi_B)
        psi = float(state.x_uav[UAV.q("psi")])
        if math.isfinite(p[4]) and math.isfinite(p[5]) and not (p[4] == 0 and p[5] == 0):
            east, north, _ = self.ap.home.to_local(p[4], p[5], self.ap.home.alt0)
            x, y = float(east), float(north)
        if math.isfinite(p[6]):
            z = float(p[6]) - self.ap.home.alt0
        if math.isfinite(p[3]):
            psi = psi_from_yaw_ned(float(p[3]))
        return self.ap.logic.hold_at(x, y, z, psi)

    def _capabilities(self, link, p):
        return M.MAV_RESULT_ACCEPTED, "", [autopilot_version(link.mav)]

    def _set_interval(self, link, p):
        msg_id, interval = int(p[0]), float(p[1])
        if link.schedule is None or not link.schedule.set_interval(msg_id, interval):
            return M.MAV_RESULT_UNSUPPORTED, f"message {msg_id} is not streamed"
        return M.MAV_RESULT_ACCEPTED, ""

    def _get_interval(self, link, p):
        msg_id = int(p[0])
        if link.schedule is None or msg_id not in STREAM_IDS.values():
            return M.MAV_RESULT_UNSUPPORTED, f"message {msg_id} is not streamed"
        return M.MAV_RESULT_ACCEPTED, "", [link.mav.message_interval_encode(msg_id, link.schedule.interval_us(msg_id))]


FLIGHT_COMMANDS = frozenset(
    {
        M.MAV_CMD_NAV_TAKEOFF,
        M.MAV_CMD_NAV_LAND,
        M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        M.MAV_CMD_DO_SET_MODE,
        M.MAV_CMD_MISSION_START,
    }
)


def _would_fly(command: int, params) -> bool:
    """Whether a command asks the vehicle to fly (arming, take-off, mode changes, ...)."""
    if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return params[0] == 1
    return command in FLIGHT_COMMANDS

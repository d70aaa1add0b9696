"""Sticks: MANUAL_CONTROL (QGroundControl's virtual joystick, a gamepad through QGroundControl or
MAVProxy's joystick module) as velocity setpoints of PX4's Position (POSCTL) and Altitude (ALTCTL)
modes, flown by the built-in stabiliser (`controllers.stabiliser.Stabiliser`).

Decoding (PX4 `MavlinkReceiver::handle_message_manual_control`): x forward (pitch stick), y right
(roll stick) and r (yaw stick, positive turns right: clockwise seen from above) in [-1000, 1000],
z throttle in [0, 1000] with 500 centred (PX4 reads throttle = 2 z / 1000 - 1). A message whose
`target` is neither 0 nor this system is ignored, as PX4 does. Axes outside their range are clipped;
INT16_MAX (the "axis invalid" value of the MAVLink spec) reads as centred.

Gating by COM_RC_IN_MODE (PX4 commander): 1 (MAVLink only), 2 (RC and MAVLink with fallback) accept
any sender; 3 (keep the first) accepts only the first (system, component) that sent sticks; 0 (RC
only: this SITL has no RC receiver) and 4 (disabled) ignore MANUAL_CONTROL. The sticks are fresh
while the last accepted message is younger than COM_RC_LOSS_T (simulated time).

Sticks to velocities (PX4 FlightTaskManualPosition / ManualAltitude, simplified): after the dead
zone MAN_DEADZONE (re-scaled so full stick is still 1), forward and right stick times MPC_VEL_MANUAL
are the horizontal velocity in the heading frame, throttle above centre times MPC_Z_VEL_MAX_UP and
below centre times MPC_Z_VEL_MAX_DN the vertical velocity, yaw stick times MPC_MAN_Y_MAX the yaw
rate. `StickReference` integrates them into the reference the stabiliser follows (its `reference`
path: position, velocity, yaw, yaw rate), the velocity changing at most `accel_max` per second:
- POSCTL: centred sticks hold the position where the reference stopped;
- ALTCTL: the horizontal reference is re-anchored at the measured position every period, so only
  the horizontal velocity is controlled: a disturbance moves the aircraft and nothing brings it
  back (PX4's Altitude mode holds no position either); the altitude is held.
Decision (docs/decisions.md): PX4's ALTCTL maps the roll/pitch sticks to tilt angles; the stabiliser
here flies positions and velocities of B (UAV coordinates (A.11)), so ALTCTL takes the sticks as
horizontal velocity setpoints without position hold, which is what "sticks as velocity setpoints"
asks and keeps the load's swing damped by the same LQR.

The reference never goes below the landing setpoint (the gear height minus the landing depth): full
down throttle on the ground presses the aircraft onto it, as the LAND mode's setpoint does.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bridge.sitl.px4_params import (
    RC_IN_MODE_FALLBACK,
    RC_IN_MODE_KEEP_FIRST,
    RC_IN_MODE_MAVLINK_ONLY,
)
from plant.coordinates import UAV

AXIS_INVALID = 32767  # INT16_MAX: "this axis is invalid" (MAVLink MANUAL_CONTROL)
ACCEL_MAX = 0.4  # [m/s^2] velocity change of the stick reference, the stabiliser profile's a_max
YAW_ACCEL_MAX = 1.0  # [rad/s^2]


@dataclasses.dataclass(frozen=True)
class Sticks:
    """Normalised sticks: forward, right, throttle (-1 down .. 0 centred .. 1 up), yaw (positive right)."""

    forward: float = 0.0
    right: float = 0.0
    throttle: float = 0.0
    yaw: float = 0.0

    @property
    def centred(self) -> bool:
        return self.forward == 0.0 and self.right == 0.0 and self.throttle == 0.0 and self.yaw == 0.0


def _axis(value: int, scale: float = 1000.0) -> float:
    if int(value) == AXIS_INVALID:
        return 0.0
    return float(np.clip(value / scale, -1.0, 1.0))


def decode(msg) -> Sticks:
    """`Sticks` of a MANUAL_CONTROL message (module docstring), before the dead zone."""
    throttle = 0.0 if int(msg.z) == AXIS_INVALID else float(np.clip(2.0 * msg.z / 1000.0 - 1.0, -1.0, 1.0))
    return Sticks(_axis(msg.x), _axis(msg.y), throttle, _axis(msg.r))


def dead_zone(value: float, width: float) -> float:
    """`value` in [-1, 1] with |value| <= width read as 0 and the rest re-scaled onto [0, 1]."""
    if abs(value) <= width:
        return 0.0
    return math.copysign((abs(value) - width) / (1.0 - width), value)


class ManualControl:
    """The latest accepted sticks and when they came (simulated time [s]); gating per module docstring."""

    def __init__(self, params, system_id: int):
        self.params = params
        self.system_id = int(system_id)
        self.sticks = Sticks()
        self.received_t = -math.inf
        self.source: tuple[int, int] | None = None  # the first sender (COM_RC_IN_MODE 3 keeps it)
        self.ignored = 0
        self.ever_received = False

    def receive(self, msg, t: float) -> str | None:
        """Take a MANUAL_CONTROL at simulated time t; the reason when it is ignored (None: taken)."""
        if msg.target not in (0, self.system_id):
            return "for another system"
        mode = int(self.params["COM_RC_IN_MODE"])
        if mode not in (RC_IN_MODE_MAVLINK_ONLY, RC_IN_MODE_FALLBACK, RC_IN_MODE_KEEP_FIRST):
            self.ignored += 1
            return f"COM_RC_IN_MODE = {mode} takes no MAVLink sticks"
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if mode == RC_IN_MODE_KEEP_FIRST and self.source is not None and source != self.source:
            self.ignored += 1
            return f"COM_RC_IN_MODE = 3 keeps the first source {self.source[0]}/{self.source[1]}"
        if self.source is None:
            self.source = source
        self.sticks = decode(msg)
        self.received_t = float(t)
        self.ever_received = True
        return None

    def fresh(self, t: float) -> bool:
        """Sticks younger than COM_RC_LOSS_T at simulated time t."""
        return self.ever_received and t - self.received_t <= float(self.params["COM_RC_LOSS_T"])

    def shaped(self) -> Sticks:
        """The sticks after the dead zone MAN_DEADZONE."""
        width = float(self.params["MAN_DEADZONE"])
        s = self.sticks
        return Sticks(*(dead_zone(v, width) for v in (s.forward, s.right, s.throttle, s.yaw)))


@dataclasses.dataclass(frozen=True)
class _Sample:
    """What `Stabiliser._follow` reads: p_d (5, 3) (position, velocity, ...), psi_d (5,)."""

    t: float
    p_d: np.ndarray
    psi_d: np.ndarray
    tracks: str = "uav"


def velocity_command(sticks: Sticks, psi: float, params) -> tuple[np.ndarray, float]:
    """(velocity ENU [m/s] (3,), psi rate [rad/s]) of shaped sticks at heading psi (thesis ENU yaw)."""
    v_xy = float(params["MPC_VEL_MANUAL"])
    forward = np.array([math.cos(psi), math.sin(psi)])
    right = np.array([math.sin(psi), -math.cos(psi)])
    horizontal = v_xy * (sticks.forward * forward + sticks.right * right)
    up = sticks.throttle * float(params["MPC_Z_VEL_MAX_UP" if sticks.throttle > 0 else "MPC_Z_VEL_MAX_DN"])
    psi_rate = -sticks.yaw * math.radians(float(params["MPC_MAN_Y_MAX"]))  # stick right: clockwise, psi decreases
    return np.array([horizontal[0], horizontal[1], up]), psi_rate


class StickReference:
    """The stabiliser's reference in POSCTL/ALTCTL (module docstring); `tracks` the aircraft (point B)."""

    tracks = "uav"
    duration = math.inf

    def __init__(self, x_uav, hold_position: bool, z_floor: float, period_s: float):
        x = np.asarray(x_uav, dtype=float)
        self.hold_position = bool(hold_position)
        self.z_floor = float(z_floor)
        self.period_s = float(period_s)
        self.position = x[UAV.qs("x", "y", "z")].copy()
        self.velocity = np.zeros(3)
        self.psi = float(x[UAV.q("psi")])
        self.psi_rate = 0.0
        self._t = math.nan

    def advance(self, t: float, x_uav, sticks: Sticks, params) -> None:
        """One control period at simulated time t: move the reference by the stick velocities."""
        x = np.asarray(x_uav, dtype=float)
        target_v, target_r = velocity_command(sticks, float(x[UAV.q("psi")]), params)
        dt = self.period_s
        dv = np.clip(target_v - self.velocity, -ACCEL_MAX * dt, ACCEL_MAX * dt)
        self.velocity = self.velocity + dv
        self.psi_rate += float(np.clip(target_r - self.psi_rate, -YAW_ACCEL_MAX * dt, YAW_ACCEL_MAX * dt))
        if not self.hold_position:  # ALTCTL: no horizontal position hold
            self.position[:2] = x[UAV.qs("x", "y")]
        self.position = self.position + self.velocity * dt
        if self.position[2] <= self.z_floor:
            self.position[2] = self.z_floor
            self.velocity[2] = max(0.0, self.velocity[2])
        self.psi += self.psi_rate * dt
        self._t = float(t)

    def at(self, t: float) -> _Sample:
        p = np.zeros((5, 3))
        p[0], p[1] = self.position, self.velocity
        psi = np.zeros(5)
        psi[0], psi[1] = self.psi, self.psi_rate
        return _Sample(float(t), p, psi, self.tracks)

    def airborne_target(self, ground_height: float) -> bool:
        """Whether the reference asks to leave (or stay off) the ground."""
        return self.position[2] > ground_height + 0.3 or self.velocity[2] > 0.05

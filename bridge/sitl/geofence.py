"""The geofence the autopilot enforces: the exclusion fences uploaded with the mission protocol.

An uploaded fence is applied (`bridge.sitl.mission_owner`): it is an obstacle of the mission the
companion flies (the avoiding controllers, EMPC and REMPC, keep out of it), a solid the plant
collides with (docs/obstacles.md), and the geofence the autopilot checks every control period
while armed, as PX4's geofence does with its breach prediction (GF_PREDICT):

- breach: the vehicle's body could touch an exclusion (circle: vertical cylinder, polygon:
  vertical prism, unbounded in z) before it stops: B is nearer the fence than the body's bounding
  radius (`plant.vehicle.BodyGeometry.bounding_radius`, the rotors reach 0.4 m from B) plus the
  braking distance v_n^2 / (2 `BRAKE_ACCELERATION`) of its speed v_n towards the fence. The
  load's centre inside a fence is a breach too. (The fence's safe distance d* is the controllers'
  margin, not the geofence's.) A path beside a fence is no breach; running at it is one while
  there is still room to stop.
- on a breach (once per entry; a new breach needs the vehicle clear of every fence first): a
  STATUSTEXT at CRITICAL naming the fence and the point, then `GF_ACTION` (PX4's values): 0 none,
  1 warning only, 2 HOLD (PX4's default), 3 RTL, 5 LAND. PX4's 4 (flight termination) is not
  offered (ParamSpec.allowed).

The obstacles of a mission file are not fences (they are the file's scenario, flown as `tiltrotor
fly` flies them) and are not enforced.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl.params import INT32, ParamSpec
from bridge.sitl.protocol import FlightMode
from plant.coordinates import LOAD, UAV

M = mavlink2
GF_NONE, GF_WARN, GF_HOLD, GF_RETURN, GF_LAND = 0, 1, 2, 3, 5
GEOFENCE_PARAMS = (
    ParamSpec(
        "GF_ACTION",
        INT32,
        GF_HOLD,
        allowed=(GF_NONE, GF_WARN, GF_HOLD, GF_RETURN, GF_LAND),
        description="geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 5 land",
    ),
)
BRAKE_ACCELERATION = 1.0  # deceleration the breach prediction assumes [m/s^2] (the brake of missions.transition)
STEP_M = 1e-3  # finite-difference step of the fence distance's gradient [m]
_ACTION_MODES = {GF_HOLD: FlightMode.HOLD, GF_RETURN: FlightMode.RTL, GF_LAND: FlightMode.LAND}


class Geofence:
    """Breach detection and action (module docstring). `fences`: the enforced exclusions (obstacles
    with `distance` and `describe`), set by the mission owner; `breaches` counts them."""

    def __init__(self, params, reach_m: float = 0.0):
        """reach_m: how far from B the body reaches [m] (`BodyGeometry.bounding_radius`)."""
        self.params = params
        self.reach_m = float(reach_m)
        self.fences: tuple = ()
        self.breaches = 0
        self._inside: int | None = None  # index of the fence the vehicle is in (latched)

    def check(self, state, logic) -> None:
        """Once per control period, after the plant step (`logic`: `bridge.sitl.modes.FlightLogic`)."""
        if not self.fences or not logic.armed or state.outcome is not None:
            self._inside = None
            return
        inside = self._breach(state)
        if inside is None:
            self._inside = None
            return
        k, who, point = inside
        if self._inside is not None:
            return
        self._inside = k
        self.breaches += 1
        action = int(self.params["GF_ACTION"])
        if action == GF_NONE:
            return
        logic.say(
            f"Geofence breached: {who} in exclusion {k} at ({point[0]:.2f}, {point[1]:.2f}) m", M.MAV_SEVERITY_CRITICAL
        )
        mode = _ACTION_MODES.get(action)
        if mode is not None and logic.mode is not mode:
            logic.set_mode(mode)

    def _breach(self, state) -> tuple[int, str, np.ndarray] | None:
        """(fence index, which point, the point) of the first breach (module docstring), else None."""
        b = np.asarray(state.xi_B, dtype=float)
        load = np.asarray(state.x_load[LOAD.qs("x_L", "y_L", "z_L")], dtype=float)
        v = np.asarray(state.x_uav[UAV.qdots("x", "y", "z")], dtype=float)
        for k, fence in enumerate(self.fences):
            d = float(fence.distance(b))
            gradient = np.array([float(fence.distance(b + STEP_M * e)) - d for e in np.eye(3)]) / STEP_M
            toward = max(0.0, -float(gradient @ v))  # speed towards the fence [m/s]
            if d < self.reach_m + toward**2 / (2.0 * BRAKE_ACCELERATION):
                return k, "B", b
            if float(fence.distance(load)) < 0.0:
                return k, "the load", load
        return None

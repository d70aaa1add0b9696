"""The geofence the autopilot enforces: the exclusion fences uploaded with the mission protocol.

An uploaded fence is applied twice (`bridge.sitl.mission_owner`): as obstacles of the mission the
companion flies (the avoiding controllers, EMPC and REMPC, keep out of them) and as a geofence
the autopilot checks every control period while armed, as PX4's geofence does:

- breach: B or the load's centre inside an exclusion (circle: vertical cylinder, polygon:
  vertical prism, unbounded in z; the fence itself, not its safe distance d*, which is the
  controllers' margin);
- on a breach (once per entry; a new breach needs the vehicle out of every fence first): a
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
from plant.coordinates import LOAD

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
_ACTION_MODES = {GF_HOLD: FlightMode.HOLD, GF_RETURN: FlightMode.RTL, GF_LAND: FlightMode.LAND}


class Geofence:
    """Breach detection and action (module docstring). `fences`: the enforced exclusions (obstacles
    with `distance` and `describe`), set by the mission owner; `breaches` counts them."""

    def __init__(self, params):
        self.params = params
        self.fences: tuple = ()
        self.breaches = 0
        self._inside: int | None = None  # index of the fence the vehicle is in (latched)

    def check(self, state, logic) -> None:
        """Once per control period, after the plant step (`logic`: `bridge.sitl.modes.FlightLogic`)."""
        if not self.fences or not logic.armed or state.outcome is not None:
            self._inside = None
            return
        points = np.array([state.xi_B, state.x_load[LOAD.qs("x_L", "y_L", "z_L")]], dtype=float)
        inside = None
        for k, fence in enumerate(self.fences):
            d = np.asarray(fence.distance(points))
            if np.any(d < 0.0):
                inside = (k, "B" if d[0] < 0.0 else "the load", points[0] if d[0] < 0.0 else points[1])
                break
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

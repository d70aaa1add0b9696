"""Which controller can fly which mission: the checks made before flying (SITL).

A combination that makes no sense is refused before the vehicle flies it, with one line saying why
(the autopilot refuses the upload or the MISSION start with a STATUSTEXT; `tiltrotor sitl` refuses
its command line, exit code 2):

- **No horizontal tracking.** A controller that does not track the horizontal position
  (`controllers.registry.tracks_position` False: the Appendix B inner loop alone holds z and psi,
  x and y drift) cannot fly a reference that moves the tracked point sideways by more than
  `HORIZONTAL_TOLERANCE_M`. It flies vertical missions (take-off, hover, landing, yaw turns).
- **Yaw beyond its model.** A controller with a limited yaw range (`controllers.registry.yaw_range`:
  the LTI-MPCs, linearised at psi = 0) cannot fly a reference whose yaw leaves it (e.g. the
  head-on turns of a waypoint square); giving the waypoints a heading (param4) keeps the yaw.
- **Fences it does not avoid.** A controller that ignores obstacles
  (`controllers.registry.avoids_obstacles` False) cannot fly a reference of B that comes nearer an
  uploaded exclusion fence than the body reaches (`reach_m`, the vehicle's bounding radius): the
  fence is solid and the autopilot enforces it (`bridge.sitl.geofence`), so the flight would end
  in a collision or the breach action. (The obstacles of a mission file are the file author's:
  they are not fences, and `tiltrotor fly` flies such missions with any controller.) PX4 checks
  the same before a mission (MissionFeasibilityChecker: "waypoint violates geofence"); we check the
  whole path, sampled every `PATH_STEP_S`, not only the waypoints.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.registry import avoids_obstacles, tracks_position, yaw_range
from plant.rotations import wrap_angle

HORIZONTAL_TOLERANCE_M = 0.05  # a reference moving less than this sideways is "vertical" [m]
PATH_STEP_S = 0.05  # sampling of the reference for the fence check [s]


def horizontal_extent(reference, step_s: float = PATH_STEP_S) -> float:
    """The largest horizontal distance [m] of the reference's point from its start."""
    p = _path(reference, step_s)
    return float(np.max(np.hypot(p[:, 0] - p[0, 0], p[:, 1] - p[0, 1])))


def _path(reference, step_s: float) -> np.ndarray:
    n = max(2, int(math.ceil(reference.duration / step_s)) + 1)
    return np.asarray(reference.sample(np.linspace(0.0, reference.duration, n)).p, dtype=float)


def _yaw(reference, step_s: float = PATH_STEP_S) -> np.ndarray:
    n = max(2, int(math.ceil(reference.duration / step_s)) + 1)
    return np.asarray(reference.sample(np.linspace(0.0, reference.duration, n)).psi, dtype=float)


def fence_entry(
    reference, fences, step_s: float = PATH_STEP_S, reach_m: float = 0.0
) -> tuple[int, float, np.ndarray] | None:
    """(index of the fence, time [s], point (3,) [m]) where the reference first comes nearer than
    reach_m [m] to one of the `fences` (obstacles with `distance`), None if it never does. A load
    reference is checked as it is (its point is the load's)."""
    if not fences:
        return None
    p = _path(reference, step_s)
    t = np.linspace(0.0, reference.duration, len(p))
    for k, fence in enumerate(fences):
        inside = np.flatnonzero(np.asarray(fence.distance(p)) < reach_m)
        if inside.size:
            i = int(inside[0])
            return k, float(t[i]), p[i]
    return None


def mission_problem(mission, controller: str, fences=(), reach_m: float = 0.0) -> str | None:
    """Why `controller` cannot fly `mission` (a `missions.Mission`) with the autopilot enforcing the
    exclusion `fences` (obstacles) on a vehicle whose body reaches reach_m [m] from B, None if it
    can (module docstring)."""
    if not tracks_position(controller):
        extent = horizontal_extent(mission.reference)
        if extent > HORIZONTAL_TOLERANCE_M:
            return (
                f"{controller} does not control x, y (they drift): it cannot fly a mission that moves "
                f"{extent:.2f} m sideways; use a tracking controller"
            )
    limit = yaw_range(controller)
    if math.isfinite(limit):
        psi = np.abs(wrap_angle(np.asarray(_yaw(mission.reference), dtype=float)))
        if psi.max() > limit + 1e-9:
            return (
                f"{controller} is linearised at yaw 0 (section 3.1): it cannot fly the yaw {psi.max():.2f} rad "
                f"of this mission (limit {limit:.2f} rad); give the waypoints a heading, or use ltv-mpc"
            )
    if not avoids_obstacles(controller):
        entry = fence_entry(mission.reference, tuple(fences), reach_m=reach_m)
        if entry is not None:
            k, t, point = entry
            return (
                f"the path enters exclusion fence {k} ({fences[k].describe()}) at t = {t:.1f} s, "
                f"({point[0]:.2f}, {point[1]:.2f}) m (with the body's {reach_m:.2f} m), "
                f"and {controller} does not avoid obstacles"
            )
    return None

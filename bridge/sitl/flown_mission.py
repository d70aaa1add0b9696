"""The mission both SITL processes fly after a MISSION start: one function, the same numbers.

The autopilot holds one plan (`PlanContent`, kept by `bridge.sitl.mission_owner`; the companion
keeps a copy, `bridge.sitl.mission_sync`): where its reference comes from (the `--mission` file,
the uploaded mission items, or none) and where its obstacles come from (the file's, the uploaded
fence's exclusions, or none). At a MISSION start both build the mission flown from it with
`flown_mission(content, x_uav, x_load, ...)`, from the state of the first MISSION period (the
companion as it decodes the state frame, the autopilot from that frame as the companion decodes it,
`bridge.sitl.protocol.as_received`), so they fly the same reference:

- uploaded items: `bridge.sitl.mission_reference.mission_from_items` from the vehicle's position,
  velocity and yaw (a moving start begins with the brake of `missions.transition`);
- the file: its reference from plan time `from_time_s` (0, or where the current item starts)
  flown from the vehicle's state (`missions.transition.from_moving_start`: brake, way to the
  reference's point, then the reference; nothing is inserted when the vehicle is there at rest,
  e.g. with --autostart, so `tiltrotor sitl --autostart` flies what `tiltrotor fly` flies);
- the obstacles: the file's, or the exclusion fences uploaded (vertical cylinders and prisms,
  `missions.qgc`), or none.

The world of the file (vehicle, disturbance, noise, seed) is not part of the plan: an upload
replaces what the vehicle flies, not the weather.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

from bridge.sitl import mission_reference as mr
from bridge.sitl.protocol import PlanSource
from missions.transition import from_moving_start

TRANSITION_SPEEDS = {  # the way from a moving start to a file's reference [m/s], [rad/s]
    "cruise_speed": mr.DEFAULT_CRUISE_SPEED,
    "climb_speed": mr.DEFAULT_CLIMB_SPEED,
    "descent_speed": mr.DEFAULT_DESCENT_SPEED,
    "turn_rate": mr.DEFAULT_TURN_RATE,
}


@dataclasses.dataclass(frozen=True, eq=False)
class PlanContent:
    """One plan: the sources of the reference and of the obstacles (`PlanSource`), the --mission
    file's Mission (None without a file), the mission and fence item lists (the uploaded ones; for a
    file reference, the items the autopilot serves for download), home (lat deg, lon deg, alt m AMSL)."""

    mission_source: PlanSource = PlanSource.NONE
    fence_source: PlanSource = PlanSource.NONE
    file_mission: object | None = None
    mission_items: tuple = ()
    fence_items: tuple = ()
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @functools.cached_property
    def fence_obstacles(self) -> tuple:
        """The obstacles of the uploaded fence: exclusion circles and polygons (MissionError if bad)."""
        if not self.fence_items:
            return ()
        plan = mr.plan_from_items((), self.fence_items, home=self.home, source="uploaded fence")
        return plan.obstacles(plan.home_frame(), mr.DEFAULT_FENCE_D_STAR)

    @property
    def obstacles(self) -> tuple:
        """The obstacles of this plan (its fence source), the same objects every time."""
        if self.fence_source is PlanSource.FILE and self.file_mission is not None:
            return tuple(self.file_mission.obstacles)
        if self.fence_source is PlanSource.UPLOAD:
            return self.fence_obstacles
        return ()

    def describe(self) -> str:
        """One line: what the plan is."""
        name = getattr(self.file_mission, "name", "?")
        if self.mission_source is PlanSource.FILE:
            what = f"the file's mission {name}"
        elif self.mission_source is PlanSource.UPLOAD:
            what = f"an uploaded mission of {len(self.mission_items)} items"
        else:
            what = "no mission"
        if self.fence_source is PlanSource.FILE:
            fence = f"its {len(self.obstacles)} obstacles"
        elif self.fence_source is PlanSource.UPLOAD:
            fence = f"an uploaded fence of {len(self.obstacles)} exclusions"
        else:
            fence = "no obstacles"
        return f"{what}, {fence}"


def flown_mission(
    content: PlanContent,
    x_uav: Sequence[float],
    x_load: Sequence[float],
    vehicle,
    *,
    from_time_s: float = 0.0,
    controller: str = "ltv-mpc",
    seed: int = 0,
):
    """The `missions.Mission` flown from a MISSION start at state (x_uav (A.11), x_load (A.31)) (see
    the module docstring), None without a mission. MissionError / ValueError when it does not convert."""
    if content.mission_source is PlanSource.NONE:
        return None
    obstacles = content.obstacles
    if content.mission_source is PlanSource.FILE:
        mission = content.file_mission
        if mission is None:
            raise ValueError("the plan names a mission file this process does not have")
        start, _ = mr.moving_start(x_uav, vehicle, x_load=x_load, tracks=mission.tracks)
        reference = from_moving_start(start, mission.reference, from_t=from_time_s, **TRANSITION_SPEEDS)
        extra = max(0.0, float(mission.duration) - float(mission.reference.duration))
        if reference is mission.reference and obstacles == tuple(mission.obstacles):
            return mission
        return dataclasses.replace(
            mission, reference=reference, duration=reference.duration + extra, obstacles=tuple(obstacles)
        )
    start, on_ground = mr.moving_start(x_uav, vehicle)
    return mr.mission_from_items(
        content.mission_items,
        content.fence_items if content.fence_source is PlanSource.UPLOAD else (),
        home=content.home,
        start=start.p,
        psi0=start.psi,
        on_ground=on_ground,
        velocity=start.v,
        yaw_rate=start.r,
        vehicle=vehicle,
        controller=controller,
        seed=seed,
    )

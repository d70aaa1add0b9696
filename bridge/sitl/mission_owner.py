"""Who owns the mission: the autopilot holds ONE plan, the companion flies the same one.

The rule (docs/sitl/autopilot.md, "One mission for both processes"):

- The autopilot's plan (`bridge.sitl.flown_mission.PlanContent`) has a reference source and an
  obstacle source. With `--mission FILE` both start as the file's (`PlanSource.FILE`), else none.
- An accepted upload replaces the file's plan in both processes: a mission upload makes the
  uploaded items the reference AND the uploaded fence (possibly empty) the obstacles (the file's
  obstacles belong to the file's path); a fence upload makes its exclusions the obstacles and keeps
  the reference. A clear (MISSION_CLEAR_ALL, an upload of 0 items) is an upload of nothing. Each
  accepted change increments the plan's `revision` and is announced (STATUSTEXT, NOTICE), e.g.
  "Mission of 4 items replaces the file's mission ch4_square_yaw".
- An upload is refused (MISSION_ACK MAV_MISSION_INVALID and a STATUSTEXT with the reason) when it
  does not convert, while a mission is flown, or when the companion's controller (TR_CTRL)
  cannot fly it (`bridge.sitl.feasibility`: no horizontal tracking, a fence on a path it does not
  avoid).
- The fence is applied, not stored: its exclusions are the obstacles of the flown mission (the
  avoiding controllers keep out of them) and the geofence the autopilot enforces
  (`bridge.sitl.geofence`).
- Every state frame carries the plan stamp (`bridge.sitl.protocol.PlanStamp`); the companion
  loads a new revision (downloading the lists it needs) while it is not flying and announces the
  revision it holds with NAMED_VALUE_INT "TR_PLAN" (-1 - revision when it cannot fly it, with a
  STATUSTEXT saying why, forwarded to the ground station). A MISSION start while a connected
  companion has not loaded the current revision is refused: MAV_RESULT_TEMPORARILY_REJECTED while it
  loads (retry), DENIED when it cannot. Without a companion, the built-in stabiliser flies the plan.
- At every MISSION start both processes build the mission flown from the plan and the state of
  that period (`bridge.sitl.flown_mission.flown_mission`): a moving vehicle starts the reference
  at its position and velocity. A file's mission resumes at the current item (from plan time
  `PlanStamp.from_time_s`); an uploaded mission starts at item 0, as the companion builds it.
"""

from __future__ import annotations

import dataclasses
import logging
import math

from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl.feasibility import mission_problem
from bridge.sitl.flown_mission import PlanContent, flown_mission
from bridge.sitl.geofence import GF_NONE
from bridge.sitl.mission_protocol import MissionItem
from bridge.sitl.modes import MissionPlan, item_end_times
from bridge.sitl.protocol import FlightMode, PlanSource, PlanStamp, as_received, state_frame

LOG = logging.getLogger(__name__)
M = mavlink2
PLAN_VALUE_NAME = "TR_PLAN"  # NAMED_VALUE_INT the companion announces the revision it holds with
CONTROLLER_VALUE_NAME = "TR_RUNNING"  # NAMED_VALUE_INT: the index (controller_names()) of the controller it runs


def fill_times(ends) -> tuple[float, ...]:
    """Items without a reference piece (speed changes ...) are reached with the item before them."""
    out, last = [], 0.0
    for end in ends:
        last = end if math.isfinite(end) else last
        out.append(last)
    return tuple(out)


def ends_landing(items) -> bool:
    return bool(items) and items[-1].command == M.MAV_CMD_NAV_LAND


class MissionOwner:
    """The autopilot's plan (module docstring). `ap`: the `bridge.sitl.autopilot.Autopilot` (its
    logic, missions server, params, vehicle, state, home, seed and companion link are read)."""

    def __init__(self, ap, file_mission=None, file_items: tuple = (), file_id: int = 0):
        self.ap = ap
        home = (ap.home.lat0, ap.home.lon0, ap.home.alt0)
        source = PlanSource.FILE if file_mission is not None else PlanSource.NONE
        self.content = PlanContent(source, source, file_mission, tuple(file_items), (), home)
        self.revision = 0
        self.file_id = int(file_id) if file_mission is not None else 0
        self.from_time_s = 0.0
        self.companion_revision: int | None = None  # what the companion announced (None: nothing yet)
        self.companion_controller: int | None = None  # the index of the controller it announced it runs

    # ------------------------------------------------------------------ state
    def stamp(self) -> PlanStamp:
        c = self.content
        return PlanStamp(self.revision, c.mission_source, c.fence_source, self.file_id, self.from_time_s)

    @property
    def reach_m(self) -> float:
        """How far from B the vehicle's body reaches [m] (its bounding radius)."""
        return float(self.ap.vehicle.body.bounding_radius)

    @property
    def enforced_fences(self) -> tuple:
        """The exclusions the autopilot enforces: an uploaded fence's (a file's obstacles are not
        fences), none with GF_ACTION 0 (then the fence is only the avoiding controllers' obstacles)."""
        return self._enforced(self.content)

    def _enforced(self, content: PlanContent) -> tuple:
        if content.fence_source is not PlanSource.UPLOAD or int(self.ap.params["GF_ACTION"]) == GF_NONE:
            return ()
        return content.obstacles

    def controller(self) -> str:
        """The controller that flies the mission: the one the companion announced it runs
        (NAMED_VALUE_INT TR_RUNNING; TR_CTRL before it said), the built-in stabiliser without a companion."""
        from controllers.registry import controller_names

        if not self.ap.companion_connected():
            return "stabiliser"
        names = controller_names()
        index = self.companion_controller if self.companion_controller is not None else int(self.ap.params["TR_CTRL"])
        return names[index] if 0 <= index < len(names) else "stabiliser"

    def install(self) -> None:
        """Hand the plan to the flight logic and the geofence (at start and after each change)."""
        logic = self.ap.logic
        if self.content.mission_source is PlanSource.FILE:
            self.ap.missions.set_list(M.MAV_MISSION_TYPE_MISSION, self.content.mission_items)
        plan = self._file_plan() if self.content.mission_source is PlanSource.FILE else None
        if self.content.mission_source is PlanSource.UPLOAD:
            plan = self._plan(self._flown(self.ap.state), 0)
        logic.set_plan(plan)
        logic.plan_factory = self.plan_at if plan is not None else None
        logic.mission_gate = self.gate
        self.ap.geofence.fences = self.enforced_fences

    def _file_plan(self) -> MissionPlan:
        """The file's own plan (its reference from its initial state, the file's time axis)."""
        mission = self.content.file_mission
        n = len(self.content.mission_items)
        return MissionPlan(mission, fill_times(item_end_times(mission, n)), ends_landing(self.content.mission_items))

    def _plan(self, mission, first_item: int) -> MissionPlan:
        n = len(self.ap.missions.lists[M.MAV_MISSION_TYPE_MISSION])
        return MissionPlan(
            mission,
            fill_times(item_end_times(mission, n)),
            ends_landing(self.ap.missions.lists[M.MAV_MISSION_TYPE_MISSION]),
            first_item,
        )

    def _flown(self, state, content: PlanContent | None = None, from_time_s: float = 0.0):
        frame = as_received(state_frame(state, FlightMode.MISSION, 0.0))
        return flown_mission(
            content or self.content,
            frame.x_uav,
            frame.x_load,
            self.ap.vehicle,
            from_time_s=from_time_s,
            controller=self.controller(),
            seed=self.ap.seed(),
        )

    # ------------------------------------------------------------------ MISSION start
    def plan_at(self, state) -> MissionPlan:
        """The plan flown from a MISSION start at `state` (the flight logic's plan_factory); ValueError
        with the reason when the companion's controller cannot fly it."""
        logic = self.ap.logic
        first, from_time = 0, 0.0
        if self.content.mission_source is PlanSource.FILE and logic.mission_state != M.MISSION_STATE_COMPLETE:
            first = min(max(int(logic.current_item), 0), max(len(self.content.mission_items) - 1, 0))
            from_time = self._file_plan().start_time(first)
        mission = self._flown(state, from_time_s=from_time)
        problem = mission_problem(mission, self.controller(), self.enforced_fences, self.reach_m)
        if problem:
            raise ValueError(problem)
        self.from_time_s = from_time
        return self._plan(mission, first)

    def gate(self) -> tuple[int, str] | None:
        """Refusal of a MISSION start while a connected companion does not hold the current plan."""
        if not self.ap.companion_connected():
            return None
        held = self.companion_revision
        if held == self.revision:
            return None
        if held is not None and held == -1 - self.revision:
            return M.MAV_RESULT_DENIED, f"the companion cannot fly plan revision {self.revision} (see its message)"
        return M.MAV_RESULT_TEMPORARILY_REJECTED, f"the companion is loading plan revision {self.revision}; retry"

    def companion_announced(self, value: int) -> None:
        """NAMED_VALUE_INT TR_PLAN from the companion: the revision it holds (-1 - r: cannot fly r)."""
        if value == self.companion_revision:
            return
        self.companion_revision = int(value)
        if value == self.revision:
            LOG.info("the companion holds plan revision %d", value)

    # ------------------------------------------------------------------ uploads
    def validate_upload(self, mission_type: int, items: tuple[MissionItem, ...]) -> str | None:
        """An upload (or clear) of the mission or fence list: accepted (None) or the reason it is not."""
        from missions.errors import MissionError

        logic = self.ap.logic
        if logic.mode is FlightMode.MISSION and logic.armed:
            return "cannot change the mission or fence while flying it (switch to HOLD first)"
        c = self.content
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            source = PlanSource.UPLOAD if items else PlanSource.NONE
            new = dataclasses.replace(c, mission_source=source, mission_items=tuple(items))
            if c.fence_source is PlanSource.FILE:  # the file's obstacles go with the file's path
                new = dataclasses.replace(new, fence_source=PlanSource.UPLOAD, fence_items=())
        else:
            new = dataclasses.replace(c, fence_source=PlanSource.UPLOAD, fence_items=tuple(items))
        try:
            obstacles = new.obstacles
            mission = self._flown(self.ap.state, new) if new.mission_source is not PlanSource.NONE else None
        except (MissionError, ValueError) as exc:
            return str(exc)
        fences = self._enforced(new) if obstacles else ()
        if mission is not None:
            problem = mission_problem(mission, self.controller(), fences, self.reach_m)
            if problem:
                return problem
        before = c
        self.content = new
        self.revision += 1
        self.from_time_s = 0.0
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            self.ap.missions.set_list(M.MAV_MISSION_TYPE_MISSION, tuple(items))  # the server stores it too
        self.install()
        logic.say(self._announcement(mission_type, before, new), M.MAV_SEVERITY_NOTICE)
        return None

    def _announcement(self, mission_type: int, before: PlanContent, new: PlanContent) -> str:
        file_name = getattr(before.file_mission, "name", "")
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            if not new.mission_items:
                return f"Mission cleared (plan {self.revision}): nothing to fly"
            what = f"Mission of {len(new.mission_items)} items"
            replaced = f"replaces the file's mission {file_name}" if before.mission_source is PlanSource.FILE else "set"
            return f"{what} {replaced} (plan {self.revision})"
        n = len(new.obstacles)
        if not new.fence_items:
            return f"Fence cleared (plan {self.revision}): no obstacles"
        replaced = " replaces the file's obstacles" if before.fence_source is PlanSource.FILE else ""
        return f"Fence of {n} exclusions applied{replaced}: obstacles and geofence (plan {self.revision})"


__all__ = ["PLAN_VALUE_NAME", "MissionOwner", "ends_landing", "fill_times"]

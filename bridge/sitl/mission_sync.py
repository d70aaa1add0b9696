"""The companion's copy of the autopilot's plan (`bridge.sitl.mission_owner` has the rule).

Every state frame carries the autopilot's plan stamp (`bridge.sitl.protocol.PlanStamp`). When its
revision differs from the one the companion holds, the companion loads it while it is not flying
(MISSION and OFFBOARD frames are flown with what it holds; a MISSION start waits for the load,
`load(stamp, wait=True)`, which the autopilot's gate makes rare):

- the reference: the `--mission` file's (the autopilot's file id must be this file's,
  `plan_file_id`), or the uploaded mission items, downloaded with the mission protocol;
- the obstacles: the file's, or the exclusions of the uploaded fence (downloaded), or none;
- an obstacle-avoiding controller (`controllers.registry.avoids_obstacles`) is rebuilt for new
  obstacles in a background thread, the frames answered meanwhile (building the REMPC takes
  seconds); the new controller replaces the old one when it is built and the companion is not flying.

Then it announces the revision it holds: NAMED_VALUE_INT "TR_PLAN" = revision (or -1 - revision
when it cannot fly it, with a STATUSTEXT saying why, which the autopilot forwards to the ground
stations), at once and with every heartbeat. Nothing here stops the companion: a failed download or
build is announced and the previous plan is kept for nothing (the autopilot refuses the MISSION start).
"""

from __future__ import annotations

import concurrent.futures
import logging
import time

from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl.flown_mission import PlanContent
from bridge.sitl.mission_owner import CONTROLLER_VALUE_NAME, PLAN_VALUE_NAME
from bridge.sitl.mission_reference import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION
from bridge.sitl.protocol import PlanSource, PlanStamp, plan_file_id
from controllers.registry import avoids_obstacles, with_obstacles

LOG = logging.getLogger(__name__)
M = mavlink2


class Stale(Exception):
    """The autopilot's plan changed while its lists were downloaded."""


class MissionSync:
    """The companion's plan (module docstring). `companion`: the `bridge.sitl.companion.Companion`
    (its link, download, request_home, controller, vehicle, mission file are used)."""

    def __init__(self, companion):
        self.c = companion
        self.file_id = plan_file_id(companion.mission.source) if companion.mission is not None else 0
        self.revision: int | None = None  # the revision held
        self.failed: int | None = None  # the revision that could not be loaded
        self.content: PlanContent | None = None
        has_file_obstacles = companion.mission is not None and bool(companion.mission.obstacles)
        self.obstacles_key: tuple = ("file",) if has_file_obstacles else ()  # of the controller's obstacles
        self._build: concurrent.futures.Future | None = None
        self._build_for: tuple[int, PlanContent, tuple] | None = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self.loads = 0
        self.builds = 0

    # ------------------------------------------------------------------ announcements
    def announce(self) -> None:
        """NAMED_VALUE_INT TR_RUNNING: the index of the controller it runs (`controller_names()`), and
        TR_PLAN: the revision held, -1 - revision when it failed (nothing before the first)."""
        from controllers.registry import controller_names

        link = self.c.link
        names = controller_names()
        if self.c.controller_name in names:
            index = names.index(self.c.controller_name)
            link.send(link.mav.named_value_int_encode(_ms(), CONTROLLER_VALUE_NAME.encode(), index))
        if self.revision is None and self.failed is None:
            return
        value = self.revision if self.failed is None else -1 - self.failed
        link.send(link.mav.named_value_int_encode(_ms(), PLAN_VALUE_NAME.encode(), int(value)))

    def _say(self, text: str, severity: int) -> None:
        from bridge.sitl.autopilot import statustext_chunks

        link = self.c.link
        for msg in statustext_chunks(link.mav, severity, text, (self.loads % 0xFFFF) + 1):
            link.send(msg)

    # ------------------------------------------------------------------ loading
    def on_frame(self, frame) -> None:
        """Per state frame: harvest a finished build; load a new revision while not flying."""
        self.poll()
        stamp = frame.plan
        if stamp.revision in (self.revision, self.failed) or self._building(stamp.revision):
            return
        if not frame.flight_mode.flown_by_companion:
            self.load(stamp)

    def _building(self, revision: int) -> bool:
        return self._build_for is not None and self._build_for[0] == revision

    def load(self, stamp: PlanStamp, wait: bool = False) -> bool:
        """Load the plan of `stamp` (module docstring); True once it is held. wait: also wait for a
        controller build (a MISSION start that found the revision not loaded)."""
        if stamp.revision == self.revision:
            return True
        self.loads += 1
        try:
            content = self._content(stamp)
        except Stale as exc:
            LOG.info("%s", exc)
            return False
        except Exception as exc:  # noqa: BLE001 - a failed download or a foreign file never stops the companion
            self.failed = stamp.revision
            LOG.warning("cannot load plan revision %d: %s", stamp.revision, exc)
            self._say(f"cannot fly plan {stamp.revision}: {exc}", M.MAV_SEVERITY_ERROR)
            self.announce()
            return False
        key = _obstacles_key(content)
        if key != self.obstacles_key and avoids_obstacles(self.c.controller_name):
            self._start_build(stamp.revision, content, key)
            if not wait:
                return False
            self._build.result()
            return self.poll()
        self.hold(stamp.revision, content, key)
        return True

    def _content(self, stamp: PlanStamp) -> PlanContent:
        mission = self.c.mission
        wants_file = PlanSource.FILE in (stamp.mission_source, stamp.fence_source)
        if wants_file and (mission is None or stamp.file_id != self.file_id):
            have = "no mission file" if mission is None else f"another mission file ({mission.source.name})"
            raise ValueError(f"the autopilot flies its --mission file, this companion has {have}")
        mission_items = fence_items = ()
        if stamp.mission_source is PlanSource.UPLOAD:
            mission_items = tuple(self.c.download(MISSION_TYPE_MISSION))
        if stamp.fence_source is PlanSource.UPLOAD:
            fence_items = tuple(self.c.download(MISSION_TYPE_FENCE))
        home = self.c.request_home() if PlanSource.UPLOAD in (stamp.mission_source, stamp.fence_source) else (0, 0, 0)
        content = PlanContent(
            stamp.mission_source, stamp.fence_source, mission if wants_file else None, mission_items, fence_items, home
        )
        content.obstacles  # noqa: B018 - parse the fence now: a bad one fails the load, not the flight
        self.c.stats.downloads += int(bool(mission_items or fence_items))
        if self.c.plan_revision_seen != stamp.revision:  # the plan changed during the download: load again
            raise Stale(f"plan revision {self.c.plan_revision_seen} came during the download of {stamp.revision}")
        return content

    def _start_build(self, revision: int, content: PlanContent, key: tuple) -> None:
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="controller-build")
        c = self.c
        obstacles = content.obstacles
        LOG.info("building %s with %d obstacles for plan revision %d", c.controller_name, len(obstacles), revision)
        self._build_for = (revision, content, key)
        self._build = self._executor.submit(
            _timed, with_obstacles, c.controller_name, c.controller, c.vehicle, dict(c._overrides), obstacles
        )

    def poll(self) -> bool:
        """Take a finished controller build (not while flying); True when a plan was taken."""
        if self._build is None or not self._build.done() or self.c.flying:
            return False
        build, (revision, content, key) = self._build, self._build_for
        self._build = self._build_for = None
        try:
            controller, seconds = build.result()
        except Exception as exc:  # noqa: BLE001 - keep the previous controller, say why
            self.failed = revision
            LOG.warning("cannot build %s for plan revision %d: %s", self.c.controller_name, revision, exc)
            self._say(f"cannot build {self.c.controller_name} for plan {revision}: {exc}", M.MAV_SEVERITY_ERROR)
            self.announce()
            return False
        self.builds += 1
        self.c.use_controller(controller, content.obstacles)
        LOG.info("%s rebuilt with %d obstacles in %.2f s", self.c.controller_name, len(content.obstacles), seconds)
        self.hold(revision, content, key)
        return True

    def hold(self, revision: int, content: PlanContent, key: tuple | None = None) -> None:
        """Hold plan `revision` (its obstacles already in the controller, or ignored by it: then one
        warning line when they change) and announce it."""
        key = _obstacles_key(content) if key is None else key
        changed = key != self.obstacles_key
        self.revision, self.failed, self.content, self.obstacles_key = revision, None, content, key
        if not avoids_obstacles(self.c.controller_name):
            self.c._obstacles = content.obstacles
            if content.obstacles and changed:
                from bridge.flight import ignored_obstacles_warning

                LOG.warning("%s", ignored_obstacles_warning(self.c.controller_name, content.obstacles))
        LOG.info("plan revision %d held: %s", revision, content.describe())
        self.announce()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)


def _obstacles_key(content: PlanContent) -> tuple:
    """What identifies the obstacles of a plan: the file's, the uploaded fence items, or () for none."""
    if not content.obstacles:
        return ()
    if content.fence_source is PlanSource.FILE:
        return ("file",)
    return tuple(content.fence_items)


def _timed(build, *args):
    start = time.perf_counter()
    return build(*args), time.perf_counter() - start


def _ms() -> int:
    return int(time.monotonic() * 1e3) & 0xFFFFFFFF

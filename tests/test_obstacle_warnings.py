"""A controller that ignores obstacles, given a mission with obstacles, says so in one warning line
before the flight: `tiltrotor fly` (tests/test_obstacle_matrix.py), `tiltrotor companion` at start-up
and when fences arrive with a downloaded mission."""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
from support.autopilot_process import FIRST_INSTANCE, ROOT, child_env

from bridge.flight import avoiding_controllers, ignored_obstacles_warning
from missions.obstacles import Cylinder

FENCE = Cylinder(np.array([1.0, 2.0]), 0.5, -math.inf, math.inf, 0.5)


def test_the_warning_names_the_controller_and_only_for_those_that_ignore_obstacles():
    assert avoiding_controllers() == ["empc", "rempc"]
    line = ignored_obstacles_warning("ltv-mpc", (FENCE,))
    assert line.startswith("warning: controller ltv-mpc does not avoid obstacles") and "\n" not in line
    assert "has 1" in line and "empc, rempc" in line
    assert ignored_obstacles_warning("empc", (FENCE,)) is None
    assert ignored_obstacles_warning("ltv-mpc", ()) is None


def test_companion_warns_once_when_fences_arrive_for_a_controller_that_ignores_them(caplog):
    from bridge.sitl import companion as companion_module
    from bridge.sitl.flown_mission import PlanContent
    from bridge.sitl.mission_reference import MissionItem
    from bridge.sitl.protocol import PlanSource
    from missions.geodesy import LocalFrame

    home = (-19.8697, -43.9640, 800.0)
    lat, lon, _ = LocalFrame(*home).to_geodetic(1.0, 2.0, 0.0)
    circle = MissionItem(0, 5, 5004, 0.5, x=round(float(lat) * 1e7), y=round(float(lon) * 1e7), mission_type=1)
    plan = PlanContent(PlanSource.NONE, PlanSource.UPLOAD, None, (), (circle,), home)  # a fence, downloaded
    link = companion_module.companion_link("udpout:127.0.0.1:9")  # a discard port: nothing is sent here
    try:
        flying = companion_module.Companion(link, controller_name="ltv-mpc")
        with caplog.at_level("WARNING"):
            flying.sync.hold(1, plan)
            flying.sync.hold(2, plan)  # the same fence again: no second warning
        warned = [r.getMessage() for r in caplog.records if "does not avoid obstacles" in r.getMessage()]
        assert len(warned) == 1 and "ltv-mpc" in warned[0]
    finally:
        link.close()


def test_companion_command_warns_before_it_is_ready():
    """`tiltrotor companion --mission ch4_obstacles --controller lti-mpc`: one warning line on stderr
    before the ready line (the real process)."""
    argv = [sys.executable, "-m", "bridge.cli", "companion", "--mission", "ch4_obstacles", "--controller", "lti-mpc"]
    proc = subprocess.Popen(
        [*argv, "--instance", str(FIRST_INSTANCE + 12)],
        cwd=ROOT,
        env=child_env(),
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    lines = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line.rstrip("\n"))
            if line.startswith("companion ready"):
                break
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    ready = next(i for i, line in enumerate(lines) if line.startswith("companion ready"))
    warnings = [line for line in lines[:ready] if line.startswith("warning:")]
    assert len(warnings) == 1 and "lti-mpc does not avoid obstacles" in warnings[0], lines

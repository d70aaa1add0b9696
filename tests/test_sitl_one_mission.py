"""One mission for both SITL processes (bridge.sitl.mission_owner, bridge.sitl.mission_sync).

The real autopilot and the real companion run in this process, each in its thread, over their UDP
companion link in lockstep (instance 146); a pymavlink ground station on the GCS link uploads while
the vehicle climbs, as a MAVSDK script does. Known answers: both processes fly the SAME reference
(sampled values equal to the last bit: built from the same numbers), which starts at the vehicle's
position and velocity; the first MISSION frame carries mission time 0 (mode changes happen at
period boundaries); a companion without the autopilot's mission file says so and the MISSION start
is denied with the reason."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE
from support.mavlink_client import Client, statustext
from support.ports import remotes
from test_sitl_autopilot import _upload

from bridge.sitl import protocol
from bridge.sitl.autopilot import Autopilot, AutopilotConfig
from bridge.sitl.companion import Companion, companion_link, run
from bridge.sitl.mission_reference import MissionItem
from bridge.sitl.protocol import FlightMode, PlanSource, custom_mode
from missions import load_mission, resolve_mission
from plant.coordinates import UAV

INSTANCE = FIRST_INSTANCE + 6


class Pair:
    """Autopilot + companion threads on one instance, and a ground station."""

    def __init__(self, autopilot_mission, companion_mission, controller: str = "stabiliser"):
        self.autopilot = Autopilot(
            AutopilotConfig(instance=INSTANCE, **remotes(INSTANCE), mission=autopilot_mission, lockstep=True)
        )
        self.autopilot.open_links()
        self.gcs = Client("udpin", self.autopilot.ports.gcs_remote.port)
        url = f"udpout:127.0.0.1:{self.autopilot.ports.companion.port}"
        self.companion = Companion(companion_link(url), controller_name=controller, mission=companion_mission)
        self.first_mission_frame: protocol.StateFrame | None = None
        self.companion._on_frame_hooks.append(self._hook)
        self.stop = threading.Event()
        self.threads = [
            threading.Thread(target=self.autopilot.run, args=(self.stop,), daemon=True),
            threading.Thread(target=run, args=(self.companion, self.stop), daemon=True),
        ]
        for thread in self.threads:
            thread.start()
        assert self.gcs.recv("HEARTBEAT", 10) is not None

    def _hook(self, frame, u):
        if frame.flight_mode is FlightMode.MISSION and self.first_mission_frame is None:
            self.first_mission_frame = frame

    def wait(self, condition, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f"{what} not within {timeout} s (t = {self.autopilot.state.t:.2f} s)"
            assert self.autopilot.state.outcome is None, self.autopilot.state.detail
            time.sleep(0.01)

    def close(self):
        self.stop.set()
        for thread in self.threads:
            thread.join(10)
        self.companion.sync.close()
        self.gcs.close()
        self.autopilot.close()


def _item(autopilot, seq: int, east: float, north: float, z: float, mission_type: int = 0, **kw) -> MissionItem:
    lat, lon, _ = autopilot.home.to_geodetic(east, north, 0.0)
    return MissionItem(
        seq,
        kw.pop("frame", 6),
        kw.pop("command", 16),
        x=round(float(lat) * 1e7),
        y=round(float(lon) * 1e7),
        z=z,
        mission_type=mission_type,
        **kw,
    )


@pytest.fixture
def short_line():
    return load_mission(resolve_mission("short_line"))  # hovering at 1.5 m, a gust, noise


def test_an_upload_while_climbing_is_the_mission_both_fly(short_line):
    pair = Pair(short_line, short_line)
    ap, gcs = pair.autopilot, pair.gcs
    try:
        pair.wait(lambda: ap.owner.companion_revision == 0, 30, "the companion holding the file's plan")
        assert ap.owner.stamp().mission_source is PlanSource.FILE
        # take-off to 30 m, MISSION at 2.5 m: still climbing at full rate, however far the lockstep pair runs ahead
        assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, ap.home.alt0 + 30.0).result == 0
        square = [_item(ap, k, e, n, 3.0) for k, (e, n) in enumerate([(1, 0), (1, 1), (0, 1), (0, 0)])]
        fence = [_item(ap, 0, 0.5, -0.85, 0.0, 1, frame=5, command=M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, param1=0.2)]
        assert _upload(gcs, square, M.MAV_MISSION_TYPE_MISSION) == M.MAV_MISSION_ACCEPTED
        assert _upload(gcs, fence, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
        assert ap.owner.stamp().revision == 2 and ap.owner.stamp().fence_source is PlanSource.UPLOAD
        pair.wait(lambda: ap.owner.companion_revision == 2, 30, "the companion holding plan 2")
        assert len(pair.companion.sync.content.obstacles) == 1
        pair.wait(lambda: ap.state.xi_B[2] > 2.5, 60, "climbing above 2.5 m")
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4).result == M.MAV_RESULT_ACCEPTED
        pair.wait(lambda: pair.first_mission_frame is not None, 30, "the companion flying")
        frame = pair.first_mission_frame
        assert frame.mission_time_s == 0.0  # the mode changed at a period boundary, before this frame
        v_z = float(frame.x_uav[UAV.qdot("z")])
        assert v_z > 0.3  # the vehicle was still climbing
        ours = ap.logic.plan.mission.reference
        theirs = pair.companion._flown_mission.reference
        assert ours.duration == theirs.duration
        t = np.linspace(-1.0, ours.duration + 1.0, 997)
        a, b = ours.sample(t), theirs.sample(t)
        assert np.array_equal(a.p_d, b.p_d) and np.array_equal(a.psi_d, b.psi_d)  # the same reference, bit for bit
        start = ours.at(0.0)
        assert np.allclose(start.p_d[0], frame.x_uav[UAV.qs("x", "y", "z")], atol=0.006)  # quantised to 1 cm
        assert np.allclose(start.p_d[1], frame.x_uav[UAV.qdots("x", "y", "z")], atol=0.006)  # and to 1 cm/s
        assert ours.pieces[0].label == "brake"
        assert np.allclose(ours.at(1e9).p, [0.0, 0.0, 3.0], atol=0.02)  # it ends at the square's last corner
        beat = gcs.recv("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1)
        assert beat.custom_mode == custom_mode(FlightMode.MISSION)
    finally:
        pair.close()


def test_a_companion_without_the_file_says_so_and_the_mission_is_denied(short_line):
    pair = Pair(short_line, None)
    ap, gcs = pair.autopilot, pair.gcs
    try:
        pair.wait(lambda: ap.owner.companion_revision == -1, 30, "the companion's refusal")
        texts = [statustext(gcs, 3) for _ in range(6)]
        forwarded = [t for t in texts if t and t.startswith("Companion: cannot fly plan 0")]
        assert forwarded and "this companion has no mission file" in forwarded[0], texts
        ack = gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)
        assert ack.result == M.MAV_RESULT_DENIED
        assert ap.logic.mode is FlightMode.HOLD
    finally:
        pair.close()


def test_the_gate_waits_for_the_companion():
    autopilot = Autopilot(AutopilotConfig(instance=FIRST_INSTANCE + 9, **remotes(FIRST_INSTANCE + 9)))
    owner = autopilot.owner
    assert owner.gate() is None  # no companion: the stabiliser flies the plan
    autopilot._companion_wall = time.monotonic()  # a companion is connected ...
    assert owner.gate()[0] == M.MAV_RESULT_TEMPORARILY_REJECTED  # ... and has announced nothing yet
    owner.companion_announced(0)
    assert owner.gate() is None
    owner.revision = 1
    refusal = owner.gate()
    assert refusal[0] == M.MAV_RESULT_TEMPORARILY_REJECTED and "revision 1" in refusal[1]
    owner.companion_announced(-2)  # cannot fly revision 1
    assert owner.gate()[0] == M.MAV_RESULT_DENIED

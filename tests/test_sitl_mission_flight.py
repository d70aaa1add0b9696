"""An uploaded mission and fence become the reference and the obstacles; without a companion the
built-in stabiliser flies the mission to the end: items reached in order, COMPLETE, landed, disarmed.

The mission and fence of the shipped sample .plan are uploaded over UDP by a pymavlink ground
station on the GCS link (instance 143); the autopilot runs in this process, stepped as fast as it
goes (no pacing): the 128 s mission takes 15-45 s of wall time on 2 shared cores (slow test).
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE, ROOT
from support.mavlink_client import Client, statustext
from support.ports import remotes
from test_sitl_autopilot import _download, _upload

from bridge.sitl.autopilot import Autopilot, AutopilotConfig
from bridge.sitl.mission_reference import items_from_plan_file
from bridge.sitl.protocol import FlightMode, custom_mode
from missions.geodesy import LocalFrame
from missions.obstacles import Cylinder

INSTANCE = FIRST_INSTANCE + 3


@pytest.mark.slow
def test_uploaded_plan_is_flown_by_the_stabiliser_to_the_end():
    mission, fence, home = items_from_plan_file(ROOT / "missions" / "examples" / "sample.plan")
    # the plan's exclusion circle lies across the first leg and obstacles are solid (docs/obstacles.md);
    # the stabiliser ignores obstacles, so the circle is moved 2 m north, off the path (1.5 m clear)
    fence = (dataclasses.replace(fence[0], x=fence[0].x + round(2.0 / 111_320 * 1e7)),)
    autopilot = Autopilot(AutopilotConfig(instance=INSTANCE, **remotes(INSTANCE), home=home))
    autopilot.open_links()
    stop = threading.Event()

    def spin():
        while not stop.is_set() and autopilot.state.t < 300.0:
            autopilot.step()

    gcs = Client("udpin", autopilot.ports.gcs_remote.port)
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        assert gcs.recv("HEARTBEAT", 10) is not None
        assert _upload(gcs, fence, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
        assert _upload(gcs, mission, M.MAV_MISSION_TYPE_MISSION) == M.MAV_MISSION_ACCEPTED
        assert len(_download(gcs, M.MAV_MISSION_TYPE_MISSION)) == len(mission)
        # the fence's exclusion circle is an obstacle of the reference mission, at its local position
        (obstacle,) = autopilot.obstacles
        assert isinstance(obstacle, Cylinder)
        east, north, _ = LocalFrame(*home).to_local(fence[0].x * 1e-7, fence[0].y * 1e-7, home[2])
        assert np.allclose(obstacle.centre_xy, [east, north], atol=0.02)
        assert obstacle.radius == pytest.approx(fence[0].param1)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
        assert gcs.recv("HEARTBEAT", 5, lambda m: m.custom_mode == custom_mode(FlightMode.MISSION)) is not None
        reached, states = [], set()
        while True:
            msg = gcs.recv(("MISSION_ITEM_REACHED", "MISSION_CURRENT", "HEARTBEAT"), 60)
            assert msg is not None, f"mission stalled at t = {autopilot.state.t:.1f} s, reached {reached}"
            if msg.get_type() == "MISSION_ITEM_REACHED":
                reached.append(msg.seq)
            elif msg.get_type() == "MISSION_CURRENT":
                states.add(msg.mission_state)
                assert msg.total == len(mission)
            elif not msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                break
    finally:
        stop.set()
        thread.join(10)
        gcs.close()
        autopilot.close()
    assert reached == list(range(len(mission)))
    assert M.MISSION_STATE_ACTIVE in states and M.MISSION_STATE_COMPLETE in states
    modes = [mode for _, mode, _ in autopilot.mode_changes]
    assert modes[-3:] == [FlightMode.MISSION, FlightMode.LAND, FlightMode.READY]  # the plan ends with NAV_LAND
    assert autopilot.state.outcome is None and autopilot.state.uav_on_ground
    assert np.linalg.norm(autopilot.state.xi_B[:2]) < 0.05  # landed back at home, as the plan says
    t_mission, t_land = autopilot.mode_changes[-3][0], autopilot.mode_changes[-2][0]
    assert t_land - t_mission == pytest.approx(autopilot.logic.plan.duration, abs=0.03)


def test_uploaded_fence_exclusions_become_obstacles():
    """Circle and polygon exclusions of an uploaded fence are the mission's obstacles; inclusions are not."""
    mission, fence, home = items_from_plan_file(ROOT / "missions" / "examples" / "sample.plan")
    frame = LocalFrame(*home)
    lat, lon, _ = frame.to_geodetic(np.array([3.0, 5.0, 5.0, 3.0]), np.array([3.0, 3.0, 4.0, 4.0]), np.zeros(4))
    polygon = [(round(float(a) * 1e7), round(float(b) * 1e7)) for a, b in zip(lat, lon, strict=False)]
    autopilot = Autopilot(AutopilotConfig(instance=INSTANCE, **remotes(INSTANCE), home=home))
    autopilot.open_links()
    gcs = Client("udpin", autopilot.ports.gcs_remote.port)
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            autopilot.poll(0.01)
            autopilot._publish()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        assert gcs.recv("HEARTBEAT", 10) is not None
        items = [
            gcs.mav.mission_item_int_encode(
                1,
                1,
                k,
                M.MAV_FRAME_GLOBAL_INT,
                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                0,
                1,
                4,
                0,
                0,
                0,
                x,
                y,
                0.0,
                M.MAV_MISSION_TYPE_FENCE,
            )
            for k, (x, y) in enumerate(polygon)
        ]
        items.append(
            gcs.mav.mission_item_int_encode(
                1,
                1,
                4,
                M.MAV_FRAME_GLOBAL_INT,
                M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                0,
                1,
                50.0,
                0,
                0,
                0,
                fence[0].x,
                fence[0].y,
                0.0,
                M.MAV_MISSION_TYPE_FENCE,
            )
        )
        items.append(fence[0].encode(gcs.mav))  # the plan's exclusion circle
        items[-1].seq = 5
        assert _upload(gcs, items, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
        # the plan's path crosses its own exclusion circle (it is made for the avoiding controllers):
        # refused for the stabiliser while the geofence is enforced, accepted with GF_ACTION 0
        assert _upload(gcs, mission, M.MAV_MISSION_TYPE_MISSION) == M.MAV_MISSION_INVALID
        texts = [statustext(gcs, 5) for _ in range(3)]
        assert any(t and "does not avoid obstacles" in t for t in texts), texts
        autopilot.params.set("GF_ACTION", 0, armed=False)
        assert len(autopilot.obstacles) == 2  # applied at once, before any mission: obstacles and geofence
        assert autopilot.geofence.fences == autopilot.obstacles
        assert _upload(gcs, mission, M.MAV_MISSION_TYPE_MISSION) == M.MAV_MISSION_ACCEPTED
        kinds = sorted(type(o).__name__ for o in autopilot.obstacles)
        assert kinds == ["Cylinder", "Prism"]
        prism = next(o for o in autopilot.obstacles if type(o).__name__ == "Prism")
        assert prism.contains(np.array([4.0, 3.5, 1.0])) and not prism.contains(np.array([2.0, 3.5, 1.0]))
        # a polygon with too few vertices is refused, and says why
        gcs.drain()
        assert _upload(gcs, items[:2], M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_INVALID
        text = statustext(gcs)
        assert text is not None and text.startswith("fence refused:") and "vertex count" in text
    finally:
        stop.set()
        thread.join(5)
        gcs.close()
        autopilot.close()

"""MISSION_ITEM_INT lists -> Mission: the same reference and obstacles as the .plan they come from."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bridge.sitl.mission_reference import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FRAME_GLOBAL_INT,
    MISSION_TYPE_FENCE,
    MissionItem,
    items_from_plan_file,
    mission_from_items,
    mission_start,
)
from missions import Cylinder, MissionError, Prism, load_mission
from missions.geodesy import LocalFrame

PLAN_MISSION = "missions/examples/sample_plan.yaml"
PLAN = "missions/examples/sample.plan"


def _wire(items):
    """Through real MAVLink 2 bytes and back (float32 params, int32 lat/lon)."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for item in items:
        msg = item.encode(mav)
        decoded = mav.parse_char(msg.pack(mav))
        out.append(decoded)
    return out


def test_plan_file_and_its_items_give_the_same_reference():
    from_file = load_mission(PLAN_MISSION)
    items, fence, home = items_from_plan_file(PLAN)
    from_items = mission_from_items(
        _wire(items),
        _wire(fence),
        home=home,
        cruise_speed=0.6,
        climb_speed=0.4,
        descent_speed=0.3,
        turn_rate=0.8,
        fence_d_star=0.5,
    )
    assert from_items.reference.duration == pytest.approx(from_file.reference.duration, abs=0.05)
    t = np.linspace(0.0, min(from_file.reference.duration, from_items.reference.duration), 400)
    a, b = from_file.reference.window(0.0, t[1], len(t)), from_items.reference.window(0.0, t[1], len(t))
    assert np.max(np.abs(a.p_d[:, 0] - b.p_d[:, 0])) < 0.03  # 1e-7 deg quantisation of MISSION_ITEM_INT
    assert np.max(np.abs(np.unwrap(a.psi_d[:, 0]) - np.unwrap(b.psi_d[:, 0]))) < 0.05
    assert len(from_items.obstacles) == len(from_file.obstacles) == 1
    o_file, o_items = from_file.obstacles[0], from_items.obstacles[0]
    assert isinstance(o_items, Cylinder)
    assert np.allclose(o_items.centre_xy, o_file.centre_xy, atol=0.02) and o_items.radius == pytest.approx(0.8)
    assert from_items.initial.on_ground and from_items.tracks == "uav"


def test_square_mission_from_the_air_and_a_polygon_fence(vehicle):
    home = (-19.869, -43.964, 800.0)
    frame = LocalFrame(*home)
    corners = [(2, 0), (2, 2), (0, 2), (0, 0)]
    items = []
    for seq, (e, n) in enumerate(corners):
        lat, lon, _ = frame.to_geodetic(e, n, 0.0)
        items.append(MissionItem(seq, 6, 16, 0, 0, 0, math.nan, round(lat * 1e7), round(lon * 1e7), 2.5))
    square = [(4, 4), (5, 4), (5, 5), (4, 5)]
    fence = []
    for e, n in square:
        lat, lon, _ = frame.to_geodetic(e, n, 0.0)
        fence.append(
            MissionItem(
                len(fence),
                FRAME_GLOBAL_INT,
                FENCE_POLYGON_EXCLUSION,
                4,
                0,
                0,
                0,
                round(lat * 1e7),
                round(lon * 1e7),
                0,
                MISSION_TYPE_FENCE,
            )
        )
    start, psi0, on_ground = mission_start(np.r_[[0.0, 0.0, 2.5, 0, 0, 0.0], np.zeros(14)], vehicle)
    assert not on_ground and start == (0.0, 0.0, 2.5)
    m = mission_from_items(items, fence, home=home, start=start, psi0=psi0, on_ground=on_ground)
    assert np.allclose(m.reference.at(0.0).p_d[0], [0, 0, 2.5])
    end = m.reference.at(m.reference.duration).p_d[0]
    assert np.allclose(end, [0, 0, 2.5], atol=0.01)
    samples = m.reference.window(0.0, 0.1, int(m.reference.duration / 0.1))
    assert np.allclose(samples.p_d[:, 0, 2], 2.5, atol=1e-6)  # all at 2.5 m
    assert np.max(samples.p_d[:, 0, 0]) == pytest.approx(2.0, abs=0.01)
    assert isinstance(m.obstacles[0], Prism) and m.obstacles[0].contains(np.array([4.5, 4.5, 1.0]))


def test_bad_items_are_named(vehicle):
    home = (-19.869, -43.964, 800.0)
    with pytest.raises(MissionError, match="mission item 1.*command"):
        mission_from_items([MissionItem(0, 6, 22, z=2.0), MissionItem(1, 6, 999)], home=home)
    with pytest.raises(MissionError, match="fence item 0.*param1"):
        mission_from_items(
            [MissionItem(0, 6, 22, z=2.0)],
            [
                MissionItem(
                    0, 5, FENCE_CIRCLE_EXCLUSION, -1.0, x=-198690000, y=-439640000, mission_type=MISSION_TYPE_FENCE
                )
            ],
            home=home,
        )
    with pytest.raises(MissionError, match="take-off needs an altitude"):
        mission_from_items([MissionItem(0, 6, 22, z=math.nan)], home=home)


def test_mission_start_rounds_so_both_processes_agree(vehicle):
    x = np.zeros(20)
    x[:6] = [1.23456, -2.0049, 0.1003, 0, 0, 0.3333]
    x32 = x.astype(np.float32).astype(float)
    assert mission_start(x, vehicle) == mission_start(x32, vehicle) == ((1.23, -2.0, 0.1), 0.33, True)


def test_an_obstacle_avoiding_controller_gets_the_fences(vehicle, monkeypatch):
    """Fences downloaded with the mission reach a controller that avoids obstacles (every factory
    gets them as its third argument; `ControllerInfo.avoids_obstacles` says who uses them)."""
    import dataclasses

    from bridge.sitl import companion as companion_module
    from controllers import registry
    from controllers.stabiliser import Stabiliser

    seen = []

    @dataclasses.dataclass(frozen=True)
    class AvoidingInfo:
        name: str = "avoiding"
        description: str = "a stabiliser that records its obstacles"
        avoids_obstacles: bool = True

        @staticmethod
        def factory(v, overrides, obstacles):
            seen.append(obstacles)
            return Stabiliser(v)

    monkeypatch.setitem(registry.REGISTRY, "avoiding", AvoidingInfo())
    fence = Cylinder(np.array([1.0, 2.0]), 0.5, -math.inf, math.inf, 0.5)
    controller = registry.make_controller("avoiding", vehicle, {}, (fence,))
    assert isinstance(controller, Stabiliser) and seen == [(fence,)]
    assert not registry.avoids_obstacles("ltv-mpc") and registry.avoids_obstacles("empc")
    assert isinstance(registry.make_controller("stabiliser", vehicle, {}, (fence,)), Stabiliser)
    link = companion_module.companion_link("udpout:127.0.0.1:9")  # a discard port: nothing is sent here
    try:
        flying = companion_module.Companion(link, controller_name="avoiding")
        assert seen[-1] == ()  # no mission file: no obstacles yet
        # what the plan sync (bridge.sitl.mission_sync) builds and installs for one exclusion fence
        rebuilt = registry.with_obstacles("avoiding", flying.controller, vehicle, {}, (fence,))
        flying.use_controller(rebuilt, (fence,))
        assert seen[-1] == (fence,) and flying._obstacles == (fence,) and flying.controller is rebuilt
        assert len(seen) == 3  # a fresh build (a Stabiliser has no with_obstacles)
    finally:
        link.close()

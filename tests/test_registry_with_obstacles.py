"""controllers.registry.with_obstacles: the REMPC cascade rebuilt for other obstacles shares its inner
loop and tube design and commands exactly what a freshly built REMPC commands; the others are built
afresh. (The SITL companion rebuilds its controller this way when an uploaded fence changes.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.registry import make_controller, with_obstacles
from missions import load_mission, resolve_mission
from missions.obstacles import Cylinder
from plant.sensors import Measurement

FENCE = (Cylinder(np.array([0.5, -0.45]), 0.2, -math.inf, math.inf, 0.5),)


def _commands(controller, mission, steps: int = 30) -> np.ndarray:
    """The commands over `steps` periods on the mission's initial state, held (open loop)."""
    from bridge.flight import mission_simulator, mission_vehicle, reset_to_initial

    simulator = mission_simulator(mission, mission_vehicle(mission), 0.012)
    state = reset_to_initial(simulator, mission)
    m = Measurement(t=0.0, x_uav=state.x_uav, x_load=state.x_load, rope_length=state.rope_length)
    controller.reset(m, mission.reference)
    out = []
    for k in range(steps):
        m = Measurement(t=k * 0.012, x_uav=state.x_uav, x_load=state.x_load, rope_length=state.rope_length)
        out.append(controller.update(k * 0.012, m, mission.reference).u)
    return np.array(out)


def test_the_rempc_is_rebuilt_for_new_obstacles_without_redesigning_its_tube(vehicle):
    mission = load_mission(resolve_mission("short_line"))
    old = make_controller("rempc", vehicle, {}, ())
    new = with_obstacles("rempc", old, vehicle, {}, FENCE)
    assert new is not old and new.inner is old.inner and new.outer.design is old.outer.design
    assert len(new.outer.obstacles) == 1 and len(old.outer.obstacles) == 0
    fresh = make_controller("rempc", vehicle, {}, FENCE)
    assert np.array_equal(_commands(new, mission), _commands(fresh, mission))


@pytest.mark.parametrize("name", ["empc", "ltv-mpc"])
def test_the_others_are_built_afresh(vehicle, name):
    old = make_controller(name, vehicle, {}, ())
    new = with_obstacles(name, old, vehicle, {}, FENCE)
    assert new is not old and type(new) is type(old)
    if name == "empc":
        assert len(new.obstacles) == 1

"""The built-in stabiliser on the real simulator: hold, step, yaw symmetry, take-off and landing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.stabiliser import Setpoint, Stabiliser
from plant.coordinates import UAV
from plant.sensors import SensorNoise, measure
from plant.simulator import ContactMode

EXACT = SensorNoise(enabled=False)


@pytest.fixture(scope="module")
def stabiliser(vehicle):
    return Stabiliser(vehicle)


def fly(simulator, stabiliser, state, until_t, rng, noise=EXACT):
    """Step the closed loop until `until_t`; the states after each step."""
    states = []
    while state.t < until_t - 1e-9:
        command = stabiliser.update(state.t, measure(state, noise, rng))
        state = simulator.step(command.u)
        states.append(state)
        assert state.outcome is None, state.detail
    return states


def test_lqr_closed_loop_is_stable(stabiliser, models):
    """The gain stabilises the augmented discrete linearisation it was computed for."""
    from plant.linearize import discretize_zoh, linearize

    lin = discretize_zoh(linearize(models["uav"], stabiliser.trim.x, stabiliser.trim.u), 0.012)
    n, n_i = UAV.n_x, 4
    C = np.zeros((n_i, n))
    for row, name in enumerate(("x", "y", "z", "psi")):
        C[row, UAV.q(name)] = 1.0
    A = np.block([[lin.A, np.zeros((n, n_i))], [0.012 * C, np.eye(n_i)]])
    B = np.vstack([lin.B, np.zeros((n_i, 4))])
    assert np.max(np.abs(np.linalg.eigvals(A + B @ stabiliser.K))) < 1.0


def test_hold_keeps_the_trim_with_noise(simulator, stabiliser, rng):
    state = simulator.reset_hover((1.0, -2.0, 3.0), 0.7)
    stabiliser.reset(measure(state, EXACT, rng))
    stabiliser.set_setpoint(Setpoint((1.0, -2.0, 3.0), 0.7))
    states = fly(simulator, stabiliser, state, 4.0, rng, noise=SensorNoise())
    errors = np.array([np.linalg.norm(s.xi_B - [1.0, -2.0, 3.0]) for s in states])
    assert errors.max() < 0.1
    assert abs(states[-1].x_uav[UAV.q("psi")] - 0.7) < 0.02


def _step(simulator, stabiliser, rng, psi):
    R = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
    state = simulator.reset_hover((0.0, 0.0, 2.0), psi)
    stabiliser.reset(measure(state, EXACT, rng))
    stabiliser.set_setpoint(Setpoint(tuple(R @ [1.5, 0.0, 0.0] + [0, 0, 2.0]), psi))
    states = fly(simulator, stabiliser, state, 10.0, rng)
    return np.array([R.T @ (s.xi_B - [0, 0, 2.0]) for s in states])


def test_step_reaches_the_setpoint_and_is_yaw_invariant(simulator, stabiliser, rng):
    """A 1.5 m step along the body x axis settles; rotated by 1 rad of yaw it is the same response
    (the plant and the yaw-rotated gain are invariant under yaw)."""
    body = _step(simulator, stabiliser, rng, 0.0)
    rotated = _step(simulator, stabiliser, rng, 1.0)
    assert np.linalg.norm(body[-1] - [1.5, 0, 0]) < 0.05
    assert body[:, 0].max() < 1.5 + 0.25  # overshoot of the load-carrying aircraft
    assert np.max(np.abs(body - rotated)) < 1e-9  # the same response to rounding (measured < 1e-12)


def test_take_off_from_the_ground_lifts_the_load(simulator, stabiliser, rng):
    state = simulator.reset_on_ground(0.5, 0.5, 0.3)
    assert state.uav_on_ground and state.load_on_ground
    stabiliser.reset(measure(state, EXACT, rng))
    stabiliser.set_setpoint(Setpoint((0.5, 0.5, 2.5), 0.3))
    states = fly(simulator, stabiliser, state, 9.0, rng)
    climb = np.array([s.x_uav[UAV.qdot("z")] for s in states])
    assert climb.max() < stabiliser.tuning.v_up_max + 0.15  # rate-limited climb
    final = states[-1]
    assert final.mode is ContactMode.CARRIED and not final.load_on_ground
    assert np.linalg.norm(final.xi_B - [0.5, 0.5, 2.5]) < 0.05


def test_landing_sets_the_load_down_first_and_touches_down_slowly(simulator, stabiliser, rng, vehicle):
    state = simulator.reset_hover((-1.0, 2.0, 3.0), -0.5)
    stabiliser.reset(measure(state, EXACT, rng))
    stabiliser.set_setpoint(stabiliser.landing_setpoint(-1.0, 2.0, -0.5))
    states = fly(simulator, stabiliser, state, 10.0, rng)
    landed = next(i for i, s in enumerate(states) if s.uav_on_ground)
    load_down = next(i for i, s in enumerate(states) if s.load_on_ground)
    assert load_down < landed
    touchdown_speed = -states[landed - 1].x_uav[UAV.qdot("z")]
    assert 0.2 < touchdown_speed < 1.0
    assert all(s.uav_on_ground for s in states[landed:])  # it stays down
    assert np.linalg.norm(states[-1].xi_B[:2] - [-1.0, 2.0]) < 0.05
    assert states[-1].xi_B[2] == pytest.approx(vehicle.ground.clearance)

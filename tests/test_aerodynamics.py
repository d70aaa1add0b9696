"""Drag in wind and runtime mass scales of the compiled plant (plant.aerodynamics, Simulator(wind=, mass_scales=))."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from plant.aerodynamics import drag_expressions, drag_forces
from plant.coordinates import LOAD, UAV
from plant.rotations import rot_zyx
from plant.simulator import Simulator
from plant.vehicle import MassScales


def _constant_wind(w_B, w_L=None):
    w = np.r_[w_B, w_B if w_L is None else w_L].astype(float)
    return lambda t: w


def test_numpy_and_casadi_drag_agree(rng):
    R_s, vB_s, vL_s, w_s, k_s = (
        ca.SX.sym(n, *s) for n, s in [("R", (3, 3)), ("vB", (3,)), ("vL", (3,)), ("w", (6,)), ("k", (4,))]
    )
    f = ca.Function("drag", [R_s, vB_s, vL_s, w_s, k_s], [drag_expressions(R_s, vB_s, vL_s, w_s, k_s)])
    for _ in range(5):
        R = rot_zyx(*rng.uniform(-1, 1, 3))
        vB, vL, w, k = rng.normal(size=3), rng.normal(size=3), rng.normal(size=6), rng.uniform(0, 0.1, 4)
        assert np.allclose(np.asarray(f(R, vB, vL, w, k)).ravel(), drag_forces(R, vB, vL, w, k), rtol=1e-12, atol=1e-15)


def test_drag_at_rest_in_wind_is_k_w_abs_w_along_body_axes(vehicle):
    k = vehicle.aerodynamics.coefficients()
    w = np.array([3.0, -1.0, 0.5])
    sim = Simulator(vehicle, wind=_constant_wind(w))
    state = sim.reset_hover((0.0, 0.0, 2.0), psi=0.0)
    R_B = rot_zyx(*state.x_uav[UAV.qs("phi", "theta", "psi")])
    expected_B = np.linalg.norm(w) * (R_B @ (k[:3] * (R_B.T @ w)))  # the air pushes the body at rest downwind
    assert np.allclose(state.d[:3], expected_B, rtol=1e-12)
    assert np.allclose(state.d[3:], k[3] * np.linalg.norm(w) * w, rtol=1e-12)
    assert state.d[0] > 0 and state.d[1] < 0


def test_still_air_exerts_no_force_on_a_hovering_plant(vehicle):
    plain = Simulator(vehicle)
    still = Simulator(vehicle, wind=_constant_wind(np.zeros(3)))
    a, b = plain.reset_hover((0.0, 0.0, 2.0)), still.reset_hover((0.0, 0.0, 2.0))
    for _ in range(100):
        a, b = plain.step(a.u), still.step(b.u)
    # at trim the rates are round-off (1e-15): their quadratic drag is ~1e-30 N
    assert np.max(np.abs(b.d)) < 1e-20
    assert np.allclose(a.x_uav, b.x_uav, rtol=0, atol=1e-13)


def test_momentum_of_the_hovering_plant_grows_with_the_drag_force(vehicle):
    """At trim, gravity and thrust balance: d(m v_com)/dt = F_B + F_L (the drag) for a short time."""
    w = np.array([4.0, 2.0, 0.0])
    sim = Simulator(vehicle, wind=_constant_wind(w))
    state = sim.reset_hover((0.0, 0.0, 2.0))
    force = state.d.copy()
    tau = 0.048
    state = sim.step(state.u, until_t=tau)
    _, J_com = sim.model_uav.centre_of_mass(state.x_uav[: UAV.n_q], vehicle.l)
    v_com = np.asarray(J_com) @ state.x_uav[UAV.n_q :]
    expected = (force[:3] + force[3:]) / vehicle.m_total * tau
    assert np.linalg.norm(v_com - expected) < 0.02 * np.linalg.norm(expected)
    assert np.linalg.norm(expected) > 1e-3  # a measurable push


def test_slack_load_falls_with_drag_towards_its_terminal_speed(vehicle):
    """Dropped in still air the load's speed approaches sqrt(m_L g / k_L) from below. (The aircraft has no
    drag here: it falls faster than the load, so the rope stays slack.)"""
    import dataclasses

    aero = dataclasses.replace(vehicle.aerodynamics, aircraft_drag_area=np.zeros(3))
    sim = Simulator(dataclasses.replace(vehicle, aerodynamics=aero), wind=_constant_wind(np.zeros(3)))
    state = sim.reset_hover((0.0, 0.0, 40.0))
    sim._carried_to_slack(resting=False)  # cut the rope: the load flies ballistically
    k_L = vehicle.aerodynamics.coefficients()[3]
    terminal = np.sqrt(vehicle.load.mass * vehicle.g / k_L)
    for _ in range(100):
        state = sim.step(np.zeros(4))
    v_z = state.x_load[LOAD.qdot("z_L")]
    t = state.t
    expected = terminal * np.tanh(vehicle.g * t / terminal)  # exact speed of a quadratic-drag fall from rest
    assert -v_z == pytest.approx(expected, rel=1e-3)
    assert -v_z < vehicle.g * t - 0.1  # slower than the fall in vacuum


def test_mass_scales_are_runtime_parameters_of_the_compiled_plant(vehicle):
    scales = MassScales(aircraft_mass=1.1, aircraft_inertia=0.8, load_mass=1.5)
    scaled = Simulator(vehicle, mass_scales=scales)
    assert scaled.integrators.carried.name == Simulator(vehicle).integrators.carried.name  # the same library
    reference = Simulator(vehicle.scaled(scales))
    assert scaled.vehicle.load.mass == pytest.approx(0.135) and scaled.vehicle.m_uav == pytest.approx(
        1.1 * vehicle.m_uav
    )
    a, b = scaled.reset_hover((0.0, 0.0, 2.0)), reference.reset_hover((0.0, 0.0, 2.0))
    thrust = a.u[0] + a.u[1]
    assert thrust > scaled.vehicle.m_total * vehicle.g * 0.99  # the trim carries the heavier plant
    u = a.u + np.array([0.3, -0.2, 0.01, 0.0])
    for _ in range(50):
        a, b = scaled.step(u), reference.step(u)
    assert np.allclose(a.x_uav, b.x_uav, rtol=1e-9, atol=1e-12)
    hover = Simulator(vehicle, mass_scales=scales)
    s0 = hover.reset_hover((0.0, 0.0, 2.0))
    s = s0
    for _ in range(80):
        s = hover.step(s0.u)
    assert np.max(np.abs(s.x_uav - s0.x_uav)) < 1e-8  # the compiled plant is in equilibrium at the scaled trim


def test_wind_needs_the_vehicle_drag_areas(vehicle):
    import dataclasses

    with pytest.raises(ValueError, match="no aerodynamics"):
        Simulator(dataclasses.replace(vehicle, aerodynamics=None), wind=_constant_wind(np.zeros(3)))

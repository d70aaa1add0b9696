"""The Euler-Lagrange model: physics identities, the printed (A.27), Jacobians, coordinate maps."""

from __future__ import annotations

import numpy as np
import pytest

from plant.coordinates import LOAD, UAV
from plant.integrator import build_integrators
from plant.linearize import discretize_zoh, linearize
from plant.model import N_DIST, Model
from plant.perspectives import PerspectiveMap
from plant.rotations import euler_rate_matrix, rot_zyx
from plant.vehicle import ThrustMoments


def random_state(rng, coords, rate_scale=1.0):
    """A random regular state: angles within +-0.6 rad, positions within +-5 m, rates ~ rate_scale."""
    q = rng.uniform(-0.6, 0.6, coords.n_q)
    for name in coords.q_names:
        if name in ("x", "y", "z", "x_L", "y_L", "z_L"):
            q[coords.q(name)] = rng.uniform(-5, 5)
        if name in ("psi", "psi_L"):
            q[coords.q(name)] = rng.uniform(-np.pi, np.pi)
    return np.concatenate([q, rate_scale * rng.normal(size=coords.n_q)])


@pytest.mark.parametrize("name", ["uav", "load", "free_uav"])
def test_inertia_matrix_symmetric_positive_definite(models, rng, name):
    model = models[name]
    for _ in range(20):
        q = random_state(rng, model.coords)[: model.coords.n_q]
        M = np.asarray(model.M(q, 1.0))
        assert np.allclose(M, M.T, atol=1e-15)
        assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("name", ["uav", "load"])
def test_mdot_minus_2c_is_skew_symmetric_and_coriolis_forms_agree(models, rng, name):
    model = models[name]
    energy_form = model.lag.C_qdot_energy_form()
    import casadi as ca

    f_energy = ca.Function("ce", [model.q, model.qdot, model.l], [energy_form])
    for _ in range(5):
        x = random_state(rng, model.coords)
        q, qd = x[: model.coords.n_q], x[model.coords.n_q :]
        C = np.asarray(model.C(q, qd, 1.0))
        N = np.asarray(model.M_dot(q, qd, 1.0)) - 2 * C
        assert np.abs(N + N.T).max() < 1e-12
        Cqd = np.asarray(model.C_qdot(q, qd, 1.0)).ravel()
        assert np.allclose(C @ qd, Cqd, atol=1e-12)
        assert np.allclose(np.asarray(f_energy(q, qd, 1.0)).ravel(), Cqd, atol=1e-12)


def test_generalized_forces_reproduce_a27_as_printed(models, vehicle, rng):
    """theta_Bu = B(q) u with the columns of (A.27) typed from the thesis."""
    model = models["uav"]
    sb, cb = np.sin(vehicle.beta), np.cos(vehicle.beta)
    dy, dz, k = 0.27761, 0.05493, vehicle.k_tau / vehicle.b
    for _ in range(5):
        q = random_state(rng, UAV)[: UAV.n_q]
        phi, theta, psi, aR, aL = q[UAV.qs("phi", "theta", "psi", "alpha_R", "alpha_L")]
        R, W = rot_zyx(phi, theta, psi), euler_rate_matrix(phi, theta)
        r_R = np.array([np.sin(aR), np.cos(aR) * sb, np.cos(aR) * cb])
        r_L = np.array([np.sin(aL), -np.cos(aL) * sb, np.cos(aL) * cb])
        tau_R = np.array(
            [
                -np.cos(aR) * cb * dy - k * np.sin(aR),
                np.sin(aR) * dz + k * np.cos(aR) * sb,
                np.sin(aR) * dy + k * np.cos(aR) * cb,
            ]
        )
        tau_L = np.array(
            [
                np.cos(aL) * cb * dy + k * np.sin(aL),
                np.sin(aL) * dz - k * np.cos(aL) * sb,
                -np.sin(aL) * dy - k * np.cos(aL) * cb,
            ]
        )
        B = np.zeros((10, 4))
        B[0:3, 0], B[0:3, 1] = R @ r_R, R @ r_L
        B[3:6, 0], B[3:6, 1] = W.T @ tau_R, W.T @ tau_L
        B[6, 2] = B[7, 3] = 1.0
        assert np.allclose(np.asarray(model.input_matrix(q, 1.0)), B, atol=1e-13)


def test_friction_and_disturbance_generalized_forces(models, rng):
    model = models["uav"]
    x = random_state(rng, UAV)
    q, qd = x[:10], x[10:]
    zero_u = np.zeros(4)
    theta0 = np.asarray(model.theta(q, qd, zero_u, np.zeros(N_DIST), 1.0)).ravel()
    g = UAV.qs("gamma_1", "gamma_2")
    assert np.allclose(theta0[g], -0.005 * qd[g]) and np.allclose(np.delete(theta0, g), 0)  # (A.28)
    d_B = np.array([1.0, -2.0, 0.5])
    theta_d = np.asarray(model.theta(q, qd, zero_u, np.r_[d_B, 0, 0, 0], 1.0)).ravel() - theta0
    assert np.allclose(theta_d[:3], d_B) and np.allclose(theta_d[3:], 0)  # (A.29)
    d_L = np.array([0.3, 0.2, -0.1])
    theta_dL = np.asarray(model.theta(q, qd, zero_u, np.r_[0, 0, 0, d_L], 1.0)).ravel() - theta0
    J_L = np.asarray(model.load_point_jacobian(q, 1.0))
    assert np.allclose(theta_dL, J_L.T @ d_L)
    theta_dL_load = np.asarray(
        models["load"].theta(PerspectiveMap().to_load(x, 1.0)[:10], np.zeros(10), zero_u, np.r_[0, 0, 0, d_L], 1.0)
    ).ravel()
    assert np.allclose(theta_dL_load[:3], d_L) and np.allclose(theta_dL_load[3:], 0, atol=1e-15)  # (A.48)


def test_energy_conserved_without_inputs_and_friction(vehicle, rng):
    """Without inputs and friction the energy is constant (drift measured 4e-12 J over 2 s, on 2033 J
    of which 1.6 J kinetic); with the hinge friction of Table A.1 the energy lost equals the work of
    the friction forces -mu_gamma gamma_dot (A.28), the integral of mu_gamma (gamma_1_dot^2 + gamma_2_dot^2)."""
    v = vehicle
    import dataclasses

    from plant.coordinates import FREE_UAV

    frictionless = dataclasses.replace(v, mu_gamma=0.0)
    uav = Model(frictionless, UAV)
    integ = build_integrators(*(Model(frictionless, c, plant=True) for c in (UAV, LOAD, FREE_UAV)), 12, compiled=False)
    still_air = (np.zeros((6, 12)), 1.0, 0.001, np.ones(3), np.zeros(4))  # W, l, h, mass scales, no drag
    x = random_state(rng, UAV, rate_scale=0.8)
    x[UAV.q("z")] = 100.0

    def energy(x):
        return float(np.sum(np.asarray(uav.energy(x[:10], x[10:], 1.0))))

    E0 = energy(x)
    for _ in range(int(2.0 / 0.012)):
        X, _ = integ.carried(x, np.zeros(4), np.zeros((6, 12)), *still_air)
        x = X[:, -1]
    assert abs(energy(x) - E0) < 1e-9
    # with the hinge friction of Table A.1: E0 - E = the friction's dissipation (trapezoid over the 1 ms sub-steps)
    integ_f = build_integrators(*(Model(v, c, plant=True) for c in (UAV, LOAD, FREE_UAV)), 12, compiled=False)
    x = random_state(np.random.default_rng(1), UAV, rate_scale=0.8)
    x[UAV.q("z")] = 100.0
    E0, dissipated = energy(x), 0.0
    rates = [UAV.qdot("gamma_1"), UAV.qdot("gamma_2")]
    for _ in range(int(1.0 / 0.012)):
        X, _ = integ_f.carried(x, np.zeros(4), np.zeros((6, 12)), *still_air)
        power = v.mu_gamma * np.sum(np.column_stack([x, X])[rates] ** 2, axis=0)
        dissipated += 0.001 * float(np.sum(power[1:] + power[:-1])) / 2
        x = X[:, -1]
    assert dissipated > 1e-3  # the motion does swing the rope
    assert E0 - energy(x) == pytest.approx(dissipated, rel=1e-5)  # measured: 4e-7


@pytest.mark.parametrize("name", ["uav", "load"])
def test_jacobians_agree_with_finite_differences(models, rng, name):
    model = models[name]
    x = random_state(rng, model.coords, rate_scale=0.5)
    u = np.array([9.5, 10.5, 0.2, -0.1])
    d = rng.normal(size=N_DIST)
    lin = linearize(model, x, u, d)
    f = model.state_derivative
    eps = 1e-6
    A_fd = np.column_stack([(f(x + eps * e, u, d) - f(x - eps * e, u, d)) / (2 * eps) for e in np.eye(x.size)])
    B_fd = np.column_stack([(f(x, u + eps * e, d) - f(x, u - eps * e, d)) / (2 * eps) for e in np.eye(4)])
    Bd_fd = np.column_stack([(f(x, u, d + eps * e) - f(x, u, d - eps * e)) / (2 * eps) for e in np.eye(N_DIST)])
    scale = max(1.0, np.abs(lin.A).max())
    assert np.abs(lin.A - A_fd).max() < 1e-6 * scale
    assert np.abs(lin.B - B_fd).max() < 1e-6
    assert np.abs(lin.B_d - Bd_fd).max() < 1e-6


def test_zero_order_hold_matches_scipy(models, vehicle):
    from scipy.signal import cont2discrete

    from plant.trim import hover_trim

    model = models["uav"]
    trim = hover_trim(model)
    lin = linearize(model, trim.x, trim.u)
    disc = discretize_zoh(lin, 0.012)
    Ad, Bd, *_ = cont2discrete((lin.A, lin.B, np.eye(20), np.zeros((20, 4))), 0.012, method="zoh")
    assert np.allclose(disc.A, Ad, atol=1e-12) and np.allclose(disc.B, Bd, atol=1e-12)
    assert disc.period_s == 0.012


def test_perspective_maps_round_trip(rng):
    maps = PerspectiveMap()
    for _ in range(20):
        x_B = random_state(rng, UAV)
        x_L = maps.to_load(x_B, 1.0)
        assert np.allclose(maps.to_uav(x_L, 1.0), x_B, atol=1e-12)
        x_L2 = random_state(rng, LOAD)
        assert np.allclose(maps.to_load(maps.to_uav(x_L2, 0.7), 0.7), x_L2, atol=1e-12)


def test_both_perspectives_are_the_same_mechanism(models, rng):
    """phi_L(map(x)) equals the time derivative of map(x(t)) under phi_B: the same dynamics."""
    maps = PerspectiveMap()
    for _ in range(5):
        x = random_state(rng, UAV, rate_scale=0.5)
        u = np.array([9.0, 11.0, 0.1, -0.2])
        d = rng.normal(size=N_DIST)
        xd_B = models["uav"].state_derivative(x, u, d)
        eps = 1e-6
        fd = (maps.to_load(x + eps * xd_B, 1.0) - maps.to_load(x - eps * xd_B, 1.0)) / (2 * eps)
        assert np.allclose(models["load"].state_derivative(maps.to_load(x, 1.0), u, d), fd, atol=1e-7)
        # positions of B and of the load agree between the two sets
        P_B = np.asarray(models["uav"].points(x[:10], 1.0))
        P_L = np.asarray(models["load"].points(maps.to_load(x, 1.0)[:10], 1.0))
        assert np.allclose(P_B, P_L, atol=1e-12)
        assert np.isclose(np.linalg.norm(P_B[:, 0] - P_B[:, 1]), 1.0)


def test_exact_moments_differ_from_printed_only_in_the_moments(models, exact_models, rng):
    q = random_state(rng, UAV)[:10]
    B_p = np.asarray(models["uav"].input_matrix(q, 1.0))
    B_e = np.asarray(exact_models["uav"].input_matrix(q, 1.0))
    assert np.allclose(B_p[:3], B_e[:3]) and np.allclose(B_p[6:], B_e[6:])
    assert not np.allclose(B_p[3:6], B_e[3:6])
    assert exact_models["uav"].vehicle.thrust_moments is ThrustMoments.EXACT

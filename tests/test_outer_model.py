"""The outer-loop model (B.3, 4.4.2): (B.29)/(B.30), the linearisation, the polytope, gamma_tilde."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.tube.outer_model import (
    OUTER_STATES,
    OuterModel,
    attitude_from_upsilon,
    ix,
    rotation_zyx,
    upsilon_from_attitude,
    vertex_weights,
    zeta_vertices,
)
from plant.coordinates import UAV


@pytest.fixture(scope="module")
def outer(vehicle):
    return OuterModel(vehicle)


def test_b30_inverts_b29(rng):
    """(B.30) returns the roll and pitch that produced Upsilon by (B.29), for any yaw."""
    for _ in range(200):
        phi, theta = rng.uniform(-0.5, 0.5, 2)
        psi = rng.uniform(-np.pi, np.pi)
        f_z = rng.uniform(15.0, 25.0)
        n_xy = rng.normal(scale=0.5, size=2)
        Upsilon = upsilon_from_attitude(phi, theta, psi, f_z, n_xy)
        assert np.allclose(attitude_from_upsilon(Upsilon, n_xy, f_z, psi), (phi, theta), atol=1e-12)


def test_b30_saturates_instead_of_failing():
    """sigma(.) of (B.30): an unreachable Upsilon gives a finite attitude at the arcsin limits."""
    phi, theta = attitude_from_upsilon([1e3, -1e3], [0.0, 0.0], 20.0, 0.3)
    assert np.isfinite(phi) and np.isfinite(theta)
    assert abs(phi) <= np.pi / 2 and abs(theta) <= np.pi / 2


def test_b29_is_the_horizontal_thrust():
    """Upsilon + n_xy = the x, y components of R_B^I [0, 0, f_z] (the thrust's tilt)."""
    phi, theta, psi, f_z = 0.1, -0.2, 0.7, 19.0
    U = upsilon_from_attitude(phi, theta, psi, f_z, np.zeros(2))
    assert np.allclose(U, (rotation_zyx(phi, theta, psi) @ [0.0, 0.0, f_z])[:2], atol=1e-12)


def test_equilibrium_is_4_96(outer):
    """The rope plumb in the frozen frame: gamma_1 = 0.000154, gamma_2 = 0.0411 rad (4.96)."""
    assert outer.gamma_eq[0] == pytest.approx(0.000154, abs=2e-6)
    assert outer.gamma_eq[1] == pytest.approx(0.0411, abs=2e-3)
    A, _ = outer.continuous([0.0, 0.0])
    x_eq = np.r_[0.0, 0.0, outer.gamma_eq, np.zeros(4)]
    assert np.allclose(np.asarray(outer.f(x_eq, [0.0, 0.0])).ravel(), 0.0, atol=1e-10)


def test_upsilon_tr_is_total_mass_times_acceleration(outer, vehicle):
    """(4.100), x, y rows: M_q2[xy, xy] zeta = (total mass) zeta for the plumb rope."""
    assert np.allclose(outer.upsilon_tr([1.0, -0.5]), vehicle.m_total * np.array([1.0, -0.5]), rtol=1e-6)


def test_linearisation_matches_finite_differences(outer):
    zeta = np.array([0.7, -0.4])
    A, B = outer.continuous(zeta)
    x0 = np.r_[0.0, 0.0, outer.gamma_eq, np.zeros(4)]
    U0 = outer.upsilon_tr(zeta)
    f = lambda x, u: np.asarray(outer.f(x, u)).ravel()  # noqa: E731
    h = 1e-6
    A_fd = np.column_stack([(f(x0 + h * e, U0) - f(x0 - h * e, U0)) / (2 * h) for e in np.eye(8)])
    B_fd = np.column_stack([(f(x0, U0 + h * e) - f(x0, U0 - h * e)) / (2 * h) for e in np.eye(2)])
    assert np.allclose(A, A_fd, atol=1e-7)
    assert np.allclose(B, B_fd, atol=1e-7)


def test_jacobians_are_affine_in_zeta(outer, rng):
    """zeta enters only through Upsilon_tr: A(zeta) = A(0) + zeta_1 A_1 + zeta_2 A_2 exactly."""
    A0, B0 = outer.continuous([0, 0])
    A1 = outer.continuous([1, 0])[0] - A0
    A2 = outer.continuous([0, 1])[0] - A0
    for _ in range(5):
        z = rng.uniform(-1, 1, 2)
        A, B = outer.continuous(z)
        assert np.allclose(A, A0 + z[0] * A1 + z[1] * A2, atol=1e-12)
        assert np.allclose(B, B0, atol=1e-12)


def test_vertex_weights_are_convex_and_reproduce_zeta(rng):
    V = zeta_vertices()
    assert V.shape == (4, 2)
    for _ in range(50):
        z = rng.uniform(-1, 1, 2)
        w = vertex_weights(z)
        assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
        assert np.allclose(w @ V, z)
    assert np.allclose(vertex_weights([5.0, -5.0]) @ V, [1.0, -1.0])  # clipped to Delta


def test_augmented_model_integrates_the_position_errors(outer):
    """(4.104): the integral states integrate x and y only."""
    A_hat, B_hat = outer.augment(*outer.continuous([0, 0]))
    assert A_hat.shape == (10, 10) and B_hat.shape == (10, 2)
    assert A_hat[ix("int_x"), ix("x")] == 1.0 and A_hat[ix("int_y"), ix("y")] == 1.0
    assert np.count_nonzero(A_hat[8:]) == 2 and not B_hat[8:].any()
    assert len(OUTER_STATES) == 10


def test_polytopic_model_is_close_to_the_exact_zoh(outer, rng):
    """The vertex combination (4.101)-(4.102) differs from the ZOH at zeta only to second order."""
    for _ in range(5):
        z = rng.uniform(-1, 1, 2)
        exact, comb = outer.discrete_exact(z), outer.discrete(z)
        assert np.max(np.abs(exact.A - comb.A)) < 1e-6
        assert np.max(np.abs(exact.B - comb.B)) < 1e-6
    at_vertex = outer.discrete(zeta_vertices()[2])
    assert np.allclose(at_vertex.A, outer.vertices[2].A)


def test_gamma_tilde_ignores_the_body_attitude(outer):
    """Pitching the body with the rope's inertial direction unchanged leaves gamma_tilde unchanged,
    and gamma_tilde's rate is the derivative of gamma_tilde along a motion."""
    x = np.r_[outer.q_eq, np.zeros(UAV.n_q)]
    q2, q2d = outer.measure(x)
    assert np.allclose(q2[2:], outer.gamma_eq, atol=1e-12) and np.allclose(q2d, 0.0)
    base = x.copy()
    base[UAV.qs("phi", "gamma_1")] = 0.0  # Ry(theta) Ry(gamma_2) = Ry(theta + gamma_2) without roll
    pitched = base.copy()
    pitched[UAV.q("theta")] += 0.1  # body pitched; body-relative gamma_2 compensates
    pitched[UAV.q("gamma_2")] -= 0.1
    assert np.allclose(outer.measure(pitched)[0][2:], outer.measure(base)[0][2:], atol=1e-12)
    moving = x.copy()
    moving[UAV.n_q :] = np.linspace(0.1, 0.5, UAV.n_q)
    h = 1e-6
    later = moving.copy()
    later[: UAV.n_q] += h * moving[UAV.n_q :]
    rate_fd = (outer.measure(later)[0] - outer.measure(moving)[0]) / h
    assert np.allclose(outer.measure(moving)[1], rate_fd, atol=1e-5)


def test_hover_thrust_gives_the_hover_attitude(outer, vehicle):
    """With Upsilon = 0 and the trim's body thrust, (B.30) returns the trim attitude (4.86)."""
    trim = outer.trim
    a_R, a_L = trim.q[UAV.q("alpha_R")], trim.q[UAV.q("alpha_L")]
    sb, cb = np.sin(vehicle.beta), np.cos(vehicle.beta)
    f_B = (
        np.array([np.sin(a_R), np.cos(a_R) * sb, np.cos(a_R) * cb]) * trim.u[0]
        + np.array([np.sin(a_L), -np.cos(a_L) * sb, np.cos(a_L) * cb]) * trim.u[1]
    )
    q2, q2d = outer.measure(np.r_[trim.q, np.zeros(UAV.n_q)])
    n_xy = outer.n_xy(q2, q2d, f_B, outer.phi_eq, outer.theta_eq, 0.0)
    phi, theta = attitude_from_upsilon([0.0, 0.0], n_xy, f_B[2], 0.0)
    assert phi == pytest.approx(outer.phi_eq, abs=1e-6)
    assert theta == pytest.approx(outer.theta_eq, abs=1e-6)

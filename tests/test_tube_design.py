"""The offline tube design (4.2.2, 4.2.5): the LMI (4.36)-(4.37), K(zeta) (4.42), Omega (4.50),
and the online tightening (4.43)-(4.47) against brute force."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from controllers.sets import HPolytope, closed_loop_constraints, tightened_bounds
from controllers.tube.design import (
    TubeTuning,
    adaptive_gain,
    decrease_residuals,
    lmi_design,
    lmi_residuals,
    tube_design,
)
from controllers.tube.outer_model import OuterModel


@pytest.fixture(scope="module")
def outer(vehicle):
    return OuterModel(vehicle)


@pytest.fixture(scope="module")
def tuning():
    return TubeTuning()


@pytest.fixture(scope="module")
def design(outer, tuning):
    return tube_design(outer, tuning)  # cached on disk after the first run (~20 s)


def test_lmi_solution_satisfies_4_36_at_every_vertex(outer, tuning):
    lmi = lmi_design(outer.vertices, tuning.Q, tuning.R)
    P = lmi["P"]
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > 0
    assert np.all(lmi_residuals(outer.vertices, tuning.Q, tuning.R, P, lmi["K"]) > -1e-7)
    # (4.34) with the LMI's vertex gains, and with the adaptive gain (4.42), which minimises its left side
    assert np.all(decrease_residuals(outer.vertices, tuning.Q, tuning.R, P, lmi["K"]) < 1e-7)
    K_adaptive = [adaptive_gain(v.A, v.B, P, tuning.R) for v in outer.vertices]
    assert np.all(decrease_residuals(outer.vertices, tuning.Q, tuning.R, P, K_adaptive) < 1e-7)


def test_lmi_with_one_model_is_the_riccati_solution(outer, tuning):
    """Four identical vertices: the minimum-trace solution of (4.37) is the DARE solution."""
    v = outer.nominal()
    lmi = lmi_design([v] * 4, tuning.Q, tuning.R)
    P_are = solve_discrete_are(v.A, v.B, tuning.Q, tuning.R)
    assert np.allclose(lmi["P"], P_are, rtol=1e-4, atol=1e-4 * np.abs(P_are).max())
    K_are = -np.linalg.solve(tuning.R + v.B.T @ P_are @ v.B, v.B.T @ P_are @ v.A)
    assert np.allclose(lmi["K"][0], K_are, rtol=1e-3, atol=1e-3 * np.abs(K_are).max())


def test_lmi_residuals_detect_a_violated_lmi(outer, tuning, design):
    """The check can fail: half of P does not satisfy (4.36)."""
    assert np.any(lmi_residuals(outer.vertices, tuning.Q, tuning.R, 0.5 * design.P, design.K_lmi) < -1e-3)


def test_adaptive_gain_decreases_the_lyapunov_function_inside_the_polytope(outer, tuning, design, rng):
    """(4.34) with K(zeta) of (4.42) at sampled zeta inside Delta (models by (4.101)-(4.102))."""
    for z in rng.uniform(-1, 1, (20, 2)):
        m = outer.discrete(z)
        K = adaptive_gain(m.A, m.B, design.P, tuning.R)
        assert decrease_residuals([m], tuning.Q, tuning.R, design.P, [K])[0] < 1e-7


def test_omega_is_robust_invariant_under_every_vertex_and_w(outer, tuning, design, rng):
    """Sampled points of Omega stay in Omega under every vertex closed loop and every sampled w in W
    (the vertices of W included), and satisfy E and V under every vertex gain."""
    E, V, W = tuning.sets()
    Omega = HPolytope(design.Omega_H, design.Omega_b)
    assert not Omega.is_empty()
    X = closed_loop_constraints(E, V, list(design.K_vertex))
    points = Omega.sample(300, rng)
    corners = W.lower + (W.upper - W.lower) * rng.integers(0, 2, (200, W.dim))  # vertices of W
    ws = np.vstack([corners, rng.uniform(W.lower, W.upper, (200, W.dim))])
    assert np.all(X.contains(points, tol=1e-7))
    for v, K in zip(outer.vertices, design.K_vertex, strict=False):
        nxt = points @ (v.A + v.B @ K).T
        for w in ws[::10]:
            assert np.all(Omega.contains(nxt + w, tol=1e-7))
        for x in points[::15]:
            assert np.all(Omega.contains(x @ (v.A + v.B @ K).T + ws, tol=1e-7))


def test_tightened_bounds_equal_the_worst_case_disturbance(outer, tuning, design, rng):
    """(4.46): the tightening of state j at step i is attained by the disturbance sequence
    w_l = sign(e_j^T Phi_{i,l}) r_W (brute force over W's vertices), and never exceeded by random w."""
    E, V, W = tuning.sets()
    N = 5
    zetas = rng.uniform(-1, 1, (N, 2))
    models = [outer.discrete(z) for z in zetas]
    K = np.array([adaptive_gain(m.A, m.B, design.P, tuning.R) for m in models])
    A_K = np.array([m.A + m.B @ k for m, k in zip(models, K, strict=False)])
    tight = tightened_bounds(A_K, K, W, E, V)
    r = W.half_widths
    for i in range(1, N + 1):  # R_i = sum_{l < i} Phi_{i,l} W, Phi_{i,l} = A_K,i-1 ... A_K,l+1
        Phis = []
        for l in range(i):
            Phi = np.eye(10)
            for s in range(l + 1, i):
                Phi = A_K[s] @ Phi
            Phis.append(Phi)
        for j in range(10):
            worst = sum(Phi[j] @ (np.sign(Phi[j]) * r) for Phi in Phis)
            assert E.upper[j] - tight.state_upper[i - 1, j] == pytest.approx(worst, rel=1e-10, abs=1e-14)
        samples = sum(rng.uniform(-r, r, (500, 10)) @ Phi.T for Phi in Phis)
        assert np.all(samples <= E.upper - tight.state_upper[i - 1] + 1e-12)
    # the input tightening (4.47): V_bar_0 = V (R_0 = {0}), then V minus K_i R_i
    assert np.allclose(tight.input_upper[0], V.upper)
    assert np.all(tight.input_upper[1:] < V.upper)

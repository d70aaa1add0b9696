"""The flight tube behind `tube_containment` (controllers.tube.flight_tube): sound, bounded, able to say no.

Exact answers on the linear mismatch recursion e+ = A_K e + w (4.43) with the RMPC's own A_K(zeta):
the exact reachable set R_k is the zonotope sum of Phi_{k,j+1} W; the flight tube's R~_k contains it,
stays within a fixed factor of it (no compounding), contains every e_k driven by w in W, and rejects
an e_k driven by w outside W (the worst-case sequence scaled past W, and random w beyond W).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.sets import Zonotope
from controllers.tube.flight_tube import DEFAULT_WINDOW, FlightTube, zonotope_contains
from controllers.tube.rmpc import Rmpc


@pytest.fixture(scope="module")
def rmpc(vehicle):
    return Rmpc(vehicle)


@pytest.fixture(scope="module")
def closed_loops(rmpc):
    """A_K,k = A(zeta_k) + B(zeta_k) K(zeta_k) for 300 steps, zeta_k drawn in Delta (4.97)."""
    rng = np.random.default_rng(7)
    out = []
    for _ in range(300):
        ref = np.zeros((rmpc.tuning.N_p + 1, 3, 2))
        ref[:, 2, :] = rng.uniform(-1.0, 1.0, 2)
        _, A, B, K = rmpc.models(ref, rmpc.tuning.N_p)
        out.append(A[0] + B[0] @ K[0])
    return np.array(out)


def exact_generators(A_K: np.ndarray, W, k: int) -> np.ndarray:
    """The generators of R_k = ⊕_{j<k} Phi_{k,j+1} W (4.43), exactly (k n columns)."""
    G = np.zeros((W.dim, 0))
    for j in range(k):
        G = np.hstack([A_K[j] @ G, np.diag(W.half_widths)])
    return G


def test_tube_contains_the_exact_set_and_stays_within_a_fixed_factor(rmpc, closed_loops):
    W = rmpc.W
    tube = FlightTube(W)
    hulls = {}
    for k in range(len(closed_loops) + 1):
        if k in (1, DEFAULT_WINDOW, 2 * DEFAULT_WINDOW, 150, 300):
            hulls[k] = (tube.half_widths, np.abs(exact_generators(closed_loops, W, k)).sum(axis=1))
        if k < len(closed_loops):
            tube.advance(closed_loops[k])
    for k, (window, exact) in hulls.items():
        assert np.all(window >= exact - 1e-12), k  # sound: R_k ⊆ R~_k
        if k <= DEFAULT_WINDOW:  # no tail yet: the set is the exact one
            assert np.allclose(window, exact, rtol=1e-12, atol=1e-15), k
        assert np.all(window <= 1.35 * exact), (k, (window / exact).max())  # bounded over-approximation
    # no compounding: once the exact set has converged (slowest mode 0.948 per step) the bound
    # settles too (ratio 1.293 at 150 steps, 1.2998 at 300, 1.29988 at 600) instead of growing
    assert np.all(hulls[300][0] <= 1.01 * hulls[150][0])
    # exact points of R_300 (corners of random generator sign patterns) lie in R~_300
    G = exact_generators(closed_loops, W, 300)
    rng = np.random.default_rng(3)
    for _ in range(20):
        assert zonotope_contains(tube.R, G @ rng.choice([-1.0, 1.0], G.shape[1]))


def test_a_fixed_order_reduction_at_every_step_compounds(rmpc, closed_loops):
    """Why the flight tube is not Girard-reduced at every step (the first version): its x half-width
    grows far past the exact set's (the issue measured 0.81 m vs 0.30 m at step 40 in flight)."""
    W = rmpc.W
    R = Zonotope.point(np.zeros(W.dim))
    for A_K in closed_loops[:100]:
        R = R.linear_map(A_K).minkowski_sum(W.as_zonotope()).reduce_order(60)
    exact = np.abs(exact_generators(closed_loops, W, 100)).sum(axis=1)
    assert R.interval_hull().half_widths[0] > 3.0 * exact[0]


def _worst_case_disturbances(A_K: np.ndarray, W, k: int, direction: np.ndarray) -> np.ndarray:
    """w_0..w_{k-1} in W with direction . e_k = h_{R_k}(direction): w_j = r_W sign(Phi_{k,j+1}^T d)."""
    w = np.zeros((k, W.dim))
    phi = np.eye(W.dim)
    for j in range(k - 1, -1, -1):
        w[j] = W.half_widths * np.sign(phi.T @ direction)
        phi = phi @ A_K[j]
    return w


@pytest.mark.parametrize("k", [DEFAULT_WINDOW, 4 * DEFAULT_WINDOW])
def test_the_boundary_of_the_exact_set_is_in_and_beyond_it_is_out(rmpc, closed_loops, k):
    """e_k pushed to the support of R_k along x by the worst-case w: in at 0.999 of it (soundness);
    out at 1.001 where R~_k is exact (k <= L), and at 1.5 where it carries its bounded tail (k > L)."""
    W = rmpc.W
    direction = np.zeros(W.dim)
    direction[0] = 1.0
    w = _worst_case_disturbances(closed_loops, W, k, direction)
    beyond = 1.001 if k <= DEFAULT_WINDOW else 1.5
    for scale, inside in ((0.999, True), (beyond, False)):
        tube = FlightTube(W)
        e = np.zeros(W.dim)
        for j in range(k):
            tube.check(e)
            tube.advance(closed_loops[j])
            e = closed_loops[j] @ e + scale * w[j]
        assert tube.check(e).in_reachable_set is inside, scale
        assert tube.counts.disturbance_in_W == (k if scale < 1 else 0)  # every residual, or none


def test_sampled_w_in_W_is_always_in_and_w_beyond_W_is_not(rmpc, closed_loops):
    """e+ = A_K e + w over 300 steps: w uniform in W (a third of them corners): containment 1.0 and
    every residual in W; w of random signs at 2 W: the first steps already leave R_k."""
    W = rmpc.W
    rng = np.random.default_rng(11)
    for scale, expected in ((1.0, 1.0), (2.0, None)):
        tube = FlightTube(W)
        e = np.zeros(W.dim)
        for A_K in closed_loops:
            tube.check(e)
            tube.advance(A_K)
            if scale == 1.0:
                w = rng.uniform(W.lower, W.upper) if rng.random() < 2 / 3 else rng.choice([-1.0, 1.0], W.dim) * W.upper
            else:
                w = scale * rng.choice([-1.0, 1.0], W.dim) * W.upper
            e = A_K @ e + w
        c = tube.counts
        if expected is not None:
            assert tube.containment == expected and c.disturbance_in_W == c.residuals == len(closed_loops) - 1
        else:
            assert tube.containment < 0.9 and c.disturbance_in_W == 0
        assert c.in_first_section <= c.steps and c.steps == len(closed_loops)


def test_tube_summary_follows_the_flight_tube(rmpc, closed_loops):
    """The summary's fractions are the counts of `FlightTube.check` (via `Diagnostics.tube_check`)."""
    from controllers.base import Diagnostics
    from controllers.metrics import DiagnosticsRecord

    W = rmpc.W
    tube, record = FlightTube(W), DiagnosticsRecord(np.zeros(4), np.full(4, 15.0))
    rng = np.random.default_rng(5)
    e = np.zeros(W.dim)
    for A_K in closed_loops[:80]:
        check = tube.check(e)
        record.record(Diagnostics(in_tube=check.in_reachable_set, tube_check=check), np.full(4, 7.0))
        tube.advance(A_K)
        e = A_K @ e + rng.uniform(1.3 * W.lower, 1.3 * W.upper)
    s = record.summary()
    c = tube.counts
    assert s["tube_containment"] == pytest.approx(c.in_reachable_set / c.steps)
    assert s["tube_first_section_containment"] == pytest.approx(c.in_first_section / c.steps)
    assert s["tube_disturbance_in_W"] == pytest.approx(c.disturbance_in_W / c.residuals)
    assert 0.0 < s["tube_disturbance_in_W"] < 1.0  # 1.3 W: some residuals in W, some not


def test_a_force_beyond_W_lowers_the_containment_of_a_flight():
    """On the plant: hover without noise stays in the tube at every outer step; a lateral force
    step of 0.5 N on B from t = 1 s is a disturbance bigger than W, and the containment drops
    (0.76 of the outer steps over 3 s; 0.36 with 2 N)."""
    from bridge.flight import fly
    from missions import load_mission, resolve_mission
    from missions.disturbance import ConstantForce, DisturbanceProfile

    mission = dataclasses.replace(load_mission(resolve_mission("hover")), duration=3.0)
    fractions = []
    for force in (0.0, 0.5):
        push = DisturbanceProfile((ConstantForce("uav", np.array([force, 0.0, 0.0]), start=1.0),))
        s = fly(dataclasses.replace(mission, disturbance=push), "rmpc").summary
        assert s["outcome"] == "completed"
        fractions.append((s["tube_containment"], s["tube_disturbance_in_W"]))
    assert fractions[0] == (1.0, 1.0)
    assert fractions[1][0] < 0.9 and fractions[1][1] < 0.6

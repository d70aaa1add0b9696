"""The LTI-MPC's terminal set Omega (3.27): invariant under the terminal law, inside the constraints."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.base import Status
from controllers.sets import HPolytope
from controllers.tracking.mpc import LtiMpc


@pytest.fixture(scope="module")
def mpc(vehicle):
    return LtiMpc(vehicle)  # computes Omega once (about two minutes), then reads it from the cache


def test_terminal_set_is_invariant_and_admissible(mpc, rng):
    assert mpc.terminal_set is not None
    H, b = mpc.terminal_set
    omega = HPolytope(H, b)
    A_K = mpc.A_bar + mpc.B_bar @ mpc.K
    x_min, x_max = mpc.terminal_constraint_box()
    V = np.asarray(mpc.tuning.delta_u_max)
    points = omega.sample(200, rng)
    assert np.all(omega.contains(points, tol=1e-9))
    scale = np.maximum(np.abs(b), 1.0)
    for x in points:
        assert np.all(x <= x_max + 1e-9) and np.all(x >= x_min - 1e-9)  # inside E_hat and U_hat
        assert np.all(np.abs(mpc.K @ x) <= V + 1e-9)  # the terminal law's increments are in V
        assert np.all(H @ (A_K @ x) <= b + 1e-7 * scale)  # and the next state is in Omega again
    # Omega is inside X but not all of it: some admissible points of X are not invariant (the input
    # rows' bounds are 0.64 of X's), and it bounds every coordinate X leaves free (14 of 28)
    lo, hi = omega.bounds()
    assert np.all(hi <= x_max + 1e-9) and np.all(lo >= x_min - 1e-9)
    finite = np.isfinite(x_max)
    assert np.any(hi[finite] < x_max[finite] - 1e-3) and np.any(lo[finite] > x_min[finite] + 1e-3)
    assert np.all(np.isfinite(hi)) and np.all(np.isfinite(lo)) and not np.all(finite)


def test_lti_mpc_uses_the_terminal_constraint(mpc, simulator):
    from support.refs import QuinticMove

    from plant.coordinates import Perspective
    from plant.sensors import SensorNoise, measure

    rows = mpc.constraints.A.shape[0]
    assert rows > len(mpc.terminal_set[1])
    state = simulator.reset_hover((0, 0, 2), 0.0, Perspective.LOAD)
    ref = QuinticMove(state.xi_L, state.xi_L + np.array([0.3, 0.0, 0.0]), t_start=0.0, T=2.0)
    meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
    mpc.reset(meas, ref)
    command = mpc.update(meas.t, meas, ref)
    assert command.diagnostics.status is Status.OPTIMAL
    H, b = mpc.terminal_set
    assert np.all(H @ command.diagnostics.extra["x_bar_predicted"][-1] <= b + 1e-6)  # x_bar_{k+N_p} in Omega

"""The LTI-MPC's compiled feedback step (`controllers.linear.lti_kernels`) against its numpy form."""

import math

import numpy as np
import pytest

from controllers.linear.lti_kernels import LtiKernels
from controllers.linear.qp import INFINITE_BOUND, finite_bounds
from plant.rotations import wrap_angle


def _kernels(rng, compiled: bool):
    n_x, n_i, m, k, r, n_u = 20, 4, 4, 8, 50, 8
    n = n_x + n_i + m
    lower0 = rng.normal(size=r) - 3.0
    upper0 = rng.normal(size=r) + 3.0
    lower0[10:15], upper0[20:25] = -np.inf, np.inf  # unbounded sides are clipped to +-INFINITE_BOUND
    args = (rng.normal(size=(k, n)), rng.normal(size=(r, n)), rng.normal(size=(m, n)), rng.normal(size=(m, k)))
    kernels = LtiKernels(*args, lower0, upper0, n_x, 3, np.array([0, 1, 2, 3]), n_u)
    if not compiled:
        kernels._lib = None  # the numpy fallback
    return kernels, (n_x, n_i, m, k, n_u)


@pytest.mark.parametrize("hold", [False, True])
def test_compiled_lti_step_matches_numpy_and_the_controllers_expressions(hold):
    rng = np.random.default_rng(3)
    compiled, (n_x, n_i, m, k, n_u) = _kernels(rng, True)
    if not compiled.compiled:
        pytest.skip("no C compiler")
    reference, _ = _kernels(np.random.default_rng(3), False)
    for trial in range(5):
        x, x_tr = rng.normal(size=n_x), rng.normal(size=n_x)
        x[3] = x_tr[3] + (trial - 2) * 2.5  # yaw errors beyond +-pi are wrapped
        integral, du_prev, u_flat, plan = (
            rng.normal(size=n_i),
            rng.normal(size=m),
            rng.normal(size=n_u),
            rng.normal(size=k),
        )
        a = compiled.feedback(x, x_tr, integral, du_prev, u_flat)
        ca = compiled.command(plan, 0.012, hold)
        b = reference.feedback(x, x_tr, integral, du_prev, u_flat)
        cb = reference.command(plan, 0.012, hold)
        for u, v in zip(a + ca, b + cb, strict=True):
            np.testing.assert_allclose(u, v, rtol=1e-13, atol=1e-13)
        # the fallback is the controller's former expressions
        dx = x - x_tr
        dx[3] = wrap_angle(dx[3])
        assert -math.pi <= a[1][3] < math.pi and a[1][3] == dx[3]
        x_bar = np.concatenate([dx, integral, du_prev])
        lower, upper = reference.lower0.copy(), reference.upper0.copy()
        lower[:n_u] -= u_flat
        upper[:n_u] -= u_flat
        lo, hi = finite_bounds(lower - reference.G @ x_bar, upper - reference.G @ x_bar)
        np.testing.assert_array_equal(b[3], lo)
        np.testing.assert_array_equal(b[4], hi)
        assert np.all(np.abs(a[3]) <= INFINITE_BOUND) and np.all(np.abs(a[4]) <= INFINITE_BOUND)
        if hold:
            np.testing.assert_array_equal(ca[3], integral)

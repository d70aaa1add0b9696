"""The QP back-end's compiled row check (`controllers.linear.row_check`) against its numpy form."""

import numpy as np
import pytest

from controllers.linear.qp import DaqpBackend, constraint_violation
from controllers.linear.row_check import RowCheck


def _case(rng, r=300, k=12):
    A = rng.normal(size=(r, k))
    lower, upper = rng.normal(size=r) - 2.0, rng.normal(size=r) + 2.0
    lam = np.where(rng.random(r) < 0.1, rng.normal(size=r), 0.0)
    return A, lower, upper, lam


def test_compiled_row_check_matches_numpy():
    rng = np.random.default_rng(5)
    A, lower, upper, lam = _case(rng)
    check = RowCheck(A)
    if not check.compiled:
        pytest.skip("no C compiler")
    fallback = RowCheck(A)
    fallback._lib = None
    for trial in range(6):
        z = rng.normal(size=A.shape[1]) * trial
        z[::3] = 0.0  # zero entries skip their columns
        violation, active = check.check(z, lower, upper, lam)
        assert violation == pytest.approx(constraint_violation(A @ z, lower, upper), abs=1e-12)
        assert active == np.count_nonzero(lam)
        assert fallback.check(z, lower, upper, lam) == (pytest.approx(violation, abs=1e-12), active)
    assert check.check(np.zeros(A.shape[1]), lower, upper, lam)[0] == max(0.0, lower.max(), -upper.min())


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_row_check_refuses_a_non_finite_solution(bad):
    A, lower, upper, lam = _case(np.random.default_rng(6))
    z = np.zeros(A.shape[1])
    z[4] = bad
    for compiled in (True, False):
        check = RowCheck(A)
        if not compiled:
            check._lib = None
        assert check.check(z, lower, upper, lam) is None


def test_daqp_without_a_linear_term_solves_the_shifted_problem():
    """linear=False and solve(None, ...): the QP in z' = z - z_u, z_u = -H^{-1} f, has the same
    solution z' + z_u, the same active rows and multipliers as the QP with the linear term f."""
    rng = np.random.default_rng(7)
    k, r = 6, 40
    M = rng.normal(size=(k, k))
    H = M @ M.T + k * np.eye(k)
    A = rng.normal(size=(r, k))
    lower, upper = -np.ones(r), np.ones(r)
    with_f, without = DaqpBackend(), DaqpBackend()
    with_f.setup(H, A, lower, upper)
    without.setup(H, A, lower, upper, linear=False)
    for scale in (0.1, 1.0, 5.0):  # unconstrained, then active rows
        f = rng.normal(size=k) * scale * 10
        z_u = -np.linalg.solve(H, f)
        a = with_f.solve(f, lower, upper)
        b = without.solve(None, lower - A @ z_u, upper - A @ z_u)
        assert a.ok and b.ok and a.active == b.active
        np.testing.assert_allclose(b.z + z_u, a.z, atol=1e-10)
        np.testing.assert_allclose(without.last_multipliers, with_f.last_multipliers, atol=1e-8)
    assert a.active > 0

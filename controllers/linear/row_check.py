"""The QP back-end's check of a solution against its rows, compiled (C, cached), one call per solve.

`DaqpBackend` checks every solution z against its rows (docs/decisions.md, "QP results are checked
against their rows"):

    violation = max(0, max_i (lower_i - a_i z), max_i (a_i z - upper_i))       (`qp.constraint_violation`)

and counts the rows with a nonzero multiplier (`QPResult.active`). In numpy that is one product A z
(a new array), two differences (two more), two reductions and a count: on the LTI-MPCs' ~1900-2900
rows 15-25 us per step, as long as DAQP's own update and solve of `lti-mpc-short`. Here it is one
compiled call that checks z finite, forms A z by columns from a transposed copy of A, skipping the columns whose z_j
is exactly 0 (the LTI-MPC's QP in the deviation from its unconstrained minimiser, `LtiMpc`, has
z' = 0 whenever no row is active: then no column of A is read), and reduces the violation and the
count in the same pass over the rows.

The numbers are those of the numpy expressions except for the order of the sums in A z (over the
columns instead of BLAS's order; round-off, ~1e-16 relative, against a tolerance of 1e-5).
`RowCheck(A, cache_dir)` compiles once (`plant.codegen.compile_c_library`) and falls back on the
numpy expressions when there is no C compiler. The step's vectors are copied into one buffer whose
address is taken once (one `np.concatenate`: ctypes costs 1-3 us per array argument).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from plant.codegen import compile_c_library

SOURCE = r"""
/* in = [z (k), lower (r), upper (r), lam (r)]; A_T (k, r): A transposed; y (r): scratch.
   out = [max(0, lower - A z, A z - upper) over the rows, rows with lam != 0]; returns 1 (and
   nothing else) when an entry of z is not finite, else 0. */
int row_check(const double *A_T, const double *in, double *y, int r, int k, double *out) {
    const double *z = in, *lo = in + k, *hi = lo + r, *lam = hi + r;
    for (int j = 0; j < k; ++j)
        if (!(z[j] - z[j] == 0.0)) return 1;  /* NaN or +-inf */
    for (int i = 0; i < r; ++i) y[i] = 0.0;
    for (int j = 0; j < k; ++j) {
        const double zj = z[j];
        if (zj == 0.0) continue;  /* a zero entry adds nothing: its column is not read */
        const double *a = A_T + (long)j * r;
        for (int i = 0; i < r; ++i) y[i] += a[i] * zj;
    }
    double worst = 0.0;
    int count = 0;
    for (int i = 0; i < r; ++i) {
        const double below = lo[i] - y[i], above = y[i] - hi[i];
        if (below > worst) worst = below;
        if (above > worst) worst = above;
        if (lam[i] != 0.0) ++count;
    }
    out[0] = worst;
    out[1] = (double)count;
    return 0;
}
"""


class RowCheck:
    """`check(z, lower, upper, lam)` -> (violation, active rows) of the rows A (r, k) (see module)."""

    def __init__(self, A: np.ndarray, cache_dir: Path | None = None):
        self.A = np.ascontiguousarray(A, dtype=float)
        self.r, self.k = self.A.shape
        self._lib = compile_c_library("qp_row_check", SOURCE, cache_dir) if self.r else None
        if self._lib is None:
            return
        self._A_T = np.ascontiguousarray(self.A.T)
        self._in = np.zeros(self.k + 3 * self.r)
        self._y = np.zeros(self.r)
        self._out = np.zeros(2)
        fn = self._lib.row_check
        fn.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_int] * 2 + [ctypes.c_void_p]
        fn.restype = ctypes.c_int
        self._args = (self._A_T.ctypes.data, self._in.ctypes.data, self._y.ctypes.data, self.r, self.k)
        self._args += (self._out.ctypes.data,)

    @property
    def compiled(self) -> bool:
        return self._lib is not None

    def check(self, z: np.ndarray, lower: np.ndarray, upper: np.ndarray, lam: np.ndarray) -> tuple[float, int] | None:
        """(max(0, lower - A z, A z - upper), count of lam != 0) for z (k,), lower, upper, lam (r,);
        None when an entry of z is not finite (NaN, +-inf)."""
        if self._lib is None:
            from controllers.linear.qp import constraint_violation

            if not np.isfinite(z).all():
                return None
            return constraint_violation(self.A @ z, lower, upper), int(np.count_nonzero(lam))
        np.concatenate((z, lower, upper, lam), out=self._in)
        if self._lib.row_check(*self._args):
            return None
        violation, active = self._out.tolist()
        return violation, int(active)

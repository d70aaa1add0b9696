"""One linear-programming engine for the set layer: max c·x subject to H x ≤ b, x free.

Every LP of the set layer (support functions, emptiness, Chebyshev balls, redundancy removal,
the invariant-set iterations) has this shape: a fixed polyhedron {x : H x ≤ b} and many
objectives. `HalfspaceLP` keeps one HiGHS model alive and re-solves it for each objective,
warm-started from the previous basis. The model is the dual LP, min bᵀλ s.t. Hᵀλ = c, λ ≥ 0:
a new objective c is a new right-hand side, which keeps the previous basis dual feasible, and
the basis is only n × n (n variables ≪ m rows). Measured on a 2-core machine, 28 variables and
576 rows of an invariant-set iterate: 11 ms per LP, against 24 ms for the warm primal simplex
on the primal LP and ~30 ms for a fresh `scipy.optimize.linprog(method="highs")` call.

Back-ends:
- "highspy": the HiGHS Python binding (installed with cvxpy). We use its core class `_Highs`
  rather than the `Highs` wrapper because the wrapper prints the HiGHS banner on stdout when it
  is constructed, and a library must not print.
- "scipy": `scipy.optimize.linprog(method="highs")`, one cold solve per objective. Always there;
  used when highspy is missing and as the reference in the tests.

The tolerances of both back-ends are tightened to 1e-9 (HiGHS defaults to 1e-7) so that the
set layer can decide redundancy with a 1e-8 margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import linprog

try:  # the core binding: same solver as highspy.Highs, without the banner on construction
    from highspy import _core as _highs_core
except ImportError:  # pragma: no cover - depends on the environment
    _highs_core = None

Backend = Literal["auto", "highspy", "scipy"]
Status = Literal["optimal", "unbounded", "infeasible"]

FEASIBILITY_TOLERANCE = 1e-9
"""Primal and dual feasibility tolerance given to HiGHS (dimensionless, on unit-norm rows)."""


def highspy_available() -> bool:
    """True when the warm-started highspy back-end can be used."""
    return _highs_core is not None


@dataclass(frozen=True)
class LPResult:
    """Outcome of max c·x s.t. H x ≤ b.

    `value` is the optimum (+inf when unbounded, -inf when infeasible); `x` a maximiser
    (None unless optimal).
    """

    status: Status
    value: float
    x: np.ndarray | None


class HalfspaceLP:
    """max c·x over {x ∈ R^n : H x ≤ b}, re-solved for many objectives.

    This object owns a solver and is deliberately mutable (row bounds can be relaxed and
    restored for redundancy tests); it is local to one computation, never shared.
    """

    def __init__(self, H: np.ndarray, b: np.ndarray, backend: Backend = "auto") -> None:
        H = np.asarray(H, dtype=float)
        b = np.asarray(b, dtype=float)
        if H.ndim != 2 or b.shape != (H.shape[0],):
            raise ValueError(f"HalfspaceLP needs H (m, n) and b (m,), got {H.shape} and {b.shape}")
        if backend == "auto":
            backend = "highspy" if highspy_available() else "scipy"
        if backend == "highspy" and not highspy_available():
            raise ValueError("backend 'highspy' requested but highspy is not installed")
        if backend not in ("highspy", "scipy"):
            raise ValueError(f"unknown LP backend {backend!r}")
        self.backend: str = backend
        self.n = H.shape[1]
        self.H = H
        self.b_upper = b.copy()  # row upper bounds, +inf for relaxed rows
        self._model = self._build_highs() if backend == "highspy" else None

    # ------------------------------------------------------------------ building
    # The highspy model holds the dual LP: min bᵀλ s.t. Hᵀλ = c, λ ≥ 0 (one column per row of
    # H, n equality rows). A new objective c is a new right-hand side, so the previous basis
    # stays dual feasible and the dual simplex restarts from it; with n ≪ m its basis is n × n.
    # Measured 2.2× faster than the warm primal simplex for 28 variables and 576 rows. The
    # primal maximiser x is the vector of row duals.
    def _build_highs(self):
        core = _highs_core
        h = core._Highs()
        for name, value in (
            ("output_flag", False),
            ("presolve", "off"),  # presolve would discard the warm-start basis
            ("simplex_strategy", 1),  # dual simplex: right-hand-side changes keep dual feasibility
            ("threads", 1),
            ("primal_feasibility_tolerance", FEASIBILITY_TOLERANCE),
            ("dual_feasibility_tolerance", FEASIBILITY_TOLERANCE),
        ):
            h.setOptionValue(name, value)
        m, n = self.H.shape
        lp = core.HighsLp()
        lp.num_col_ = m
        lp.num_row_ = n
        finite = np.isfinite(self.b_upper)
        lp.col_cost_ = np.where(finite, self.b_upper, 0.0)
        lp.col_lower_ = np.zeros(m)
        lp.col_upper_ = np.where(finite, core.kHighsInf, 0.0)  # a relaxed row: λ_i = 0
        lp.row_lower_ = np.zeros(n)
        lp.row_upper_ = np.zeros(n)
        start, index, value = _columns(self.H)
        lp.a_matrix_.format_ = core.MatrixFormat.kColwise
        lp.a_matrix_.start_ = start
        lp.a_matrix_.index_ = index
        lp.a_matrix_.value_ = value
        h.passModel(lp)
        return h

    # ------------------------------------------------------------------ rows
    def add_rows(self, H: np.ndarray, b: np.ndarray) -> None:
        """Append rows H x ≤ b (new columns of the dual; the warm-start basis is kept)."""
        H = np.asarray(H, dtype=float).reshape(-1, self.n)
        b = np.asarray(b, dtype=float).reshape(-1)
        if H.shape[0] != b.size:
            raise ValueError(f"{H.shape[0]} rows but {b.size} right-hand sides")
        if b.size == 0:
            return
        if self._model is not None:
            start, index, value = _columns(H)
            self._model.addCols(
                b.size,
                b,
                np.zeros(b.size),
                np.full(b.size, _highs_core.kHighsInf),
                value.size,
                start[:-1],
                index,
                value,
            )
        self.H = np.vstack([self.H, H])
        self.b_upper = np.concatenate([self.b_upper, b])

    def set_row_upper(self, i: int, value: float) -> None:
        """Change the right-hand side of row i (use +inf to relax the row away)."""
        self.b_upper[i] = value
        if self._model is not None:
            if np.isinf(value):
                self._model.changeColBounds(int(i), 0.0, 0.0)
            else:
                self._model.changeColCost(int(i), float(value))
                self._model.changeColBounds(int(i), 0.0, _highs_core.kHighsInf)

    # ------------------------------------------------------------------ solving
    def maximize(self, c: np.ndarray) -> LPResult:
        """Solve max c·x s.t. H x ≤ b_upper."""
        c = np.asarray(c, dtype=float)
        if c.shape != (self.n,):
            raise ValueError(f"objective must have shape ({self.n},), got {c.shape}")
        active = np.isfinite(self.b_upper)
        if not active.any():  # no constraint at all: R^n
            if np.any(c != 0.0):
                return LPResult("unbounded", np.inf, None)
            return LPResult("optimal", 0.0, np.zeros(self.n))
        if self._model is None:
            return self._maximize_scipy(c, active)
        return self._maximize_highs(c)

    def _maximize_scipy(self, c: np.ndarray, active: np.ndarray) -> LPResult:
        res = linprog(
            -c,
            A_ub=self.H[active],
            b_ub=self.b_upper[active],
            bounds=(None, None),
            method="highs",
            options={
                "primal_feasibility_tolerance": FEASIBILITY_TOLERANCE,
                "dual_feasibility_tolerance": FEASIBILITY_TOLERANCE,
            },
        )
        if res.status == 0:
            return LPResult("optimal", float(c @ res.x), res.x)
        if res.status == 2:
            return LPResult("infeasible", -np.inf, None)
        if res.status == 3:
            return LPResult("unbounded", np.inf, None)
        raise RuntimeError(f"linprog failed: status {res.status}, {res.message}")

    def _maximize_highs(self, c: np.ndarray) -> LPResult:
        core = _highs_core
        h = self._model
        h.changeRowsBounds(self.n, np.arange(self.n, dtype=np.int32), c, c)
        h.run()
        status = h.getModelStatus()
        if status == core.HighsModelStatus.kOptimal:
            x = np.array(h.getSolution().row_dual)
            return LPResult("optimal", float(h.getInfo().objective_function_value), x)
        if status == core.HighsModelStatus.kUnbounded:  # a Farkas ray: H x ≤ b is infeasible
            return LPResult("infeasible", -np.inf, None)
        if status in (core.HighsModelStatus.kInfeasible, core.HighsModelStatus.kUnboundedOrInfeasible):
            # c is not in the cone of the active rows: unbounded, unless H x ≤ b is infeasible
            if np.any(c != 0.0) and self._maximize_highs(np.zeros(self.n)).status == "optimal":
                return LPResult("unbounded", np.inf, None)
            return LPResult("infeasible", -np.inf, None)
        # Rare numerical trouble in the warm-started simplex: retry cold with scipy.
        return self._maximize_scipy(c, np.isfinite(self.b_upper))


def _columns(H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hᵀ in compressed-column form: column i of the dual is row i of H (zeros dropped)."""
    rows, cols = np.nonzero(H)
    start = np.searchsorted(rows, np.arange(H.shape[0] + 1)).astype(np.int32)
    return start, cols.astype(np.int32), H[rows, cols]

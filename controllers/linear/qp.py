"""Quadratic-program back-ends for the condensed MPCs, behind one small interface.

    minimize 1/2 z^T H z + f^T z   subject to   lower <= A z <= upper

`setup(H, A, lower, upper)` once, then `solve(f, lower, upper)` every step (and `update_matrices(H, A)`
when the prediction model changes, as in the LTV-MPC). A problem whose linear term is always zero
(the LTI-MPC's, posed in the deviation from its unconstrained minimiser) is set up with
`linear=False` and solved with `solve(None, lower, upper)`: DAQP then updates only its bounds (O(rows)
per step) instead of re-forming every row's offset M v from a new linear term (O(rows x variables)).
Back-ends:

- `daqp` (default): DAQP, a dual active-set solver for dense QPs, kept as a workspace
  (`daqp.Model`) so that every step starts from the previous active set. On the condensed chapter 3
  problems (40 variables, ~1000 two-sided rows) it is one to two orders of magnitude faster than
  OSQP (see `tiltrotor bench` and README).
- `osqp`: OSQP (ADMM; the design card's solver), warm-started; kept for comparison and for large
  sparse problems, where it is the better tool.

A failed solve never raises: the result has `ok = False` and a status text; controllers fall back.
DAQP's persistent workspace, after `update` of the bounds, reports exit flag 1 ("optimal") on some
infeasible problems with rows violated by up to 0.3 (52 of 63 infeasible chapter 3 problems in a
sample; the one-shot `daqp.solve` says -1 on all of them): the DAQP back-end therefore checks the
rows of every solution and reports "infeasible" when they leave the bounds by more than
`PRIMAL_TOLERANCE` (docs/decisions.md, "QP results are checked against their rows"). Those cases
were the workspace solving its previous problem after an `update` that found the new bounds
infeasible; that return code is now reported first, and the row check is the guard behind it.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from controllers.linear.row_check import RowCheck

INFINITE_BOUND = 1e20
"""A bound this large stands for +-infinity: the back-ends get finite numbers (far beyond any
physical bound of the problems here) instead of inf."""


PRIMAL_TOLERANCE = 1e-5
"""A solution whose rows leave [lower, upper] by more than this is not accepted as optimal."""


def constraint_violation(rows: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """max(lower - A z, A z - upper, 0) over the rows A z: how far a point leaves its bounds."""
    if rows.shape[0] == 0:
        return 0.0
    # the reductions as array methods (np.max with `initial` costs a Python-level wrapper per call)
    return max(0.0, float(np.subtract(lower, rows).max()), float(np.subtract(rows, upper).max()))


def finite_bounds(lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) with entries beyond +-INFINITE_BOUND (e.g. +-inf) clipped to it."""
    return np.maximum(lower, -INFINITE_BOUND), np.minimum(upper, INFINITE_BOUND)


@dataclasses.dataclass(frozen=True)
class QPResult:
    """Solution z (None when failed), status text, iterations, solve time [s] (wall clock) and the
    number of constraint rows active at the solution (nonzero multiplier; None if the back-end does
    not say); slack: the soft rows' slack sigma of `controllers.linear.soft` (None: no soft rows);
    solve_cpu_s: this thread's CPU time (`time.thread_time`) over the same span as solve_time_s [s]
    (None: not measured), the part of the solve that does not count other processes' time slices."""

    z: np.ndarray | None
    status: str
    iterations: int
    solve_time_s: float
    active: int | None = None
    slack: float | None = None
    solve_cpu_s: float | None = None

    @property
    def ok(self) -> bool:
        """True when z is an optimal solution."""
        return self.z is not None and self.status == "optimal"


class DaqpBackend:
    """DAQP with a persistent workspace (warm-started from the previous active set)."""

    name = "daqp"
    _STATUS = {
        1: "optimal",
        2: "optimal",
        -1: "infeasible",
        -2: "cycling",
        -3: "unbounded",
        -4: "iteration_limit",
        -5: "nonconvex",
        -6: "initial_point_infeasible",
    }

    def __init__(self, iter_limit: int = 2000):
        import daqp

        self._daqp = daqp
        self._iter_limit = iter_limit
        self._model = None
        self._H = self._A = None
        self.last_multipliers = None  # the rows' multipliers of the last solve (None: failed)
        self._pending = {}  # matrices DAQP did not take yet (see update_matrices)

    def setup(self, H: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray, linear: bool = True) -> None:
        """linear=False: the linear term is zero in every solve (`solve(None, ...)`, see module)."""
        self._H = np.ascontiguousarray(H, dtype=float)
        self._A = np.ascontiguousarray(A, dtype=float)
        self._model = self._daqp.Model()
        f = np.zeros(self._H.shape[0]) if linear else None  # None: DAQP keeps no linear term
        self._model.setup(
            self._H, f, self._A, np.ascontiguousarray(upper, dtype=float), np.ascontiguousarray(lower, dtype=float)
        )
        self._model.settings = {"iter_limit": self._iter_limit}
        self._pending = {}
        # the rows' check, compiled (`controllers.linear.row_check`), built at the second solve with the
        # same rows (not for a problem set up for one solve, or rows that change every step)
        self._check, self._solves_with_rows = None, 0

    def update_matrices(self, H: np.ndarray | None = None, A: np.ndarray | None = None) -> None:
        """New H and/or A. DAQP refreshes its transformed problem with them at once; if that fails
        (its presolve may find the previous step's bounds infeasible with the new rows) they are
        handed over again with the next step's vectors."""
        kwargs = dict(self._pending)
        if H is not None:
            kwargs["H"] = self._H = np.ascontiguousarray(H, dtype=float)
        if A is not None:  # the rows the next solution is checked against (taken now or with it)
            kwargs["A"] = self._A = np.ascontiguousarray(A, dtype=float)
            self._check, self._solves_with_rows = None, 0
        try:
            rc = self._model.update(**kwargs)
        except Exception:  # noqa: BLE001 - handed over again, and reported, by the next solve
            rc = -1
        self._pending = {} if rc is None or rc >= 0 else kwargs

    def solve(self, f: np.ndarray | None, lower: np.ndarray, upper: np.ndarray) -> QPResult:
        """f None: a problem set up with linear=False (its linear term stays zero)."""
        c0, t0 = time.thread_time(), time.perf_counter()  # (the wall span without the CPU clock)
        try:
            # DAQP's update returns < 0 when it finds the problem infeasible before solving (its
            # presolve); `solve` would then solve the previous, stale problem: that is a failure
            # (DAQP's update makes the vectors contiguous float64 itself)
            if f is None and not self._pending:
                rc = self._model.update(bupper=upper, blower=lower)
            else:
                linear = {} if f is None else {"f": f}
                rc = self._model.update(bupper=upper, blower=lower, **linear, **self._pending)
            if rc is not None and rc < 0:
                self.last_multipliers = None
                status = self._STATUS.get(int(rc), f"exitflag {rc}")
                return QPResult(None, status, 0, time.perf_counter() - t0, solve_cpu_s=time.thread_time() - c0)
            self._pending = {}
            z, _, exitflag, info = self._model.solve()
        except Exception as exc:  # a solver error never stops a flight
            self.last_multipliers = None
            return QPResult(None, f"error: {exc}", 0, time.perf_counter() - t0, solve_cpu_s=time.thread_time() - c0)
        elapsed, elapsed_cpu = time.perf_counter() - t0, time.thread_time() - c0
        status = self._STATUS.get(int(exitflag), f"exitflag {exitflag}")
        iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        lam = info.get("lam") if isinstance(info, dict) else None
        self.last_multipliers = lam
        active = None
        if status != "optimal":
            z = None
        else:
            z = np.asarray(z, dtype=float)
            check = self._check
            if check is None:
                self._solves_with_rows += 1
                if self._solves_with_rows >= 2:
                    check = self._check = RowCheck(self._A)
            if check is not None and lam is not None and lam.shape == (check.r,):
                checked = check.check(z, lower, upper, lam)  # finite z, violation, active: one pass
                if checked is None:
                    z = None
                else:
                    violation, active = checked
            elif not np.isfinite(z).all():  # (np.all: the same test through a Python-level wrapper)
                z = None
            else:
                violation = constraint_violation(self._A @ z, lower, upper)
        if active is None and lam is not None:
            active = int(np.count_nonzero(lam))
        if z is not None and violation > PRIMAL_TOLERANCE:  # the warm-started workspace's "optimal" on an infeasible QP
            self.last_multipliers = None
            z, status, active = None, f"infeasible (rows violated by {violation:.3g})", None
        status = status if z is not None or status != "optimal" else "nan"
        return QPResult(z, status, iterations, elapsed, active, solve_cpu_s=elapsed_cpu)


class OsqpBackend:
    """OSQP (ADMM), warm-started, absolute/relative tolerance 1e-4 by default."""

    name = "osqp"

    def __init__(self, eps: float = 1e-4, max_iter: int = 20000):
        import osqp
        from scipy import sparse

        self._osqp = osqp
        self._sparse = sparse
        self._eps = eps
        self._max_iter = max_iter
        self._solver = None
        self.last_multipliers = None  # the rows' multipliers of the last solve, below 10 eps set to 0

    def setup(self, H: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray, linear: bool = True) -> None:
        """linear=False: the linear term is zero in every solve (`solve(None, ...)`)."""
        self._H_dense, self._A_dense = np.asarray(H, dtype=float), np.asarray(A, dtype=float)
        self._lower, self._upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self._H = self._sparse.csc_matrix(np.triu(H))
        self._A = self._sparse.csc_matrix(A)
        self._solver = self._osqp.OSQP()
        self._solver.setup(
            P=self._H,
            q=np.zeros(H.shape[0]),
            A=self._A,
            l=lower,
            u=upper,
            eps_abs=self._eps,
            eps_rel=self._eps,
            max_iter=self._max_iter,
            verbose=False,
            polishing=False,
            warm_starting=True,
        )

    def update_matrices(self, H: np.ndarray | None = None, A: np.ndarray | None = None) -> None:
        # the sparsity of changed matrices may differ: set the solver up again
        H = self._H_dense if H is None else H
        A = self._A_dense if A is None else A
        self.setup(H, A, self._lower, self._upper)

    def solve(self, f: np.ndarray | None, lower: np.ndarray, upper: np.ndarray) -> QPResult:
        """f None: the linear term zero (as set up)."""
        c0, t0 = time.thread_time(), time.perf_counter()  # (the wall span without the CPU clock)
        try:
            self._lower, self._upper = lower, upper
            if f is None:
                self._solver.update(l=lower, u=upper)
            else:
                self._solver.update(q=f, l=lower, u=upper)
            result = self._solver.solve(raise_error=False)
        except Exception as exc:
            return QPResult(None, f"error: {exc}", 0, time.perf_counter() - t0, solve_cpu_s=time.thread_time() - c0)
        elapsed, elapsed_cpu = time.perf_counter() - t0, time.thread_time() - c0
        status = str(result.info.status)
        ok = status.startswith("solved") and result.x is not None and np.all(np.isfinite(result.x))
        self.last_multipliers = None
        if ok and result.y is not None:
            self.last_multipliers = np.where(np.abs(result.y) > 10 * self._eps, result.y, 0.0)
        active = int(np.count_nonzero(self.last_multipliers)) if self.last_multipliers is not None else None
        return QPResult(
            np.asarray(result.x, dtype=float) if ok else None,
            "optimal" if ok else status,
            int(result.info.iter),
            elapsed,
            active,
            solve_cpu_s=elapsed_cpu,
        )


BACKENDS = {"daqp": DaqpBackend, "osqp": OsqpBackend}


def make_backend(name: str):
    """A fresh QP back-end by name ("daqp" or "osqp")."""
    try:
        return BACKENDS[name]()
    except KeyError:
        raise ValueError(f"unknown QP back-end {name!r}; choose one of {', '.join(BACKENDS)}") from None

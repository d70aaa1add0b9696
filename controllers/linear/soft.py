"""Soft state-error constraints with an exact penalty for the condensed chapter 3 QPs (3.30), (3.45).

The thesis imposes the state-error bounds (3.48) as hard rows of (3.30) (LTI-MPC) and (3.45)
(LTV-MPC) over all N_p predicted steps. A state error that already exceeds its bound, or one the
inputs cannot bring back inside within the first predicted steps (a fast reference, a load step,
a gust), makes that QP infeasible, and the controller can only fall back on its previous plan:
on a mission that pushes the vehicle, the flight is lost within a second of the first binding row.

Here the soft rows (the state-error rows, and the LTI-MPC's terminal-set rows (3.29), which bound
state errors too) are relaxed by slacks sigma_g >= 0, one per GROUP of rows (one group per bounded
state coordinate over the whole horizon, one for the terminal set), in units of each row's own
bound (`scale`):

    minimise 1/2 z^T Lambda z + f^T z + sum_g (rho_1 sigma_g + 1/2 rho_2 sigma_g^2)
    subject to  lower_h <= A_h z <= upper_h                       (hard: the input rows (3.20)-(3.22))
                lower_i - scale_i sigma_g(i) <= A_i z <= upper_i + scale_i sigma_g(i)   (soft row i)
                sigma >= 0

Within a group this is the l_inf exact penalty of Kerrigan and Maciejowski (2000): if the hard QP
is feasible and, in every group, rho_1 exceeds the sum of its rows' multipliers times their
scales, the soft QP has the same solution with sigma = 0. In particular, while no soft row binds
(zero multipliers) every answer is the hard QP's, and any rho_1 > 0 would do. When the hard QP is
infeasible, sigma_g is the least relative violation of coordinate g the inputs can reach (weighed
against the tracking cost by rho_1), and the flight goes on. One slack per coordinate, not one for
all rows: a position error the vehicle cannot remove at once must not relax the attitude bounds
too (with one shared slack the MPC tilted past 0.8 (1 + sigma) rad on a 2 m load step and lost the
vehicle). The input rows stay hard: with z free they can always be met.

A two-sided soft row becomes two one-sided rows (the slack enters them with opposite signs), so
the relaxed QP has one variable and about twice the soft rows more than the hard one. It is solved
only when it can differ from the hard one: each step the hard QP is solved first; if it is
feasible and sum_i |lambda_i| scale_i <= rho_1 (the stationarity condition of sigma at 0, with
the hard QP's multipliers lambda), its solution IS the relaxed QP's (sigma = 0) and is returned;
otherwise the relaxed QP is solved (its matrices brought up to date then). So a step costs the
hard QP while no soft row needs relaxing, and the answers are always those of the relaxed QP.
"""

from __future__ import annotations

import time

import numpy as np

from controllers.linear.qp import INFINITE_BOUND, QPResult

RHO_LINEAR = 1e3
"""Default exact-penalty weight rho_1 of each slack (cost units per unit of relative violation).
Exact while the hard QP's multipliers stay below it (checked every step, see `exact`). A larger
weight is "more exact" but makes the relaxed QP minimise violations at any price: on
missions/examples/ch3_fast_square.yaml the LTV-MPC flew with 1e2 and 1e3 and lost the vehicle with
1e5 (docs/decisions.md)."""
RHO_QUADRATIC = 1e3
"""Default quadratic weight rho_2 of the slack (keeps the QP strictly convex)."""


class ExactPenaltyBackend:
    """Two QP back-ends (`controllers.linear.qp`), the hard QP and its relaxation (see module).

    Same interface as a back-end: `setup(H, A, lower, upper)`, `update_matrices(H, A)`,
    `solve(f, lower, upper) -> QPResult` in the variables z of the hard problem, where the rows
    from `n_hard` on are soft; `scale` (one per soft row, > 0) is the size of one unit of sigma in
    each soft row's units (its bound), `groups` (one per soft row, 0..G-1) the slack it shares.
    The result's `slack` is max_g sigma_g (0.0 when the hard solution was exact), its `active` counts the active rows (a soft row at its relaxed bound counts, the
    row sigma >= 0 does not), its `solve_time_s` (and `solve_cpu_s`, thread CPU time) both solves of the step. Which sides of a soft
    row are bounded is taken from the bounds given to `setup` (a side infinite there stays free). `relaxed_steps` counts
    the solves that needed the relaxed QP.
    """

    def __init__(
        self,
        hard,
        relaxed,
        n_hard: int,
        scale: np.ndarray,
        groups: np.ndarray,
        rho_linear: float = RHO_LINEAR,
        rho_quadratic: float = RHO_QUADRATIC,
    ):
        self.hard = hard
        self.relaxed = relaxed
        self.name = f"{hard.name}+soft"
        self.n_hard = int(n_hard)
        self.scale = np.asarray(scale, dtype=float)
        if np.any(self.scale <= 0) or not np.all(np.isfinite(self.scale)):
            raise ValueError("soft row scales must be positive and finite")
        self.groups = np.asarray(groups, dtype=int)
        if self.groups.shape != self.scale.shape or self.groups.min(initial=0) < 0:
            raise ValueError("one non-negative slack group per soft row")
        self.n_slack = int(self.groups.max(initial=-1)) + 1
        self.rho_linear = float(rho_linear)
        self.rho_quadratic = float(rho_quadratic)
        self._upper_rows = self._lower_rows = None
        self._k = None
        self._H = self._A = None  # the hard matrices the relaxed QP was last set up with
        self._relaxed_stale = True
        self._relaxed_ready = False
        self.relaxed_steps = 0
        self._relaxed_last = False  # the last solve needed the relaxed QP
        self.update_solver_time_s = 0.0  # time of the last `update_matrices` inside the solver [s]
        self.update_solver_cpu_s = 0.0  # the same span's thread CPU time [s]
        self.last_multipliers = None
        self.last_slacks = None  # sigma_g of the last solve (zeros when the hard QP was exact)

    # ------------------------------------------------------------------ layout
    def _layout(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Which soft rows have a finite upper / lower bound (the relaxed QP's one-sided rows)."""
        n_soft = len(lower) - self.n_hard
        if n_soft != len(self.scale):
            raise ValueError(f"{n_soft} soft rows but {len(self.scale)} scales")
        lo, hi = np.asarray(lower[self.n_hard :]), np.asarray(upper[self.n_hard :])
        self._upper_rows = np.flatnonzero(hi < INFINITE_BOUND / 2)
        self._lower_rows = np.flatnonzero(lo > -INFINITE_BOUND / 2)
        n_u, n_l = len(self._upper_rows), len(self._lower_rows)
        g = self.n_slack
        self._n_rows = self.n_hard + n_u + n_l + g
        self._lo = np.empty(self._n_rows)
        self._hi = np.empty(self._n_rows)
        u0, l0 = self.n_hard, self.n_hard + n_u
        self._lo[u0:l0] = -INFINITE_BOUND
        self._hi[l0 : l0 + n_l] = INFINITE_BOUND
        self._lo[self._n_rows - g :], self._hi[self._n_rows - g :] = 0.0, INFINITE_BOUND  # sigma >= 0
        # the relaxed QP's multipliers of its soft rows map back to the hard rows
        self._soft_of_relaxed = np.concatenate([self._upper_rows, self._lower_rows])

    def _matrix(self, A: np.ndarray) -> np.ndarray:
        h, k = self.n_hard, A.shape[1]
        up, lo = self._upper_rows, self._lower_rows
        g = self.n_slack
        out = np.zeros((self._n_rows, k + g))
        out[:h, :k] = A[:h]
        soft = A[h:]
        rows_u = np.arange(h, h + len(up))
        rows_l = np.arange(h + len(up), h + len(up) + len(lo))
        out[rows_u, :k] = soft[up]
        out[rows_u, k + self.groups[up]] = -self.scale[up]
        out[rows_l, :k] = soft[lo]
        out[rows_l, k + self.groups[lo]] = self.scale[lo]
        out[self._n_rows - g :, k:] = np.eye(g)
        return out

    def _hessian(self, H: np.ndarray) -> np.ndarray:
        k, g = H.shape[0], self.n_slack
        out = np.zeros((k + g, k + g))
        out[:k, :k] = H
        out[k:, k:] = self.rho_quadratic * np.eye(g)
        return out

    def _bounds(self, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, up, lo = self.n_hard, self._upper_rows, self._lower_rows
        self._lo[:h], self._hi[:h] = lower[:h], upper[:h]
        self._hi[h : h + len(up)] = upper[h:][up]
        self._lo[h + len(up) : h + len(up) + len(lo)] = lower[h:][lo]
        return self._lo, self._hi

    # ------------------------------------------------------------------ the back-end interface
    def setup(self, H: np.ndarray, A: np.ndarray, lower: np.ndarray, upper: np.ndarray, linear: bool = True) -> None:
        """linear=False: the hard QP's linear term is zero in every solve (`solve(None, ...)`, see
        `controllers.linear.qp`); the relaxed QP's is then (0, rho_1)."""
        self._k = H.shape[0]
        self._layout(lower, upper)
        self.hard.setup(H, A, lower, upper, linear=linear)
        self._H, self._A = H, A
        # the relaxed QP is set up now too (its first use then costs an update, not a setup)
        self.relaxed.setup(self._hessian(H), self._matrix(A), *self._bounds(lower, upper))
        self._relaxed_ready = True
        self._relaxed_stale = False

    def update_matrices(self, H: np.ndarray | None = None, A: np.ndarray | None = None) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        self.hard.update_matrices(H=H, A=A)
        self.update_solver_time_s = time.perf_counter() - t0
        self.update_solver_cpu_s = time.thread_time() - c0
        self._H = self._H if H is None else H
        self._A = self._A if A is None else A
        self._relaxed_stale = True  # brought up to date when a step needs it ...
        if self._relaxed_last:  # ... or now, when the last step needed it (a binding row tends to bind on)
            H_aug, A_aug = self._hessian(self._H), self._matrix(self._A)
            t0, c0 = time.perf_counter(), time.thread_time()
            self.relaxed.update_matrices(H=H_aug, A=A_aug)
            self._relaxed_stale = False
            self.update_solver_time_s += time.perf_counter() - t0
            self.update_solver_cpu_s += time.thread_time() - c0

    def exact(self, result) -> bool:
        """The hard QP's solution solves the relaxed QP (sigma = 0): it is optimal and its soft rows'
        multipliers satisfy sum_{i in g} |lambda_i| scale_i <= rho_1 in every group g (sigma_g's
        stationarity at 0)."""
        if not result.ok:
            return False
        lam = getattr(self.hard, "last_multipliers", None)
        if lam is None:
            return False
        if result.active == 0:  # no nonzero multiplier (the back-end counted them): every sum is 0
            return True
        weights = np.abs(lam[self.n_hard :]) * self.scale
        if float(weights.sum()) <= self.rho_linear:  # every group's sum is below the total
            return True
        return bool(np.all(np.bincount(self.groups, weights, self.n_slack) <= self.rho_linear))

    def solve(self, f: np.ndarray | None, lower: np.ndarray, upper: np.ndarray) -> QPResult:
        """f None: a zero linear term (set up with linear=False)."""
        first = self.hard.solve(f, lower, upper)
        self._relaxed_last = not self.exact(first)
        if not self._relaxed_last:
            self.last_multipliers = self.hard.last_multipliers
            self.last_slacks = np.zeros(self.n_slack)
            return QPResult(
                first.z, first.status, first.iterations, first.solve_time_s, first.active, 0.0, first.solve_cpu_s
            )
        self.relaxed_steps += 1
        t0, c0 = time.perf_counter(), time.thread_time()
        if not self._relaxed_ready:
            self.relaxed.setup(self._hessian(self._H), self._matrix(self._A), *self._bounds(lower, upper))
            self._relaxed_ready = True
        elif self._relaxed_stale:
            self.relaxed.update_matrices(H=self._hessian(self._H), A=self._matrix(self._A))
        self._relaxed_stale = False
        update_time, update_cpu = time.perf_counter() - t0, time.thread_time() - c0
        f_aug = np.empty(self._k + self.n_slack)
        f_aug[: self._k] = 0.0 if f is None else f
        f_aug[self._k :] = self.rho_linear
        result = self.relaxed.solve(f_aug, *self._bounds(lower, upper))
        solve_time = first.solve_time_s + update_time + result.solve_time_s
        solve_cpu = None
        if first.solve_cpu_s is not None and result.solve_cpu_s is not None:
            solve_cpu = first.solve_cpu_s + update_cpu + result.solve_cpu_s
        if result.z is None:
            self.last_multipliers = None
            iterations = first.iterations + result.iterations
            return QPResult(None, result.status, iterations, solve_time, result.active, solve_cpu_s=solve_cpu)
        self.last_slacks = np.maximum(result.z[self._k :], 0.0)
        lam = getattr(self.relaxed, "last_multipliers", None)
        active = result.active
        self.last_multipliers = None
        if lam is not None:
            n_rows = len(lam) - self.n_slack
            active = int(np.count_nonzero(lam[:n_rows]))  # without the rows sigma >= 0
            hard_lam = np.zeros(len(lower))
            hard_lam[: self.n_hard] = lam[: self.n_hard]
            np.add.at(hard_lam, self.n_hard + self._soft_of_relaxed, lam[self.n_hard : n_rows])
            self.last_multipliers = hard_lam
        return QPResult(
            result.z[: self._k],
            result.status,
            first.iterations + result.iterations,
            solve_time,
            active,
            slack=max(0.0, float(np.max(result.z[self._k :]))),
            solve_cpu_s=solve_cpu,
        )

"""The robust tube-based MPC (4.2, 4.4.5, Algorithm 4.2) as the outer-loop policy of the cascade.

Every T_s = 120 ms, with zeta_k the reference acceleration of B (clipped to Delta) and the model
(A, B) at zeta_k = the vertex combination of `OuterModel.discrete`:

1. K(zeta_k) by (4.42); the model and the gain at zeta_k serve the whole horizon, as (4.43) and
   (4.54) write them.
2. The measured augmented error Delta x_hat_k (4.103) and the nominal error Delta x_hat^nom_k, which
   starts at 0 (Algorithm 4.2, step 3) and follows the nominal model (4.54); the mismatch e_k (4.113).
3. The reachable sets (4.43) with R_0 = {0} and the tightened constraints (4.46), (4.47) and the
   terminal set Omega ⊖ R_Np (4.51), exactly, by row-wise support functions of zonotopes
   (`controllers.sets.tightened_bounds`).
4. The nominal MPC (4.52)-(4.55) as a condensed QP solved by DAQP. The nominal inputs use the
   closed-loop parametrisation of the chapter 3 MPCs: g_{k+i} = K(zeta_k) Delta x^nom_{k+i} + c_i,
   c_i free for i < N_c and 0 after (the thesis's g = 0 after N_c would leave the nominal double
   integrators open over the tail); the tightened input set bounds every g_{k+i} of the horizon.
   The cost is (4.52) with the terminal weight P of the LMI, and R on the tail's g as well
   (`controllers.linear.condensed.condensed_cost`).
5. Delta Upsilon_k = K(zeta_k) e_k + g_k (4.26); Upsilon_k = Upsilon_tr(zeta_k) + Delta Upsilon_k (4.100),
   saturated to V (4.114).

If the QP fails, the shifted previous plan is used and counted (`solver_failures`). The flight tube
(`controllers.tube.flight_tube.FlightTube`) records whether e_k lies in the reachable set of the
mismatch since the start (`diagnostics.in_tube`), in W (the first cross-section the tightening
assumed) and whether the one-step residual lay in W (`diagnostics.tube_check`). The command's `plan` (`OuterPlan`) has the nominal
positions of B over the horizon and the tube the constraints were tightened with (the boxes and
zonotopes of R_i around the nominal, (4.43), R_0 = {0}); `diagnostics.raw_limit_violation` says
whether Delta Upsilon was clipped to V. The private extra carries the nominal error `nominal`, the
measured error `error`, the mismatch `mismatch`, g_k, Delta Upsilon, zeta_k, the flight's
`tube_containment` so far and the tightened state bounds of the horizon (`tube_lower`,
`tube_upper`, E ⊖ R_i, i = 1..N_p).

With the nominal error starting at 0 and no constraint active, the nominal stays at 0 and g = 0:
the RMPC then applies the tube law K(zeta) e on the tracking error, as the thesis's algorithm does;
the nominal MPC acts when a tightened constraint binds (tests exercise both).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from controllers.base import Diagnostics, Status
from controllers.linear.condensed import condensed_cost, prediction_matrices
from controllers.linear.qp import finite_bounds, make_backend
from controllers.sets import tightened_bounds
from controllers.tube.design import TubeDesign, TubeTuning, adaptive_gain, tube_design
from controllers.tube.outer_model import N_PHYSICAL, OUTER_STATES, OuterModel, ix
from controllers.tube.outer_policy import FlightTube, OuterCommand, OuterPlan, OuterState, outer_reference
from plant.vehicle import Vehicle

POS = [ix("x"), ix("y")]  # the position rows of the outer state (B.24)


class TubeCore:
    """What the RMPC and the REMPC share: model, design, error state, nominal, tube and gains."""

    name = "tube"

    def __init__(
        self,
        vehicle: Vehicle,
        tuning: TubeTuning = TubeTuning(),
        model: OuterModel | None = None,
        design: TubeDesign | None = None,
        cache_dir: Path | None = None,
    ):
        self.vehicle = vehicle
        self.tuning = tuning
        self.model = model or OuterModel(vehicle, tuning.period_s)
        self.design = design or tube_design(self.model, tuning, cache_dir)
        self.period_s = tuning.period_s
        self.E, self.V, self.W = tuning.sets()
        self.Q, self.R, self.P = tuning.Q, tuning.R, self.design.P
        self.n, self.m = len(OUTER_STATES), 2
        self._integral = np.zeros(2)
        self._nominal = np.zeros(self.n)
        self._failures = 0
        self._saturations = 0
        self.tube = FlightTube(self.W)

    # ------------------------------------------------------------------ state
    def reset(self, state: OuterState, reference) -> None:
        """Algorithm 4.2, step 3, generalised to a start off the reference or in motion: the nominal
        error starts at the measured error Delta x_hat_0 (4.103) clipped into E, so the mismatch
        e_0 = 0 lies in R_0 = {0} of the tube (4.43). The thesis's x^nom_0 = 0 when the vehicle starts
        on its reference at rest (docs/decisions.md, "Tube MPCs started in motion")."""
        self._integral = np.zeros(2)
        self._nominal = np.zeros(self.n)
        ref = outer_reference(reference, state.t, self.period_s, 1)
        self._nominal = np.clip(self.error_state(state, ref[0]), self.E.lower, self.E.upper)
        self._failures = 0
        self._saturations = 0
        self.tube = FlightTube(self.W)

    def error_state(self, state: OuterState, ref_xy: np.ndarray) -> np.ndarray:
        """Delta x_hat_k (4.103) against the reference position/velocity ref_xy (3, 2)."""
        dx = np.empty(self.n)
        dx[[ix("x"), ix("y")]] = state.q2[:2] - ref_xy[0]
        dx[[ix("gamma_1"), ix("gamma_2")]] = state.q2[2:] - self.model.gamma_eq
        dx[[ix("x_dot"), ix("y_dot")]] = state.q2_dot[:2] - ref_xy[1]
        dx[[ix("gamma_1_dot"), ix("gamma_2_dot")]] = state.q2_dot[2:]
        dx[[ix("int_x"), ix("int_y")]] = self._integral
        return dx

    def models(self, ref: np.ndarray, N: int):
        """(zeta (N, 2), A (N, n, n), B (N, n, m), K (N, m, n)) over the horizon: the model and gain at
        the current zeta_k for every step, as (4.43) and (4.54) write them (A(zeta_k), K(zeta_k));
        the arrays keep the time-varying shape the tube and the condensing accept."""
        zeta = np.broadcast_to(ref[0, 2, :], (N, 2))
        now = self.model.discrete(zeta[0])
        K0 = adaptive_gain(now.A, now.B, self.P, self.R)
        A = np.broadcast_to(now.A, (N,) + now.A.shape)
        B = np.broadcast_to(now.B, (N,) + now.B.shape)
        return zeta, A, B, np.broadcast_to(K0, (N,) + K0.shape)

    def finish(self, dx: np.ndarray, g0: np.ndarray, K0: np.ndarray, zeta0: np.ndarray):
        """(Upsilon, Delta Upsilon, e, clipped): the mismatch (4.113), the law (4.26) saturated to V,
        Upsilon = Upsilon_tr(zeta_k) + Delta Upsilon (4.100), and whether the saturation acted."""
        e = dx - self._nominal
        dU = K0 @ e + g0
        dU_sat = np.clip(dU, self.V.lower, self.V.upper)
        clipped = bool(np.any(dU_sat != dU))
        if clipped:
            self._saturations += 1
        Upsilon = self.model.upsilon_tr(zeta0) + dU_sat
        return Upsilon, dU_sat, e, clipped

    @staticmethod
    def plan(xi_tr: np.ndarray, nominal_xy: np.ndarray, tight, goal_xy: np.ndarray | None = None) -> OuterPlan:
        """The `OuterPlan` of a step: xi_tr (N_p, 2) the reference of B at k+1..k+N_p, nominal_xy
        (N_p, 2) the nominal's offsets from it [m], tight the step's `TightenedConstraints`."""
        nominal = xi_tr + nominal_xy
        return OuterPlan(
            nominal_xy=nominal,
            tube_centres_xy=nominal + tight.reach_centres[:, POS],
            tube_half_widths_xy=tight.reach_half_widths[:, POS],
            tube_generators_xy=tight.reach_generators[:, POS, :],
            goal_xy=goal_xy,
        )

    def integrate(self, dx: np.ndarray, dU: np.ndarray, A0: np.ndarray, B0: np.ndarray) -> np.ndarray:
        """The integrals of the x, y errors one step on, by the model's own integral rows (4.104)
        (ZOH over the period, as the predictions assume; not a rectangle rule)."""
        rows = [ix("int_x"), ix("int_y")]
        return self._integral + A0[rows, :N_PHYSICAL] @ dx[:N_PHYSICAL] + B0[rows] @ dU

    def advance(self, dx: np.ndarray, g0: np.ndarray, dU: np.ndarray, A0, B0, K0) -> None:
        """Nominal (4.54), integral of the position errors, and the flight tube, one step on."""
        self._nominal = A0 @ self._nominal + B0 @ g0
        self._integral = self.integrate(dx, dU, A0, B0)
        self.tube.advance(A0 + B0 @ K0)


class Rmpc(TubeCore):
    """The RMPC outer-loop policy (Algorithm 4.2): `update(state, reference) -> OuterCommand`."""

    name = "rmpc"

    def __init__(self, vehicle: Vehicle, tuning: TubeTuning = TubeTuning(), **kwargs):
        super().__init__(vehicle, tuning, **kwargs)
        self._plan = np.zeros(tuning.N_c * self.m)
        self._backend = None
        self._shape = None

    def reset(self, state: OuterState, reference) -> None:
        super().reset(state, reference)
        self._plan = np.zeros(self.tuning.N_c * self.m)
        self._backend = make_backend(self.tuning.backend)
        self._shape = None

    def nominal_qp(self, x0: np.ndarray, A: np.ndarray, B: np.ndarray, K: np.ndarray, K0: np.ndarray):
        """The condensed nominal problem (4.55) from Delta x^nom_k = x0: (Lambda, f, rows, lower, upper,
        prediction, tightened). Variables c (N_c m); rows: g_i in V_bar_i (i < N_p), x_i in E_bar_i
        (i = 1..N_p), H_Omega x_Np <= b_Omega - h_{R_Np}(H_Omega)."""
        tu = self.tuning
        pred = prediction_matrices(A, B, tu.N_c, K0)
        Lambda, F = condensed_cost(pred, self.Q, self.R, self.P)
        A_K = A + np.matmul(B, K)
        tight = tightened_bounds(A_K, K, self.W, self.E, self.V)
        H_O, b_O = self.design.Omega_H, self.design.Omega_b
        b_term = b_O - tight.R_N.support_rows(H_O)
        k = pred.H.shape[2]
        rows = np.vstack([pred.H_u.reshape(-1, k), pred.H.reshape(-1, k), H_O @ pred.H[-1]])
        shift = np.concatenate([(pred.P_u @ x0).ravel(), (pred.P @ x0).ravel(), H_O @ (pred.P[-1] @ x0)])
        lower = np.concatenate([tight.input_lower.ravel(), tight.state_lower.ravel(), np.full(len(b_O), -np.inf)])
        upper = np.concatenate([tight.input_upper.ravel(), tight.state_upper.ravel(), b_term])
        return Lambda, F @ x0, rows, lower - shift, upper - shift, pred, tight

    def update(self, state: OuterState, reference) -> OuterCommand:
        t0 = time.perf_counter()
        tu = self.tuning
        ref = outer_reference(reference, state.t, self.period_s, tu.N_p + 1)
        zeta, A, B, K = self.models(ref, tu.N_p)
        dx = self.error_state(state, ref[0])
        x0 = self._nominal
        Lambda, f, rows, lower, upper, pred, tight = self.nominal_qp(x0, A, B, K, K[0])
        lower, upper = finite_bounds(lower, upper)
        c_setup = time.thread_time()
        t_setup = time.perf_counter()
        if self._shape != rows.shape:
            self._backend = make_backend(tu.backend)
            self._backend.setup(Lambda, rows, lower, upper)
            self._shape = rows.shape
        else:
            self._backend.update_matrices(Lambda, rows)
        setup_time = time.perf_counter() - t_setup  # the solver's factorisation: solver time
        setup_cpu = time.thread_time() - c_setup
        result = self._backend.solve(f, lower, upper)
        if result.ok and tight.feasible:
            self._plan = result.z
            status, detail = Status.OPTIMAL, ""
        else:
            self._failures += 1
            self._plan = np.concatenate([self._plan[self.m :], np.zeros(self.m)])
            status, detail = Status.FALLBACK, "empty tube" if not tight.feasible else str(result.status)
        g0 = pred.P_u[0] @ x0 + pred.H_u[0] @ self._plan
        Upsilon, dU, e, clipped = self.finish(dx, g0, K[0], zeta[0])
        predicted = pred.P @ x0 + pred.H @ self._plan
        plan = self.plan(ref[1:, 0, :], predicted[:, POS], tight)
        step_time = time.perf_counter() - t0
        t_check, cpu_check = time.perf_counter(), time.thread_time()
        tube_check = self.tube.check(e)
        tube_check_s, tube_check_cpu_s = time.perf_counter() - t_check, time.thread_time() - cpu_check
        extra = {
            "nominal": x0.copy(),
            "error": dx,
            "mismatch": e,
            "g": g0,
            "Delta_Upsilon": dU,
            "zeta": zeta[0],
            "tube_containment": self.tube.containment,
            "tube_lower": tight.state_lower,
            "tube_upper": tight.state_upper,
            "nominal_predicted": predicted,
            "saturations": self._saturations,
        }
        self.advance(dx, g0, dU, A[0], B[0], K[0])
        diagnostics = Diagnostics(
            status=status,
            detail=detail,
            iterations=result.iterations,
            step_time_s=step_time,
            solve_time_s=setup_time + result.solve_time_s,
            solve_cpu_s=None if result.solve_cpu_s is None else setup_cpu + result.solve_cpu_s,
            active_constraints=result.active if result.ok else None,
            solver_failures=self._failures,
            raw_limit_violation=clipped,
            in_tube=tube_check.in_reachable_set,
            tube_check=tube_check,
            extra=extra,
        )
        return OuterCommand(
            Upsilon=Upsilon,
            diagnostics=diagnostics,
            plan=plan,
            check_time_s=tube_check_s,
            check_cpu_s=tube_check_cpu_s,
        )

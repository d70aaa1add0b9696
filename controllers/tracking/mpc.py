"""The chapter 3 MPCs: LTI-MPC (3.1, 3.3.2, Algorithm 3.1) and LTV-MPC (3.2, 3.3.3, Algorithm 3.2).

Both track the load's position and yaw from the load perspective (A.31) with the incremental,
integral-augmented model (`controllers.linear.augmented`) and the condensed QP (`controllers.linear.condensed`):

    x_bar_k = [x_k - x_tr_k, int (xi_L - xi_tr, psi_L - psi_tr), du_{k-1}]          (3.53), (3.8)
    minimise (3.12) subject to (3.30) / (3.45)
    u_k = u_tr_k + du_{k-1} + delta_u_k,   du_k = du_{k-1} + delta_u_k             (3.19)

with u_tr from the model by the left pseudo-inverse (3.58). The reference state x_tr follows (3.57):
the position and yaw from the mission, the other coordinates at their hover values.

LTI-MPC: one linearisation at our model's load-perspective hover (the printed (3.47) is not an
equilibrium of Table A.1, see README), terminal cost P = the discrete Riccati solution (the
minimum-trace solution of the LMI (3.16)-(3.17) for one LTI model) and, optionally, a terminal set.
LTV-MPC: linearised along the reference with zeta = reference state, feed-forward input and the
rope length in use; a FIFO holds the N_p step models and only the newest one is computed per step
(Remark of 3.3.4); no terminal ingredients.

Take-off and landing (chapter 3, scenario 2). While the rope is slack (rope length in use l_k < l)
the load cannot be moved and the load-perspective state of the plant says little; the controller
then sees, as the thesis's model of take-off does, a virtual load hanging plumb at the rope length
in use: the UAV state with the rope angles at their hover values, mapped to load coordinates with
l = l_k. The error integrals are held while the rope is slack (anti-windup).

The state-error rows of (3.30)/(3.45) (and the LTI-MPC's terminal set (3.29)) are soft with an
exact penalty by default (`controllers.linear.soft`, `Chapter3Tuning.soft_state_constraints`): the
hard QP is solved first and is the answer whenever it is feasible with small enough multipliers
(always while no row binds); otherwise the relaxed QP keeps the flight going (docs/decisions.md).

If the QP fails, the shifted previous plan is applied (its first increment after dropping the one
already used) and the failure is counted in the diagnostics; the flight goes on.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from controllers.base import (
    Command,
    Controller,
    Diagnostics,
    LazyExtra,
    Point,
    Prediction,
    Preparation,
    Status,
    saturation,
)
from controllers.linear.augmented import REGULATED, IncrementalLayout, incremental_model
from controllers.linear.condensed import ConstraintSpec, condensed_constraints, condensed_cost, prediction_matrices
from controllers.linear.kernels import Kernels
from controllers.linear.lti_kernels import LtiKernels
from controllers.linear.qp import QPResult, finite_bounds, make_backend
from controllers.linear.riccati import cached_riccati_terminal
from controllers.linear.sliding import SlidingCondensed
from controllers.linear.soft import ExactPenaltyBackend
from controllers.reference import load_reference_states
from controllers.tracking.tuning import Chapter3Tuning
from plant.codegen import compile_function, compile_memoised
from plant.coordinates import LOAD, UAV, Perspective
from plant.linearize import linearize
from plant.model import N_DIST, Model
from plant.perspectives import PerspectiveMap
from plant.rotations import wrap_angle
from plant.trim import feedforward_function, hover_trim
from plant.vehicle import Vehicle


def _none() -> None:
    """`Diagnostics.extra["x_bar_predicted"]` of a failed step."""
    return None


@dataclasses.dataclass
class _Prepared:
    """What one step needs that does not depend on its measurement (the preparation phase)."""

    t: float  # the step's time [s]
    l: float  # rope length the reference and feed-forward were formed with [m]
    reference: object
    q_tr: np.ndarray  # reference state at t (3.57)
    qd_tr: np.ndarray
    psi_ref: float  # [rad]
    u_tr: np.ndarray  # feed-forward inputs over the control horizon (N_c x 4) (3.58)
    solve_time_s: float = 0.0  # time in the QP solver's matrix update while preparing [s]
    solve_cpu_s: float | None = 0.0  # its thread CPU time [s] (None: not measured)
    x_tr: np.ndarray | None = None  # LTI-MPC: [q_tr, qd_tr] (3.57)
    u_flat: np.ndarray | None = None  # LTI-MPC: u_tr stacked, the feed-forward part U u_tr of the bounds


@dataclasses.dataclass(frozen=True)
class StepProblem:
    """The MPC problem of the last step, for peers and benchmarks (`tiltrotor bench versus`).

    x_bar (n,): incremental state (3.8); A, B (N_p, n, n), (N_p, n, m): the open-loop step models;
    K (N_p, m, n): the prestabilising gains (delta_u_i = K_i x_i + z_i, z_i = 0 for i >= N_c);
    Q, R, Q_terminal: weights of (3.12); terminal: (H_Omega, b) or None; u_tr (N_c, m): feed-forward;
    u_min, u_max, x_min, x_max: bounds (3.18), (3.48); du_slice: du_{k-1} in x_bar;
    the condensed QP as solved: 1/2 z^T H z + f^T z, lower <= A_rows z <= upper; z (or None) its
    solution and delta_u (m,) the first increment applied. soft: None (hard rows), else the exact
    penalty of `controllers.linear.soft`: (n_hard, scale, groups, rho_linear, rho_quadratic) of the
    condensed rows (the state rows' slack g is that of the g-th bounded coordinate, the terminal
    set's the last), and slack: sigma_g of the step.
    """

    x_bar: np.ndarray
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    Q_terminal: np.ndarray
    terminal: tuple[np.ndarray, np.ndarray] | None
    u_tr: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    du_slice: slice
    N_c: int
    H: np.ndarray
    f: np.ndarray
    A_rows: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    z: np.ndarray | None
    delta_u: np.ndarray
    soft: tuple | None = None
    slack: np.ndarray | None = None


class Chapter3Mpc(Controller):
    """What the LTI-MPC and the LTV-MPC share: error state, integrals, feed-forward, QP, fallback.

    Real-time iteration split: `prepare()` (called after the command is sent, or by `update` itself
    when nobody called it) forms everything of the next step that does not depend on its measurement:
    the reference and feed-forward over the control horizon, and for the LTV-MPC the new step model,
    the slid prediction, Hessian and constraint rows and the QP solver's update of its matrices. The
    feedback phase (`update`) then only forms the error state, applies it to the prepared products
    (free response, linear term, bounds) and solves the QP. The prediction of step k + 1 uses the
    rope length measured at step k; if the measured one differs, the reference and feed-forward are
    formed again in the feedback phase (the step models keep the rope length they entered with, as
    they always did: the newest one enters N_p - 1 steps ahead). See docs/decisions.md.
    """

    perspective = Perspective.LOAD

    def __init__(self, vehicle: Vehicle, tuning: Chapter3Tuning = Chapter3Tuning(), cache_dir: Path | None = None):
        self.vehicle = vehicle
        self.tuning = tuning
        self.period_s = tuning.period_s
        self.model = Model(vehicle, Perspective.LOAD)
        self.layout = IncrementalLayout(LOAD, REGULATED["load"])
        self.trim = hover_trim(self.model)
        gammas = self.trim.q[LOAD.qs("gamma_1", "gamma_2")]
        self.trim_uav_gamma = {"gamma_1": float(gammas[0]), "gamma_2": float(gammas[1])}
        self.Q, self.R = tuning.weights(self.trim.u, self.layout)
        self.x_min, self.x_max = tuning.state_bounds(self.layout)
        self._feedforward = compile_function(feedforward_function(self.model), cache_dir)
        self._to_load = compile_function(PerspectiveMap().uav_to_load, cache_dir)
        self._m = 4
        self._integral = np.zeros(self.layout.n_i)
        self._du_prev = np.zeros(self._m)
        self._plan = np.zeros(tuning.N_c * self._m)
        self._failures = 0
        self._psi_ref = 0.0
        self._backend = None
        self._prepared: _Prepared | None = None
        self._ff: dict[int, tuple] = {}  # step index -> (q_tr, qd_tr, u_tr) (see _prepare_reference)
        self._states = None  # (first step index, Q, Qd, Qdd) of the reference states sampled ahead
        self._ff_reference = None
        self._ff_l = None
        self._last: tuple[float, float, object] | None = None  # (t, l, reference) of the last step
        self._i_psi = LOAD.q("psi_L")
        self._regulated = np.array(self.layout.regulated_indices)  # the integrated entries of dx
        self._u_min, self._u_max = vehicle.limits.u_min, vehicle.limits.u_max  # (frozen limits)
        self._last_qp = None  # (x_bar, QP vectors (see _qp_form), u_tr, z, delta_u) of the last step

    # -------------------------------------------------------------- reference
    def _reference(self, reference, t: float, n: int, l: float):
        window = reference.window(t, self.period_s, n)
        Q, Qd, Qdd = load_reference_states(window, self.trim.q, reference.tracks, l)
        return Q, Qd, Qdd

    def _x_bar(self, x_meas: np.ndarray, q_tr: np.ndarray, qd_tr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_bar_k, dx_k): the incremental state (3.8), (3.53) and the state error."""
        dx = x_meas - np.concatenate([q_tr, qd_tr])
        dx[self._i_psi] = wrap_angle(dx[self._i_psi])
        return np.concatenate([dx, self._integral, self._du_prev]), dx

    def _virtual_load_state(self, measurement, l: float) -> np.ndarray:
        """The load-perspective state of a load hanging plumb at the rope length in use l [m]."""
        x_uav = np.array(measurement.x_uav, dtype=float)
        for name in ("gamma_1", "gamma_2"):
            x_uav[UAV.q(name)] = self.trim_uav_gamma[name]
            x_uav[UAV.qdot(name)] = 0.0
        return self._to_load(x_uav, max(l, 1e-3))[0]

    # -------------------------------------------------------------- preparation
    def reset(self, measurement, reference) -> None:
        self._integral = np.zeros(self.layout.n_i)
        self._du_prev = np.zeros(self._m)
        self._plan = np.zeros(self.tuning.N_c * self._m)
        self._failures = 0
        self._last = None
        self._prepared = None
        self._ff.clear()
        self._states = None
        self._ff_reference = None
        self._prepare(measurement, reference)
        self._prepared = self._prepare_step(float(measurement.t), float(measurement.rope_length), reference)

    def _prepare(self, measurement, reference) -> None:
        """Set up what the controller needs before its first step."""

    def _make_backend(self, n_hard: int, soft_scale: np.ndarray, groups: np.ndarray):
        """The QP back-end: rows from `n_hard` on (state errors, terminal set) soft with the exact
        penalty of `controllers.linear.soft` (the tuning's `soft_state_constraints`), else all hard;
        `groups`: the slack of each soft row (one per bounded coordinate, one for the terminal set)."""
        backend = make_backend(self.tuning.backend)
        if not self.tuning.soft_state_constraints:
            return backend
        relaxed = make_backend(self.tuning.backend)
        return ExactPenaltyBackend(backend, relaxed, n_hard, soft_scale, groups, self.tuning.soft_penalty)

    def _prepare_model(self, t: float, l: float, reference) -> tuple[float, float | None]:
        """Move the prediction model to the step at t [s]; returns the time spent in the QP solver
        [s], wall clock and thread CPU time."""
        return 0.0, 0.0

    def _prepare_step(self, t: float, l: float, reference) -> _Prepared:
        solve_time, solve_cpu = self._prepare_model(t, l, reference)
        prepared = self._prepare_reference(t, l, reference, solve_time)
        prepared.solve_cpu_s = solve_cpu
        return prepared

    reference_block = 1
    """Reference states sampled per call of the reference, ahead of need (`_prepare_reference`)."""

    def _prepare_reference(self, t: float, l: float, reference, solve_time: float = 0.0) -> _Prepared:
        """The reference state at t and the feed-forward (3.58) over the control horizon. The samples
        of the steps k..k + N_c - 1 slide too: each step forms only those it has not formed before
        (one, when the reference and the rope length l are the same as at the step before). The
        reference states (3.57) come from one window of at least `reference_block` steps, sampled
        when a step needs one past its end (a window's call costs about as much for 1 step as for 100,
        and more than that when it was not called for a while: its code leaves the caches). Right
        after the reference or the rope length changed (every step while the rope is paid out) only
        the missing steps are sampled, as before."""
        N_c, T = self.tuning.N_c, self.period_s
        k0 = round(t / T)
        block = self.reference_block
        if self._ff_reference is not reference or self._ff_l != l:
            self._ff.clear()
            self._states = None
            self._ff_reference, self._ff_l = reference, l
            block = 1
        ff = self._ff
        first_missing = next((j for j in range(N_c) if k0 + j not in ff), N_c)
        if first_missing < N_c:
            k1, k_end = k0 + first_missing, k0 + N_c  # the steps k1 .. k_end - 1 are missing
            states = self._states
            if states is None or not (states[0] <= k1 and k_end <= states[0] + len(states[1])):
                n = max(block, k_end - k1)
                states = self._states = (k1, *self._reference(reference, t + first_missing * T, n, l))
            k_s, Q, Qd, Qdd = states
            for k in range(k1, k_end):
                i = k - k_s
                ff[k] = (Q[i], Qd[i], self._feedforward(Q[i], Qd[i], Qdd[i], l)[0])
        for key in [key for key in ff if key < k0]:
            del ff[key]
        q0, qd0, _ = ff[k0]
        u_tr = np.array([ff[k0 + j][2] for j in range(N_c)])
        return _Prepared(t, l, reference, q0, qd0, float(q0[self._i_psi]), u_tr, solve_time)

    def prepare(self) -> Preparation | None:
        """The next step's preparation (see the class docstring); None before the first step."""
        if self._last is None or (self._prepared is not None and self._prepared.t > self._last[0] + 1e-9):
            return None
        t0 = time.perf_counter()
        t_last, l, reference = self._last
        self._prepared = self._prepare_step(t_last + self.period_s, l, reference)
        return Preparation(time.perf_counter() - t0, self._prepared.solve_time_s, self._prepared.solve_cpu_s)

    # -------------------------------------------------------------- feedback
    def _solve(self, x_bar: np.ndarray, prepared: _Prepared):
        """(QPResult, free response x_bar part P x_bar (N_p n,) or None, P_u x_bar (N_p m,) or None)."""
        raise NotImplementedError

    def _feedback(self, x_meas: np.ndarray, prepared: _Prepared):
        """(x_bar, dx, QPResult, P x_bar or None, P_u x_bar) of the feedback phase: the incremental
        state (3.8) and the QP's solve (`_solve`, which leaves its vectors in `_qp_vectors`, read by
        `_qp_form`)."""
        x_bar, dx = self._x_bar(x_meas, prepared.q_tr, prepared.qd_tr)
        return x_bar, dx, *self._solve(x_bar, prepared)

    def _advance(self, Pux: np.ndarray, prepared: _Prepared, dx: np.ndarray, hold: bool):
        """(delta_u, du_k, u_k, integral_k) from the plan: delta_u = K x_bar + z_0 (3.19), du_k =
        du_{k-1} + delta_u, u_k = u_tr_k + du_k, the integral advanced unless hold (slack rope)."""
        delta_u = Pux[: self._m] + self._responses()[1][0] @ self._plan  # K x_bar + z_0, (3.19)
        du = self._du_prev + delta_u
        u = prepared.u_tr[0] + du
        integral = self._integral if hold else self._integral + self.period_s * dx[self._regulated]
        return delta_u, du, u, integral

    def _predicted(self, x_bar: np.ndarray, z: np.ndarray, Px: np.ndarray | None):
        """A zero-argument function giving the predicted x_bar_{k+1..k+N_p} (deviations from the
        reference), N_p x n_bar: P x_bar + H z (3.38), computed when first called, once (two products
        of the whole horizon, 2800 x 28 and 2800 x 40 for N_p = 100, that only the tests and the
        telemetry's prediction read). Px: P x_bar (N_p n,) if the step formed it (the LTV-MPC's free
        response), else formed then from the constant P (the LTI-MPC). The function holds this step's
        H: the LTV-MPC's window does not overwrite a held H (`SlidingCondensed.slide`)."""
        H = self._responses()[0]
        done: list[np.ndarray] = []

        def predicted() -> np.ndarray:
            if not done:
                free = self._P_flat @ x_bar if Px is None else Px
                N_p, n, k = H.shape
                done.append((free + H.reshape(-1, k) @ z).reshape(N_p, n))
            return done[0]

        return predicted

    def _responses(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, H_u) of the prediction (3.38): the responses of the states and increments to z."""
        return self.prediction.H, self.prediction.H_u

    def _load_prediction(self, t: float, reference, predicted, l: float) -> Prediction:
        """The predicted load positions in the world frame: the load reference xi_tr_{k+i} (3.57) (a
        reference of B lowered by the rope length in use l [m], as `load_reference_states` does) plus
        the predicted position deviations of x_bar_{k+i} (3.53), i = 1..N_p (`predicted()`, see
        `_predicted`). Computed when read (a reference window of N_p = 100 points costs about a fifth
        of an LTI-MPC step)."""
        dt = self.period_s
        lowered = reference.tracks == "uav"

        def points() -> np.ndarray:  # `predicted()` is this step's own array, never changed afterwards
            states = predicted()
            xi_tr = np.array(reference.window(t + dt, dt, len(states)).p_d, dtype=float)[:, 0, :]
            if lowered:
                xi_tr[:, 2] -= l
            return xi_tr + states[:, LOAD.qs("x_L", "y_L", "z_L")]

        return Prediction(points, Point.LOAD, dt)

    def update(self, t: float, measurement, reference) -> Command:
        t0 = time.perf_counter()
        l = float(measurement.rope_length)
        prepared = self._prepared
        inline_solve, inline_cpu = 0.0, 0.0
        if prepared is None or abs(prepared.t - t) > 1e-9 or prepared.reference is not reference:
            prepared = self._prepare_step(t, l, reference)  # nobody prepared this step: do it now
            inline_solve, inline_cpu = prepared.solve_time_s, prepared.solve_cpu_s
        elif abs(prepared.l - l) > 1e-12:
            prepared = self._prepare_reference(t, l, reference)  # the rope length moved since
        self._prepared = None
        self._last = (t, l, reference)
        slack = l < self.vehicle.l - 1e-6
        x_meas = self._virtual_load_state(measurement, l) if slack else np.asarray(measurement.x_load, dtype=float)
        self._psi_ref = prepared.psi_ref
        x_bar, dx, result, Px, Pux = self._feedback(x_meas, prepared)
        if result.ok:
            self._plan = result.z
            status, detail = Status.OPTIMAL, ""
        else:
            self._failures += 1
            self._plan = np.concatenate([self._plan[self._m :], np.zeros(self._m)])
            status, detail = Status.FALLBACK, str(result.status)
        delta_u, self._du_prev, u, self._integral = self._advance(Pux, prepared, dx, slack)
        self._last_qp = (x_bar, self._qp_vectors, prepared.u_tr, result.z, delta_u)
        predicted = self._predicted(x_bar, result.z, Px) if result.ok else None
        prediction = None if predicted is None else self._load_prediction(t, reference, predicted, l)
        diagnostics = Diagnostics(
            status=status,
            detail=detail,
            iterations=result.iterations,
            step_time_s=time.perf_counter() - t0,
            solve_time_s=result.solve_time_s + inline_solve,
            solve_cpu_s=None if result.solve_cpu_s is None or inline_cpu is None else result.solve_cpu_s + inline_cpu,
            active_constraints=result.active if result.ok else None,
            solver_failures=self._failures,
            prediction=prediction,
            saturated=saturation(u, self._u_min, self._u_max),
            extra=LazyExtra(
                {
                    "slack": result.slack,
                    "qp_time_s": result.solve_time_s,
                    "prepared_inline": inline_solve > 0 or prepared.t != t,
                },
                lazy={"x_bar_predicted": predicted or _none},
            ),
        )
        return Command(u=u, diagnostics=diagnostics)

    def step_problem(self) -> StepProblem:
        """The problem of the last `update` (call it before `prepare`, which moves the LTV window)."""
        if self._last_qp is None:
            raise RuntimeError("step_problem() needs a step: call update() first")
        x_bar, vectors, u_tr, z, delta_u = self._last_qp
        f, lower, upper = self._qp_form(x_bar, vectors)
        A, B, K, Q_T, terminal, H, A_rows = self._horizon()
        return StepProblem(
            x_bar=x_bar.copy(),
            A=A,
            B=B,
            K=K,
            Q=self.Q,
            R=self.R,
            Q_terminal=Q_T,
            terminal=terminal,
            u_tr=np.array(u_tr),
            u_min=np.asarray(self.vehicle.limits.u_min, dtype=float),
            u_max=np.asarray(self.vehicle.limits.u_max, dtype=float),
            x_min=self.x_min,
            x_max=self.x_max,
            du_slice=self.layout.du_slice,
            N_c=self.tuning.N_c,
            H=np.array(H),
            f=np.array(f),
            A_rows=np.array(A_rows),
            lower=np.array(lower),
            upper=np.array(upper),
            z=None if z is None else np.array(z),
            delta_u=np.array(delta_u),
            soft=self._soft_layout(),
            slack=None if getattr(self._backend, "last_slacks", None) is None else self._backend.last_slacks.copy(),
        )

    def _qp_form(self, x_bar: np.ndarray, vectors) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, lower, upper) of the condensed QP in z (3.12), (3.30) from the step's `_qp_vectors`
        (here they are those vectors)."""
        return vectors

    def _soft_layout(self) -> tuple | None:
        b = self._backend
        if not isinstance(b, ExactPenaltyBackend):
            return None
        return (b.n_hard, b.scale.copy(), b.groups.copy(), b.rho_linear, b.rho_quadratic)

    def _horizon(self):
        """(A, B, K, Q_terminal, terminal, H, A_rows) of the current horizon (copies)."""
        raise NotImplementedError


class LtiMpc(Chapter3Mpc):
    """LTI-MPC: one hover linearisation, Riccati terminal cost, optional terminal set (H_Omega, b).

    Its feedback phase around the QP solve is two compiled calls (`controllers.linear.lti_kernels`):
    x_bar, the shift z_u, the bounds and P_u0 x_bar before it (with numpy's G_u x_bar), the command,
    du and the integral after it; the commands agree with the numpy expressions to round-off
    (docs/decisions.md).

    The QP is solved in the deviation z' = z - z_u from its unconstrained minimiser
    z_u = -Lambda^{-1} F x_bar = L x_bar (3.12): 1/2 z'^T Lambda z' (no linear term) subject to
    lower - A z_u <= A z' <= upper - A z_u. The same problem (the same active rows and multipliers,
    z = z' + z_u); its bounds are lower0 - U u_tr - G_u x_bar with the constant G_u = G + A L, one
    product of the size of G x_bar as before, and the solver then updates only its bounds each step
    (`controllers.linear.qp`, linear=False) instead of re-forming every row's offset from a new linear
    term (for N_p = 100: 2923 x 40 per step, most of DAQP's time).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        tuning: Chapter3Tuning = Chapter3Tuning(),
        terminal_set="auto",
        name: str = "lti-mpc",
        cache_dir: Path | None = None,
    ):
        super().__init__(vehicle, tuning, cache_dir)
        self.name = name
        lin = linearize(self.model, self.trim.x, self.trim.u)
        self.A_bar, self.B_bar = incremental_model(lin.A, lin.B, tuning.period_s, self.layout)
        self.P_terminal, self.K = cached_riccati_terminal(self.A_bar, self.B_bar, self.Q, self.R, cache_dir)
        if isinstance(terminal_set, str):  # "auto": the MPI set of the terminal law, if the tuning asks for it
            terminal_set = self._terminal_set(cache_dir) if tuning.terminal_set else None
        self.terminal_set = terminal_set
        N_p = tuning.N_p
        A_seq = np.broadcast_to(self.A_bar, (N_p, *self.A_bar.shape))
        B_seq = np.broadcast_to(self.B_bar, (N_p, *self.B_bar.shape))
        self.prediction = prediction_matrices(A_seq, B_seq, tuning.N_c, self.K if tuning.prestabilize else None)
        self.Lambda, self.F = condensed_cost(self.prediction, self.Q, self.R, self.P_terminal)
        spec = ConstraintSpec(
            u_min=vehicle.limits.u_min,
            u_max=vehicle.limits.u_max,
            x_min=self.x_min,
            x_max=self.x_max,
            du_index=self.layout.du_slice,
            terminal=terminal_set,
        )
        self.constraints = condensed_constraints(self.prediction, spec)
        n = self.layout.n_bar
        self._P_flat = np.ascontiguousarray(self.prediction.P.reshape(-1, n))
        self._n_input_rows = tuning.N_c * self._m
        # the QP in z' = z - L x_bar (see the class docstring): L = -Lambda^{-1} F, G_u = G + A L
        import scipy.linalg  # here: the LTV-MPC's flight needs no scipy.linalg (0.2 s import)

        self._L = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(self.Lambda), self.F)
        G_u = self.constraints.G + self.constraints.A @ self._L
        # the feedback phase around the QP solve in two compiled calls (x_bar, z_u, bounds; the command)
        self._kernels = LtiKernels(
            self._L,
            G_u,
            self.prediction.P_u[0],
            self.prediction.H_u[0],
            self.constraints.lower0,
            self.constraints.upper0,
            LOAD.n_x,
            self._i_psi,
            self._regulated,
            self._n_input_rows,
            cache_dir,
        )
        self._bounded = np.flatnonzero(np.isfinite(self.x_min) | np.isfinite(self.x_max))

    def terminal_constraint_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(x_min, x_max) of X for the terminal set: (3.48) and the actuator limits on du (3.18)."""
        x_min, x_max = self.x_min.copy(), self.x_max.copy()
        du = self.layout.du_slice
        x_min[du] = self.vehicle.limits.u_min - self.trim.u
        x_max[du] = self.vehicle.limits.u_max - self.trim.u
        return x_min, x_max

    def _terminal_set(self, cache_dir):
        from controllers.linear.terminal_set import terminal_constraint_set

        x_min, x_max = self.terminal_constraint_box()
        return terminal_constraint_set(
            self.A_bar + self.B_bar @ self.K,
            x_min,
            x_max,
            self.K,
            np.asarray(self.tuning.delta_u_max),
            max_iter=400,
            cache_dir=cache_dir,
        )

    def _horizon(self):
        N_p, (n, m) = self.tuning.N_p, self.B_bar.shape
        K = self.K if self.tuning.prestabilize else np.zeros((m, n))
        return (
            np.repeat(self.A_bar[None], N_p, axis=0),
            np.repeat(self.B_bar[None], N_p, axis=0),
            np.repeat(K[None], N_p, axis=0),
            self.P_terminal,
            self.terminal_set,
            self.Lambda,
            self.constraints.A,
        )

    def _prepare(self, measurement, reference) -> None:
        c = self.constraints
        n_b, N_p = len(self._bounded), self.tuning.N_p
        scale = [np.tile(self.x_max[self._bounded], N_p)]
        groups = [np.tile(np.arange(n_b), N_p)]
        if self.terminal_set is not None:
            b = self.terminal_set[1]
            scale.append(np.maximum(np.abs(b), 1e-6))  # H_Omega x <= b (1 + sigma)
            groups.append(np.full(len(b), n_b))
        self._backend = self._make_backend(self._n_input_rows, np.concatenate(scale), np.concatenate(groups))
        self._backend.setup(self.Lambda, c.A, *finite_bounds(c.lower0, c.upper0), linear=False)

    reference_block = 256  # one window of the reference per 256 steps (3 s), not one per step

    def _prepare_reference(self, t, l, reference, solve_time=0.0):
        prepared = super()._prepare_reference(t, l, reference, solve_time)
        # what the compiled feedback takes: the reference state (3.57) and U u_tr (3.58), stacked
        prepared.x_tr = np.concatenate([prepared.q_tr, prepared.qd_tr])
        prepared.u_flat = np.ravel(prepared.u_tr)
        return prepared

    def _feedback(self, x_meas, prepared):
        """x_bar (3.8), z_u = L x_bar, the bounds of z' (lower0 - U u_tr - G_u x_bar, (3.30)) and
        P_u0 x_bar in one compiled call (`LtiKernels.feedback`), then the QP in z' (see the class
        docstring); the result's z is z' + z_u. P x_bar is formed when the prediction is read."""
        x = np.ascontiguousarray(x_meas, dtype=float)
        x_bar, dx, z_u, lower, upper, pux = self._kernels.feedback(
            x, prepared.x_tr, self._integral, self._du_prev, prepared.u_flat
        )
        self._qp_vectors = prepared.u_flat
        result = self._backend.solve(None, lower, upper)
        if result.z is not None:
            r = result
            result = QPResult(r.z + z_u, r.status, r.iterations, r.solve_time_s, r.active, r.slack, r.solve_cpu_s)
        return x_bar, dx, result, None, pux

    def _qp_form(self, x_bar, u_flat):
        """(f, lower, upper) of the QP in z (3.12), (3.30): F x_bar and
        finite_bounds(lower0 - U u_tr - G x_bar, upper0 - U u_tr - G x_bar) (for `step_problem`)."""
        c, n_u = self.constraints, self._n_input_rows
        lower, upper = c.lower0.copy(), c.upper0.copy()
        lower[:n_u] -= u_flat
        upper[:n_u] -= u_flat
        shift = c.G @ x_bar
        return self.F @ x_bar, *finite_bounds(lower - shift, upper - shift)

    def _advance(self, Pux, prepared, dx, hold):
        """`Chapter3Mpc._advance` in one compiled call (`LtiKernels.command`, after `_feedback`)."""
        return self._kernels.command(self._plan, self.period_s, hold)


class LtvMpc(Chapter3Mpc):
    """LTV-MPC: linearised along the reference each step with a FIFO of step models.

    The prediction of the window is updated, not rebuilt, when the FIFO slides
    (`controllers.linear.sliding`). The prestabilising gain of each step model is fixed when the
    model enters: the gain for the rope length in use and the model's own reference yaw
    (`_gain`), so that the closed-loop step models A_i + B_i K_i never change inside the window.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        tuning: Chapter3Tuning = Chapter3Tuning(),
        name: str = "ltv-mpc",
        cache_dir: Path | None = None,
    ):
        super().__init__(vehicle, tuning, cache_dir)
        self.name = name
        # the Jacobian's library is found by a memo of the vehicle and the sources (plant.codegen):
        # its symbolic build and code generation (0.4 s) run only when they change
        self._jacobian = compile_memoised(
            "ltv_load_jacobian", vehicle.fingerprint(), self._jacobian_function, [Path(__file__)], cache_dir
        )
        self.spec = ConstraintSpec(
            u_min=vehicle.limits.u_min,
            u_max=vehicle.limits.u_max,
            x_min=self.x_min,
            x_max=self.x_max,
            du_index=self.layout.du_slice,
        )
        # prestabilising gains scheduled on the rope length in use (a gain designed for l = 1 m does
        # not stabilise the model of a 0.1 m rope): LQR at hover for l on a grid, nearest one used
        self._l_grid = np.linspace(0.05, vehicle.l, 20)
        self._K_grid = []
        for l in self._l_grid:
            A_bar, B_bar = self.step_model(self.trim.q, np.zeros(LOAD.n_q), np.zeros(LOAD.n_q), float(l))
            self._K_grid.append(cached_riccati_terminal(A_bar, B_bar, self.Q, self.R, cache_dir)[1])
        self.K = self._K_grid[-1] if tuning.prestabilize else None
        self._gain_key, self._gain_value = None, None
        self._window = SlidingCondensed(
            tuning.N_p, tuning.N_c, self.Q, self.R, self.Q, self.spec, kernels=Kernels(cache_dir)
        )
        self._fifo_t = 0.0  # time of the newest model in the window [s]

    def _jacobian_function(self):
        """[d phi / d x, d phi / d u] of the load-coordinate model, a CasADi function of (x, u, d, l) (the step models' linearisation)."""
        import casadi as ca

        m = self.model
        AB = ca.horzcat(ca.jacobian(m.phi_expr, m.x), ca.jacobian(m.phi_expr, m.u))
        return ca.Function("ltv_load_jacobian", [m.x, m.u, m.d, m.l], [ca.cse(AB)])

    @property
    def prediction(self):
        """The window's prediction (forms P and P_u: for tests and peers, not the controller's path)."""
        return self._window.prediction

    def _responses(self):
        return self._window.H, self._window.H_u

    def step_model(self, q_tr, qd_tr, qdd_tr, l: float):
        """(A_bar, B_bar) at the reference point zeta = (x_tr, u_tr, l)."""
        u_tr = self._feedforward(q_tr, qd_tr, qdd_tr, l)[0]
        AB = self._jacobian(np.concatenate([q_tr, qd_tr]), u_tr, np.zeros(N_DIST), l)[0]
        n = LOAD.n_x
        return incremental_model(AB[:, :n], AB[:, n:], self.tuning.period_s, self.layout, fast=True)

    def _closed_step_model(self, q_tr, qd_tr, qdd_tr, l: float):
        """(A_bar + B_bar K, B_bar, K) of one step model, K for its rope length and reference yaw."""
        A_bar, B_bar = self.step_model(q_tr, qd_tr, qdd_tr, l)
        K = self._gain(l, float(q_tr[self._i_psi]))
        if K is None:
            K = np.zeros((self._m, self.layout.n_bar))
        return A_bar + B_bar @ K, B_bar, K

    def _horizon(self):
        w = self._window
        A = w.A_K - np.matmul(w.B, w.K)
        return A, w.B.copy(), w.K.copy(), self.Q, None, w.Lambda, w.A_rows

    def _prepare(self, measurement, reference) -> None:
        l = float(measurement.rope_length)
        t0 = float(measurement.t)
        N_p = self.tuning.N_p
        Q, Qd, Qdd = self._reference(reference, t0, N_p, l)
        models = [self._closed_step_model(q, qd, qdd, l) for q, qd, qdd in zip(Q, Qd, Qdd, strict=False)]
        self._window.rebuild(*(np.array(x) for x in zip(*models, strict=True)))
        self._fifo_t = t0 + (N_p - 1) * self.period_s
        w = self._window
        n_b = len(w.bounded)
        self._backend = self._make_backend(
            w.n_input_rows, np.tile(self.x_max[w.bounded], N_p), np.tile(np.arange(n_b), N_p)
        )
        self._backend.setup(w.Lambda, w.A_rows, *finite_bounds(w.lower0, w.upper0))

    def _prepare_model(self, t: float, l: float, reference) -> float:
        """Slide the window to start at t: one new step model per elapsed period; then the QP's matrices."""
        target = t + (self.tuning.N_p - 1) * self.period_s
        steps = int(round((target - self._fifo_t) / self.period_s))
        if steps <= 0:
            return 0.0, 0.0
        N_p = self.tuning.N_p
        if steps >= N_p:  # a jump longer than the horizon: build the window anew
            Q, Qd, Qdd = self._reference(reference, t, N_p, l)
            models = [self._closed_step_model(q, qd, qdd, l) for q, qd, qdd in zip(Q, Qd, Qdd, strict=False)]
            self._window.rebuild(*(np.array(x) for x in zip(*models, strict=True)))
        else:
            Q, Qd, Qdd = self._reference(reference, self._fifo_t + self.period_s, steps, l)
            for q, qd, qdd in zip(Q, Qd, Qdd, strict=False):
                self._window.slide(*self._closed_step_model(q, qd, qdd, l))
        self._fifo_t = target
        t0, c0 = time.perf_counter(), time.thread_time()
        self._backend.update_matrices(H=self._window.Lambda, A=self._window.A_rows)
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
        # the time inside the solver proper (the soft rows' augmentation is ours, not the solver's)
        b = self._backend
        return getattr(b, "update_solver_time_s", wall), getattr(b, "update_solver_cpu_s", cpu)

    def _gain(self, l: float, psi: float):
        """The prestabilising gain for the rope length in use l [m] and yaw psi [rad] (None: open loop).

        The model is yaw-equivariant (a rotation about z changes only the horizontal components and psi),
        so the gain designed at psi = 0 is rotated: K(psi) = K_0 S(psi), with S rotating the horizontal
        position, velocity and integral pairs into the reference heading.
        """
        if not self.tuning.prestabilize:
            return None
        index = int(np.argmin(np.abs(self._l_grid - l)))
        if self._gain_key != (index, psi):  # a constant yaw and rope length: the same gain every step
            self._gain_key = (index, psi)
            self._gain_value = self._K_grid[index] @ self._heading_rotation(psi)
        return self._gain_value

    def _heading_rotation(self, psi: float) -> np.ndarray:
        c, s = np.cos(psi), np.sin(psi)
        R_T = np.array([[c, s], [-s, c]])  # world (x, y) -> heading frame
        S = np.eye(self.layout.n_bar)
        n_i0 = self.layout.integral_slice.start
        for i, j in ((LOAD.q("x_L"), LOAD.q("y_L")), (LOAD.qdot("x_L"), LOAD.qdot("y_L")), (n_i0, n_i0 + 1)):
            S[np.ix_([i, j], [i, j])] = R_T
        return S

    def _solve(self, x_bar, prepared):
        w = self._window
        Px, Pux = w.free_response(x_bar)
        # finite_bounds(lower0 - shift, upper0 - shift), shift = G x_bar (+ U u_tr on the input rows)
        bounds = w.kernels.shifted_bounds(w.lower0, w.upper0, Px, w.row_index, np.ravel(prepared.u_tr))
        self._qp_vectors = (w.linear_term(Px, Pux), *bounds)
        result = self._backend.solve(*self._qp_vectors)
        return result, Px, Pux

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

If the QP fails, the shifted previous plan is applied (its first increment after dropping the one
already used) and the failure is counted in the diagnostics; the flight goes on.
"""

from __future__ import annotations

import collections
import time
from pathlib import Path

import numpy as np

from controllers.base import Command, Controller, Diagnostics, Point, Prediction, Status, saturation
from controllers.linear.augmented import REGULATED, IncrementalLayout, incremental_model
from controllers.linear.condensed import ConstraintSpec, condensed_constraints, condensed_cost, prediction_matrices
from controllers.linear.qp import finite_bounds, make_backend
from controllers.linear.riccati import cached_riccati_terminal
from controllers.reference import load_reference_states
from controllers.tracking.tuning import Chapter3Tuning
from plant.codegen import compile_function
from plant.coordinates import LOAD, UAV, Perspective
from plant.linearize import linearize
from plant.model import N_DIST, Model
from plant.perspectives import PerspectiveMap
from plant.rotations import wrap_angle
from plant.trim import feedforward_function, hover_trim
from plant.vehicle import Vehicle


class Chapter3Mpc(Controller):
    """What the LTI-MPC and the LTV-MPC share: error state, integrals, feed-forward, QP, fallback."""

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

    # -------------------------------------------------------------- reference
    def _reference(self, reference, t: float, n: int, l: float):
        window = reference.window(t, self.period_s, n)
        Q, Qd, Qdd = load_reference_states(window, self.trim.q, reference.tracks, l)
        return Q, Qd, Qdd

    def _u_tr(self, Q, Qd, Qdd, l: float) -> np.ndarray:
        return np.array([self._feedforward(q, qd, qdd, l)[0] for q, qd, qdd in zip(Q, Qd, Qdd, strict=False)])

    def _x_bar(self, x_meas: np.ndarray, q_tr: np.ndarray, qd_tr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_bar_k, dx_k): the incremental state (3.8), (3.53) and the state error."""
        dx = x_meas - np.concatenate([q_tr, qd_tr])
        i_psi = LOAD.q("psi_L")
        dx[i_psi] = wrap_angle(dx[i_psi])
        return np.concatenate([dx, self._integral, self._du_prev]), dx

    def _virtual_load_state(self, measurement, l: float) -> np.ndarray:
        """The load-perspective state of a load hanging plumb at the rope length in use l [m]."""
        x_uav = np.array(measurement.x_uav, dtype=float)
        for name in ("gamma_1", "gamma_2"):
            x_uav[UAV.q(name)] = self.trim_uav_gamma[name]
            x_uav[UAV.qdot(name)] = 0.0
        return self._to_load(x_uav, max(l, 1e-3))[0]

    # -------------------------------------------------------------- the loop
    def reset(self, measurement, reference) -> None:
        self._integral = np.zeros(self.layout.n_i)
        self._du_prev = np.zeros(self._m)
        self._plan = np.zeros(self.tuning.N_c * self._m)
        self._failures = 0
        self._prepare(measurement, reference)

    def _prepare(self, measurement, reference) -> None:
        """Set up what the controller needs before its first step."""

    def _solve(self, t: float, x_bar: np.ndarray, u_tr: np.ndarray, measurement, reference):
        """(QPResult, predicted x_bar deviations (N_p x n_bar) or None)."""
        raise NotImplementedError

    def _first_increment(self, x_bar: np.ndarray) -> np.ndarray:
        """delta_u_k = P_u[0] x_bar + H_u[0] z (K x_bar + z_0 in the closed-loop parametrisation)."""
        return self.prediction.P_u[0] @ x_bar + self.prediction.H_u[0] @ self._plan

    def _predicted(self, x_bar: np.ndarray, result) -> np.ndarray | None:
        """Predicted x_bar_{k+1..k+N_p} (deviations from the reference), N_p x n_bar."""
        if not result.ok:
            return None
        return self.prediction.P @ x_bar + self.prediction.H @ result.z

    def _load_prediction(self, t: float, reference, predicted: np.ndarray, l: float) -> Prediction:
        """The predicted load positions in the world frame: the load reference xi_tr_{k+i} (3.57) (a
        reference of B lowered by the rope length in use l [m], as `load_reference_states` does) plus
        the predicted position deviations of x_bar_{k+i} (3.53), i = 1..N_p. Computed when read
        (a reference window of N_p = 100 points costs about a fifth of an LTI-MPC step)."""
        dt = self.period_s
        lowered = reference.tracks == "uav"

        def points() -> np.ndarray:  # `predicted` is this step's own array, never changed afterwards
            xi_tr = np.array(reference.window(t + dt, dt, len(predicted)).p_d, dtype=float)[:, 0, :]
            if lowered:
                xi_tr[:, 2] -= l
            return xi_tr + predicted[:, LOAD.qs("x_L", "y_L", "z_L")]

        return Prediction(points, Point.LOAD, dt)

    def update(self, t: float, measurement, reference) -> Command:
        t0 = time.perf_counter()
        l = float(measurement.rope_length)
        N_c = self.tuning.N_c
        Q, Qd, Qdd = self._reference(reference, t, N_c, l)
        u_tr = self._u_tr(Q, Qd, Qdd, l)
        slack = l < self.vehicle.l - 1e-6
        x_meas = self._virtual_load_state(measurement, l) if slack else np.asarray(measurement.x_load, dtype=float)
        self._psi_ref = float(Q[0, LOAD.q("psi_L")])
        x_bar, dx = self._x_bar(x_meas, Q[0], Qd[0])
        result, predicted = self._solve(t, x_bar, u_tr, measurement, reference)
        if result.ok:
            self._plan = result.z
            status, detail = Status.OPTIMAL, ""
        else:
            self._failures += 1
            self._plan = np.concatenate([self._plan[self._m :], np.zeros(self._m)])
            status, detail = Status.FALLBACK, str(result.status)
        delta_u = self._first_increment(x_bar)
        self._du_prev = self._du_prev + delta_u
        u = u_tr[0] + self._du_prev
        if not slack:
            self._integral = self._integral + self.period_s * dx[self.layout.regulated_indices]
        limits = self.vehicle.limits
        prediction = None if predicted is None else self._load_prediction(t, reference, predicted, l)
        diagnostics = Diagnostics(
            status=status,
            detail=detail,
            iterations=result.iterations,
            step_time_s=time.perf_counter() - t0,
            solve_time_s=result.solve_time_s,
            solver_failures=self._failures,
            prediction=prediction,
            saturated=saturation(u, limits.u_min, limits.u_max),
            extra={"x_bar_predicted": predicted},
        )
        return Command(u=u, diagnostics=diagnostics)


class LtiMpc(Chapter3Mpc):
    """LTI-MPC: one hover linearisation, Riccati terminal cost, optional terminal set (H_Omega, b)."""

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

    def _prepare(self, measurement, reference) -> None:
        self._backend = make_backend(self.tuning.backend)
        c = self.constraints
        self._backend.setup(self.Lambda, c.A, *finite_bounds(c.lower0, c.upper0))

    def _solve(self, t, x_bar, u_tr, measurement, reference):
        lower, upper = self.constraints.bounds(x_bar, u_tr)
        result = self._backend.solve(self.F @ x_bar, *finite_bounds(lower, upper))
        return result, self._predicted(x_bar, result)


class LtvMpc(Chapter3Mpc):
    """LTV-MPC: linearised along the reference each step with a FIFO of step models."""

    def __init__(
        self,
        vehicle: Vehicle,
        tuning: Chapter3Tuning = Chapter3Tuning(),
        name: str = "ltv-mpc",
        cache_dir: Path | None = None,
    ):
        super().__init__(vehicle, tuning, cache_dir)
        self.name = name
        import casadi as ca

        AB = ca.horzcat(ca.jacobian(self.model.phi_expr, self.model.x), ca.jacobian(self.model.phi_expr, self.model.u))
        self._jacobian = compile_function(
            ca.Function("ltv_load_jacobian", [self.model.x, self.model.u, self.model.d, self.model.l], [ca.cse(AB)]),
            cache_dir,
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
        self._fifo: collections.deque = collections.deque(maxlen=tuning.N_p)
        self._fifo_t = 0.0  # time of the newest model in the FIFO [s]

    def step_model(self, q_tr, qd_tr, qdd_tr, l: float):
        """(A_bar, B_bar) at the reference point zeta = (x_tr, u_tr, l)."""
        u_tr = self._feedforward(q_tr, qd_tr, qdd_tr, l)[0]
        AB = self._jacobian(np.concatenate([q_tr, qd_tr]), u_tr, np.zeros(N_DIST), l)[0]
        n = LOAD.n_x
        return incremental_model(AB[:, :n], AB[:, n:], self.tuning.period_s, self.layout)

    def _prepare(self, measurement, reference) -> None:
        l = float(measurement.rope_length)
        t0 = measurement.t
        N_p = self.tuning.N_p
        Q, Qd, Qdd = self._reference(reference, t0, N_p, l)
        self._fifo.clear()
        for q, qd, qdd in zip(Q, Qd, Qdd, strict=False):
            self._fifo.append(self.step_model(q, qd, qdd, l))
        self._fifo_t = t0 + (N_p - 1) * self.period_s
        self._backend = make_backend(self.tuning.backend)
        self._build(first=True, l=l, psi=float(Q[0, LOAD.q("psi_L")]))

    def _advance_fifo(self, t: float, reference, l: float) -> None:
        """Slide the horizon to start at t: one new step model per elapsed period."""
        target = t + (self.tuning.N_p - 1) * self.period_s
        while self._fifo_t < target - 1e-9:
            self._fifo_t += self.period_s
            Q, Qd, Qdd = self._reference(reference, self._fifo_t, 1, l)
            self._fifo.append(self.step_model(Q[0], Qd[0], Qdd[0], l))

    def _gain(self, l: float, psi: float):
        """The prestabilising gain for the rope length in use l [m] and yaw psi [rad] (None: open loop).

        The model is yaw-equivariant (a rotation about z changes only the horizontal components and psi),
        so the gain designed at psi = 0 is rotated: K(psi) = K_0 S(psi), with S rotating the horizontal
        position, velocity and integral pairs into the reference heading.
        """
        if not self.tuning.prestabilize:
            return None
        K0 = self._K_grid[int(np.argmin(np.abs(self._l_grid - l)))]
        return K0 @ self._heading_rotation(psi)

    def _heading_rotation(self, psi: float) -> np.ndarray:
        c, s = np.cos(psi), np.sin(psi)
        R_T = np.array([[c, s], [-s, c]])  # world (x, y) -> heading frame
        S = np.eye(self.layout.n_bar)
        n_i0 = self.layout.integral_slice.start
        for i, j in ((LOAD.q("x_L"), LOAD.q("y_L")), (LOAD.qdot("x_L"), LOAD.qdot("y_L")), (n_i0, n_i0 + 1)):
            S[np.ix_([i, j], [i, j])] = R_T
        return S

    def _build(self, first: bool = False, l: float | None = None, psi: float = 0.0) -> None:
        self.K = self._gain(self.vehicle.l if l is None else l, psi)
        A_seq = np.array([a for a, _ in self._fifo])
        B_seq = np.array([b for _, b in self._fifo])
        self.prediction = prediction_matrices(A_seq, B_seq, self.tuning.N_c, self.K)
        Lambda, self.F = condensed_cost(self.prediction, self.Q, self.R, self.Q)
        self.constraints = condensed_constraints(self.prediction, self.spec)
        c = self.constraints
        if first:
            self._backend.setup(Lambda, c.A, *finite_bounds(c.lower0, c.upper0))
        else:
            self._backend.update_matrices(H=Lambda, A=c.A)

    def _solve(self, t, x_bar, u_tr, measurement, reference):
        self._advance_fifo(t, reference, float(measurement.rope_length))
        self._build(l=float(measurement.rope_length), psi=self._psi_ref)
        lower, upper = self.constraints.bounds(x_bar, u_tr)
        result = self._backend.solve(self.F @ x_bar, *finite_bounds(lower, upper))
        return result, self._predicted(x_bar, result)

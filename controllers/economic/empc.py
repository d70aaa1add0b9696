"""The whole-body economic MPC (EMPC) of sections 4.1 and 4.4.4, Algorithm 4.1.

Model. The UAV-perspective model (A.30) is linearised at the hover point (4.86) (our model's trim,
`plant.trim.hover_trim`), augmented with the integrals of the x, y, z and psi errors to 24 states
(4.89)-(4.90) and sampled with zero-order hold at T_s = 12 ms (4.91). The error is taken from the
collision-free trajectory xi^goal (4.106): Delta x_tilde = [x - x^goal, int (xi - xi^goal), int (psi - psi^tr)],
x^goal being x^tr (4.92) with its positions moved to xi^goal. The input is Delta u = u - u^tr, u^tr the
feed-forward (4.93).

Decision variables and the goal. We write xi^goal_{k+i} = xi^tr_{k+i} + eta_i: eta_i is the goal's
offset from the path. Then x - x^goal = (x - x^tr) - E eta (E puts eta into the position slots), and
the integral rows see -T_s eta_i, so the prediction (4.107) is exact for any goal sequence:
    Delta x_hat_{i+1} = A_d Delta x_hat_i + B_d Delta u_i + B_eta eta_i,  Delta x_hat = [x - x^tr, integrals]
    Delta x_tilde_i = Delta x_hat_i - E eta_i.
As (4.13)-(4.14) say, eta_0 is not free: it is the goal stored from the previous step (Algorithm 4.1,
step 11); eta_1..eta_{N_p} are decision variables. The increments follow the closed-loop
parametrisation of chapter 3 (`controllers.linear.condensed`): Delta u_i = K Delta x_tilde_i + z_i, z_i free
for i < N_c, zero after, K the LQR gain of the terminal cost P (Riccati, (3.17)).

Cost (4.9) + (4.11) = (4.12):
    sum_{i=1}^{N_p-1} |Delta x_tilde_i|_Q^2 + |Delta x_tilde_{N_p}|_P^2 + sum_{i=0}^{N_p-1} |Delta u_i|_R^2
    + kappa sum_{i=0}^{N_p} |eta_i|^2 + lambda sum_l chi_l sum_{i=1}^{N_p} (1/d_l(xi_i) - 1/d_l^*)^2   [d_l <= d_l^*]
(R over the whole horizon: with the closed-loop parametrisation and the Riccati P this is the dual-mode
cost; without obstacles the EMPC is then exactly the LQR while no constraint binds — tested.)

Constraints: inputs u_{k+i} in U (4.17) (hard for i < N_c; soft for N_c <= i < N_p, where u = u^tr + K x
has no free variable), state errors in E (4.16) with the bounds (4.110), the terminal set (4.18),
and the no-fly zones (4.19)-(4.20) for the predicted positions of B, of the load (whole body, our
addition: `avoid_load`) and of the goal. The vehicle is not a point (`Vehicle.body`): B's rows keep the
aircraft's bounding ball (radius max_k |d_k| + r_k over its body points: B, the rotor centres with the
propellers) out of every obstacle, the load's rows the load's ball; both are grown by `no_fly_margin`.

Solver: a sequential QP in real-time-iteration form (one QP per control step by default,
`sqp_iterations`). At each step the nonlinear terms are linearised along the previous solution shifted
by one step (started from the current measured state): the repulsive terms by Gauss-Newton (their
residuals r = 1/d - 1/d^* linearised, so the QP Hessian stays positive definite), the load position by
its exact Jacobian (CasADi, compiled), and each no-fly zone by one supporting halfspace
n . p >= h_O(n) + rho per predicted point (`controllers.economic.halfspaces`; h_O the support function,
rho the body's radius plus the margin): every point the QP accepts is outside the grown convex hull of
the obstacle, for every kind (sphere, vertical cylinder and prism, bounded in z or not). The normal n
is the tangent one (the gradient of the signed distance at the linearisation point) except on a
collision course (the point's ray along the reference's horizontal direction of travel meets the grown
obstacle): there the tangent plane faces the traveller and would only stop it in front of the
obstacle (the 41 steps inside a pillar and the state-bound exit at a box of issue 12), so n turns
towards a detour direction (left, right or up over the top), chosen once per obstacle while it is near
as the one that clears every body point soonest at the goal's speed bounds (`choose_detour`), as the
REMPC turns its normals sideways ahead of a disc. The QP is solved by DAQP (dense, active set).

Which obstacles act (chi_l of (4.10)): the thesis tests the one reference point xi^tr_{k + c N_p}.
We switch obstacle l on while any reference point from k to k + c N_p (sampled every N_p steps) or
any predicted position of B or the load is within d_l^* of it (distances of the body: the signed
distance less the body's radius), so an obstacle stays on while the vehicle passes it. The repulsive
potentials (4.7) likewise act on the body's clearance d_l - r (the thesis's robot is a point). The
goal is a decision variable only while some obstacle is on; otherwise the goal offset decays to the
path with time constant `goal_decay_s` (eta_i = rho^i eta_0 known), and with no obstacle at all the
EMPC is the tracking MPC of chapter 3 in the UAV perspective.

Additions of ours (each an `EmpcTuning` field, the reasons in README, "Economic MPC (4.1)"):
- the goal's speed is bounded (|eta_{i+1} - eta_i| <= T_s (1, 1, 0.25) m/s), and the goal and B's
  prediction keep the plumb load `ground_clearance` above the ground (or as high as the reference);
- the repulsive residual's slope is capped at 1/d_curvature^2 in the QP (damped Gauss-Newton);
- the load's rows and repulsion are left out at obstacles without a top (z_max = +inf: pillars,
  geofences), which the load, hanging below B, can only meet sideways where B meets them first: B's
  radius there is at least the load's plus `fence_swing_margin` (its swing);
- the measured coordinates pass a complementary filter with the measured rates (gain 0.1) while the
  rope is taut;
- Omega's rows are added lazily: the QP without them is a relaxation; only if its solution violates
  them is the QP solved again with them (same solution, most steps much cheaper).

Bounded work per step (the tail): at most `sqp_iterations` QPs per step, each solved at most twice
(without and, lazily, with Omega's rows), each by at most `qp_iteration_limit` DAQP iterations
(default 300; on ch4_obstacles the most any QP took was 27, p99 23; a goal starting inside a sphere,
tests/test_empc.py, took 113 at most); a QP that reaches the cap is a
failure like any other: the shifted previous plan (documented below), status FALLBACK, detail
"daqp exitflag -4" (iteration limit).

Failure handling (never raises in flight): the state-error rows, the ground rows, the terminal set and
the inputs after N_c are soft constraints of DAQP; the no-fly rows share one slack sigma >= 0 with an
exact penalty (10^4 sigma + 10^4 sigma^2), so noise or a goal still inside an obstacle cannot make the
QP infeasible; the inputs over N_c stay hard, which is always feasible because z is free there. If
DAQP still fails (iteration limit, numerical trouble), the shifted previous plan (z and eta) is
applied, the failure counted in the diagnostics, and the command is clipped to the actuator limits
(`clipped_commands` in the diagnostics).

Yaw. The model is linearised at psi = 0; it is equivariant under rotations about z, so the
prediction runs in the frame of the reference yaw psi^tr_k: horizontal position, velocity and
integral errors (and eta) are rotated by -psi^tr_k, as in the LTV-MPC (`controllers.tracking.mpc`).

Slack rope (take-off and landing from the ground): as in chapter 3, the controller sees a virtual
load hanging plumb (gamma at their hover values, gamma rates zero) and holds its error integrals.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from controllers.base import (
    Command,
    Controller,
    Diagnostics,
    LazyExtra,
    Point,
    Prediction,
    Status,
    saturation,
)
from controllers.economic import halfspaces
from controllers.economic.kernels import EmpcKernels
from controllers.economic.potentials import distance_gradient, residual_from_distance, signed_distance
from controllers.economic.tuning import EmpcTuning
from controllers.linear.augmented import REGULATED, IncrementalLayout, integral_augmentation
from controllers.linear.qp import INFINITE_BOUND
from controllers.linear.riccati import cached_riccati_terminal
from controllers.reference import ReferenceBlock, uav_reference_states
from plant.codegen import compile_function
from plant.coordinates import UAV, Perspective
from plant.linearize import linearize, zoh
from plant.model import Model
from plant.trim import feedforward_function, hover_trim
from plant.vehicle import Vehicle

LOG = logging.getLogger(__name__)

HARD, SOFT = 0, 8  # DAQP constraint senses
ROPE_POINTS = (0.25, 0.5, 0.75, 1.0)  # points of the rope below B, as fractions of l (1.0: the load) [-]
_DAQP_OK = {1: "", 2: "soft constraints relaxed"}
_NONE_ACTIVE = np.zeros(0, dtype=np.intp)  # `active_obstacles` without obstacles (np.flatnonzero of none)
_NONE_ACTIVE.flags.writeable = False  # DAQP's success exit flags -> the detail of Status.OPTIMAL


def _unbounded_above(obstacle) -> bool:
    """True for vertical cylinders and prisms without a top (pillars, geofences): the load, hanging
    below B, can only meet their walls where B does (up to its swing, covered by B's radius)."""
    return obstacle.kind != "sphere" and np.isinf(obstacle.z_max)


@dataclasses.dataclass(frozen=True)
class EmpcLayout:
    """Index layout of the stacked vector v = [Delta x_hat_0 (24), eta_0..eta_{N_p} (3 (N_p+1)), z (4 N_c)]."""

    n: int  # states of Delta x_hat (24)
    m: int  # inputs (4)
    N_p: int
    N_c: int

    @property
    def n_eta(self) -> int:
        return 3 * (self.N_p + 1)

    @property
    def n_v(self) -> int:
        return self.n + self.n_eta + self.m * self.N_c

    def eta(self, i: int) -> slice:
        return slice(self.n + 3 * i, self.n + 3 * (i + 1))

    def z(self, j: int) -> slice:
        s = self.n + self.n_eta + self.m * j
        return slice(s, s + self.m)

    @property
    def x0(self) -> slice:
        return slice(0, self.n)

    @property
    def eta_free(self) -> np.ndarray:
        """Indices of eta_1..eta_{N_p} (the goal's decision variables)."""
        return np.arange(self.n + 3, self.n + self.n_eta)

    @property
    def eta_block(self) -> slice:
        return slice(self.n, self.n + self.n_eta)

    @property
    def z_block(self) -> slice:
        return slice(self.n + self.n_eta, self.n_v)

    @property
    def z_all(self) -> np.ndarray:
        return np.arange(self.n + self.n_eta, self.n_v)


@dataclasses.dataclass(frozen=True)
class StackedPrediction:
    """Affine maps of v: Delta x_hat_i = T_x[i] v (i = 0..N_p), Delta x_tilde_i = T_e[i] v,
    Delta u_i = T_u[i] v (i = 0..N_p-1)."""

    T_x: np.ndarray  # (N_p + 1, n, n_v)
    T_e: np.ndarray  # (N_p + 1, n, n_v)
    T_u: np.ndarray  # (N_p, m, n_v)


def stacked_prediction(
    A: np.ndarray,
    B: np.ndarray,
    B_eta: np.ndarray,
    E: np.ndarray,
    K: np.ndarray | None,
    layout: EmpcLayout,
    E_v: np.ndarray | None = None,
    period_s: float = 0.012,
) -> StackedPrediction:
    """The prediction (4.107) with the goal offsets eta and Delta u_i = K Delta x_tilde_i + z_i.

    E puts eta_i into the position slots of Delta x_tilde_i; E_v (optional) puts the goal's own velocity
    (eta_{i+1} - eta_i) / T_s (backward difference at i = N_p) into the velocity slots.
    """
    n, m, N_p, N_c, n_v = layout.n, layout.m, layout.N_p, layout.N_c, layout.n_v
    T_x = np.zeros((N_p + 1, n, n_v))
    T_e = np.zeros((N_p + 1, n, n_v))
    T_u = np.zeros((N_p, m, n_v))
    T_x[0, :, layout.x0] = np.eye(n)
    for i in range(N_p + 1):
        T_e[i] = T_x[i]
        T_e[i][:, layout.eta(i)] -= E
        if E_v is not None:
            a, b = (i, i + 1) if i < N_p else (i - 1, i)
            T_e[i][:, layout.eta(b)] -= E_v / period_s
            T_e[i][:, layout.eta(a)] += E_v / period_s
        if i == N_p:
            break
        if K is not None:
            T_u[i] = K @ T_e[i]
        if i < N_c:
            T_u[i][:, layout.z(i)] += np.eye(m)
        T_x[i + 1] = A @ T_x[i] + B @ T_u[i]
        T_x[i + 1][:, layout.eta(i)] += B_eta
    return StackedPrediction(T_x, T_e, T_u)


class Empc(Controller):
    """Whole-body EMPC (4.1, 4.4.4, Algorithm 4.1): UAV perspective, 24 states, potentials, no-fly zones."""

    perspective = Perspective.UAV

    def __init__(
        self,
        vehicle: Vehicle,
        tuning: EmpcTuning = EmpcTuning(),
        obstacles: Sequence = (),
        terminal_set="auto",
        name: str = "empc",
        cache_dir: Path | None = None,
    ):
        if not 1 <= tuning.N_c <= tuning.N_p:
            raise ValueError(f"need 1 <= N_c <= N_p, got N_c={tuning.N_c}, N_p={tuning.N_p}")
        if tuning.backend != "daqp":
            raise ValueError(
                f"the EMPC solves its QPs with DAQP (soft constraints); backend {tuning.backend!r} is not supported"
            )
        self.name = name
        self.vehicle = vehicle
        self.tuning = tuning
        self.period_s = tuning.period_s
        self.obstacles = tuple(obstacles)
        self._sphere_batch = False  # the spheres' centres and radii for `_distances` (formed at first use)
        self._radius_table: dict[str, tuple[float, ...]] = {}  # `_radii`: the body's radius per key and obstacle
        # the body's radii [m] for the no-fly rows and the potentials: the aircraft's bounding ball about B
        # (its body points: B, the rotor centres with the propellers) and the load's ball
        self.r_aircraft = vehicle.body.bounding_radius
        self.r_load = vehicle.body.load_radius
        self.model = Model(vehicle, Perspective.UAV)
        self.trim = hover_trim(self.model)
        self.layout_hat = IncrementalLayout(UAV, REGULATED["uav"])
        n_x, n = UAV.n_x, self.layout_hat.n_hat
        self.Q, self.R = tuning.weights(self.trim.u)
        self.e_min, self.e_max = tuning.state_bounds(n)
        # (4.87)-(4.91): hover Jacobians, integral action, ZOH; eta enters the integral rows
        lin = linearize(self.model, self.trim.x, self.trim.u)
        A_hat, B_hat = integral_augmentation(lin.A, lin.B, self.layout_hat)
        self.i_pos = np.array(UAV.qs("x", "y", "z"))
        self.i_int = np.arange(n_x, n_x + 3)
        B_eta_c = np.zeros((n, 3))
        B_eta_c[self.i_int, [0, 1, 2]] = -1.0
        A_d, B_all = zoh(A_hat, np.hstack([B_hat, B_eta_c]), tuning.period_s)
        A_d[np.abs(A_d) < 1e-30] = 0.0
        B_all[np.abs(B_all) < 1e-30] = 0.0
        self.A_d, self.B_d, self.B_eta = A_d, B_all[:, :4], B_all[:, 4:]
        self.E = np.zeros((n, 3))
        self.E[self.i_pos, [0, 1, 2]] = 1.0
        # step 1 of Algorithm 4.1: P from (3.17) (the Riccati solution for one LTI model) and K
        self.P_terminal, self.K = cached_riccati_terminal(self.A_d, self.B_d, self.Q, self.R, cache_dir)
        # step 2: Omega
        if isinstance(terminal_set, str):
            terminal_set = self._terminal_set(cache_dir) if tuning.terminal_set else None
        self.terminal_set = terminal_set
        self.L = EmpcLayout(n=n, m=4, N_p=tuning.N_p, N_c=tuning.N_c)
        self.E_v = np.zeros((n, 3))
        self.E_v[UAV.qdots("x", "y", "z"), [0, 1, 2]] = 1.0
        self.pred = stacked_prediction(
            self.A_d,
            self.B_d,
            self.B_eta,
            self.E,
            self.K if tuning.prestabilize else None,
            self.L,
            self.E_v if tuning.goal_velocity else None,
            tuning.period_s,
        )
        self.W = self._cost_matrix()
        # the prediction's rows of the coordinates and of the whole state, steps 1..N_p, as contiguous
        # (N_p n, n_v) matrices: one matrix-vector product each (`_geometry`, `_predicted_states`)
        self._T_q = np.ascontiguousarray(self.pred.T_x[1:, : UAV.n_q, :]).reshape(-1, self.L.n_v)
        self._T_state = np.ascontiguousarray(self.pred.T_x[1:, : UAV.n_x, :]).reshape(-1, self.L.n_v)
        self._build_constant_rows()
        N_p = tuning.N_p
        self._feedforward = compile_function(feedforward_function(self.model).map(N_p), cache_dir)
        q, l = self.model.q, self.model.l
        xi_L = self.model.kin.xi_L
        load_point = ca.Function("empc_load_point", [q, l], [xi_L, ca.jacobian(xi_L, q)])
        self._load_point = compile_function(load_point.map(N_p), cache_dir)
        self._gamma_eq = self.trim.q[UAV.qs("gamma_1", "gamma_2")]
        self._build_step_indices()
        # the forming around the QP solve, compiled (numpy without a C compiler: `kernels`)
        self._kernels = EmpcKernels(
            self.L,
            UAV.n_x,
            UAV.n_q,
            self._i_psi,
            self._pairs,
            self._decay,
            self.pred.T_e[self.L.N_p],
            self.pred.T_u[0],
            self._omega_l1,
            self._u_min,
            self._u_max,
            cache_dir,
        )
        self._state_reset()

    def _build_step_indices(self) -> None:
        """Index arrays and constants every step uses, formed once (issue 15: each `UAV.q` lookup, fancy
        index list and `np.eye` of a step is a microsecond of Python)."""
        self._i_psi = UAV.q("psi")
        self._i_gamma = np.array(UAV.qs("gamma_1", "gamma_2"))
        self._i_gamma_dot = np.array(UAV.qdots("gamma_1", "gamma_2"))
        self._i_zdot_q = UAV.q("z")  # the z column of Q_dot (n_q columns)
        # the horizontal pairs of Delta x_hat rotated into the heading frame (`EmpcKernels.start`)
        self._pairs = np.array([[UAV.q("x"), UAV.q("y")], [UAV.qdot("x"), UAV.qdot("y")], list(self.i_int[:2])])
        # the x, y columns of the predicted coordinates (`_geometry`) and of the state (`_predicted_states`)
        self._i_xy = [UAV.q("x"), UAV.q("y")]
        self._i_xy_dot = [UAV.qdot("x"), UAV.qdot("y")]
        self._u_min = np.asarray(self.vehicle.limits.u_min, dtype=float)
        self._u_max = np.asarray(self.vehicle.limits.u_max, dtype=float)
        # the goal decay rho^i (i = 1..N_p) of the goal offsets while no obstacle acts
        rho = np.exp(-self.period_s / self.tuning.goal_decay_s)
        self._decay = rho ** np.arange(1, self.L.N_p + 1)[:, None]
        # the lazy terminal set's sufficient test (`_inside_terminal_set`): sum_j c_j |x_j| <= 1 with
        # c_j = max_i |H_ij| / b_i puts x in Omega when every b_i > 0 (H_i x <= sum_j |H_ij| |x_j| <= b_i)
        b = self._omega_b
        self._omega_l1 = np.max(np.abs(self._omega_H) / b[:, None], axis=0) if len(b) and np.all(b > 0.0) else None

    # ------------------------------------------------------------------ offline
    def _terminal_set(self, cache_dir):
        """Omega (4.18): the MPI set of A_d + B_d K in E (4.110) with |K x| within the input margins."""
        from controllers.linear.terminal_set import terminal_constraint_set

        limits = self.vehicle.limits
        margin = np.minimum(limits.u_max - self.trim.u, self.trim.u - limits.u_min)
        return terminal_constraint_set(
            self.A_d + self.B_d @ self.K,
            self.e_min,
            self.e_max,
            self.K,
            self.tuning.terminal_input_fraction * margin,
            max_iter=400,
            cache_dir=cache_dir,
        )

    def _cost_matrix(self) -> np.ndarray:
        """W with cost = v^T W v for the quadratic part of (4.12) (the kappa term included)."""
        L, pred = self.L, self.pred
        W = np.zeros((L.n_v, L.n_v))
        for i in range(1, L.N_p):
            W += pred.T_e[i].T @ self.Q @ pred.T_e[i]
        W += pred.T_e[L.N_p].T @ self.P_terminal @ pred.T_e[L.N_p]
        for i in range(L.N_p):
            W += pred.T_u[i].T @ self.R @ pred.T_u[i]
        for i in range(L.N_p + 1):
            s = L.eta(i)
            W[s, s] += self.tuning.kappa * np.eye(3)
        return 0.5 * (W + W.T)

    def _build_constant_rows(self) -> None:
        """Rows C v in [lo + U u_tr, hi + U u_tr]: inputs (4.17), state errors (4.16), terminal set (4.18)."""
        L, pred = self.L, self.pred
        limits = self.vehicle.limits
        rows, lo, hi, sense, u_index = [], [], [], [], []
        for i in range(L.N_p):
            rows.append(pred.T_u[i])
            lo.append(limits.u_min)
            hi.append(limits.u_max)
            sense += [HARD if i < L.N_c else SOFT] * 4
            u_index += list(range(4 * i, 4 * i + 4))
        bounded = np.flatnonzero(np.isfinite(self.e_max) | np.isfinite(self.e_min))
        for i in range(1, L.N_p + 1):
            rows.append(pred.T_e[i][bounded])
            lo.append(self.e_min[bounded])
            hi.append(self.e_max[bounded])
            sense += [SOFT] * len(bounded)
            u_index += [-1] * len(bounded)
        # the terminal set's rows (H_Omega Delta x_tilde_{N_p} <= b) are added lazily (see _solve_qp)
        if self.terminal_set is not None:
            H_omega, b = self.terminal_set
            self._omega_rows, self._omega_b = H_omega @ pred.T_e[L.N_p], np.asarray(b, dtype=float)
            self._omega_H = np.ascontiguousarray(H_omega, dtype=float)  # on Delta x_tilde_{N_p} (24)
        else:
            self._omega_rows, self._omega_b = np.zeros((0, L.n_v)), np.zeros(0)
            self._omega_H = np.zeros((0, L.n))
        self._C = np.vstack(rows)
        self._C_lo, self._C_hi = np.concatenate(lo), np.concatenate(hi)
        self._C_sense = np.array(sense, dtype=np.int32)
        self._C_u_index = np.array(u_index)  # which stacked u_tr entry shifts the row (-1: none)

    # ------------------------------------------------------------------ state
    def _state_reset(self) -> None:
        L = self.L
        self._integral = np.zeros(4)  # [int (xi - xi^goal) (world frame), int (psi - psi^tr)]
        self._eta0 = np.zeros(3)  # goal offset xi^goal_k - xi^tr_k, world frame [m]
        self._eta_plan = np.zeros((L.N_p, 3))  # eta_1..eta_{N_p} of the last solution, world frame
        self._z_plan = np.zeros((L.N_c, 4))
        self._failures = 0
        self._clipped = 0
        self._modes = {}
        self._q_hat = None  # filtered coordinates (complementary filter)
        self._qdot_prev = np.zeros(UAV.n_q)
        self._detours: dict[int, str] = {}  # obstacle index -> its detour ("left", "right", "up") while near
        # the reference states of the window (4.92), sampled 256 steps ahead at a time (ReferenceBlock)
        self._reference_block = ReferenceBlock(self._uav_states, self.period_s)

    def _uav_states(self, reference, window, l: float):
        """(Q, Q_dot, Q_ddot) of the UAV-perspective reference (4.92) along `window` (rope length l [m])."""
        return uav_reference_states(window, self.trim.q, reference.tracks, l)

    def reset(self, measurement, reference) -> None:
        """Algorithm 4.1, step 3: start with x^goal = x^tr (4.13), integrals zero."""
        self._state_reset()

    def _filtered(self, x: np.ndarray) -> np.ndarray:
        """The measured state with its coordinates passed through a complementary filter (see
        EmpcTuning.coordinate_filter_gain): q_hat = q_pred + g (q_meas - q_pred), q_pred = q_hat + T_s q_dot."""
        g = self.tuning.coordinate_filter_gain
        n_q = UAV.n_q
        if g >= 1.0:
            return x
        if self._q_hat is None:
            self._q_hat = x[:n_q].copy()
        else:
            q_pred = self._q_hat + self.period_s * self._qdot_prev
            self._q_hat = q_pred + g * (x[:n_q] - q_pred)
        self._qdot_prev = x[n_q:].copy()
        out = x.copy()
        out[:n_q] = self._q_hat
        return out

    # ------------------------------------------------------------------ frames
    @staticmethod
    def _rot(psi: float) -> np.ndarray:
        c, s = np.cos(psi), np.sin(psi)
        return np.array([[c, -s], [s, c]])  # model (heading) frame -> world

    # ------------------------------------------------------------------ one step
    def update(self, t: float, measurement, reference) -> Command:
        t0 = time.perf_counter()
        tun, L = self.tuning, self.L
        l_use = float(measurement.rope_length)
        slack = l_use < self.vehicle.l - 1e-6
        l = self.vehicle.l
        x = np.array(measurement.x_uav, dtype=float)
        if slack:  # on or near the ground the contact makes the rates jump: raw measurements, filter reset
            self._q_hat = None
        else:
            x = self._filtered(x)
        if slack:  # virtual load hanging plumb (see module docstring)
            x[self._i_gamma] = self._gamma_eq
            x[self._i_gamma_dot] = 0.0
        Qr, Qdr, Qddr = self._reference_block.states(reference, t, L.N_p + 1, l)  # (4.92), read-only
        u_tr = np.asarray(self._feedforward(Qr[:-1].T, Qdr[:-1].T, Qddr[:-1].T, l)[0]).reshape(4, L.N_p).T
        i_psi = self._i_psi
        psi_tr = float(Qr[0, i_psi])
        R2 = self._rot(psi_tr)
        c, s = float(R2[0, 0]), float(R2[1, 0])
        xi_tr = Qr[:, self.i_pos]  # (N_p + 1, 3)
        self._zdot_tr = Qdr[:, self._i_zdot_q]
        # Delta x_hat (the yaw error wrapped) in the heading frame, the guess v_bar with the goal decaying
        # (eta_i = rho^i eta_0), z the previous plan shifted, and the previous goal plan shifted
        # (eta_guess, heading frame): `EmpcKernels.start`
        v_bar, eta_guess, dx = self._kernels.start(
            x, Qr[0], Qdr[0], self._integral, self._eta0, self._eta_plan, self._z_plan, c, s
        )
        dx_psi = float(dx[i_psi])

        # chi_l (4.10) and the goal's mode
        R3 = np.eye(3)
        R3[:2, :2] = R2  # heading frame -> world, 3-D
        eta_bar = v_bar[L.eta_block].reshape(L.N_p + 1, 3)  # a view: the goal offsets, model frame
        # chi_l: the aircraft's ball about a reference point ahead within d_l^* of obstacle l
        chi = self._switched_on(t, reference, l)
        # the reference's direction of travel (only the no-fly rows use it)
        travel = halfspaces.horizontal_direction(Qdr[1, self.i_pos]) if self.obstacles else None
        avoid = bool(chi.any())
        if avoid:
            eta_bar[1:] = eta_guess
        result = None
        solve_time = 0.0  # [s] in DAQP over the step's QPs
        solve_cpu = 0.0  # [s] this thread's CPU time over the same spans
        for _ in range(max(1, tun.sqp_iterations)):
            # without obstacles the QP has no row or term along the prediction: no geometry before it
            geometry = self._geometry(v_bar, Qr, R2, l, travel) if self.obstacles else {"travel": None, "dist": {}}
            if self.obstacles:
                # predicted positions along the guess also switch obstacles on (see module docstring)
                dist = geometry["dist"]
                near = np.array(
                    [
                        min(dist["xi_B"][l].min(), dist["xi_L"][l].min()) <= self._d_star(ob)
                        for l, ob in enumerate(self.obstacles)
                    ]
                )
                chi = chi | near
                if np.any(chi) and not avoid:
                    avoid = True
                    v_bar[L.eta_block][3:] = eta_guess.ravel()
                    geometry = self._geometry(v_bar, Qr, R2, l, travel)
                self._update_detours(geometry, xi_tr[1])
            if self._needs_jacobians(geometry, avoid):
                self._add_jacobians(geometry)
            result = self._solve_qp(v_bar, u_tr, xi_tr, geometry, R3, chi, avoid)
            solve_time += result.get("qp_time_s", 0.0)
            solve_cpu += result.get("qp_cpu_s", 0.0)
            if result["ok"]:
                v_bar = result["v"]
            else:
                break
        if result["ok"]:
            v = result["v"]
            status, detail = Status.OPTIMAL, result["detail"]
        else:
            self._failures += 1
            v = v_bar  # the shifted previous plan
            status, detail = Status.FALLBACK, result["status"]
        # u = u^tr_0 + T_u[0] v clipped (np.clip's numbers), whether it was (`controllers.base.outside`),
        # and the plan's goal offsets in the world frame: `EmpcKernels.finish`
        u_min, u_max = self._u_min, self._u_max
        u_sat, clipped, eta_world = self._kernels.finish(v, u_tr[0], c, s)
        if clipped:
            self._clipped += 1
        # store the plan (world frame) and advance the goal (Algorithm 4.1, step 11)
        xi_goal = xi_tr + eta_world
        if not slack:
            self._integral[:3] += self.period_s * (x[self.i_pos] - xi_goal[0])
            self._integral[3] += self.period_s * dx_psi
        self._eta_plan = eta_world[1:]
        self._z_plan = v[L.z_block].reshape(L.N_c, 4).copy()
        eta_next = eta_world[1]
        self._eta0 = eta_next if math.sqrt(float(eta_next @ eta_next)) > 1e-6 else np.zeros(3)
        # the plan's predicted states, positions and clearances are diagnostics only (telemetry, tests):
        # formed when first read, after the command (`_plan_diagnostics`)
        plan = self._plan_diagnostics(v, Qr, Qdr, R2, l)
        diagnostics = Diagnostics(
            status=status,
            detail=detail,
            iterations=int(result.get("iterations", 0)),
            step_time_s=time.perf_counter() - t0,
            solve_time_s=solve_time,
            solve_cpu_s=solve_cpu,
            solver_failures=self._failures,
            prediction=Prediction(lambda: plan()["xi_B"], Point.AIRCRAFT, self.period_s),
            goal=xi_goal,
            saturated=saturation(u_sat, u_min, u_max),
            raw_limit_violation=clipped,
            extra=LazyExtra(
                {
                    "xi_tr": xi_tr,
                    "avoiding": avoid,
                    "active_obstacles": np.flatnonzero(chi) if len(chi) else _NONE_ACTIVE,
                    "clipped_commands": self._clipped,
                    "no_fly_slack_m": result.get("no_fly_slack_m", 0.0),
                },
                lazy={
                    "x_predicted": lambda: plan()["x_predicted"],
                    "predicted_load": lambda: plan()["xi_L"],
                    "predicted_clearance_m": lambda: plan()["clearance"],
                },
            ),
        )
        return Command(u=u_sat, diagnostics=diagnostics)

    # ------------------------------------------------------------------ pieces
    def _plan_diagnostics(self, v: np.ndarray, Qr, Qdr, R2, l: float):
        """A zero-argument callable giving, on its first call (then the same dict), the plan v's
        predicted states x_{k+1..k+N_p} (world, N_p x 20), the positions of B and the load (N_p x 3) and
        the smallest clearance of either to any obstacle [m] (inf without obstacles). v, Qr, Qdr, R2 are
        this step's arrays, not modified afterwards; the compiled load point has its own buffers."""
        cache = {}

        def plan() -> dict:
            if not cache:
                predicted = self._predicted_states(v, Qr, Qdr, R2)
                geometry = self._geometry(v, Qr, R2, l, q_pred=predicted[:, : UAV.n_q])
                clearance = (
                    min((min(d.min() for d in geometry["dist"][key]) for key in ("xi_B", "xi_L")), default=math.inf)
                    if self.obstacles
                    else math.inf
                )
                cache.update(x_predicted=predicted, xi_B=geometry["xi_B"], xi_L=geometry["xi_L"], clearance=clearance)
            return cache

        return plan

    def _goal_jacobian(self, R3: np.ndarray) -> np.ndarray:
        """d xi^goal_{k+i} / d v (N_p, 3, n_v), i = 1..N_p: R3 (heading frame -> world) on eta_i's columns."""
        L = self.L
        dgoal = np.zeros((L.N_p, 3, L.n_v))
        rows = np.arange(L.N_p)
        cols = L.n + 3 * (rows + 1)  # the first column of eta_{i+1}, i = 0..N_p-1
        for j in range(3):
            dgoal[rows, :, cols + j] = R3[:, j]
        return dgoal

    def _switched_on(self, t: float, reference, l: float) -> np.ndarray:
        """chi_l (4.10) of every obstacle: the aircraft's ball about a reference point from k to k + c N_p
        (every N_p steps) within d_l^* of it (no reference look-ahead without obstacles)."""
        if not self.obstacles:
            return np.zeros(0, dtype=bool)
        ahead = reference.window(t, self.L.N_p * self.period_s, self.tuning.c + 1)
        xi_ahead = np.asarray(ahead.p_d, dtype=float)[:, 0, :]
        if reference.tracks == "load":
            xi_ahead = xi_ahead + np.array([0.0, 0.0, l])
        return np.array(
            [
                np.min(c) <= self._d_star(ob)
                for c, ob in zip(self._clearance(xi_ahead, "xi_B"), self.obstacles, strict=True)
            ],
            dtype=bool,
        )

    def _d_star(self, ob) -> float:
        return ob.d_star if self.tuning.d_star is None else self.tuning.d_star

    def _radius(self, key: str, ob) -> float:
        """The body's radius [m] about the point `key` at obstacle `ob`: the aircraft's bounding ball for
        B and the goal (where B is to be), at obstacles without a top at least the load's ball plus its
        swing (the load has no rows there), the load's ball for the load, the rope and the goal's load."""
        if key in ("xi_B", "xi_G"):
            if _unbounded_above(ob):
                return max(self.r_aircraft, self.r_load + self.tuning.fence_swing_margin)
            return self.r_aircraft
        return self.r_load

    def _distances(self, points: np.ndarray) -> list[np.ndarray]:
        """Signed distances d_l(p) [m] (N,) of points (N, 3) to every obstacle l: the spheres' in one
        batched call (|p - c_l| - r_l, the same numbers as `Sphere.distance`), the others' one by one."""
        out = [None] * len(self.obstacles)
        spheres = self._spheres()
        if spheres is not None:
            index, centres, radii = spheres
            d = np.linalg.norm(points[None, :, :] - centres[:, None, :], axis=2) - radii[:, None]
            for row, l in enumerate(index):
                out[l] = d[row]
        for l, ob in enumerate(self.obstacles):
            if out[l] is None:
                out[l] = np.atleast_1d(signed_distance(points, ob))
        return out

    def _spheres(self):
        """(indices, centres (k, 3), radii (k,)) of the spherical obstacles, or None (formed once)."""
        if self._sphere_batch is False:
            index = [l for l, ob in enumerate(self.obstacles) if ob.kind == "sphere"]
            self._sphere_batch = (
                (
                    index,
                    np.array([np.asarray(self.obstacles[l].centre, dtype=float) for l in index]),
                    np.array([float(self.obstacles[l].radius) for l in index]),
                )
                if index
                else None
            )
        return self._sphere_batch

    def _clearance(self, points: np.ndarray, key: str) -> list[np.ndarray]:
        """The body's clearance d_l(p) - r [m] at each obstacle l for points (N, 3) standing for `key`."""
        return [d - r for d, r in zip(self._distances(points), self._radii(key), strict=True)]

    def _radii(self, key: str) -> tuple[float, ...]:
        """`_radius` of `key` at every obstacle (formed once per key)."""
        radii = self._radius_table.get(key)
        if radii is None:
            radii = self._radius_table[key] = tuple(self._radius(key, ob) for ob in self.obstacles)
        return radii

    def _clearances(self, points: dict[str, np.ndarray]) -> dict[str, list[np.ndarray]]:
        """`_clearance` of several keys' points (N_p, 3) at once: one distance call per obstacle on all
        of them stacked (the distances are row by row, so the same numbers as key by key)."""
        keys = list(points)
        if not self.obstacles or not keys:
            return {key: [] for key in keys}
        stacked = np.concatenate([points[key] for key in keys])
        bounds = np.cumsum([0] + [len(points[key]) for key in keys])
        out = {key: [] for key in keys}
        for l, d in enumerate(self._distances(stacked)):
            for key, a, b in zip(keys, bounds[:-1], bounds[1:], strict=True):
                out[key].append(d[a:b] - self._radii(key)[l])
        return out

    def _predicted_states(self, v: np.ndarray, Qr, Qdr, R2) -> np.ndarray:
        """Predicted UAV states x_{k+1..k+N_p} (world frame), N_p x 20."""
        X = (self._T_state @ v).reshape(self.L.N_p, UAV.n_x)
        n_q = UAV.n_q
        for pair in (self._i_xy, self._i_xy_dot):
            X[:, pair] = X[:, pair] @ R2.T
        X[:, :n_q] += Qr[1:]
        X[:, n_q:] += Qdr[1:]
        return X

    def _geometry(
        self,
        v: np.ndarray,
        Qr,
        R2,
        l: float,
        travel: np.ndarray | None = None,
        jacobians: bool = False,
        q_pred: np.ndarray | None = None,
    ) -> dict:
        """Predicted positions of B and the load (world) along v (steps 1..N_p), their clearances, and
        with `jacobians` d xi / d v of each (`_add_jacobians`: only the no-fly rows and the repulsive
        terms need them); "travel": the reference's horizontal direction of travel (None at rest).
        q_pred: the predicted coordinates (N_p, n_q) along v if known (`_predicted_states`' first n_q
        columns: the same products), else formed here."""
        L = self.L
        if q_pred is None:
            q_pred = (self._T_q @ v).reshape(L.N_p, UAV.n_q)  # model frame: x, y rotated to the world frame
            xy = self._i_xy
            q_pred[:, xy] = q_pred[:, xy] @ R2.T
            q_pred += Qr[1:]
        xi_B = q_pred[:, self.i_pos]
        xi_L, J_L = self._load_point(q_pred.T, l)
        xi_L = np.asarray(xi_L).reshape(3, L.N_p).T
        out = {"xi_B": xi_B, "xi_L": xi_L, "travel": travel, "J_L": J_L, "R2": R2}
        # the rope and the load hanging plumb: points of the vertical segment from B down by l
        for k, s in enumerate(ROPE_POINTS if self.tuning.avoid_load == "rope" else ()):
            out[f"rope_{k}"] = xi_B - np.array([0.0, 0.0, s * l])
        # the body's clearance (signed distance less its radius, `_radius`) of every point to every obstacle,
        # computed once: dist[key][l] (N_p,)
        out["dist"] = self._clearances({key: out[key] for key in out if key.startswith(("xi_", "rope_"))})
        if jacobians:
            self._add_jacobians(out)
        return out

    def _add_jacobians(self, geometry: dict) -> None:
        """d xi / d v (N_p, 3, n_v) of B, the load and the rope points into `geometry` (once)."""
        if "dxi_B" in geometry:
            return
        L, pred = self.L, self.pred
        n_q = UAV.n_q
        ix, iy = UAV.q("x"), UAV.q("y")
        Tq_world = pred.T_x[1:, :n_q, :].copy()  # (N_p, 10, n_v), rotated to the world frame
        Tq_world[:, [ix, iy], :] = np.matmul(geometry["R2"], pred.T_x[1:, [ix, iy], :])
        dxi_B = Tq_world[:, self.i_pos, :]
        J_L = np.asarray(geometry["J_L"]).reshape(3, L.N_p, n_q).transpose(1, 0, 2)
        geometry["dxi_B"] = dxi_B
        geometry["dxi_L"] = np.matmul(J_L, Tq_world)
        for k in range(len(ROPE_POINTS) if self.tuning.avoid_load == "rope" else 0):
            geometry[f"drope_{k}"] = dxi_B

    def _needs_jacobians(self, geometry: dict, avoid: bool) -> bool:
        """Whether the QP has a row or term linearised along the prediction: the goal is free (the
        repulsive terms, the floor rows) or a body point is within `_reach` of an obstacle (no-fly rows)."""
        if avoid:
            return True
        dist = geometry["dist"]
        return any(
            float(np.min(dist[key][l])) <= self._reach(ob)
            for l, ob in enumerate(self.obstacles)
            for key, _ in self._bodies(ob)
        )

    def _mode(self, avoid: bool) -> dict:
        """What does not change from step to step in one mode (goal free or not): the decision
        indices D, the fixed ones F, the quadratic part of the Hessian and the constant rows split."""
        if avoid in self._modes:
            return self._modes[avoid]
        L = self.L
        D = np.concatenate([L.z_all, L.eta_free]) if avoid else L.z_all
        F = np.setdiff1d(np.arange(L.n_v), D)
        C, lo, hi, sense, u_index = self._C, self._C_lo, self._C_hi, self._C_sense, self._C_u_index
        if avoid:  # the goal moves like a trajectory: |eta_{i+1} - eta_i| <= goal_speed_max T_s per axis
            step = self.tuning.goal_speed_max * self.period_s
            rate = np.zeros((3 * L.N_p, L.n_v))
            for i in range(L.N_p):
                rate[3 * i : 3 * i + 3, L.eta(i + 1)] = np.eye(3)
                rate[3 * i : 3 * i + 3, L.eta(i)] = -np.eye(3)
            C = np.vstack([C, rate])
            step = np.tile([step, step, self.tuning.goal_climb_speed_max * self.period_s], L.N_p)
            lo = np.concatenate([lo, -step])
            hi = np.concatenate([hi, step])
            sense = np.concatenate([sense, np.full(3 * L.N_p, HARD, dtype=np.int32)])
            u_index = np.concatenate([u_index, np.full(3 * L.N_p, -1)])
        mode = {
            "D": D,
            "F": F,
            "H0": 2.0 * self.W[np.ix_(D, D)],
            "WF": 2.0 * self.W[np.ix_(D, F)],
            "C_D": np.ascontiguousarray(C[:, D]),
            "C_F": np.ascontiguousarray(C[:, F]),
            "lo": lo,
            "hi": hi,
            "sense": sense,
            "u_padded_index": np.where(u_index >= 0, u_index, L.m * L.N_p),  # -1 -> the appended zero
            "O_D": np.ascontiguousarray(self._omega_rows[:, D]),
            "O_F": np.ascontiguousarray(self._omega_rows[:, F]),
        }
        self._modes[avoid] = mode
        return mode

    def _inside_terminal_set(self, x_N: np.ndarray, l1: float | None) -> bool:
        """Whether Delta x_tilde_{N_p} = x_N (24,) satisfies Omega's rows H x <= b to 1e-7 (4.18). First the
        sufficient test l1 = sum_j c_j |x_j| <= 1 (`_build_step_indices`, `EmpcKernels.candidate`; 24
        products where the rows are ~2000 x 24, and it decides 100 % of ch3_square's steps, 70 % of
        ch4_obstacles'), then the rows."""
        if l1 is not None and l1 <= 1.0:
            return True
        return bool(np.max(self._omega_H @ x_N - self._omega_b) <= 1e-7)

    def _bodies(self, obstacle) -> list[tuple[str, str]]:
        """The points kept out of this obstacle: B, and the load or rope points (not at obstacles without
        a top: pillars, geofences)."""
        bodies = [("xi_B", "dxi_B")]
        if _unbounded_above(obstacle):
            return bodies
        if self.tuning.avoid_load == "rope":
            bodies += [(f"rope_{k}", f"drope_{k}") for k in range(len(ROPE_POINTS))]
        elif self.tuning.avoid_load == "load":
            bodies += [("xi_L", "dxi_L")]
        return bodies

    def _repelled(self, obstacle) -> list[tuple[str, str]]:
        """The points the repulsive potential acts on: B, and the load unless avoid_load is "off" or
        the obstacle has no top (a pillar or geofence: see the module docstring)."""
        if self.tuning.repel == "goal":
            if self.tuning.avoid_load == "off" or _unbounded_above(obstacle):
                return [("xi_G", "dxi_G")]
            return [("xi_G", "dxi_G"), ("xi_GL", "dxi_GL")]
        if self.tuning.avoid_load == "off" or _unbounded_above(obstacle):
            return [("xi_B", "dxi_B")]
        return [
            ("xi_B", "dxi_B"),
            ("xi_L", "dxi_L")
            if self.tuning.avoid_load == "load"
            else (f"rope_{len(ROPE_POINTS) - 1}", f"drope_{len(ROPE_POINTS) - 1}"),
        ]

    def _reach(self, ob) -> float:
        """No-fly rows for points whose body clearance is at most this [m] (d_l^* + 1 m)."""
        return self._d_star(ob) + 1.0

    def _no_fly_rows(self, ob, p, dp, clear, rho, travel, s, v_bar, whole_detour: bool = False):
        """(rows (m, n_v), lower bounds (m,)) of the supporting halfspaces n . p_i >= h(n) + rho of the
        points p (N_p, 3) near `ob` (clearance `clear` within `_reach`), linearised along v_bar with their
        Jacobians dp (N_p, 3, n_v): n . (p_bar + dp (v - v_bar)) >= h(n) + rho; None if no point is near.
        The normals are along the detour s when the first near point is on a collision course (n = s itself
        with `whole_detour`: the goal's rows)."""
        near = np.flatnonzero(clear <= self._reach(ob))
        if len(near) == 0:
            return None
        detouring = s is not None and bool(halfspaces.on_course(ob, p[near[0]], travel, rho, self._reach(ob) + rho)[0])
        if detouring and whole_detour:
            n = np.tile(s, (len(near), 1))
        else:
            n = halfspaces.normals(ob, p[near], rho, travel if detouring else None, s if detouring else None)
        row = np.einsum("kj,kjv->kv", n, dp[near])
        b = halfspaces.support(ob, n) + rho
        return row, b - np.einsum("kj,kj->k", n, p[near]) + row @ v_bar

    def _update_detours(self, geometry: dict, xi_tr_next: np.ndarray) -> None:
        """Keep, choose or drop each obstacle's detour direction (`halfspaces.choose_detour`): chosen when
        a body point near the obstacle first is on a collision course with it, kept while any is near."""
        travel = geometry["travel"]
        tun = self.tuning
        for l, ob in enumerate(self.obstacles):
            bodies = [(key, geometry[key][0], self._radius(key, ob) + tun.no_fly_margin) for key, _ in self._bodies(ob)]
            near = [min(geometry["dist"][key][l]) <= self._reach(ob) for key, _ in self._bodies(ob)]
            if not any(near):
                self._detours.pop(l, None)
                continue
            if l in self._detours or travel is None:
                continue
            reach = self._reach(ob)
            if not any(halfspaces.on_course(ob, p, travel, rho, reach + rho)[0] for _, p, rho in bodies):
                continue
            name, _, cost = halfspaces.choose_detour(
                ob,
                [(p, rho) for _, p, rho in bodies],
                travel,
                reach + max(rho for _, _, rho in bodies),
                {"left": tun.goal_speed_max, "right": tun.goal_speed_max, "up": tun.goal_climb_speed_max},
                prefer=geometry["xi_B"][0] - xi_tr_next,
            )
            if np.isfinite(cost):
                self._detours[l] = name
                LOG.debug("obstacle %d (%s): detour %s (%.2f s)", l, ob.kind, name, cost)

    def _solve_qp(self, v_bar, u_tr, xi_tr, geometry, R3, chi, avoid) -> dict:
        """One QP of the sequential QP, linearised along v_bar; {"ok", "v", "status", "qp_time_s", ...}."""
        tun, L = self.tuning, self.L
        mode = self._mode(avoid)
        D, F = mode["D"], mode["F"]
        v_F = v_bar[F]
        H = mode["H0"]  # copied before the first term is added to it (`H += ...` below)
        # f = W_DF v_F and the constant rows' bounds less U u_tr + C_F v_F (`EmpcKernels.vectors`)
        f, lo_c, hi_c = self._kernels.vectors(v_bar, u_tr.reshape(-1), mode)
        rows, lo = [], []
        if avoid:
            eta_bar = v_bar[L.eta_block].reshape(L.N_p + 1, 3)
            goal = xi_tr[1:] + eta_bar[1:] @ R3.T
        if avoid and tun.repel == "goal":
            # the repulsion acts on the goal and on the load hanging plumb below it (see EmpcTuning.repel)
            dgoal = self._goal_jacobian(R3)
            goal_load = goal - np.array([0.0, 0.0, self.vehicle.l])
            geometry = dict(geometry, xi_G=goal, dxi_G=dgoal, xi_GL=goal_load, dxi_GL=dgoal)
            geometry["dist"] = dict(geometry["dist"])
            geometry["dist"]["xi_G"] = self._clearance(goal, "xi_G")
            geometry["dist"]["xi_GL"] = self._clearance(goal_load, "xi_GL")
        # Gauss-Newton repulsive terms (4.9) on the predicted positions of B and the load (or of the goal)
        if avoid:
            H = H.copy()
            for l, (ob, on) in enumerate(zip(self.obstacles, chi, strict=False)):
                if not on:
                    continue
                for key, dkey in self._repelled(ob):
                    d = geometry["dist"][key][l]
                    acting = np.flatnonzero(d <= self._d_star(ob))
                    if len(acting) == 0:
                        continue
                    r, J = residual_from_distance(
                        d[acting], distance_gradient(geometry[key][acting], ob), self._d_star(ob)
                    )
                    # damped Gauss-Newton: the residual's slope is taken at no less than d_curvature
                    # (see EmpcTuning.d_curvature)
                    if tun.d_curvature > 0.0:
                        J *= ((d[acting] / np.maximum(d[acting], tun.d_curvature)) ** 2)[:, None]
                    b = np.matmul(J[:, None, :], geometry[dkey][acting])[:, 0, :]
                    a = r.reshape(-1) - b @ v_bar
                    b_D = b[:, D]
                    H += 2.0 * tun.lam * (b_D.T @ b_D)
                    f += 2.0 * tun.lam * (b_D.T @ (a + b[:, F] @ v_F))
        # no-fly zones (4.19)-(4.20): one supporting halfspace n . p >= h(n) + rho per point near an obstacle
        # (rho: the body's radius and the margin), tangent or along the obstacle's detour (module docstring).
        # The goal's rows (B's goal and the load plumb below it, where the load has rows) ask for the whole
        # detour at once on a collision course (n = s): the goal then moves aside at its speed bound and the
        # vehicle follows it; they have their own slack, so a goal still on its way never relaxes the
        # vehicle's rows.
        travel = geometry["travel"]
        body_rows, body_lo, goal_rows, goal_lo = [], [], [], []
        if avoid:
            dgoal = self._goal_jacobian(R3)
            goal_load = goal - np.array([0.0, 0.0, self.vehicle.l])
            clear = self._clearances({"xi_G": goal, "xi_GL": goal_load})
            clear_goal, clear_goal_load = clear["xi_G"], clear["xi_GL"]
        for l, ob in enumerate(self.obstacles):
            detour = self._detours.get(l)
            s_dir = None if detour is None or travel is None else halfspaces.detour_candidates(travel)[detour]
            bodies = self._bodies(ob)
            for key, dkey in bodies:
                rho = self._radius(key, ob) + tun.no_fly_margin
                found = self._no_fly_rows(
                    ob, geometry[key], geometry.get(dkey), geometry["dist"][key][l], rho, travel, s_dir, v_bar
                )
                if found is not None:
                    body_rows.append(found[0])
                    body_lo.append(found[1])
            if not avoid:
                continue
            goals = [("xi_G", goal, clear_goal[l])]
            if len(bodies) > 1:  # the load has rows at this obstacle: so has the goal's plumb load
                goals.append(("xi_GL", goal_load, clear_goal_load[l]))
            for key, p, clear in goals:
                rho = self._radius(key, ob) + tun.no_fly_margin
                found = self._no_fly_rows(ob, p, dgoal, clear, rho, travel, s_dir, v_bar, whole_detour=True)
                if found is not None:
                    goal_rows.append(found[0])
                    goal_lo.append(found[1])
        rows += body_rows + goal_rows
        lo += body_lo + goal_lo
        slack_groups = [n for n in (sum(len(r) for r in body_rows), sum(len(r) for r in goal_rows)) if n]
        if avoid:  # the goal keeps the plumb load above the ground: z^goal - l >= min(ground_clearance, z^tr - l)
            l = self.vehicle.l
            floor = np.minimum(0.0, tun.ground_clearance - (xi_tr[1:, 2] - l))  # lower bound of eta_z (world = model)
            row = np.zeros((L.N_p, L.n_v))
            row[np.arange(L.N_p), [L.eta(i + 1).start + 2 for i in range(L.N_p)]] = 1.0
            rows.append(row)
            lo.append(floor)
            if tun.aircraft_floor:  # and so does the aircraft's prediction (off: see README)
                z_floor = np.minimum(xi_tr[1:, 2], l + tun.ground_clearance)
                row = geometry["dxi_B"][:, 2, :]
                rows.append(row)
                lo.append(z_floor - geometry["xi_B"][:, 2] + row @ v_bar)
            if tun.climb_rate_max is not None:  # |z_dot_B| <= climb_rate_max while avoiding (soft)
                iz = UAV.qdot("z")
                row = self.pred.T_x[1:, iz, :]
                zdot_tr = self._zdot_tr[1:]
                rows += [row, -row]
                lo += [-tun.climb_rate_max - zdot_tr, -tun.climb_rate_max + zdot_tr]
        if avoid:  # (H0 alone is symmetric: W is, entry for entry)
            H = 0.5 * (H + H.T)
        start = np.ascontiguousarray(v_bar[D])
        O_D = mode["O_D"]
        n_s = len(slack_groups)
        if rows:
            dyn = np.vstack(rows)
            n_dyn, n_c, n_d = len(dyn), len(mode["lo"]), len(D)
            # the QP's rows [C_D; dyn_D] and, with slack groups, one column and one row sigma_g >= 0 per
            # group, formed in place (one allocation; the same entries as stacking the blocks)
            n_row = n_c + n_dyn + n_s
            A_D = np.zeros((n_row, n_d + n_s))
            A_D[:n_c, :n_d] = mode["C_D"]
            A_D[n_c : n_c + n_dyn, :n_d] = dyn[:, D]
            lo_all = np.empty(n_row)
            lo_all[:n_c] = lo_c
            lo_all[n_c : n_c + n_dyn] = np.concatenate(lo) - dyn[:, F] @ v_F
            lo_all[n_c + n_dyn :] = 0.0
            hi_all = np.full(n_row, INFINITE_BOUND)
            hi_all[:n_c] = hi_c
            sense_all = np.full(n_row, SOFT, dtype=np.int32)
            sense_all[:n_c] = mode["sense"]
            if slack_groups:
                # one slack sigma_g >= 0 per group of no-fly rows (the vehicle's, the goal's), penalised by
                # rho_1 sigma + rho_2 sigma^2: with a 0.12 s horizon and noisy positions, hard rows would ask
                # for bang-bang inputs (see README)
                start_row = n_c
                for g, n_rows in enumerate(slack_groups):
                    A_D[start_row : start_row + n_rows, n_d + g] = 1.0
                    sense_all[start_row : start_row + n_rows] = HARD
                    start_row += n_rows
                A_D[n_c + n_dyn + np.arange(n_s), n_d + np.arange(n_s)] = 1.0
                sense_all[n_c + n_dyn :] = HARD
                H_s = np.zeros((n_d + n_s, n_d + n_s))
                H_s[:n_d, :n_d] = H
                H_s[n_d + np.arange(n_s), n_d + np.arange(n_s)] = 2.0 * tun.slack_weight
                H = H_s
                f = np.concatenate([f, np.full(n_s, tun.slack_linear_weight)])
                start = np.concatenate([start, np.zeros(n_s)])
        else:
            A_D, lo_all, hi_all, sense_all = mode["C_D"], lo_c, hi_c, mode["sense"]
        self._last_qp = {"A_D": A_D, "lo": lo_all, "hi": hi_all, "sense": sense_all, "D": D, "n_const": len(mode["lo"])}
        limit = tun.qp_iteration_limit
        result = _daqp_solve(H, f, A_D, lo_all, hi_all, sense_all, start, limit)
        if result["ok"] and len(self._omega_b):
            # lazy terminal set: the QP without Omega's rows is a relaxation; if its solution satisfies
            # them it is the solution, otherwise solve once more with all of them
            # checked on the 24 entries of Delta x_tilde_{N_p} = T_e[N_p] v (H_Omega: 24 columns) rather than
            # on the rows' (n_v columns) split into D and F: a third of the products (issue 15)
            # v_check = v_bar with v_D from the solution (the slacks are not in Omega's rows), its
            # Delta x_tilde_{N_p} and the sufficient test's sum (`EmpcKernels.candidate`)
            v_check, x_N, l1 = self._kernels.candidate(result["w"], v_bar, D)
            if not self._inside_terminal_set(x_N, l1):
                omega_hi = self._omega_b - mode["O_F"] @ v_F
                first, first_cpu = result["qp_time_s"], result["qp_cpu_s"]
                result = _daqp_solve(
                    H,
                    f,
                    np.vstack([A_D, np.hstack([O_D, np.zeros((len(O_D), n_s))]) if n_s else O_D]),
                    np.concatenate([lo_all, np.full(len(omega_hi), -INFINITE_BOUND)]),
                    np.concatenate([hi_all, omega_hi]),
                    np.concatenate([sense_all, np.full(len(omega_hi), SOFT, dtype=np.int32)]),
                    result["w"],
                    limit,
                )
                result["qp_time_s"] += first
                result["qp_cpu_s"] += first_cpu
                result["terminal_rows"] = True
        if result["ok"]:
            if len(self._omega_b) and not result.get("terminal_rows"):
                v = v_check  # the candidate checked above: the solution
            else:
                v = v_bar.copy()
                v[D] = result["w"][: len(D)]
            result["v"] = v
            # the vehicle's slack (the first group; the goal's alone when the vehicle has no rows: then 0)
            result["no_fly_slack_m"] = float(result["w"][len(D)]) if body_rows else 0.0
        return result


def _daqp_solve(H, f, A, lo, hi, sense, start, iter_limit: int = 2000) -> dict:
    """One DAQP solve from the primal start; {"ok", "w", "detail", "qp_time_s", "qp_cpu_s", "iterations"} or,
    failed, {"ok": False, "status", "qp_time_s", "qp_cpu_s"[, "iterations"]} (wall and thread CPU time [s])."""
    import daqp

    c0 = time.thread_time()  # read before the wall clock starts: the wall span does not include it
    t0 = time.perf_counter()
    try:
        w, _, exitflag, info = daqp.solve(
            H,
            f,
            A,
            np.minimum(hi, INFINITE_BOUND),
            np.maximum(lo, -INFINITE_BOUND),
            sense,
            iter_limit=iter_limit,
            primal_start=start,
        )
    except Exception as exc:  # noqa: BLE001 - a solver error never stops a flight
        return {
            "ok": False,
            "status": f"error: {exc}",
            "qp_time_s": time.perf_counter() - t0,
            "qp_cpu_s": time.thread_time() - c0,
        }
    qp_time = time.perf_counter() - t0
    qp_cpu = time.thread_time() - c0
    iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
    if int(exitflag) not in _DAQP_OK or not np.isfinite(w).all():
        return {
            "ok": False,
            "status": f"daqp exitflag {exitflag}",
            "qp_time_s": qp_time,
            "qp_cpu_s": qp_cpu,
            "iterations": iterations,
        }
    return {
        "ok": True,
        "w": np.asarray(w, dtype=float),
        "detail": _DAQP_OK[int(exitflag)],
        "qp_time_s": qp_time,
        "qp_cpu_s": qp_cpu,
        "iterations": iterations,
    }

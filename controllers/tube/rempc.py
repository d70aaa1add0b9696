"""The robust tube-based economic MPC (4.3, 4.4.6, Algorithm 4.3) as the outer-loop policy.

The RMPC's tube (K(zeta) of (4.66), reachable sets (4.70), tightened constraints (4.75), (4.77) and
terminal set Omega ⊖ R_Np (4.79)) around an economic nominal controller: the collision-free
trajectory xi^goal_{k+1..k+N_p} is a decision variable, the nominal tracks it (errors Delta x_tilde
(4.119) are positions relative to xi^goal, velocities relative to the reference), and the cost
(4.82) adds the attractive potential kappa |xi^goal - xi^tr|^2 and, for the obstacles switched on by
chi_l (4.83), the repulsive potential lambda (1/d_l - 1/d_l^*)^2 (zero beyond d_l^*, as (4.7)) of
the nominal position; no-fly zones (4.80)-(4.81) keep the nominal position (tightened by the tube's
planar extent) and xi^goal out of every obstacle. kappa = 0.1, lambda = 15, d^* = 0.5 (each
obstacle's own), c = 10, N_p = 10, N_c = 5 (4.4.6).

Decisions (README, "Tube-based MPC"):

- **Nominal dynamics.** The thesis writes the model constraint (4.73) in the goal-relative error,
  which lets the nominal position jump with xi^goal. Here the nominal's physical error is kept
  relative to the reference (the model is linearised along it) and the goal offsets
  delta_i = xi^goal_i - xi^tr_i enter the cost, the constraints and the integral
  int(x - x^goal) only: the nominal moves as the model says and chases the goal.
- **Planar obstacles.** Every obstacle is cut by the flight plane as a disc: spheres and cylinders by
  their radius (the largest cut, which also covers the hanging load), prisms by their circumscribed
  circle; the nominal's rows keep the aircraft's bounding ball (`Vehicle.body`: B, the rotor centres
  and propellers) out of them. The discs are full height: the REMPC, planar, goes round an obstacle that lies below
  the path (which the load would hit) instead of over it. chi_l looks at the reference over [k, k + c N_p] (not only its last point), so an obstacle
  stays switched on while it is passed (as `controllers.economic.empc`).
- **Solver.** The problem is nonconvex (potentials, no-fly zones). Default (`solver="sqp"`): a
  sequential QP on DAQP, at most `sqp_iterations` QPs per step, warm-started from the shifted plan:
  the quadratic cost exact, the repulsive potentials by Gauss-Newton, each no-fly zone by a
  halfspace n . (p - c) >= r (+ the aircraft's radius and the tube's planar extent for the nominal;
  these rows share one slack with an exact penalty, as the EMPC's) with n radial beside or
  past the disc and lateral (side chosen once per obstacle and direction of travel) ahead of it; any unit n excludes the
  disc, so every iterate keeps the predicted points near a disc (within r + d* + `nofly_range` at
  the linearisation point) out of it, and the lateral choice avoids the stop-in-front deadlock
  of tangent planes. `solver="ipopt"`: IPOPT on the CasADi NLP (exact Hessian, warm start), kept for
  comparison (slower, with failures, see README). A failed solve (the first QP, or IPOPT without
  success) applies the shifted previous plan and is counted (`solver_failures`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from controllers.base import Diagnostics, Status
from controllers.economic.potentials import repulsive_potential
from controllers.linear.qp import finite_bounds, make_backend
from controllers.sets import tightened_bounds
from controllers.tube.design import TubeDesign, TubeTuning
from controllers.tube.outer_model import OuterModel, ix, vertex_weights
from controllers.tube.outer_policy import OuterCommand, OuterState, outer_reference
from controllers.tube.rmpc import TubeCore
from plant.vehicle import Vehicle

POS = [ix("x"), ix("y")]
SIDE_CONE_RAD = np.pi / 4  # directions of travel within this angle share their side of an obstacle [rad]
INT = [ix("int_x"), ix("int_y")]


@dataclasses.dataclass(frozen=True)
class Disc:
    """A planar obstacle: centre_xy (2,) [m], radius [m], safe distance d_star [m] (a vertical
    cylinder without ends, the shape `controllers.economic.potentials` knows as "cylinder")."""

    centre_xy: np.ndarray
    radius: float
    d_star: float
    z_min: float = -np.inf
    z_max: float = np.inf
    kind: str = "cylinder"


def planar_obstacles(obstacles: Sequence) -> tuple[Disc, ...]:
    """The discs of the obstacles in the flight plane (see the module docstring)."""
    out = []
    for ob in obstacles:
        if ob.kind == "sphere":
            out.append(Disc(np.asarray(ob.centre[:2], dtype=float), float(ob.radius), float(ob.d_star)))
        elif ob.kind == "cylinder":
            out.append(Disc(np.asarray(ob.centre_xy, dtype=float), float(ob.radius), float(ob.d_star)))
        elif ob.kind == "prism":
            v = np.asarray(ob.vertices_xy, dtype=float)
            c = v.mean(axis=0)
            out.append(Disc(c, float(np.max(np.linalg.norm(v - c, axis=1))), float(ob.d_star)))
        else:
            raise ValueError(f"unknown obstacle kind {ob.kind!r}")
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class RempcTuning(TubeTuning):
    """`TubeTuning` with the REMPC's horizons and potentials (4.4.6)."""

    N_p: int = 10
    N_c: int = 5
    kappa: float = 0.1
    lam: float = 15.0
    c_scale: int = 10
    solver: str = "sqp"  # "sqp" (sequential QP on DAQP) or "ipopt" (CasADi nlpsol)
    sqp_iterations: int = 3  # QPs per step at most
    ipopt_max_iter: int = 60
    nofly_range: float = 1.0  # no-fly rows only for points within r + margin + this of an obstacle [m]
    slack_weight: float = 1e4  # quadratic weight rho_2 of the no-fly rows' shared slack [1/m^2] (sqp)
    slack_linear_weight: float = 1e4  # linear weight rho_1 of that slack [1/m] (sqp)


class Rempc(TubeCore):
    """The REMPC outer-loop policy (Algorithm 4.3): `update(state, reference) -> OuterCommand`."""

    name = "rempc"

    def __init__(
        self,
        vehicle: Vehicle,
        tuning: RempcTuning = RempcTuning(),
        obstacles: Sequence = (),
        model: OuterModel | None = None,
        design: TubeDesign | None = None,
        cache_dir: Path | None = None,
    ):
        super().__init__(vehicle, tuning, model=model, design=design, cache_dir=cache_dir)
        self.obstacles = planar_obstacles(obstacles)
        self._disc_table = (  # centres (L, 2), radii (L,), d_l^* (L,) of the discs, for `_switched_on`
            np.array([ob.centre_xy for ob in self.obstacles]).reshape(-1, 2),
            np.array([ob.radius for ob in self.obstacles], dtype=float),
            np.array([ob.d_star for ob in self.obstacles], dtype=float),
        )
        # the nominal B keeps the aircraft's bounding ball (its body points: B, the rotor centres with the
        # propellers) out of every disc; the load, hanging below B, stays within it up to a swing of that radius
        self.body_radius = vehicle.body.bounding_radius
        self._n_w = (tuning.N_c + tuning.N_p) * self.m
        self._n_terminal = self.design.Omega_H.shape[0]
        self._solver = None
        if tuning.solver == "ipopt":
            self._build()
        elif tuning.solver != "sqp":
            raise ValueError(f"unknown REMPC solver {tuning.solver!r}; choose sqp or ipopt")
        self._sides = {}
        self._delta0 = np.zeros(2)
        self._w = np.zeros(self._n_w)
        self._cache_dir = cache_dir
        # formed at first use from the horizons and weights: `_toeplitz_index`, `_state_weights`, `_goal_map`
        self._toeplitz = self._weights_stack = self._goal_S = None

    def with_obstacles(self, obstacles: Sequence) -> Rempc:
        """A REMPC for other obstacles that shares this one's outer model and tube design (they do not
        depend on the obstacles): building it takes a millisecond, not the design's seconds."""
        return Rempc(
            self.vehicle,
            self.tuning,
            obstacles=obstacles,
            model=self.model,
            design=self.design,
            cache_dir=self._cache_dir,
        )

    # ------------------------------------------------------------------ the NLP (4.84)
    def _build(self) -> None:
        tu = self.tuning
        N, Nc, n, m, L = tu.N_p, tu.N_c, self.n, self.m, len(self.obstacles)
        A_v = [v.A for v in self.model.vertices]
        B_v = [v.B for v in self.model.vertices]
        c = ca.SX.sym("c", Nc * m)
        delta = ca.SX.sym("delta", N * m)  # xi^goal_{k+i} - xi^tr_{k+i}, i = 1..N
        x0 = ca.SX.sym("x0", n)  # nominal: physical error vs xi^tr (8), integral vs xi^goal (2)
        d0 = ca.SX.sym("delta0", m)
        iota = ca.SX.sym("iota", N, 4)
        K0 = ca.SX.sym("K0", m, n)
        xi_tr = ca.SX.sym("xi_tr", N + 1, m)
        chi = ca.SX.sym("chi", max(L, 1))
        Q, R, P = ca.DM(self.Q), ca.DM(self.R), ca.DM(self.P)
        J = 0
        nofly, goal_rows, inputs, states = [], [], [], []
        x = x0
        d_prev = d0
        for i in range(N):
            A = sum(iota[i, j] * A_v[j] for j in range(4))
            B = sum(iota[i, j] * B_v[j] for j in range(4))
            x_t = ca.vertcat(x[0] - d_prev[0], x[1] - d_prev[1], x[2:])  # Delta x_tilde_i (4.119)
            g = ca.mtimes(K0, x_t) + (c[i * m : (i + 1) * m] if i < Nc else 0)
            inputs.append(g)
            if i > 0:
                J += ca.bilin(Q, x_t, x_t)
            J += ca.bilin(R, g, g)
            x_next = ca.mtimes(A, x) + ca.mtimes(B, g)
            x_next[INT[0]] -= tu.period_s * d_prev[0]  # int(x - x^goal): the goal offset's share
            x_next[INT[1]] -= tu.period_s * d_prev[1]
            d_i = delta[i * m : (i + 1) * m]
            x = x_next
            d_prev = d_i
            x_t_next = ca.vertcat(x[0] - d_i[0], x[1] - d_i[1], x[2:])
            states.append(x_t_next)
            J += tu.kappa * ca.sumsqr(d_i)
            xi_nom = xi_tr[i + 1, :].T + x[:2]
            xi_goal = xi_tr[i + 1, :].T + d_i
            for l, ob in enumerate(self.obstacles):
                J += 2.0 * chi[l] * repulsive_potential(xi_nom, [ob], tu.lam)
                cen = ca.DM(ob.centre_xy)
                nofly.append(ca.sumsqr(xi_nom - cen))
                goal_rows.append(ca.sumsqr(xi_goal - cen))
        J += ca.bilin(P, states[-1], states[-1])
        terminal = ca.mtimes(ca.DM(self.design.Omega_H), states[-1])
        g_all = ca.vertcat(*inputs, *states, terminal, *nofly, *goal_rows)
        w = ca.vertcat(c, delta)
        p = ca.vertcat(x0, d0, ca.vec(iota), ca.vec(K0), ca.vec(xi_tr), chi)
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": tu.ipopt_max_iter,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_init": 1e-2,
        }
        self._solver = ca.nlpsol("rempc", "ipopt", {"x": w, "p": p, "f": J, "g": g_all}, opts)

    def rest_problem(self, rest_points: np.ndarray) -> str | None:
        """Why the REMPC cannot fly a reference that rests at `rest_points` (n, 3) [m] (its start, its
        holds, its end), or None: the REMPC avoids obstacles in the plane only (its cascade holds the
        altitude), so it cannot hold a point over or under an obstacle (within the disc grown by the
        aircraft's radius), which the EMPC can."""
        for l, ob in enumerate(self.obstacles):
            gap = np.linalg.norm(np.asarray(rest_points)[:, :2] - ob.centre_xy, axis=1) - ob.radius - self.body_radius
            inside = np.flatnonzero(gap < 0.0)
            if len(inside):
                p = np.asarray(rest_points)[inside[0]]
                return (
                    f"rempc: the reference rests at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m over or under obstacles[{l}] "
                    f"(within {-gap[inside[0]]:.2f} m of its planar disc grown by the aircraft's radius); the REMPC avoids "
                    "obstacles in the plane only (it cannot climb over them) and cannot hold that point"
                )
        return None

    def reset(self, state: OuterState, reference) -> None:
        self._delta0 = np.zeros(2)  # xi^goal_0 = xi^tr_0, before the nominal starts from the error (TubeCore.reset)
        super().reset(state, reference)
        self._sides = {}
        self._w = np.zeros(self._n_w)

    def error_state(self, state: OuterState, ref_xy: np.ndarray) -> np.ndarray:
        """Delta x_tilde_k (4.119): positions against xi^goal_k = xi^tr_k + delta_0, integral of that."""
        dx = super().error_state(state, ref_xy)
        dx[POS] -= self._delta0
        return dx

    def update(self, state: OuterState, reference) -> OuterCommand:
        t0 = time.perf_counter()
        tu = self.tuning
        N, m = tu.N_p, self.m
        ref = outer_reference(reference, state.t, self.period_s, N + 1)
        zeta, A, B, K = self.models(ref, N)
        dx = self.error_state(state, ref[0])
        # the nominal in the NLP's coordinates: physical error vs xi^tr, integral vs xi^goal
        x0 = self._nominal.copy()
        x0[POS] += self._delta0
        A_K = A + np.matmul(B, K)
        tight = tightened_bounds(A_K, K, self.W, self.E, self.V)
        b_term = self.design.Omega_b - tight.R_N.support_rows(self.design.Omega_H)
        if self.obstacles:
            ahead = outer_reference(reference, state.t, self.period_s, tu.c_scale * N + 1)[:, 0, :]
            chi = self._switched_on(ahead)
        else:
            chi = np.zeros(1)
        # no-fly (4.80) for the nominal, tightened by the tube's planar extent; (4.81) for the goal
        extent = np.linalg.norm(self.E.upper[POS] - tight.state_upper[:, POS], axis=1)  # |h_R_i| in x, y
        plan = self._affine_plan(x0, A[0], B[0], K[0])
        if tu.solver == "ipopt":
            w, ok, detail, iterations, solve_time, solve_cpu = self._solve_ipopt(
                x0, zeta, K[0], ref, chi, tight, b_term, extent
            )
        else:
            w, ok, detail, iterations, solve_time, solve_cpu = self._solve_sqp(plan, ref, chi, tight, b_term, extent)
        if ok:
            status, detail = Status.OPTIMAL, ""
        else:
            self._failures += 1
            w = self._shifted(self._w)
            status = Status.FALLBACK
        predicted = plan.states_a + plan.states_S @ w
        c = w[: tu.N_c * m]
        delta = w[tu.N_c * m :].reshape(N, m)
        x_t0 = self._nominal  # Delta x_tilde^nom_k (goal-relative positions)
        g0 = K[0] @ x_t0 + c[:m]
        Upsilon, dU, e, clipped = self.finish(dx, g0, K[0], zeta[0])
        goal_now = ref[0, 0, :] + self._delta0
        outer_plan = self.plan(
            ref[1:, 0, :], plan.pos_a + plan.pos_S @ w, tight, goal_xy=np.vstack([goal_now, ref[1:, 0, :] + delta])
        )
        step_time = time.perf_counter() - t0
        t_check, cpu_check = time.perf_counter(), time.thread_time()
        tube_check = self.tube.check(e)
        tube_check_s, tube_check_cpu_s = time.perf_counter() - t_check, time.thread_time() - cpu_check
        extra = {
            "nominal": x_t0.copy(),
            "error": dx,
            "mismatch": e,
            "g": g0,
            "Delta_Upsilon": dU,
            "zeta": zeta[0],
            "tube_containment": self.tube.containment,
            "tube_lower": tight.state_lower,
            "tube_upper": tight.state_upper,
            "nominal_predicted": predicted,
            "chi": chi,
            "saturations": self._saturations,
        }
        # end of step: nominal (in tr-relative coordinates), goal x_k^goal = x_{k+1}^goal, integrals
        x_next = A[0] @ x0 + B[0] @ g0
        x_next[INT] -= tu.period_s * self._delta0
        dx_tr = dx.copy()  # the measured error against xi^tr (the model's coordinates)
        dx_tr[POS] += self._delta0
        self._integral = self.integrate(dx_tr, dU, A[0], B[0]) - tu.period_s * self._delta0
        self.tube.advance(A[0] + B[0] @ K[0])
        self._delta0 = delta[0].copy()
        x_next[POS] -= self._delta0
        self._nominal = x_next
        self._w = self._shifted(w)
        diagnostics = Diagnostics(
            status=status,
            detail=detail,
            iterations=iterations,
            step_time_s=step_time,
            solve_time_s=solve_time,
            solve_cpu_s=solve_cpu,
            solver_failures=self._failures,
            raw_limit_violation=clipped,
            in_tube=tube_check.in_reachable_set,
            tube_check=tube_check,
            extra=extra,
        )
        return OuterCommand(
            Upsilon=Upsilon,
            diagnostics=diagnostics,
            plan=outer_plan,
            check_time_s=tube_check_s,
            check_cpu_s=tube_check_cpu_s,
        )

    # ------------------------------------------------------------------ the plan as affine maps of w
    def _affine_plan(self, x0: np.ndarray, A0: np.ndarray, B0: np.ndarray, K0: np.ndarray) -> AffinePlan:
        """Every predicted quantity as a + S w, w = [c_0..c_{N_c-1}, delta_1..delta_{N_p}] (numpy).

        x_i: the nominal (physical error vs xi^tr, integral vs xi^goal); x_tilde_i = x_i with the
        goal offset delta_i taken off the positions (4.119); g_i = K0 x_tilde_i + c_i (c_i = 0 for
        i >= N_c); x_{i+1} = A0 x_i + B0 g_i, int(x - x^goal) less T_s delta_i.

        The horizon's model is the one at zeta_k for every step (`TubeCore.models`), so the recursion
        is x_{i+1} = A_cl x_i + B0 c_i + G d_i with A_cl = A0 + B0 K0 and G = -B0 K0[:, POS] - T_s E_int
        (d_0 = delta_0, d_i = delta_i): the maps are block Toeplitz in the powers A_cl^j, formed with a
        dozen array operations instead of the step-by-step recursion (issue 15, docs/decisions.md).
        """
        tu = self.tuning
        N, Nc, n, m = tu.N_p, tu.N_c, self.n, self.m
        nw = self._n_w
        idx = self._toeplitz_index()
        A_cl = A0 + B0 @ K0
        G = -B0 @ K0[:, POS]
        G[INT] -= tu.period_s * np.eye(m)
        powers = np.empty((N, n, n))  # A_cl^0 .. A_cl^{N-1}
        powers[0] = np.eye(n)
        for j in range(1, N):
            np.matmul(A_cl, powers[j - 1], out=powers[j])
        PB, PG = powers @ B0, powers @ G  # (N, n, m): A_cl^j B0, A_cl^j G
        # x_i = A_cl^i x0 + A_cl^{i-1} G delta_0 + sum_j A_cl^{i-1-j} (B0 c_j + G delta_j), i = 0..N
        x_S = np.zeros((N + 1, n, nw))
        blocks = x_S.reshape(N + 1, n, nw // m, m)
        blocks[idx["c_step"], :, idx["c_block"], :] = PB[idx["c_power"]]
        blocks[idx["d_step"], :, idx["d_block"], :] = PG[idx["d_power"]]
        x_a = np.empty((N + 1, n))
        x_a[0] = x0
        x_a[1:] = A_cl @ powers @ x0 + PG @ self._delta0
        # x_tilde_i = x_i - E_pos d_i; g_i = K0 x_tilde_i + c_i
        xt_a, xt_S = x_a.copy(), x_S.copy()
        xt_a[0, POS] -= self._delta0
        xt_S[idx["d_all"], POS[0], idx["d_col_x"]] -= 1.0
        xt_S[idx["d_all"], POS[1], idx["d_col_x"] + 1] -= 1.0
        g_a = xt_a[:N] @ K0.T
        g_S = K0 @ xt_S[:N]
        g_S.reshape(N, m, nw // m, m)[np.arange(Nc), :, np.arange(Nc), :] += np.eye(m)
        return AffinePlan(xt_a[1:], xt_S[1:], g_a, g_S, x_a[1:, POS], x_S[1:, POS])

    def _toeplitz_index(self) -> dict:
        """Index arrays of `_affine_plan`'s block Toeplitz maps (horizons only; formed once)."""
        if self._toeplitz is None:
            N, Nc, m = self.tuning.N_p, self.tuning.N_c, self.m
            c = [(i, j, i - 1 - j) for i in range(1, N + 1) for j in range(min(i, Nc))]  # x_i <- c_j
            d = [(i, Nc + j - 1, i - 1 - j) for i in range(1, N + 1) for j in range(1, i)]  # x_i <- delta_j
            d_all = np.arange(1, N + 1)  # x_tilde_i <- -delta_i (i >= 1)
            self._toeplitz = {
                "c_step": np.array([s for s, _, _ in c]),
                "c_block": np.array([b for _, b, _ in c]),
                "c_power": np.array([p for _, _, p in c]),
                "d_step": np.array([s for s, _, _ in d], dtype=int),
                "d_block": np.array([b for _, b, _ in d], dtype=int),
                "d_power": np.array([p for _, _, p in d], dtype=int),
                "d_all": d_all,
                "d_col_x": (Nc + d_all - 1) * m,
            }
        return self._toeplitz

    def _solve_sqp(self, plan: AffinePlan, ref, chi, tight, b_term, extent):
        """Sequential QP on DAQP: quadratic cost exact, repulsive potentials by Gauss-Newton, no-fly
        zones by halfspaces outside each disc (see `_normals`; a convex inner approximation of the free
        space near the obstacle). Returns (w, ok, detail, QP iterations, time inside DAQP [s]: its
        set-up (factorisation) and its solves, this thread's CPU time over the same spans [s]).

        The forming is batched (issue 15): the convex cost is one product of the stacked maps with
        their weighted copies, H = 2 S^T W S and f = 2 S^T W a over the inputs g_i (R) and the states
        (Q, P last); the Gauss-Newton terms and the no-fly rows of each obstacle are one product each
        over its active or near points."""
        tu = self.tuning
        N, Nc, m = tu.N_p, tu.N_c, self.m
        nw = self._n_w
        xi_tr = ref[1:, 0, :]
        # ---- the convex part of the cost and the linear constraints (fixed over the iterations)
        S_cost = np.concatenate([plan.g_S.reshape(-1, nw), plan.states_S.reshape(-1, nw)])
        a_cost = np.concatenate([plan.g_a.ravel(), plan.states_a.ravel()])
        WS = np.concatenate(
            [(self.R @ plan.g_S).reshape(-1, nw), (self._state_weights() @ plan.states_S).reshape(-1, nw)]
        )
        H = 2.0 * (S_cost.T @ WS)
        f = 2.0 * (WS.T @ a_cost)
        H[Nc * m :, Nc * m :] += 2.0 * tu.kappa * np.eye(N * m)
        H_O = self.design.Omega_H
        A_fixed = np.concatenate([S_cost, H_O @ plan.states_S[-1]])
        lo_fixed = np.concatenate(
            [
                tight.input_lower.ravel() - plan.g_a.ravel(),
                tight.state_lower.ravel() - plan.states_a.ravel(),
                np.full(len(b_term), -np.inf),
            ]
        )
        hi_fixed = np.concatenate(
            [
                tight.input_upper.ravel() - plan.g_a.ravel(),
                tight.state_upper.ravel() - plan.states_a.ravel(),
                b_term - H_O @ plan.states_a[-1],
            ]
        )
        goal_S = self._goal_map()
        w_bar = self._shifted(self._w) if np.any(self._w) else np.zeros(nw)
        ok_any, iterations, detail, w_best, solve_time, solve_cpu = False, 0, "", w_bar, 0.0, 0.0
        for _ in range(tu.sqp_iterations):
            xi_nom = xi_tr + plan.pos_a + plan.pos_S @ w_bar  # (N, 2)
            xi_goal = xi_tr + (goal_S @ w_bar)
            H_k, f_k = H.copy(), f.copy()
            extra_rows, extra_lo = [], []
            nonlinear = False  # any linearised term: potentials or no-fly rows
            for l, ob in enumerate(self.obstacles):
                if chi[l]:
                    r, J = _disc_residuals(xi_nom, ob)  # (N,), (N, 2)
                    active = np.flatnonzero(r != 0.0)
                    if len(active):
                        nonlinear = True
                        g_rows = np.einsum("ij,ijk->ik", J[active], plan.pos_S[active])  # dr/dw
                        H_k += 2.0 * tu.lam * (g_rows.T @ g_rows)
                        f_k += 2.0 * tu.lam * (g_rows.T @ (r[active] - g_rows @ w_bar))
                # (4.80) nominal, tightened by the tube; (4.81) goal
                for points, S_all, a_all, rho in (
                    (xi_nom, plan.pos_S, xi_tr + plan.pos_a, ob.radius + self.body_radius + extent),
                    (xi_goal, goal_S, xi_tr, np.full(N, ob.radius)),
                ):
                    normals, near = self._normals(points, ob, ref[1:, 1, :], l)
                    if np.any(near):
                        n_near = normals[near]
                        extra_rows.append(np.einsum("ij,ijk->ik", n_near, S_all[near]))
                        extra_lo.append(rho[near] + np.einsum("ij,ij->i", n_near, ob.centre_xy - a_all[near]))
            n_fixed = len(A_fixed)
            if extra_rows:
                # the no-fly rows share one slack sigma >= 0 with the exact penalty rho_1 sigma + rho_2 sigma^2
                # (no violation while a plan without one exists): with the aircraft's radius in the discs a
                # plan that turns aside only within the horizon would otherwise make the QP infeasible
                extra = np.concatenate(extra_rows)
                n_extra = len(extra)
                A_qp = np.zeros((n_fixed + n_extra + 1, nw + 1))
                A_qp[:n_fixed, :nw] = A_fixed
                A_qp[n_fixed : n_fixed + n_extra, :nw] = extra
                A_qp[n_fixed:, nw] = 1.0
                lo = np.concatenate([lo_fixed, np.concatenate(extra_lo), [0.0]])
                hi = np.concatenate([hi_fixed, np.full(n_extra + 1, np.inf)])
                H_qp = np.zeros((nw + 1, nw + 1))
                H_qp[:nw, :nw] = 0.5 * (H_k + H_k.T)
                H_qp[nw, nw] = 2.0 * tu.slack_weight
                f_k = np.concatenate([f_k, [tu.slack_linear_weight]])
            else:
                A_qp, lo, hi, H_qp = A_fixed, lo_fixed, hi_fixed, 0.5 * (H_k + H_k.T)
            qp = make_backend("daqp")
            lo, hi = finite_bounds(lo, hi)
            c_setup = time.thread_time()
            t_setup = time.perf_counter()
            qp.setup(H_qp, A_qp, lo, hi)  # DAQP's factorisation and transform of the rows: solver time
            solve_time += time.perf_counter() - t_setup
            solve_cpu += time.thread_time() - c_setup
            result = qp.solve(f_k, lo, hi)
            iterations += 1
            solve_time += result.solve_time_s
            solve_cpu += result.solve_cpu_s or 0.0
            if not result.ok:
                detail = result.status
                break
            z = result.z[:nw]
            step = z - w_bar
            w_bar, w_best, ok_any = z, z, True
            if not (nonlinear or extra_rows) or np.max(np.abs(step)) < 1e-4:
                break  # a convex QP (nothing linearised) is solved exactly by one iteration
        return w_best, ok_any, detail, iterations, solve_time, solve_cpu

    def _state_weights(self) -> np.ndarray:
        """(N_p, n, n): the weights Q of the predicted states, P of the last (formed once)."""
        if self._weights_stack is None:
            N = self.tuning.N_p
            self._weights_stack = np.array([self.P if i == N - 1 else self.Q for i in range(N)])
        return self._weights_stack

    def _goal_map(self) -> np.ndarray:
        """(N_p, m, n_w): xi^goal_{k+i} - xi^tr_{k+i} = delta_i as a map of w (formed once)."""
        if self._goal_S is None:
            tu, m = self.tuning, self.m
            goal_S = np.zeros((tu.N_p, m, self._n_w))
            for i in range(tu.N_p):
                goal_S[i, :, (tu.N_c + i) * m : (tu.N_c + i + 1) * m] = np.eye(m)
            self._goal_S = goal_S
        return self._goal_S

    def _normals(self, points: np.ndarray, ob: Disc, velocity: np.ndarray, l: int):
        """(normals (N, 2), near (N,)): unit normals of the no-fly halfspaces n . (p - c) >= rho for
        the points (N, 2) near disc `ob` (within r + d* + `nofly_range`; the others get no row).

        Beside or past the disc: the radial direction (the tangent halfspace). Ahead of it, along the
        reference's direction of travel t: the lateral direction on the side the plan is on, so that
        the halfspace asks to go round, never to stop in front. The side is chosen once per obstacle
        and direction of travel (`_side`) and kept while the reference travels that way: a path that
        comes back past the obstacle on another leg (a square round it) gets its own choice, not the
        first leg's, which there would ask for the far side of the disc.
        """
        v = points - ob.centre_xy
        dist = np.linalg.norm(v, axis=1)
        near = (dist <= ob.radius + ob.d_star + self.tuning.nofly_range) & (dist > 1e-9)
        normals = v / np.maximum(dist, 1e-9)[:, None]
        if not np.any(near):  # no row: the side is chosen only where a point is ahead and near
            return normals, near
        speed = np.linalg.norm(velocity, axis=1)
        ahead = near & (speed > 1e-3) & (np.einsum("ij,ij->i", v, velocity) < 0.0)
        for i in np.flatnonzero(ahead):
            t = velocity[i] / speed[i]
            lateral = t[0] * v[i, 1] - t[1] * v[i, 0]  # (t x v)_z: + left of the path
            normals[i] = self._side(l, t, lateral) * np.array([-t[1], t[0]])
        return normals, near

    def _side(self, l: int, t: np.ndarray, lateral: float) -> float:
        """The side (+1 left, -1 right of the direction of travel t, a unit 2-vector) on which the plan
        passes obstacle l: the one chosen for a direction within `SIDE_CONE_RAD` of t, else chosen now
        by the sign of `lateral` ((t x (p - c))_z of the first point ahead) and kept."""
        chosen = self._sides.setdefault(l, [])
        for t_s, side in chosen:
            if float(t_s @ t) >= np.cos(SIDE_CONE_RAD):
                return side
        side = 1.0 if lateral >= 0.0 else -1.0
        chosen.append((t.copy(), side))
        return side

    def _solve_ipopt(self, x0, zeta, K0, ref, chi, tight, b_term, extent):
        """IPOPT on the NLP built by `_build` (tuning.solver = "ipopt").
        Returns (w, ok, detail, iterations, time in the NLP solver [s], its thread CPU time [s])."""
        N = self.tuning.N_p
        lbg = np.concatenate(
            [
                tight.input_lower.ravel(),
                tight.state_lower.ravel(),
                np.full(self._n_terminal, -np.inf),
                np.array([(ob.radius + self.body_radius + r) ** 2 for r in extent for ob in self.obstacles]),
                np.array([ob.radius**2 for _ in range(N) for ob in self.obstacles]),
            ]
        )
        ubg = np.concatenate(
            [tight.input_upper.ravel(), tight.state_upper.ravel(), b_term, np.full(2 * N * len(self.obstacles), np.inf)]
        )
        iota = np.array([vertex_weights(z) for z in zeta])
        p = np.concatenate(
            [x0, self._delta0, iota.ravel(order="F"), K0.ravel(order="F"), ref[:, 0, :].ravel(order="F"), chi]
        )
        c_solve = time.thread_time()
        t_solve = time.perf_counter()
        sol = self._solver(x0=self._w, p=p, lbg=lbg, ubg=ubg)
        solve_time = time.perf_counter() - t_solve
        solve_cpu = time.thread_time() - c_solve
        stats = self._solver.stats()
        ok = bool(stats.get("success")) or stats.get("return_status") == "Solved_To_Acceptable_Level"
        detail = str(stats.get("return_status"))
        return np.asarray(sol["x"]).ravel(), ok, detail, int(stats.get("iter_count", 0)), solve_time, solve_cpu

    def _switched_on(self, ahead: np.ndarray) -> np.ndarray:
        """chi_l (4.83) as floats: 1 for every disc within d_l^* of any reference point `ahead` (n, 2), the
        distances of all discs in one batched call (the numbers of `potentials.obstacle_switch`)."""
        centres, radii, d_star = self._disc_table
        d = np.linalg.norm(ahead[None, :, :] - centres[:, None, :], axis=2) - radii[:, None]
        return (np.min(d, axis=1) <= d_star).astype(float)

    def _shifted(self, w: np.ndarray) -> np.ndarray:
        """The warm start / fallback: the plan shifted by one step (last entries repeated)."""
        tu, m = self.tuning, self.m
        c = w[: tu.N_c * m].reshape(tu.N_c, m)
        d = w[tu.N_c * m :].reshape(tu.N_p, m)
        c = np.vstack([c[1:], np.zeros((1, m))])
        d = np.vstack([d[1:], d[-1:]])
        return np.concatenate([c.ravel(), d.ravel()])


@dataclasses.dataclass(frozen=True)
class AffinePlan:
    """The REMPC's predictions as affine maps a + S w of its decision vector w (numpy).

    states: Delta x_tilde^nom_{k+1..k+N_p} (N, n) and (N, n, n_w); g: nominal inputs g_{k..k+N_p-1}
    (N, m), (N, m, n_w); pos: the nominal positions relative to xi^tr_{k+1..k+N_p} (N, 2), (N, 2, n_w).
    """

    states_a: np.ndarray
    states_S: np.ndarray
    g_a: np.ndarray
    g_S: np.ndarray
    pos_a: np.ndarray
    pos_S: np.ndarray


def _disc_residuals(points: np.ndarray, ob: Disc, d_floor: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Residuals r_i = 1/d_i - 1/d^* where d_i <= d^* (0 beyond) of the repulsive potential (4.82)
    (lambda r^2) at planar points (N, 2), and dr/dp (N, 2); d = |p - c| - radius, floored."""
    v = points - ob.centre_xy
    dist = np.linalg.norm(v, axis=1)
    d = dist - ob.radius
    r = np.zeros(len(points))
    J = np.zeros((len(points), 2))
    active = d <= ob.d_star
    d_eff = np.maximum(d[active], d_floor)
    r[active] = 1.0 / d_eff - 1.0 / ob.d_star
    unit = v[active] / np.maximum(dist[active], 1e-9)[:, None]
    J[active] = np.where((d[active] > d_floor)[:, None], -unit / d_eff[:, None] ** 2, 0.0)
    return r, J

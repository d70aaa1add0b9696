"""`tiltrotor bench versus`: the chapter 3 MPC step against other tools, all in one process run.

For each controller (lti-mpc, ltv-mpc) and mission (the thesis square; `--mission` adds others),
the states are recorded by flying the mission with the controller; our controller is stepped along
them (update + prepare, timed), and at each timed step the same problem (`StepProblem`: same
model, horizons, weights, constraints, terminal ingredients, the same state) is handed to peers,
each formulated as a user of that tool would write it: the sparse multistage MPC with states and
increments as variables, x_{i+1} = A_i x_i + B_i v_i, v_i = K_i x_i for i >= N_c (the tail policy of
our parametrisation, `controllers.linear.condensed`), cost sum |x_i|^2_Q + |v_i|^2_R, the input,
state-error and terminal rows:

- `cvxpy-osqp`, `cvxpy-clarabel`: cvxpy, the problem built anew every step (the usual cvxpy loop);
- `casadi-opti-<plugin>`: CasADi `Opti('conic')` built once with parameters (the step models, the
  state, the feed-forward), re-solved each step by a bundled QP solver (qpOASES, OSQP, HPIPM, ...);
  for HPIPM the same QP in the stage order its interface needs (`OptiHpipmPeer`);
- `do-mpc`: do-mpc's discrete model and MPC templates (time-varying parameters for the step
  models, IPOPT as do-mpc uses it), built once; with soft state rows, do-mpc's own soft constraints
  (its slacks, linear penalty rho_1), which are not our one-slack-per-coordinate penalty: where
  a row must be relaxed its first move may differ, and the row says by how much;
- `ours-osqp`: this project's condensed QP handed to OSQP (`controllers.linear.qp.OsqpBackend`).

With the chapter 3 MPCs' soft state rows (`controllers.linear.soft`) every peer writes the same
exact penalty (one slack per bounded coordinate, rho_1 sigma + 1/2 rho_2 sigma^2), except do-mpc.
Every peer's first move v_0 is compared with ours (delta_u_0); a row says how much it differs
(`first_move_max_abs_diff`, N and N m) and whether that is within `FIRST_MOVE_TOL`. The floor:
the QP solved with its optimal active set given (one KKT solve), and the arithmetic of forming the
problem (the products the LTV-MPC's preparation cannot avoid), both timed here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import sys
import time
import warnings

import numpy as np

from bridge.commands.bench import WARM_UP, load_average, machine

LOG = logging.getLogger(__name__)
FIRST_MOVE_TOL = 1e-3  # |v_0 - delta_u_0| allowed [N, N m]
CASADI_CONIC = ("qpoases", "osqp", "hpipm", "proxqp")


@contextlib.contextmanager
def _quiet_stdout():
    """Peers' C libraries print banners (qpOASES) and progress to file descriptor 1: send them to
    /dev/null so that `--json` prints one clean JSON object."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


# ---------------------------------------------------------------------- formulation helpers
def _bounded(sp) -> np.ndarray:
    return np.flatnonzero(np.isfinite(sp.x_min) | np.isfinite(sp.x_max))


def _soft(sp):
    """The exact penalty of the state rows as the peers write it (controllers.linear.soft): one slack
    per bounded coordinate over the horizon (and one for the terminal set), each in units of its
    bound, cost rho_1 sigma + 1/2 rho_2 sigma^2; None when the problem's rows are hard."""
    if sp.soft is None:
        return None
    _, _, _, rho_1, rho_2 = sp.soft
    b = _bounded(sp)
    scale = np.abs(sp.x_max[b])
    terminal_scale = None if sp.terminal is None else np.maximum(np.abs(sp.terminal[1]), 1e-6)
    return scale, terminal_scale, rho_1, rho_2


class CvxpyPeer:
    """cvxpy: the multistage QP built anew every step (as a cvxpy user writes the MPC loop)."""

    def __init__(self, solver: str):
        import cvxpy as cp

        self.cp = cp
        self.solver = solver
        self.name = f"cvxpy-{solver.lower()}"

    def solve(self, sp) -> np.ndarray:
        cp = self.cp
        N, n, m = sp.B.shape[0], sp.B.shape[1], sp.B.shape[2]
        X = cp.Variable((N, n))
        V = cp.Variable((N, m))
        cons = []
        for i in range(N):
            x_prev = sp.x_bar if i == 0 else X[i - 1]
            cons.append(X[i] == sp.A[i] @ x_prev + sp.B[i] @ V[i])
            if i >= sp.N_c:
                cons.append(V[i] == sp.K[i] @ x_prev)
        b = _bounded(sp)
        soft = _soft(sp)
        q, r = np.diag(sp.Q), np.diag(sp.R)
        cost = cp.sum(cp.square(X[: N - 1]) @ q) + cp.quad_form(X[N - 1], cp.psd_wrap(sp.Q_terminal))
        cost = cost + cp.sum(cp.square(V) @ r)
        if soft is None:
            cons += [X[:, b] <= np.tile(sp.x_max[b], (N, 1)), X[:, b] >= np.tile(sp.x_min[b], (N, 1))]
        else:
            scale, terminal_scale, rho_1, rho_2 = soft
            S = cp.Variable(len(b) + (sp.terminal is not None), nonneg=True)
            relax = cp.multiply(scale, S[: len(b)])
            for i in range(N):
                cons += [X[i, b] <= sp.x_max[b] + relax, X[i, b] >= sp.x_min[b] - relax]
            cost = cost + rho_1 * cp.sum(S) + 0.5 * rho_2 * cp.sum_squares(S)
        du = X[: sp.N_c, sp.du_slice]
        cons += [sp.u_tr + du <= np.tile(sp.u_max, (sp.N_c, 1)), sp.u_tr + du >= np.tile(sp.u_min, (sp.N_c, 1))]
        if sp.terminal is not None:
            bound = sp.terminal[1] if soft is None else sp.terminal[1] + terminal_scale * S[len(b)]
            cons.append(sp.terminal[0] @ X[N - 1] <= bound)
        problem = cp.Problem(cp.Minimize(cost), cons)
        if self.solver == "OSQP":
            problem.solve(solver=cp.OSQP, eps_abs=1e-7, eps_rel=1e-7, max_iter=200000, polish=True)
        else:
            problem.solve(solver=getattr(cp, self.solver))
        if V.value is None:
            raise RuntimeError(f"{self.name}: {problem.status}")
        return np.asarray(V.value[0])


def _set_step_values(peer, sp) -> None:
    """The step's parameters of an Opti peer (`OptiPeer`, `OptiHpipmPeer`): x_bar, the step models
    (A_i, B_i, K_i) and the feed-forward u_tr."""
    opti = peer.opti
    opti.set_value(peer.x0, sp.x_bar)
    for i in range(sp.B.shape[0]):
        opti.set_value(peer.A[i], sp.A[i])
        opti.set_value(peer.B[i], sp.B[i])
        opti.set_value(peer.K[i], sp.K[i])
    opti.set_value(peer.u_tr, sp.u_tr.T)


class OptiPeer:
    """CasADi Opti('conic') built once with parameters, re-solved each step by a bundled QP solver."""

    def __init__(self, plugin: str, sp):
        import casadi as ca

        self.ca = ca
        self.name = f"casadi-opti-{plugin}"
        N, n, m = sp.B.shape
        opti = ca.Opti("conic")
        X = opti.variable(n, N)
        V = opti.variable(m, N)
        self.x0 = opti.parameter(n)
        self.A = [opti.parameter(n, n) for _ in range(N)]
        self.B = [opti.parameter(n, m) for _ in range(N)]
        self.K = [opti.parameter(m, n) for _ in range(N)]
        self.u_tr = opti.parameter(m, sp.N_c)
        b = _bounded(sp)
        du = list(range(n))[sp.du_slice]
        soft = _soft(sp)
        cost = 0
        if soft is not None:
            scale, terminal_scale, rho_1, rho_2 = soft
            S = opti.variable(len(b) + (sp.terminal is not None))
            opti.subject_to(S >= 0)
            relax = scale * S[: len(b)]
            cost += rho_1 * ca.sum1(S) + 0.5 * rho_2 * ca.sumsqr(S)
        for i in range(N):
            x_prev = self.x0 if i == 0 else X[:, i - 1]
            opti.subject_to(X[:, i] == self.A[i] @ x_prev + self.B[i] @ V[:, i])
            if i >= sp.N_c:
                opti.subject_to(V[:, i] == self.K[i] @ x_prev)
            if soft is None:
                opti.subject_to(opti.bounded(sp.x_min[b], X[b, i], sp.x_max[b]))
            else:
                opti.subject_to(X[b, i] <= sp.x_max[b] + relax)
                opti.subject_to(X[b, i] >= sp.x_min[b] - relax)
            if i < sp.N_c:
                opti.subject_to(opti.bounded(sp.u_min, self.u_tr[:, i] + X[du, i], sp.u_max))
            W = sp.Q_terminal if i == N - 1 else sp.Q
            cost += X[:, i].T @ W @ X[:, i] + V[:, i].T @ sp.R @ V[:, i]
        if sp.terminal is not None:
            bound = sp.terminal[1] if soft is None else sp.terminal[1] + terminal_scale * S[len(b)]
            opti.subject_to(sp.terminal[0] @ X[:, N - 1] <= bound)
        opti.minimize(cost)
        options = {
            "qpoases": ({"printLevel": "none", "error_on_fail": False}, {}),
            "osqp": (
                {
                    "error_on_fail": False,
                    "osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 200000, "polishing": True},
                },
                {},
            ),
            "hpipm": ({"error_on_fail": False}, {}),
            "proxqp": ({"error_on_fail": False}, {}),
        }[plugin]
        opti.solver(plugin, *options)
        self.opti, self.V = opti, V

    def solve(self, sp) -> np.ndarray:
        opti = self.opti
        _set_step_values(self, sp)
        solution = opti.solve()
        return np.asarray(solution.value(self.V[:, 0])).ravel()


HPIPM_INF = 1e4  # what CasADi's HPIPM interface puts for an infinite bound (its default 1e8: see OptiHpipmPeer)


class OptiHpipmPeer:
    """CasADi Opti('conic') with HPIPM, the same QP written in the stage order HPIPM's interface needs.

    CasADi's HPIPM interface takes the QP as an optimal control problem: the variables stage by stage
    (x_0, u_0, x_1, u_1, ..., x_N), the rows of each stage after its dynamics rows x_{k+1} = A x_k +
    B u_k, and a Hessian without coupling between stages; `OptiPeer`'s formulation (all states, then
    all increments, one slack vector for the whole horizon) fails its structure check ("specified
    structure of A does not correspond to what the interface can handle"). Here: stage 0 has no state
    (x_bar is a parameter) and the input [v_0; sigma]; the slacks sigma are carried as states of every
    later stage (sigma_{k+1} = sigma_k); past the control horizon the tail policy v_i = K_i x_i is
    substituted (dynamics A_i + B_i K_i, cost x_i^T K_i^T R K_i x_i), so those stages have no input.
    The interface also bounds every variable, an infinite bound becoming its `inf` option: with the
    default 1e8 the complementarity residual of those bounds stays above HPIPM's tolerance and most
    steps end at its iteration limit (return status 1) with the solution reached; `HPIPM_INF` (1e4,
    three orders above any state, increment or slack of these problems) lets it converge (status 0).
    A step that does not converge is reported as failed with HPIPM's return status.
    """

    name = "casadi-opti-hpipm"

    def __init__(self, sp):
        import casadi as ca

        N, n, m = sp.B.shape
        opti = ca.Opti("conic")
        self.x0 = opti.parameter(n)
        self.A = [opti.parameter(n, n) for _ in range(N)]
        self.B = [opti.parameter(n, m) for _ in range(N)]
        self.K = [opti.parameter(m, n) for _ in range(N)]
        self.u_tr = opti.parameter(m, sp.N_c)
        b = _bounded(sp)
        du = list(range(n))[sp.du_slice]
        soft = _soft(sp)
        n_s = 0 if soft is None else len(b) + (sp.terminal is not None)
        u0 = opti.variable(m + n_s)  # stage 0: [v_0; sigma]
        V, s_prev, z_prev = [u0[:m]], u0[m:], self.x0
        cost, stage_rows = 0, []
        if soft is not None:
            scale, terminal_scale, rho_1, rho_2 = soft
            cost += rho_1 * ca.sum1(s_prev) + 0.5 * rho_2 * ca.sumsqr(s_prev)
            stage_rows.append(s_prev >= 0)
        for i in range(N):  # the dynamics rows of stage i -> i + 1, then the rows of stage i
            x_next = opti.variable(n + n_s)  # x_{i+1} = [z_{i+1}; sigma]
            z, s_next = x_next[:n], x_next[n:]
            if i < sp.N_c:
                z_pred = self.A[i] @ z_prev + self.B[i] @ V[i]
                cost += V[i].T @ sp.R @ V[i]
            else:
                z_pred = (self.A[i] + self.B[i] @ self.K[i]) @ z_prev
                cost += z_prev.T @ self.K[i].T @ sp.R @ self.K[i] @ z_prev
            opti.subject_to(x_next == ca.vertcat(z_pred, s_prev))
            for row in stage_rows:
                opti.subject_to(row)
            if i + 1 < min(N, sp.N_c):
                V.append(opti.variable(m))  # the input of stage i + 1
            W = sp.Q_terminal if i == N - 1 else sp.Q
            cost += z.T @ W @ z
            if soft is None:
                stage_rows = [opti.bounded(sp.x_min[b], z[b], sp.x_max[b])]
            else:
                relax = scale * s_next[: len(b)]
                stage_rows = [z[b] <= sp.x_max[b] + relax, z[b] >= sp.x_min[b] - relax]
            if i < sp.N_c:
                stage_rows.append(opti.bounded(sp.u_min, self.u_tr[:, i] + z[du], sp.u_max))
            if i == N - 1 and sp.terminal is not None:
                bound = sp.terminal[1] if soft is None else sp.terminal[1] + terminal_scale * s_next[len(b)]
                stage_rows.append(sp.terminal[0] @ z <= bound)
            z_prev, s_prev = z, s_next
        for row in stage_rows:  # the last stage's rows
            opti.subject_to(row)
        opti.minimize(cost)
        opti.solver("hpipm", {"error_on_fail": False, "inf": HPIPM_INF, "hpipm": {"iter_max": 100}}, {})
        self.opti, self.V = opti, V

    def solve(self, sp) -> np.ndarray:
        opti = self.opti
        _set_step_values(self, sp)
        try:
            solution = opti.solve()
        except RuntimeError:
            stats = opti.stats()
            raise RuntimeError(
                f"HPIPM return status {stats.get('return_status')} after {stats.get('iter_count')} iterations"
            ) from None
        v0 = np.asarray(solution.value(self.V[0])).ravel()
        return v0


class DoMpcPeer:
    """do-mpc: its discrete model and MPC templates, the step models as time-varying parameters."""

    name = "do-mpc"

    def __init__(self, sp):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
        N, n, m = sp.B.shape
        model = do_mpc.model.Model("discrete")
        x = model.set_variable("_x", "x", shape=(n, 1))
        v = model.set_variable("_u", "v", shape=(m, 1))
        A = model.set_variable("_tvp", "A", shape=(n, n))
        B = model.set_variable("_tvp", "B", shape=(n, m))
        K = model.set_variable("_tvp", "K", shape=(m, n))
        tail = model.set_variable("_tvp", "tail")  # 1 for stages >= N_c: v = K x
        head = model.set_variable("_tvp", "head")  # 1 for stages < N_c: the input rows
        u_tr = model.set_variable("_tvp", "u_tr", shape=(m, 1))
        last = model.set_variable("_tvp", "last")  # 1 at stage N_p - 1: the terminal rows on x_N
        model.set_rhs("x", A @ x + B @ v)
        model.set_expression("stage", x.T @ sp.Q @ x + v.T @ sp.R @ v)
        model.set_expression("terminal", x.T @ sp.Q_terminal @ x)
        du = list(range(n))[sp.du_slice]
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = N
        mpc.settings.t_step = 0.012
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0, "ipopt.tol": 1e-10}
        mpc.set_objective(lterm=model.aux["stage"], mterm=model.aux["terminal"])
        residual = v - K @ x
        mpc.set_nl_cons("tail_hi", tail * residual, ub=0)
        mpc.set_nl_cons("tail_lo", -tail * residual, ub=0)
        u_next = u_tr + x[du] + v  # u_{k+j} = u_tr + du part of x_{j+1} = u_tr + du_j-1 + v_j
        mpc.set_nl_cons("u_hi", head * (u_next - sp.u_max), ub=0)
        mpc.set_nl_cons("u_lo", head * (sp.u_min - u_next), ub=0)
        b = _bounded(sp)
        soft = _soft(sp)
        if soft is None:
            lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
            lower[b], upper[b] = sp.x_min[b], sp.x_max[b]
            mpc.bounds["lower", "_x", "x"] = lower
            mpc.bounds["upper", "_x", "x"] = upper
        else:  # do-mpc's own soft constraints: its slacks (per constraint) with a linear penalty rho_1
            scale, terminal_scale, rho_1, _ = soft
            for name, expr in (("x_hi", (x[b] - sp.x_max[b]) / scale), ("x_lo", (sp.x_min[b] - x[b]) / scale)):
                mpc.set_nl_cons(name, expr, ub=0, soft_constraint=True, penalty_term_cons=rho_1)
        if sp.terminal is not None:  # H_Omega x_N <= b with x_N = A x_{N-1} + B v_{N-1}
            H_omega, b_omega = sp.terminal
            expr = last * (H_omega @ (A @ x + B @ v) - b_omega)
            if soft is None:
                mpc.set_nl_cons("terminal", expr, ub=0)
            else:
                mpc.set_nl_cons("terminal", expr / terminal_scale, ub=0, soft_constraint=True, penalty_term_cons=rho_1)
        self._template = mpc.get_tvp_template()
        self._sp = sp
        mpc.set_tvp_fun(self._tvp)
        mpc.setup()
        self.mpc = mpc

    def _tvp(self, t_now):
        sp = self._sp
        N = sp.B.shape[0]
        for i in range(N + 1):
            j = min(i, N - 1)
            self._template["_tvp", i, "A"] = sp.A[j]
            self._template["_tvp", i, "B"] = sp.B[j]
            self._template["_tvp", i, "K"] = sp.K[j]
            self._template["_tvp", i, "tail"] = 1.0 if i >= sp.N_c else 0.0
            self._template["_tvp", i, "head"] = 1.0 if i < sp.N_c else 0.0
            self._template["_tvp", i, "u_tr"] = sp.u_tr[min(i, sp.N_c - 1)]
            self._template["_tvp", i, "last"] = 1.0 if i == N - 1 else 0.0
        return self._template

    def solve(self, sp) -> np.ndarray:
        self._sp = sp
        return np.asarray(self.mpc.make_step(sp.x_bar.reshape(-1, 1))).ravel()


class OursOsqpPeer:
    """This project's condensed QP on OSQP (the design card's solver), set up once per step."""

    name = "ours-osqp"

    def __init__(self):
        from controllers.linear.qp import OsqpBackend

        self.backend = OsqpBackend(eps=1e-7, max_iter=200000)

    def solve(self, sp) -> np.ndarray:
        backend = self.backend
        if sp.soft is not None:  # the same exact penalty of the soft rows, both QPs on OSQP
            from controllers.linear.qp import OsqpBackend
            from controllers.linear.soft import ExactPenaltyBackend

            n_hard, scale, groups, rho_1, rho_2 = sp.soft
            backend = ExactPenaltyBackend(
                self.backend, OsqpBackend(eps=1e-7, max_iter=200000), n_hard, scale, groups, rho_1, rho_2
            )
        backend.setup(sp.H, sp.A_rows, sp.lower, sp.upper)
        result = backend.solve(sp.f, sp.lower, sp.upper)
        if not result.ok:
            raise RuntimeError(f"ours-osqp: {result.status}")
        K0_x = sp.K[0] @ sp.x_bar
        return K0_x + result.z[: sp.B.shape[2]]


# ---------------------------------------------------------------------- floor
def floor_of(sp, repeats: int = 50) -> dict:
    """The step's floor: the QP with its optimal active set given (one KKT solve, numpy), and the
    arithmetic of forming the problem (the new window products of the LTV-MPC, or the LTI's products
    with x_bar), each the median of `repeats` runs [ms]."""
    z = sp.z
    Az = sp.A_rows @ z
    active = np.flatnonzero((np.abs(Az - sp.lower) < 1e-7) | (np.abs(sp.upper - Az) < 1e-7))
    A_act = sp.A_rows[active]
    bound = np.where(np.abs(Az[active] - sp.lower[active]) < 1e-7, sp.lower[active], sp.upper[active])
    k = sp.H.shape[0]
    kkt = np.block([[sp.H, A_act.T], [A_act, np.zeros((len(active), len(active)))]])
    rhs = np.concatenate([-sp.f, bound])

    def kkt_solve():
        return np.linalg.solve(kkt, rhs)[:k]

    z_kkt = kkt_solve()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        kkt_solve()
        times.append(time.perf_counter() - t0)
    N, n, m = sp.B.shape
    A_K = sp.A + np.matmul(sp.B, sp.K)
    PC = np.zeros((N, n, n + m))
    H_flat = np.zeros((N * n, k))

    def forming():  # the products one slide of the window cannot avoid: the free response and one new column
        prev = np.hstack([np.eye(n), sp.B[0]])
        for i in range(N):
            np.matmul(A_K[i], prev, out=PC[i])
            prev = PC[i]
        col = PC[:, :, n:].reshape(-1, m)
        return H_flat.T @ col

    forming_times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        forming()
        forming_times.append(time.perf_counter() - t0)
    return {
        "active_rows": int(len(active)),
        "kkt_solve_ms": float(np.median(times) * 1e3),
        "kkt_matches_solution": bool(np.allclose(z_kkt, z, atol=1e-6)),
        "forming_ms": float(np.median(forming_times) * 1e3),
        "forming_note": "N_p products (n x n) @ (n x n+m) for the free response and the new column, "
        "and one (N_p n x k)^T (N_p n x m) product for the new Hessian column",
    }


# ---------------------------------------------------------------------- the run
PEER_NAMES = (
    "cvxpy-osqp",
    "cvxpy-clarabel",
    *(f"casadi-opti-{p}" for p in CASADI_CONIC),
    "do-mpc",
    "ours-osqp",
)
PEER_BUDGET_S = 600.0  # wall time one peer gets for its build and steps of one (controller, mission) [s]
PEER_MEMORY_CAP_BYTES = 12 * 2**30  # address space one peer's process may take, at most half the machine [bytes]


def peer_memory_bytes() -> int:
    """The address space one peer's process may take: `PEER_MEMORY_CAP_BYTES` or half this machine's
    memory, whichever is less [bytes] (do-mpc on the N_p = 100 problem took 9.1 GB, and an uncapped
    run 23.8 GB, when the kernel killed it)."""
    physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return int(min(PEER_MEMORY_CAP_BYTES, physical // 2))


def make_peer(name: str, sp):
    """The peer called `name` (one of `PEER_NAMES`), built for the problem `sp`."""
    if name == "cvxpy-osqp":
        return CvxpyPeer("OSQP")
    if name == "cvxpy-clarabel":
        return CvxpyPeer("CLARABEL")
    if name == OptiHpipmPeer.name:
        return OptiHpipmPeer(sp)
    if name.startswith("casadi-opti-") and name.removeprefix("casadi-opti-") in CASADI_CONIC:
        return OptiPeer(name.removeprefix("casadi-opti-"), sp)
    if name == "do-mpc":
        return DoMpcPeer(sp)
    if name == "ours-osqp":
        return OursOsqpPeer()
    raise ValueError(f"unknown peer {name!r}; choose from {', '.join(PEER_NAMES)}")


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"[:300]


def _peer_process(conn, name: str, problems: list, memory_bytes: int) -> None:
    """In the peer's own process: build it, solve every problem, send each result as it comes:
    ("built",), ("step", seconds, first move), ("step_error", text), ("build_error", text), ("done",)."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    try:
        with _quiet_stdout():
            peer = make_peer(name, problems[0])
    except BaseException as exc:  # noqa: BLE001 - MemoryError included: reported, the run goes on
        conn.send(("build_error", _error_text(exc)))
        return
    conn.send(("built",))
    for sp in problems:
        try:
            with _quiet_stdout():
                t0 = time.perf_counter()
                v0 = peer.solve(sp)
                elapsed = time.perf_counter() - t0
            conn.send(("step", elapsed, np.asarray(v0, dtype=float)))
        except BaseException as exc:  # noqa: BLE001 - a failed peer step is reported
            conn.send(("step_error", _error_text(exc)))
    conn.send(("done",))


@dataclasses.dataclass
class PeerRun:
    """What one peer did on the problems of one (controller, mission): its step times [s], its first
    moves, the last failure, and whether it ran out of its wall budget (then `waited_s` is how long
    its unfinished step had run) or its process died (memory: `peer_memory_bytes`)."""

    times: list
    moves: list
    failure: str | None = None
    build_error: str | None = None
    timed_out: bool = False
    waited_s: float = 0.0


def run_peer(name: str, problems: list, budget_s: float = PEER_BUDGET_S, memory_bytes: int | None = None) -> PeerRun:
    """Run peer `name` on `problems` in a child process (fork) with a wall budget and a memory cap:
    a peer that takes minutes per step, or tens of gigabytes (a dense solver on the N_p = 100 sparse
    problem), is reported with what it did in its budget instead of ending the run (or the machine).
    memory_bytes: the cap (default `peer_memory_bytes()`)."""
    import multiprocessing

    memory_bytes = peer_memory_bytes() if memory_bytes is None else memory_bytes
    ctx = multiprocessing.get_context("fork")
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_peer_process, args=(sender, name, problems, memory_bytes), daemon=True)
    proc.start()
    sender.close()
    run = PeerRun([], [])
    start = last = time.monotonic()
    deadline = start + budget_s
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                run.timed_out, run.waited_s = True, time.monotonic() - last
                break
            if not receiver.poll(min(remaining, 1.0)):
                continue
            try:
                msg = receiver.recv()
            except EOFError:
                proc.join(5)
                run.failure = (
                    f"the peer's process died (exit code {proc.exitcode}; memory cap {memory_bytes / 2**30:.0f} GiB)"
                )
                if not run.times and run.build_error is None:
                    run.build_error = run.failure
                break
            last = time.monotonic()
            kind = msg[0]
            if kind == "step":
                run.times.append(msg[1])
                run.moves.append(msg[2])
            elif kind == "step_error":
                run.failure = msg[1]
            elif kind == "build_error":
                run.build_error = msg[1]
                break
            elif kind == "done":
                break
    finally:
        receiver.close()
        if proc.is_alive():
            proc.kill()
        proc.join()
    return run


def _peer_row(name: str, controller: str, mission: str, run: PeerRun, problems: list, ours_p50: float, budget_s: float):
    """The row of one peer (`bench versus --json`'s "rows"), or None when it did nothing to report."""
    relaxed = sum(1 for sp in problems if sp.slack is not None and float(sp.slack.max()) > 0)
    row = {"peer": name, "controller": controller, "mission": mission, "relaxed_steps": relaxed}
    if run.times:
        times_ms = np.array(run.times) * 1e3
        diffs = [float(np.max(np.abs(v0 - sp.delta_u))) for v0, sp in zip(run.moves, problems, strict=False)]
        p50 = float(np.median(times_ms))
        row.update(
            p50=p50,
            p99=float(np.percentile(times_ms, 99)),
            ratio_p50=p50 / ours_p50,
            first_move_max_abs_diff=max(diffs),
            first_move_equal=bool(max(diffs) <= FIRST_MOVE_TOL),
            steps=len(run.times),
            lower_bound=False,
        )
    elif run.timed_out:  # not one step in the budget: its step takes longer than the time it was given
        waited_ms = run.waited_s * 1e3
        row.update(
            p50=waited_ms,
            p99=waited_ms,
            ratio_p50=waited_ms / ours_p50,
            first_move_max_abs_diff=None,
            first_move_equal=None,
            steps=0,
            lower_bound=True,
        )
    else:
        return None
    if run.timed_out:
        row["note"] = f"stopped at its wall budget of {budget_s:.0f} s after {len(run.times)} of {len(problems)} steps"
    if run.failure:
        row["failed_steps_note"] = run.failure
    return row


def bench_versus(
    controllers: list[str],
    missions: list[str],
    steps: int,
    peer_steps: int,
    only: list[str] | None = None,
    budget_s: float = PEER_BUDGET_S,
) -> dict:
    """Ours and every peer on the same recorded states; one row per (peer, controller, mission).
    Each peer runs in its own process (`run_peer`) with `budget_s` of wall time per (controller,
    mission): a row with `lower_bound` true says its first step did not finish within it."""
    from bridge.commands.bench import _recorded, mission_overrides
    from controllers.registry import make_controller

    for name in only or ():
        if name not in PEER_NAMES:
            raise ValueError(f"unknown peer {name!r}; choose from {', '.join(PEER_NAMES)}")
    rows, ours_rows, floors, errors = [], [], {}, {}
    for mission_name in missions:
        for name in controllers:
            mission, vehicle, measurements = _recorded(mission_name, steps, name)
            controller = make_controller(name, vehicle, mission_overrides(mission, name), obstacles=mission.obstacles)
            controller.reset(measurements[0], mission.reference)
            ours, problems = [], []
            stride = max(1, (len(measurements) - WARM_UP) // max(1, peer_steps))
            for k, meas in enumerate(measurements):
                t0 = time.perf_counter()
                controller.update(meas.t, meas, mission.reference)
                t1 = time.perf_counter()
                problem = controller.step_problem() if k >= WARM_UP and (k - WARM_UP) % stride == 0 else None
                t2 = time.perf_counter()
                controller.prepare()
                t3 = time.perf_counter()
                if k >= WARM_UP:
                    ours.append((t1 - t0) + (t3 - t2))
                if problem is not None and len(problems) < peer_steps:
                    problems.append(problem)
            ours = np.array(ours) * 1e3
            ours_p50 = float(np.median(ours))
            ours_rows.append(
                {
                    "controller": name,
                    "mission": mission.name,
                    "p50": ours_p50,
                    "p99": float(np.percentile(ours, 99)),
                    "steps": int(ours.size),
                }
            )
            floors[f"{name}/{mission.name}"] = floor_of(problems[0])
            for peer_name in only or PEER_NAMES:
                run = run_peer(peer_name, problems, budget_s)
                key = f"{peer_name}/{name}/{mission.name}"
                if run.build_error is not None:
                    errors[key] = run.build_error
                    continue
                row = _peer_row(peer_name, name, mission.name, run, problems, ours_p50, budget_s)
                if row is None:
                    errors[key] = run.failure or "no step"
                    continue
                rows.append(row)
                LOG.info(
                    "%s on %s/%s: p50 %.2f ms%s",
                    peer_name,
                    name,
                    mission.name,
                    row["p50"],
                    " (lower bound)" if row["lower_bound"] else "",
                )
    return {
        "target": "versus",
        "machine": machine(),
        "load": load_average(),
        "first_move_tolerance": FIRST_MOVE_TOL,
        "peer_budget_s": budget_s,
        "peer_memory_bytes": peer_memory_bytes(),
        "ours": ours_rows,
        "rows": rows,
        "floor": floors,
        "errors": errors,
    }


def print_versus(result: dict) -> None:
    print(f"bench versus on {result['machine']}, load {result['load']} (one process run)")
    for o in result["ours"]:
        print(
            f"  ours {o['controller']:<8} {o['mission']:<16} p50 {o['p50']:8.3f}  p99 {o['p99']:8.3f} ms ({o['steps']} steps)"
        )
    for r in result["rows"]:
        if r["lower_bound"]:
            print(
                f"  {r['peer']:<22} {r['controller']:<8} {r['mission']:<16} p50 > {r['p50']:7.0f} ms (no step within "
                f"its budget)  x > {r['ratio_p50']:.0f}"
            )
            continue
        eq = "equal" if r["first_move_equal"] else "DIFFERS"
        print(
            f"  {r['peer']:<22} {r['controller']:<8} {r['mission']:<16} p50 {r['p50']:9.2f}  p99 {r['p99']:9.2f} ms  "
            f"x{r['ratio_p50']:8.1f}  first move {eq} ({r['first_move_max_abs_diff']:.1e}, {r['steps']} steps)"
            + (f"  [{r['note']}]" if "note" in r else "")
        )
    for key, f in result["floor"].items():
        print(
            f"  floor {key}: KKT solve with the active set given {f['kkt_solve_ms']:.3f} ms "
            f"({f['active_rows']} active rows), forming arithmetic {f['forming_ms']:.3f} ms"
        )
    for key, err in result["errors"].items():
        print(f"  not measured: {key}: {err}")

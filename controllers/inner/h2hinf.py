"""Discrete mixed H2/H-infinity state feedback with pole-placement regions (B.16)-(B.23), as LMIs.

System (B.16): e_{k+1} = A e_k + B_u u_k + B_pi pi_k, u_k = -K e_k (closed loop A_cl = A - B_u K).
Cost variables (B.17), (B.18): z~ = H e + D_u u (H2 channel), z = H e + D_u u + D_pi pi (H-inf).

    min tr N  over P = P^T, X, Y, N = N^T
    (B.19)  [[N, H X + D_u Y], [*, X + X^T - P]] > 0
    (B.20)  [[P, A X + B_u Y, B_pi], [*, X + X^T - P, 0], [*, *, I]] > 0
    (B.21)  [[P, A X + B_u Y, B_pi, 0], [*, X + X^T - P, 0, X^T H^T + Y^T D_u^T],
             [*, *, I, D_pi^T], [*, *, *, rho I]] > 0
    (B.22)  A T + T A^T + B_u Y + Y^T B_u^T - 2 epsilon T > 0      Re(eig A_cl) > epsilon
    (B.23)  [[-varpi T, A T + B_u Y], [*, -varpi T]] < 0             |eig A_cl| < varpi
    K = -Y X^-1; with a region, X = X^T = T > 0 (the thesis's merge).

Then ||T_pi->z~||_2^2 <= tr N and ||T_pi->z||_inf^2 < rho. Without (B.21)-(B.23) the problem is
the exact state-feedback H2 problem, whose solution is the LQR gain of Q = H^T H, R = D_u^T D_u
(when H^T D_u = 0) with tr N = tr(B_pi^T P_dare B_pi): the known answer the tests check.

Numerics (/work/shared/notes-performance.md: "scale first"): the problem is solved in the
coordinates e' = S e with S^T S = P_dare of the H2 weights (the Riccati solution), where the
optimal cost-to-go is |e'|^2 and every block is of order one; the solution is mapped back
(X = S^-1 X' S^-T, Y = Y' S^-T, P = S^-1 P' S^-T). cvxpy with Clarabel, SCS as fallback. Strict
inequalities are imposed with a margin of 1e-7 (scaled coordinates); `check_design` verifies every
LMI at the solution (minimum eigenvalues, in the scaled coordinates), that the closed-loop poles
lie in the region and that the achieved norms respect tr N and rho.
"""

from __future__ import annotations

import dataclasses
import logging
import warnings

import numpy as np
import scipy.linalg

LOG = logging.getLogger(__name__)
# Clarabel first (interior point; its static regularisation 1e-7 instead of the default 1e-8 keeps
# it from stopping "almost solved" at the margins of the strict LMIs), SCS as the fallback
SOLVERS = (("CLARABEL", {"static_regularization_constant": 1e-7}), ("SCS", {"eps": 1e-9, "max_iters": 200000}))


@dataclasses.dataclass(frozen=True)
class MixedProblem:
    """Data of (B.16)-(B.23). rho: H-inf bound on the squared norm (None: no H-inf constraint);
    epsilon: Re(eig) > epsilon (None: none); varpi: |eig| < varpi (None: none)."""

    A: np.ndarray
    B_u: np.ndarray
    B_pi: np.ndarray
    H: np.ndarray
    D_u: np.ndarray
    D_pi: np.ndarray | None = None
    rho: float | None = None
    epsilon: float | None = None
    varpi: float | None = None

    @property
    def has_region(self) -> bool:
        return self.epsilon is not None or self.varpi is not None

    def arrays(self) -> list[np.ndarray]:
        """Every number of the problem (for cache keys)."""
        extra = np.array([np.nan if v is None else v for v in (self.rho, self.epsilon, self.varpi)])
        D_pi = np.zeros((self.H.shape[0], self.B_pi.shape[1])) if self.D_pi is None else self.D_pi
        return [self.A, self.B_u, self.B_pi, self.H, self.D_u, D_pi, extra]


@dataclasses.dataclass(frozen=True)
class MixedSolution:
    """The LMI variables at the solution (original coordinates) and the gain K = -Y X^-1."""

    K: np.ndarray
    P: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    N: np.ndarray
    solver: str
    status: str

    @property
    def h2_bound(self) -> float:
        """tr N: an upper bound of the squared H2 norm from pi to z~."""
        return float(np.trace(self.N))


class LmiInfeasible(RuntimeError):
    """The LMI problem has no solution (or the solvers failed)."""


def dare_scaling(problem: MixedProblem) -> np.ndarray:
    """S with S^T S = P_dare of (A, B_u, H^T H, D_u^T D_u, S = H^T D_u)."""
    Q = problem.H.T @ problem.H
    R = problem.D_u.T @ problem.D_u
    cross = problem.H.T @ problem.D_u
    P = scipy.linalg.solve_discrete_are(problem.A, problem.B_u, Q, R, s=cross)
    P = 0.5 * (P + P.T)
    return np.linalg.cholesky(P).T


def lqr_gain(problem: MixedProblem) -> tuple[np.ndarray, np.ndarray]:
    """(K, P_dare) of the discrete LQR with Q = H^T H, R = D_u^T D_u, cross H^T D_u; u = -K e."""
    A, B = problem.A, problem.B_u
    Q = problem.H.T @ problem.H
    R = problem.D_u.T @ problem.D_u
    cross = problem.H.T @ problem.D_u
    P = scipy.linalg.solve_discrete_are(A, B, Q, R, s=cross)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + cross.T)
    return K, P


def _scaled(problem: MixedProblem, S: np.ndarray) -> MixedProblem:
    S_inv = np.linalg.inv(S)
    return dataclasses.replace(
        problem, A=S @ problem.A @ S_inv, B_u=S @ problem.B_u, B_pi=S @ problem.B_pi, H=problem.H @ S_inv
    )


def _sym(M):
    """The symmetric part (cvxpy needs it stated for the >> of a block matrix)."""
    return (M + M.T) / 2


def _build(problem: MixedProblem, margin: float, rho=None, h2: bool = True):
    """cvxpy constraints and variables of (B.19)-(B.23) for `problem` (already scaled).

    rho: the H-inf bound (a number or a cvxpy variable; default problem.rho, None: no (B.21));
    h2: include (B.19), (B.20) and N. Returns (constraints, {"P", "X", "Y", "N"}).
    """
    import cvxpy as cp

    rho = problem.rho if rho is None else rho
    A, B, Bw, H, Du = problem.A, problem.B_u, problem.B_pi, problem.H, problem.D_u
    n, m = B.shape
    nw, nz = Bw.shape[1], H.shape[0]
    P = cp.Variable((n, n), symmetric=True)
    N = cp.Variable((nz, nz), symmetric=True) if h2 else None
    Y = cp.Variable((m, n))
    X = cp.Variable((n, n), symmetric=True) if problem.has_region else cp.Variable((n, n))
    AXBY = A @ X + B @ Y
    XX = X + X.T - P
    C = H @ X + Du @ Y
    I_w = np.eye(nw)
    lmis = {}
    if h2:
        lmis["B.19"] = cp.bmat([[N, C], [C.T, XX]])
        lmis["B.20"] = cp.bmat([[P, AXBY, Bw], [AXBY.T, XX, np.zeros((n, nw))], [Bw.T, np.zeros((nw, n)), I_w]])
    if rho is not None:
        Dp = np.zeros((nz, nw)) if problem.D_pi is None else problem.D_pi
        lmis["B.21"] = cp.bmat(
            [
                [P, AXBY, Bw, np.zeros((n, nz))],
                [AXBY.T, XX, np.zeros((n, nw)), C.T],
                [Bw.T, np.zeros((nw, n)), I_w, Dp.T],
                [np.zeros((nz, n)), C, Dp, rho * np.eye(nz)],
            ]
        )
    if problem.epsilon is not None:
        lmis["B.22"] = AXBY + AXBY.T - 2 * problem.epsilon * X
    if problem.varpi is not None:
        lmis["B.23"] = -cp.bmat([[-problem.varpi * X, AXBY], [AXBY.T, -problem.varpi * X]])
    cons = [_sym(M) >> margin * np.eye(M.shape[0]) for M in lmis.values()]
    if problem.has_region:
        cons.append(X >> margin * np.eye(n))
    return cons, {"P": P, "X": X, "Y": Y, "N": N}


def _solve(prob) -> str:
    """Solve with Clarabel, then SCS; the last status."""
    import cvxpy as cp

    last = "not solved"
    for solver, opts in SOLVERS:
        try:
            with warnings.catch_warnings():  # "optimal_inaccurate" is reported in the status and checked
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=solver, **opts)
        except cp.error.SolverError as exc:
            last = f"{solver}: {exc}"
            continue
        last = f"{solver}: {prob.status}"
        if prob.status in ("optimal", "optimal_inaccurate"):
            return solver
    raise LmiInfeasible(last)


def solve_mixed(problem: MixedProblem, margin: float = 1e-7, scale: bool = True) -> MixedSolution:
    """Solve (B.19)-(B.23); LmiInfeasible if neither Clarabel nor SCS finds a solution."""
    import cvxpy as cp

    S = dare_scaling(problem) if scale else np.eye(problem.A.shape[0])
    S_inv = np.linalg.inv(S)
    cons, var = _build(_scaled(problem, S), margin)
    prob = cp.Problem(cp.Minimize(cp.trace(var["N"])), cons)
    try:
        solver = _solve(prob)
    except LmiInfeasible as exc:
        raise LmiInfeasible(f"mixed H2/H-inf LMIs: {exc}") from None
    Xs, Ys, Ps, Ns = (np.asarray(var[k].value) for k in ("X", "Y", "P", "N"))
    X = S_inv @ Xs @ S_inv.T
    Y = Ys @ S_inv.T
    P = S_inv @ Ps @ S_inv.T
    K = -Y @ np.linalg.inv(X)
    return MixedSolution(K=K, P=P, X=X, Y=Y, N=Ns, solver=solver, status=prob.status)


@dataclasses.dataclass(frozen=True)
class DesignCheck:
    """Minimum eigenvalue of each LMI at the solution (>= -tol * scale passes), the closed-loop
    poles and whether they lie in the region, and the norms achieved."""

    min_eigenvalues: dict
    poles: np.ndarray
    poles_in_region: bool
    h2_norm_sq: float
    hinf_norm: float
    ok: bool


def lmi_matrices(problem: MixedProblem, sol: MixedSolution) -> dict[str, np.ndarray]:
    """The LMI matrices (B.19)-(B.23), each written so that it must be positive (semi)definite."""
    A, B, Bw, H, Du = problem.A, problem.B_u, problem.B_pi, problem.H, problem.D_u
    P, X, Y, N = sol.P, sol.X, sol.Y, sol.N
    n, nw, nz = A.shape[0], Bw.shape[1], H.shape[0]
    AXBY = A @ X + B @ Y
    XX = X + X.T - P
    C = H @ X + Du @ Y
    out = {
        "B.19": np.block([[N, C], [C.T, XX]]),
        "B.20": np.block([[P, AXBY, Bw], [AXBY.T, XX, np.zeros((n, nw))], [Bw.T, np.zeros((nw, n)), np.eye(nw)]]),
    }
    if problem.rho is not None:
        Dp = np.zeros((nz, nw)) if problem.D_pi is None else problem.D_pi
        out["B.21"] = np.block(
            [
                [P, AXBY, Bw, np.zeros((n, nz))],
                [AXBY.T, XX, np.zeros((n, nw)), C.T],
                [Bw.T, np.zeros((nw, n)), np.eye(nw), Dp.T],
                [np.zeros((nz, n)), C, Dp, problem.rho * np.eye(nz)],
            ]
        )
    if problem.epsilon is not None:
        out["B.22"] = AXBY + AXBY.T - 2 * problem.epsilon * X
    if problem.varpi is not None:
        out["B.23"] = -np.block([[-problem.varpi * X, AXBY], [AXBY.T, -problem.varpi * X]])
    if problem.has_region:
        out["T > 0"] = X
    return out


def closed_loop_norms(problem: MixedProblem, K: np.ndarray, n_freq: int = 4000) -> tuple[float, float]:
    """(squared H2 norm pi -> z~, H-inf norm pi -> z) of A - B_u K; inf if unstable."""
    A_cl = problem.A - problem.B_u @ K
    if np.max(np.abs(np.linalg.eigvals(A_cl))) >= 1.0:
        return np.inf, np.inf
    C = problem.H - problem.D_u @ K
    # in the Riccati coordinates (the norms are invariant; the Gramian equation is well conditioned)
    S = dare_scaling(problem)
    S_inv = np.linalg.inv(S)
    A_cl, B_pi, C = S @ A_cl @ S_inv, S @ problem.B_pi, C @ S_inv
    Wc = scipy.linalg.solve_discrete_lyapunov(A_cl, B_pi @ B_pi.T, method="direct")
    h2 = float(np.trace(C @ Wc @ C.T))
    Dp = np.zeros((C.shape[0], problem.B_pi.shape[1])) if problem.D_pi is None else problem.D_pi
    n = A_cl.shape[0]
    w = np.concatenate([np.linspace(0, np.pi, n_freq), np.geomspace(1e-6, np.pi, n_freq)])
    gains = []
    for wk in w:
        G = C @ np.linalg.solve(np.exp(1j * wk) * np.eye(n) - A_cl, B_pi) + Dp
        gains.append(np.linalg.norm(G, 2))
    return h2, float(max(gains))


def scaled_solution(sol: MixedSolution, S: np.ndarray) -> MixedSolution:
    """The LMI variables in the coordinates e' = S e (X' = S X S^T, Y' = Y S^T, P' = S P S^T)."""
    return dataclasses.replace(sol, X=S @ sol.X @ S.T, Y=sol.Y @ S.T, P=S @ sol.P @ S.T, K=sol.K @ np.linalg.inv(S))


def check_design(problem: MixedProblem, sol: MixedSolution, tol: float = 1e-7) -> DesignCheck:
    """Verify at the solution that every LMI holds and that the poles of A - B_u K lie in
    {Re > epsilon} and {|.| < varpi}, and the achieved norms respect tr N and rho.

    The LMIs are checked in the Riccati coordinates e' = S e (a congruence: definiteness is
    unchanged), where their entries are of order one, with lambda_min >= -tol * max(1, max|M|);
    in the original coordinates the entries span twelve orders of magnitude and a relative
    tolerance would mean nothing. `min_eigenvalues` are those scaled values.
    """
    S = dare_scaling(problem)
    scaled_problem, scaled = _scaled(problem, S), scaled_solution(sol, S)
    mins = {}
    ok = True
    for name, M in lmi_matrices(scaled_problem, scaled).items():
        M = 0.5 * (M + M.T)
        lam = float(np.min(np.linalg.eigvalsh(M)))
        mins[name] = lam
        if lam < -tol * max(1.0, float(np.max(np.abs(M)))):
            ok = False
    poles = np.linalg.eigvals(problem.A - problem.B_u @ sol.K)
    inside = bool(np.all(np.abs(poles) < 1.0))
    if problem.epsilon is not None:
        inside &= bool(np.all(poles.real > problem.epsilon - tol))
    if problem.varpi is not None:
        inside &= bool(np.all(np.abs(poles) < problem.varpi + tol))
    h2, hinf = closed_loop_norms(problem, sol.K)
    if problem.rho is not None and not hinf**2 <= problem.rho * (1 + 1e-4):
        ok = False
    if not h2 <= sol.h2_bound * (1 + 1e-4) + 1e-9:
        ok = False
    return DesignCheck(mins, poles, inside, h2, hinf, ok and inside)


def minimal_hinf_bound(problem: MixedProblem, margin: float = 1e-7) -> float:
    """The smallest rho for which (B.21) (with (B.22), (B.23) if set; X = T symmetric with a region)
    is feasible: min rho, in the scaled coordinates. (B.20) is a principal block of (B.21) and
    (B.19) holds for N large enough, so the mixed problem is feasible for every rho above it."""
    import cvxpy as cp

    rho = cp.Variable(nonneg=True)
    cons, _ = _build(_scaled(problem, dare_scaling(problem)), margin, rho=rho, h2=False)
    prob = cp.Problem(cp.Minimize(rho), cons)
    try:
        _solve(prob)
    except LmiInfeasible as exc:
        raise LmiInfeasible(f"minimal H-inf bound: {exc}") from None
    return float(rho.value)

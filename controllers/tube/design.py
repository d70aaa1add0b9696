"""Offline design of the tube MPCs (4.2.2, 4.2.5, 4.4.5): P, the vertex gains, K(zeta), Omega.

- `TubeTuning`: Q, R (4.115)/(4.123), (4.116); the sets E, V, W (4.114) and horizons.
- `lmi_design`: the minimum-trace Lyapunov matrix P and vertex gains K_i of (4.36)-(4.37) over the
  four vertices of Delta, solved with cvxpy + Clarabel in scaled coordinates (x' = T x with
  T^T T = P_DARE of the centre model: in raw coordinates the S = P^-1 problem is badly scaled), and
  `lmi_residuals` to check that the LMIs hold at the solution.
- `adaptive_gain`: K(zeta) of (4.42) for a model (A, B).
- `terminal_set`: the maximal robust positively invariant set Omega of the mismatch error
  e+ = (A_i + B_i K(zeta_i)) e + w, w in W, inside X = E ∩ {K(zeta_i) e ∈ V} for the four vertices
  (the robust one-step operator (4.50) with the adaptive gain fixed per vertex, see
  `controllers.sets.invariant`): exact polytopic iteration with a row guard, and the sound
  mismatch-bound variant if the guard trips.
- `TubeDesign` / `tube_design(model, tuning)`: all of it, cached on disk (`controllers.offline`).

Decisions (see README): (4.115) prints 11 weights for 10 states (1/2^2 appears three times);
(4.123), the REMPC's, has the 10 of the layout and is used for both. E, V, W of (4.114) bound
only x, y, gamma (and W) per the thesis; a polytope needs every direction bounded, so the rates and
integrals get bounds of our choice (`TubeTuning`), in the spirit of the Bryson normalisation
behind Q (2 m/s, 3 rad/s). W's rate and integral entries are ours as well (the thesis's W has
four entries); they cover the measurement noise of 4.4.3 on the rates and one step of position
error in the integrals.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.linalg import solve_discrete_are

from controllers.offline import cached_arrays
from controllers.tube.outer_model import OUTER_PERIOD_S, OUTER_STATES, DiscreteOuterModel, OuterModel, zeta_vertices

LOG = logging.getLogger(__name__)

PI2_SQ = (np.pi / 2) ** 2
THREE_PI_SQ = (3 * np.pi) ** 2


@dataclasses.dataclass(frozen=True)
class TubeTuning:
    """Weights, sets and horizons of the RMPC/REMPC (4.114)-(4.116), (4.123)-(4.124).

    Half widths, in the order of `OUTER_STATES` (x, y [m], gamma_1, gamma_2 [rad], rates [m/s,
    rad/s], integrals [m s]) and of Upsilon [N].
    """

    N_p: int = 5
    N_c: int = 2
    period_s: float = OUTER_PERIOD_S
    q_diag: tuple[float, ...] = (
        1 / 4,
        1 / 4,
        5 / PI2_SQ,
        5 / PI2_SQ,
        1 / 4,
        1 / 4,
        1 / THREE_PI_SQ,
        1 / THREE_PI_SQ,
        10.0,
        10.0,
    )  # (4.123)
    Upsilon_max: tuple[float, float] = (13.0, 15.0)  # V (4.114) [N]
    E_half: tuple[float, ...] = (1.0, 1.0, 0.5, 0.5, 2.0, 2.0, 3.0, 3.0, 1.0, 1.0)  # (4.114) + ours
    W_half: tuple[float, ...] = (0.02, 0.02, 0.005, 0.005, 0.02, 0.02, 0.01, 0.01, 0.002, 0.002)  # ours, see README
    Upsilon_eq: tuple[float, float] = (0.0, 0.0)  # (4.96)
    r_scale: float = 10.0  # R = r_scale x (4.116) (see README: the inner loop's attitude lag)
    max_rows: int = 1500  # row guard of the exact polytopic terminal-set iteration
    backend: str = "daqp"

    @property
    def Q(self) -> np.ndarray:
        return np.diag(self.q_diag)

    @property
    def R(self) -> np.ndarray:
        """(4.116): diag(1/(13 - Upsilon_1_eq)^2, 1/(15 - Upsilon_2_eq)^2)."""
        return self.r_scale * np.diag(
            [1 / (self.Upsilon_max[0] - self.Upsilon_eq[0]) ** 2, 1 / (self.Upsilon_max[1] - self.Upsilon_eq[1]) ** 2]
        )

    def sets(self):
        """(E, V, W) as `controllers.sets.Box`."""
        from controllers.sets import Box

        if len(self.E_half) != len(OUTER_STATES) or len(self.W_half) != len(OUTER_STATES):
            raise ValueError(f"E_half and W_half need {len(OUTER_STATES)} entries")
        return Box.symmetric(self.E_half), Box.symmetric(self.Upsilon_max), Box.symmetric(self.W_half)


# ------------------------------------------------------------------ (4.36)-(4.37)
def _lmi_blocks(A, B, S, Y, Qh, Rh, cp=None):
    """The 4x4 block matrix of (4.36) for one vertex (numeric, or cvxpy when cp is given)."""
    n, m = B.shape
    H = A @ S + B @ Y

    def Z(r, c):
        return np.zeros((r, c))

    if cp is None:
        return np.block(
            [
                [S, H.T, S @ Qh, Y.T @ Rh],
                [H, S, Z(n, n), Z(n, m)],
                [Qh @ S, Z(n, n), np.eye(n), Z(n, m)],
                [Rh @ Y, Z(m, n), Z(m, n), np.eye(m)],
            ]
        )
    return cp.bmat(
        [
            [S, H.T, S @ Qh, Y.T @ Rh],
            [H, S, Z(n, n), Z(n, m)],
            [Qh @ S, Z(n, n), np.eye(n), Z(n, m)],
            [Rh @ Y, Z(m, n), Z(m, n), np.eye(m)],
        ]
    )


def lmi_design(
    vertices: list[DiscreteOuterModel] | tuple, Q: np.ndarray, R: np.ndarray, margin: float = 1e-6
) -> dict[str, np.ndarray]:
    """min Tr(P) s.t. (4.36) at every vertex (4.37): {"P", "K" (v, m, n), "seconds"}.

    Solved in the coordinates x' = T x, T^T T = P_DARE of the mean vertex model (a well-scaled
    problem: there S' = I is close to feasible); Tr(P) = Tr(T^T P' T) is the objective in the
    original coordinates, through the epigraph [X I; I S'] >= 0, X >= S'^-1 = P'.
    margin: each (4.36) is asked to be >= margin I (scaled coordinates), so that the interior-point
    solution satisfies the LMIs strictly, not only to the solver's tolerance.
    """
    import cvxpy as cp

    start = time.perf_counter()
    A_mean = np.mean([v.A for v in vertices], axis=0)
    B_mean = np.mean([v.B for v in vertices], axis=0)
    P0 = solve_discrete_are(A_mean, B_mean, Q, R)
    T = np.linalg.cholesky(0.5 * (P0 + P0.T)).T  # P0 = T^T T
    Ti = np.linalg.inv(T)
    n, m = B_mean.shape
    Qs = Ti.T @ Q @ Ti
    Qh = _sqrtm(Qs)
    Rh = _sqrtm(R)
    S = cp.Variable((n, n), symmetric=True)
    X = cp.Variable((n, n), symmetric=True)
    Ys = [cp.Variable((m, n)) for _ in vertices]
    cons = [cp.bmat([[X, np.eye(n)], [np.eye(n), S]]) >> 0, S >> 1e-9 * np.eye(n)]
    for v, Y in zip(vertices, Ys, strict=False):
        L = _lmi_blocks(T @ v.A @ Ti, T @ v.B, S, Y, Qh, Rh, cp)
        cons.append(0.5 * (L + L.T) >> margin * np.eye(L.shape[0]))
    # Tr(P) = Tr(T^T P' T) = Tr(T T^T P') <= Tr(T T^T X)
    problem = cp.Problem(cp.Minimize(cp.trace((T @ T.T) @ X)), cons)
    with warnings.catch_warnings():  # "may be inaccurate": the caller checks the LMIs (lmi_residuals)
        warnings.simplefilter("ignore", UserWarning)
        problem.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    if problem.status not in ("optimal", "optimal_inaccurate") or S.value is None:
        raise RuntimeError(f"the LMI (4.37) has no solution (cvxpy status {problem.status})")
    S_s = 0.5 * (S.value + S.value.T)
    P_s = np.linalg.inv(S_s)
    P = T.T @ P_s @ T
    K = np.array([(Y.value @ P_s) @ T for Y in Ys])  # K' = Y' S'^-1, u = K' T x
    return {"P": 0.5 * (P + P.T), "K": K, "seconds": np.array(time.perf_counter() - start)}


def lmi_residuals(vertices, Q: np.ndarray, R: np.ndarray, P: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue, relative to the largest, of the (4.36) block matrix at each vertex in
    the original coordinates (S = P^-1, Y_i = K_i S): >= -tol means the LMI holds."""
    S = np.linalg.inv(P)
    S = 0.5 * (S + S.T)
    out = []
    for v, K_i in zip(vertices, K, strict=False):
        L = _lmi_blocks(v.A, v.B, S, K_i @ S, _sqrtm(Q), _sqrtm(R))
        ev = np.linalg.eigvalsh(0.5 * (L + L.T))
        out.append(ev.min() / max(abs(ev).max(), 1e-300))
    return np.array(out)


def decrease_residuals(vertices, Q, R, P, gains) -> np.ndarray:
    """Largest eigenvalue of A_f^T P A_f + K^T R K + Q - P (4.34) at each vertex, relative to ||P||
    (<= tol: the Lyapunov decrease holds), for the given gains (one per vertex)."""
    out = []
    for v, K_i in zip(vertices, gains, strict=False):
        A_f = v.A + v.B @ K_i
        L = A_f.T @ P @ A_f + K_i.T @ R @ K_i + Q - P
        out.append(np.linalg.eigvalsh(0.5 * (L + L.T)).max() / np.linalg.norm(P, 2))
    return np.array(out)


def adaptive_gain(A: np.ndarray, B: np.ndarray, P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K(zeta) = -(R + B^T P B)^-1 B^T P A (4.42), (4.66)."""
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def _sqrtm(M: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return (V * np.sqrt(np.maximum(w, 0.0))) @ V.T


# ------------------------------------------------------------------ Omega
def terminal_set(vertices, gains, E, V, W, max_rows: int = 4000):
    """(H, b, method) of the maximal robust positively invariant set Omega (4.50) of the mismatch
    error under the vertex closed loops A_i + B_i K_i, inside X = E ∩ {K_i e ∈ V}.

    method: "polytopic" (the exact iteration over the four vertices converged within max_rows),
    or "mismatch-bound" (`polytopic_rpi_by_mismatch_bound`: sound, not maximal).
    """
    from controllers.sets import (
        closed_loop_constraints,
        maximal_robust_positively_invariant_polytopic,
        polytopic_rpi_by_mismatch_bound,
    )

    A_K = [v.A + v.B @ K_i for v, K_i in zip(vertices, gains, strict=False)]
    X = closed_loop_constraints(E, V, list(gains))
    result = maximal_robust_positively_invariant_polytopic(A_K, X, W, max_iter=300, max_rows=max_rows)
    LOG.info(
        "Omega, polytopic: %s, %d rows, %d one-steps, %.1f s",
        result.status,
        result.n_rows,
        result.iterations,
        result.seconds,
    )
    if result.converged:
        return result.polytope.H, result.polytope.b, "polytopic"
    result = polytopic_rpi_by_mismatch_bound(A_K, X, W, max_iter=300, max_rows=max_rows)
    LOG.info("Omega, mismatch bound: %s, %d rows, %.1f s", result.status, result.n_rows, result.seconds)
    if not result.converged:
        raise RuntimeError(f"no robust invariant terminal set ({result.status}); W too large for E and V?")
    return result.polytope.H, result.polytope.b, "mismatch-bound"


@dataclasses.dataclass(frozen=True)
class TubeDesign:
    """The offline products of Algorithm 4.2/4.3, steps 1-2.

    P (10x10): Lyapunov matrix / terminal cost; K_lmi (4, 2, 10): vertex gains of the LMI;
    K_vertex (4, 2, 10): K(zeta_i) of (4.42) at the vertices (the online law); Omega_H, Omega_b:
    the terminal set; omega_method: how it was computed; lmi_seconds, omega_seconds.
    """

    P: np.ndarray
    K_lmi: np.ndarray
    K_vertex: np.ndarray
    Omega_H: np.ndarray
    Omega_b: np.ndarray
    omega_method: str
    lmi_seconds: float
    omega_seconds: float


def tube_design(model: OuterModel, tuning: TubeTuning = TubeTuning(), cache_dir: Path | None = None) -> TubeDesign:
    """P, gains and Omega for the model's vertices and the tuning, computed once and cached."""
    vertices = model.vertices
    Q, R = tuning.Q, tuning.R
    E, V, W = tuning.sets()
    inputs = [
        np.array([v.A for v in vertices]),
        np.array([v.B for v in vertices]),
        Q,
        R,
        np.asarray(tuning.E_half),
        np.asarray(tuning.Upsilon_max),
        np.asarray(tuning.W_half),
    ]

    def compute() -> dict[str, np.ndarray]:
        LOG.info("tube design: LMI (4.37) and terminal set Omega (once, about 15 s; then cached)")
        lmi = lmi_design(vertices, Q, R)
        P = lmi["P"]
        worst = lmi_residuals(vertices, Q, R, P, lmi["K"]).min()
        if worst < -1e-7:
            raise RuntimeError(f"the LMI solution violates (4.36) (relative eigenvalue {worst:.2e})")
        K_vertex = np.array([adaptive_gain(v.A, v.B, P, R) for v in vertices])
        t0 = time.perf_counter()
        H, b, method = terminal_set(vertices, K_vertex, E, V, W, tuning.max_rows)
        return {
            "P": P,
            "K_lmi": lmi["K"],
            "K_vertex": K_vertex,
            "Omega_H": H,
            "Omega_b": b,
            "omega_method": np.array(method),
            "lmi_seconds": lmi["seconds"],
            "omega_seconds": np.array(time.perf_counter() - t0),
        }

    data = cached_arrays("tube-design", inputs, compute, text=f"max_rows={tuning.max_rows};v2", cache_dir=cache_dir)
    return TubeDesign(
        P=data["P"],
        K_lmi=data["K_lmi"],
        K_vertex=data["K_vertex"],
        Omega_H=data["Omega_H"],
        Omega_b=data["Omega_b"],
        omega_method=str(data["omega_method"]),
        lmi_seconds=float(data["lmi_seconds"]),
        omega_seconds=float(data["omega_seconds"]),
    )


__all__ = [
    "TubeDesign",
    "TubeTuning",
    "adaptive_gain",
    "decrease_residuals",
    "lmi_design",
    "lmi_residuals",
    "terminal_set",
    "tube_design",
    "zeta_vertices",
]

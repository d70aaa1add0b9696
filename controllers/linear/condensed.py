"""Condensed MPC: prediction matrices (3.9)/(3.38)-(3.40), cost (3.11)-(3.12), constraints (3.30)/(3.45).

With x_bar_{k+i+1} = A_i x_bar_{k+i} + B_i delta_u_{k+i}, the predictions stack as
X = P x_bar_k + H z and the increments as dU = P_u x_bar_k + H_u z (3.38).

Parametrisation of the increments. The thesis holds delta_u = 0 after N_c (3.9). For our model the
open loop has an unstable pole (|lambda| = 1.055 per 12 ms step) and chains of six integrators
(incremental input, double integrators of attitude and position, integral action): over N_p = 100
steps the condensed Hessian then has a condition number of ~1e13 and dense active-set solvers stop
at their iteration limit. We therefore use the closed-loop paradigm (Rossiter): the increments are
    delta_u_{k+i} = K x_bar_{k+i} + z_i   (z_i free for i < N_c, z_i = 0 after),
with K the terminal (LQR) gain, so that predictions run on the stable A_i + B_i K. K = 0 gives the
thesis's parametrisation exactly. With the terminal cost P of the same K, the tail's cost is the
one the terminal cost assumes (dual-mode MPC); see README, notes.

The cost sum_{i=1}^{N_p} |x_i|^2_{Q_i} + sum_{i=0}^{N_p-1} |delta_u_i|^2_R (Q_{N_p} = P for the LTI-MPC
(3.10), Q for the LTV-MPC (3.41); the i = 0 term is a constant) becomes 1/2 z^T Lambda z +
(F x_bar_k)^T z (3.12). With K = 0 the R terms after N_c vanish, as in (3.10).

Constraints, all as two-sided rows  lower <= A_c z <= upper  whose bounds depend on x_bar_k:
- inputs (3.20)-(3.22): u_{k+j} = u_tr_{k+j} + du_{k+j} in [u_min, u_max], j < N_c, where du_{k+j}
  is the input-deviation part of x_bar_{k+j+1} (= du_{k-1} + sum_{i<=j} delta_u_i);
- state errors (3.24)-(3.26): the bounded entries of every predicted x_bar_{k+i}, i = 1..N_p;
- terminal set (3.28)-(3.29): H_Omega x_bar_{k+N_p} <= b.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Prediction:
    """X_i = P[i] x0 + H[i] z (state after step i, i = 0..N_p-1 -> x_{i+1});
    dU_i = P_u[i] x0 + H_u[i] z (increment applied at step i)."""

    P: np.ndarray  # (N_p, n, n)
    H: np.ndarray  # (N_p, n, N_c m)
    P_u: np.ndarray  # (N_p, m, n)
    H_u: np.ndarray  # (N_p, m, N_c m)

    @property
    def N_c(self) -> int:
        return self.H.shape[2] // self.P_u.shape[1]


def prediction_matrices(A_seq: np.ndarray, B_seq: np.ndarray, N_c: int, K: np.ndarray | None = None) -> Prediction:
    """The stacked prediction of the step models A_seq (N_p, n, n), B_seq (N_p, n, m) with increments
    delta_u_i = K_i x_i + z_i: K (m, n) one gain for every step, (N_p, m, n) one per step, or None
    (the thesis's open-loop increments).

    One product per step: [P_i | H_i] = (A_i + B_i K) [P_{i-1} | H_{i-1}] + B_i E_i, with E_i selecting z_i;
    then P_u = K P_{i-1}, H_u = K H_{i-1} + E_i for all steps at once.
    """
    N_p, n, _ = A_seq.shape
    m = B_seq.shape[2]
    if not 1 <= N_c <= N_p:
        raise ValueError(f"need 1 <= N_c <= N_p, got N_c={N_c}, N_p={N_p}")
    k = N_c * m
    A_K = A_seq if K is None else A_seq + np.matmul(B_seq, K)
    blocks = np.empty((N_p + 1, n, n + k))
    blocks[0, :, :n] = np.eye(n)
    blocks[0, :, n:] = 0.0
    for i in range(N_p):
        np.matmul(A_K[i], blocks[i], out=blocks[i + 1])
        if i < N_c:
            blocks[i + 1, :, n + i * m : n + (i + 1) * m] += B_seq[i]
    if K is None:
        U = np.zeros((N_p, m, n + k))
    else:
        U = np.matmul(K, blocks[:-1])  # K (m, n) broadcasts; K (N_p, m, n) pairs step by step
    for i in range(N_c):
        U[i, :, n + i * m : n + (i + 1) * m] += np.eye(m)
    return Prediction(blocks[1:, :, :n], blocks[1:, :, n:], U[:, :, :n], U[:, :, n:])


def _weigh(W: np.ndarray, X: np.ndarray) -> np.ndarray:
    """W @ X[i] for every i, with a fast path for diagonal W."""
    if np.count_nonzero(W - np.diag(np.diag(W))) == 0:
        return np.diag(W)[None, :, None] * X
    return np.matmul(W, X)


def condensed_cost(pred: Prediction, Q: np.ndarray, R: np.ndarray, Q_terminal: np.ndarray):
    """(Lambda, F) of (3.12): Q on x_1..x_{N_p-1}, Q_terminal on x_{N_p}, R on every increment."""
    H, P = pred.H, pred.P
    N_p, n, k = H.shape
    QH = np.concatenate([_weigh(Q, H[:-1]), (Q_terminal @ H[-1])[None]], axis=0)
    RH = _weigh(R, pred.H_u)
    Hf, QHf = H.reshape(-1, k), QH.reshape(-1, k)
    Huf, RHf = pred.H_u.reshape(-1, k), RH.reshape(-1, k)
    Lambda = 2.0 * (Hf.T @ QHf + Huf.T @ RHf)
    F = 2.0 * (QHf.T @ P.reshape(-1, n) + RHf.T @ pred.P_u.reshape(-1, n))
    return 0.5 * (Lambda + Lambda.T), F


@dataclasses.dataclass(frozen=True)
class ConstraintSpec:
    """Bounds of the condensed problem.

    u_min, u_max: actuator limits (4); x_min, x_max: bounds on x_bar entries (inf where free);
    du_index: where du_{k-1} sits in x_bar; terminal: (H_Omega, b) or None.
    """

    u_min: np.ndarray
    u_max: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    du_index: slice
    terminal: tuple[np.ndarray, np.ndarray] | None = None


@dataclasses.dataclass(frozen=True)
class CondensedConstraints:
    """Rows lower <= A z <= upper with lower = lower0 - G x_bar_k - U u_tr, upper likewise.

    U maps the stacked feed-forward inputs [u_tr_k ... u_tr_{k+N_c-1}] onto the input rows.
    """

    A: np.ndarray
    G: np.ndarray
    U: np.ndarray
    lower0: np.ndarray
    upper0: np.ndarray

    def bounds(self, x_bar: np.ndarray, u_tr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) for the current x_bar_k and feed-forward u_tr (N_c x m)."""
        shift = self.G @ x_bar + self.U @ np.ravel(u_tr)
        return self.lower0 - shift, self.upper0 - shift


def condensed_constraints(pred: Prediction, spec: ConstraintSpec) -> CondensedConstraints:
    """The rows of (3.30)/(3.45) for the prediction."""
    P, H = pred.P, pred.H
    N_p, n, k = H.shape
    m = pred.P_u.shape[1]
    N_c = pred.N_c
    du = spec.du_index
    rows_A = [H[:N_c, du, :].reshape(-1, k)]
    rows_G = [P[:N_c, du, :].reshape(-1, n)]
    rows_U = [np.eye(N_c * m)]
    lo = [np.tile(spec.u_min, N_c)]
    hi = [np.tile(spec.u_max, N_c)]
    bounded = np.flatnonzero(np.isfinite(spec.x_min) | np.isfinite(spec.x_max))
    if len(bounded):
        rows_A.append(H[:, bounded, :].reshape(-1, k))
        rows_G.append(P[:, bounded, :].reshape(-1, n))
        rows_U.append(np.zeros((N_p * len(bounded), N_c * m)))
        lo.append(np.tile(spec.x_min[bounded], N_p))
        hi.append(np.tile(spec.x_max[bounded], N_p))
    if spec.terminal is not None:
        H_omega, b = spec.terminal
        rows_A.append(H_omega @ H[-1])
        rows_G.append(H_omega @ P[-1])
        rows_U.append(np.zeros((len(b), N_c * m)))
        lo.append(np.full(len(b), -np.inf))
        hi.append(np.asarray(b, dtype=float))
    return CondensedConstraints(
        A=np.vstack(rows_A),
        G=np.vstack(rows_G),
        U=np.vstack(rows_U),
        lower0=np.concatenate(lo),
        upper0=np.concatenate(hi),
    )

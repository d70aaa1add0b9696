"""The condensed prediction of a sliding window of step models, updated instead of rebuilt.

The LTV-MPC (3.2, Remark of 3.3.4) keeps its N_p step models in a FIFO: every step the oldest model
leaves and one new model enters at the far end. With the increments parametrised per step,
delta_u_{k+i} = K_i x_bar_{k+i} + z_i (`controllers.linear.condensed`; K_i fixed when model i enters),
the response of x_bar_{k+i+1} to z_j is H[i][j] = Phi(i+1, j+1) B_j with Phi(a, b) = A_K,a-1 ... A_K,b.
After the window slides by one model (new index i' = i - 1):

    H'[i][j] = H[i+1][j+1]                       j < N_c - 1, i < N_p - 1  (a copy)
    H'[i][N_c-1] = Phi'(i+1, N_c) B'_{N_c-1}       the one new column: one n x m propagation
    H'[N_p-1][j] = A_K'_{N_p-1} H'[N_p-2][j]        the one new row (the new model)

and the condensed Hessian (3.12) keeps its old blocks: the response of x_bar_{k+1} to z_j, j >= 1, is
zero, so no term leaves the sums of the blocks (j, l >= 1), and

    Lambda'[:-1, :-1] = Lambda[1:, 1:] + (terms of the new last row) (+ the change of the terminal weight)
    Lambda'[:, -1]    = sum_i H'_i^T Q_i H'_i[:, new] + the increment terms   (one n x m column of sums)

That is O(N_p n^2 m) per step instead of O(N_p n^2 N_c m) for H and O(N_p n N_c^2 m^2) for Lambda.
The free response P[i] = Phi(i+1, 0) loses its first factor at every slide; it is never formed as a
matrix (that was N_p products of n x n by n x n per step, most of the preparation): the feedback
phase propagates the measured x_bar itself, x_{i+1} = A_K,i x_i (N_p matrix-vector products,
`free_response`), and applies it to the linear term F x_bar (3.12) and to the state-dependent part
of the constraint bounds (`linear_term`, `state_shift`). The new column needs only the response to
z_{N_c-1}, an n x m block propagated from step N_c on.

No sums are subtracted and every block leaves the window after N_c slides, so the update does not
drift: `tests/test_sliding.py` checks it against a full rebuild after many slides.

H is double-buffered (the slide writes the spare buffer, which then becomes H). A caller may hold
the H of a step to form that step's prediction later (the LTI/LTV-MPCs' lazy `x_bar_predicted`):
a spare buffer that anyone besides the window still references is never overwritten; that slide
writes into a fresh one instead.
"""

from __future__ import annotations

import sys

import numpy as np

from controllers.linear.condensed import ConstraintSpec, Prediction, prediction_matrices
from controllers.linear.kernels import Kernels


class _Fifo:
    """A window of N arrays (N, ...) kept as the contiguous view `window` = buffer[head:head + N] of a
    buffer of 2N: `push` moves the window on by one item (no copy of the other N - 1, which the
    in-place shift `window[:-1] = window[1:]` made every step: 0.6 MB for the LTV-MPC's A_K) and
    copies the window back to the start once every N pushes."""

    def __init__(self, items: np.ndarray):
        self.N = items.shape[0]
        self._buffer = np.empty((2 * self.N, *items.shape[1:]))
        self._buffer[: self.N] = items
        self._head = 0
        self.window = self._buffer[: self.N]

    def push(self, item: np.ndarray) -> np.ndarray:
        """Drop the oldest item, append `item`; the new window."""
        N, head = self.N, self._head + 1
        if head > N:  # the window reached the buffer's end: its newest N - 1 items back to the start
            self._buffer[: N - 1] = self._buffer[head : head + N - 1]
            head = 0
        self._buffer[head + N - 1] = item
        self._head = head
        self.window = self._buffer[head : head + N]
        return self.window


class SlidingCondensed:
    """Condensed prediction, Hessian and constraint rows of a window of N_p step models.

    Q (n x n) weighs x_bar_1..x_bar_{N_p-1}, Q_terminal x_bar_{N_p}, R (m x m) every increment.
    `rebuild(A_K, B, K)` from a whole window (A_K = A + B K per step); `slide(A_K_new, B_new, K_new)`
    drops the oldest model and appends one. After either: `Lambda` (k x k, k = N_c m), the rows
    `A_rows` (lower <= A_rows z <= upper), `prediction` (for the first increment and the plan).
    """

    def __init__(
        self,
        N_p: int,
        N_c: int,
        Q: np.ndarray,
        R: np.ndarray,
        Q_terminal: np.ndarray,
        spec: ConstraintSpec,
        kernels: Kernels | None = None,
    ):
        if not 1 <= N_c < N_p:
            raise ValueError(f"need 1 <= N_c < N_p, got N_c={N_c}, N_p={N_p}")
        self.N_p, self.N_c = N_p, N_c
        self.Q, self.R, self.Q_terminal = Q, R, Q_terminal
        self.n, self.m = Q.shape[0], R.shape[0]
        self.k = N_c * self.m
        self.spec = spec
        self.kernels = kernels or Kernels()  # the recursions through the window, compiled
        self._q_diag = np.diag(Q) if np.count_nonzero(Q - np.diag(np.diag(Q))) == 0 else None
        self.bounded = np.flatnonzero(np.isfinite(spec.x_min) | np.isfinite(spec.x_max))
        du = np.arange(self.n)[spec.du_index]
        # rows: inputs u_{k+j}, j < N_c (du part of x_bar_{j+1}), then the bounded entries of x_bar_1..N_p
        self._row_step = np.concatenate(
            [np.repeat(np.arange(N_c), len(du)), np.repeat(np.arange(N_p), len(self.bounded))]
        )
        self._row_state = np.concatenate([np.tile(du, N_c), np.tile(self.bounded, N_p)])
        self._row_flat = self._row_step * self.n + self._row_state
        self.lower0 = np.concatenate([np.tile(spec.u_min, N_c), np.tile(spec.x_min[self.bounded], N_p)])
        self.upper0 = np.concatenate([np.tile(spec.u_max, N_c), np.tile(spec.x_max[self.bounded], N_p)])
        self.n_input_rows = N_c * len(du)
        self._dQ_terminal = Q - Q_terminal
        self.A_K = self.B = self.K = None
        self.H = self.H_u = self._C = None
        self.Lambda = None

    # ------------------------------------------------------------------ full build
    def rebuild(self, A_K: np.ndarray, B: np.ndarray, K: np.ndarray) -> None:
        """Everything from a whole window: A_K (N_p, n, n) = A + B K, B (N_p, n, m), K (N_p, m, n)."""
        self._fifos = tuple(_Fifo(np.asarray(x, dtype=float)) for x in (A_K, B, K))
        self.A_K, self.B, self.K = (fifo.window for fifo in self._fifos)
        pred = prediction_matrices(self.A_K, self.B, self.N_c)  # A_K is closed already: no K here
        # the increments: dU_i = K_i x_i + z_i (prediction_matrices with K = None gave z_i only)
        H_prev = np.concatenate([np.zeros((1, self.n, self.k)), pred.H[:-1]])
        n, m, N_p = self.n, self.m, self.N_p
        self.H = np.ascontiguousarray(pred.H)
        self._C = np.zeros((N_p, n, m))  # response of x_bar_{i+1} to the newest z, see `slide`
        self._X = np.empty((N_p + 1, n))  # free response buffer: x_bar_0 .. x_bar_{N_p}
        self.H_u = np.matmul(self.K, H_prev) + pred.H_u
        QH = self._weigh_rows(self.H)
        RH = np.matmul(self.R, self.H_u)
        k = self.k
        Lam = self.H.reshape(-1, k).T @ QH.reshape(-1, k) + self.H_u.reshape(-1, k).T @ RH.reshape(-1, k)
        self.Lambda = Lam + Lam.T
        self._spare_H, self._spare_Hu = np.empty_like(self.H), np.empty_like(self.H_u)
        self._rows()

    # ------------------------------------------------------------------ the slide
    def slide(self, A_K_new: np.ndarray, B_new: np.ndarray, K_new: np.ndarray) -> None:
        """Drop the oldest step model, append (A_K_new, B_new, K_new); update everything (see module)."""
        N_c, m, k = self.N_c, self.m, self.k
        new_col = slice(k - m, k)
        old_cols = slice(0, k - m)
        # the FIFO of the step models (views of the window, see `_Fifo`)
        self.A_K, self.B, self.K = (fifo.push(x) for fifo, x in zip(self._fifos, (A_K_new, B_new, K_new), strict=True))
        A_K, B, K = self.A_K, self.B, self.K
        H_old, Hu_old = self.H, self.H_u
        if sys.getrefcount(self._spare_H) > 2:  # held by someone (a lazy prediction of a past step)
            self._spare_H = np.empty_like(H_old)  # ... which keeps it: a fresh buffer for this slide
        H, Hu = self._spare_H, self._spare_Hu  # double buffers: no large allocation per step
        H[:-1, :, old_cols] = H_old[1:, :, m:]
        Hu[:-1, :, old_cols] = Hu_old[1:, :, m:]
        # the new column c (x response to z_{N_c-1}): zero before step N_c - 1, B_{N_c-1} there, then
        # one n x m product per later model
        C = self._C
        C[N_c - 1] = B[N_c - 1]
        self.kernels.propagate(A_K, C, N_c)
        H[:, :, new_col] = C
        np.matmul(A_K[-1], H[-2, :, old_cols], out=H[-1, :, old_cols])
        # increments: H_u[i] = K_i H[i-1] + E_i; old blocks copied, the new column and row computed
        Hu[0, :, new_col] = 0.0
        np.matmul(K[1:], C[:-1], out=Hu[1:, :, new_col])
        Hu[N_c - 1, :, new_col] += np.eye(m)
        np.matmul(K[-1], H[-2, :, old_cols], out=Hu[-1, :, old_cols])
        # Hessian: old blocks shifted, plus the new last row, plus the change of weight of the old last row
        Lam = np.empty((k, k))
        h_last, hu_last = H[-1, :, old_cols], Hu[-1, :, old_cols]
        h_moved = H[-2, :, old_cols]  # was the terminal row, now weighed by Q
        Lam[old_cols, old_cols] = (
            0.5 * self.Lambda[m:, m:]
            + h_last.T @ (self.Q_terminal @ h_last)
            + hu_last.T @ (self.R @ hu_last)
            + h_moved.T @ (self._dQ_terminal @ h_moved)
        )
        QH_col = self._weigh_rows(C)  # = H[:, :, new_col], contiguous
        new = H.reshape(-1, k).T @ QH_col.reshape(-1, m) + Hu.reshape(-1, k).T @ (
            np.matmul(self.R, Hu[:, :, new_col]).reshape(-1, m)
        )
        Lam[:, new_col] = new
        Lam[new_col, :] = new.T
        self._spare_H, self._spare_Hu = self.H, self.H_u
        self.H, self.H_u = H, Hu
        self.Lambda = 2.0 * Lam
        self._rows()

    # ------------------------------------------------------------------ feedback-phase products
    def linear_term(self, Px: np.ndarray, Pux: np.ndarray) -> np.ndarray:
        """F x_bar of (3.12) from the free responses Px = P x_bar (N_p n) and Pux = P_u x_bar (N_p m)."""
        N_p, n, k = self.N_p, self.n, self.k
        QPx = self._weigh_rows(Px.reshape(N_p, n, 1)).reshape(-1)
        RPux = (Pux.reshape(N_p, self.m) @ self.R.T).reshape(-1)
        return 2.0 * (self.H.reshape(-1, k).T @ QPx + self.H_u.reshape(-1, k).T @ RPux)

    def free_response(self, x_bar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P x_bar, P_u x_bar), stacked over the horizon (N_p n,), (N_p m,): x_bar propagated through
        the closed-loop models, x_{i+1} = A_K,i x_i, and the increments K_i x_i."""
        X = self._X
        self.kernels.free_response(self.A_K, x_bar, X)
        Pux = np.matmul(self.K, X[:-1, :, None])
        return X[1:].reshape(-1).copy(), Pux.reshape(-1)

    def state_shift(self, Px: np.ndarray) -> np.ndarray:
        """G x_bar: the part of every constraint row's bound that the state moves (same row order)."""
        return Px[self._row_flat]

    @property
    def row_index(self) -> np.ndarray:
        """The entry of the stacked x_bar_1..N_p (N_p n,) each constraint row bounds: G x_bar = Px[row_index]."""
        return self._row_flat

    @property
    def P(self) -> np.ndarray:
        """Free response P[i]: x_bar_{i+1} = P[i] x_bar_0 + H[i] z (N_p, n, n), formed when read
        (not on the controller's path)."""
        P = np.empty((self.N_p, self.n, self.n))
        np.matmul(self.A_K[0], np.eye(self.n), out=P[0])
        for i in range(1, self.N_p):
            np.matmul(self.A_K[i], P[i - 1], out=P[i])
        return P

    @property
    def P_u(self) -> np.ndarray:
        """P_u[i] = K_i P[i-1] (P[-1] = I), formed when read."""
        P_prev = np.concatenate([np.eye(self.n)[None], self.P[:-1]])
        return np.matmul(self.K, P_prev)

    @property
    def prediction(self) -> Prediction:
        """The window's prediction in the shape of `controllers.linear.condensed.Prediction`."""
        return Prediction(self.P, self.H, self.P_u, self.H_u)

    # ------------------------------------------------------------------ helpers
    def _weigh_rows(self, X: np.ndarray) -> np.ndarray:
        """Q X[i] for i < N_p - 1 and Q_terminal X[N_p - 1] (X: (N_p, n, c))."""
        if self._q_diag is not None:
            out = self._q_diag[None, :, None] * X
        else:
            out = np.matmul(self.Q, X)
        out[-1] = self.Q_terminal @ X[-1]
        return out

    def _rows(self) -> None:
        H = self.H.reshape(-1, self.k)
        self.A_rows = np.ascontiguousarray(H[self._row_flat])

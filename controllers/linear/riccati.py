"""The discrete Riccati solution as the terminal cost of an MPC ((3.14)-(3.17)), kept in the offline cache.

For one LTI model the minimum-trace solution of the LMI (3.16)-(3.17) is the Riccati solution P
(tests/test_ch3_mpc.py checks it against the SDP); the gain K is the LQR's, delta_u = K x_bar.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.offline import cached_arrays


def riccati_terminal(A_bar: np.ndarray, B_bar: np.ndarray, Q: np.ndarray, R: np.ndarray):
    """(P, K): the discrete Riccati solution and the LQR gain with delta_u = K x_bar (3.14)-(3.17)."""
    from scipy.linalg import solve_discrete_are  # here: a cached flight never needs scipy.linalg (0.2 s import)

    P = solve_discrete_are(A_bar, B_bar, Q, R)
    K = -np.linalg.solve(R + B_bar.T @ P @ B_bar, B_bar.T @ P @ A_bar)
    return 0.5 * (P + P.T), K


def cached_riccati_terminal(A_bar, B_bar, Q, R, cache_dir: Path | None = None):
    """`riccati_terminal`, computed once per (A_bar, B_bar, Q, R) and kept in the offline cache."""

    def compute():
        P, K = riccati_terminal(A_bar, B_bar, Q, R)
        return {"P": P, "K": K}

    terminal = cached_arrays("riccati", [A_bar, B_bar, Q, R], compute, cache_dir=cache_dir)
    return terminal["P"], terminal["K"]

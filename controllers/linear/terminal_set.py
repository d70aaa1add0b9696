"""The terminal set Omega of the LTI-MPC (3.27), computed once and cached on disk.

The thesis iterates the one-step operator (3.27) from Omega_0 = E_hat ∩ {K omega ∈ V}. Its
existential form (there is a delta_u in V ...) needs a projection from 32 to 28 dimensions, which is
not tractable; with the terminal law delta_u = K x_bar fixed (the law of the terminal cost), the
iteration becomes the maximal positively invariant set of A_K = A_bar + B_bar K inside
X = E_hat ∩ U_hat ∩ {K x ∈ V}, computed by the Gilbert-Tan iteration with LP redundancy removal
(`controllers.sets.maximal_positively_invariant`). X holds:
- E_hat: the state-error bounds (3.48) on the bounded entries of x_bar;
- U_hat: the actuator limits on the input-deviation part du of x_bar (u = u_eq + du in U, (3.18));
- V: the input-increment bounds (`Chapter3Tuning.delta_u_max`).
Every point of Omega stays in X forever under the terminal law, so the MPC's terminal constraint
x_bar_{k+N_p} ∈ Omega (3.28)-(3.29) keeps its stability argument.

The result is cached on disk (`controllers.offline`), keyed by the SHA-256 of A_K and X.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from controllers.offline import cached_arrays

LOG = logging.getLogger(__name__)


def terminal_constraint_set(
    A_K: np.ndarray,
    x_min: np.ndarray,
    x_max: np.ndarray,
    K: np.ndarray,
    delta_u_max: np.ndarray,
    max_iter: int = 400,
    cache_dir: Path | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """(H_Omega, b) of the MPI set of A_K in {x_min <= x <= x_max, |K x| <= delta_u_max}, or None.

    None (with a warning) when the iteration does not converge within max_iter: the MPC then runs
    with its terminal cost only.
    """
    from controllers.sets import HPolytope, maximal_positively_invariant

    n = A_K.shape[0]
    rows, b = [], []
    for i in range(n):
        if np.isfinite(x_max[i]):
            rows.append(np.eye(n)[i])
            b.append(x_max[i])
        if np.isfinite(x_min[i]):
            rows.append(-np.eye(n)[i])
            b.append(-x_min[i])
    rows.extend(K)
    b.extend(delta_u_max)
    rows.extend(-K)
    b.extend(delta_u_max)
    H, b = np.array(rows), np.array(b, dtype=float)

    def compute() -> dict[str, np.ndarray]:
        LOG.info("computing the terminal set (once; about two minutes on a 2-core machine)")
        result = maximal_positively_invariant(A_K, HPolytope(H, b), max_iter=max_iter, max_rows=8000)
        LOG.info(
            "terminal set: %s, %d rows after %d iterations (%.1f s)",
            result.status,
            result.polytope.n_rows,
            result.iterations,
            result.seconds,
        )
        return {
            "H": result.polytope.H,
            "b": result.polytope.b,
            "converged": np.array(result.converged),
            "iterations": np.array(result.iterations),
        }

    omega = cached_arrays("omega", [A_K, H, b], compute, text=f"max_iter={max_iter}", cache_dir=cache_dir)
    if not bool(omega["converged"]):
        LOG.warning("the terminal set did not converge within %d iterations: terminal cost only", max_iter)
        return None
    return omega["H"], omega["b"]

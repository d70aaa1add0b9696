"""The online part of the tube-based MPCs (chapter 4.2): reachable sets and tightened constraints.

With R_0 = {0} and a box disturbance set W = ⟨c_W, diag(r_W)⟩, the reachable sets of (4.43),
    R_{i+1} = A_K,i R_i ⊕ W,        A_K,i = A(ζ) + B(ζ) K(ζ) at prediction step i,
are zonotopes: R_i = ⟨c_i, [Φ_{i,0} diag(r_W), …, Φ_{i,i-1} diag(r_W)]⟩ with the transition
products Φ_{i,l} = A_K,i-1 ⋯ A_K,l+1 (Φ_{i,i-1} = I) and c_{i+1} = A_K,i c_i + c_W.
For box constraints E = {e_min ≤ Δx ≤ e_max}, V = {v_min ≤ δu ≤ v_max} the Pontryagin
differences (4.46), (4.47) are boxes again, exactly, with the support of R_i along ±e_j:
    h_{R_i}(±e_j) = ±c_i,j + Σ_l |e_jᵀ Φ_{i,l}| r_W,
    Ē_i = E ⊖ R_i  (i = 1..N_p),      V̄_i = V ⊖ K_i R_i  (i = 0..N_c-1, V̄_0 = V),
and the terminal set (4.51) Ω ⊖ R_N is b_Ω - h_{R_N}(H_Ω) row by row. No vertex enumeration,
no LP: a few small matrix products per prediction step, which is what makes the thesis's
"set arithmetic too slow to run online" run online.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.sets.box import Box
from controllers.sets.polytope import HPolytope
from controllers.sets.zonotope import Zonotope


@dataclass(frozen=True)
class TightenedConstraints:
    """Box constraints for the nominal MPC (4.48)-(4.49), in the units of Δx and δu.

    state_lower, state_upper: (N, n); row i-1 bounds Δx^nom_{k+i}, i = 1..N (4.46).
    input_lower, input_upper: (N, m); row i bounds g_{k+i}, i = 0..N-1 (4.47).
    R_N: the reachable set at the end of the horizon, for the terminal set (4.51).
    reach_centres (N, n), reach_generators (N, n, N n): R_i = ⟨reach_centres[i-1], reach_generators[i-1]⟩,
    i = 1..N (columns of the disturbance blocks not yet reached are zero); reach_half_widths (N, n):
    the half-widths of the boxes bounding them, h_{R_i}(e_j) - c_i,j (what (4.46) takes off E).
    A step whose lower bound exceeds its upper bound has an empty tightened set (W too large
    for the constraints): check `feasible` before handing the bounds to a QP.
    """

    state_lower: np.ndarray
    state_upper: np.ndarray
    input_lower: np.ndarray
    input_upper: np.ndarray
    R_N: Zonotope
    reach_centres: np.ndarray
    reach_generators: np.ndarray
    reach_half_widths: np.ndarray

    @property
    def feasible(self) -> bool:
        """All tightened sets are non-empty."""
        return bool(np.all(self.state_lower <= self.state_upper) and np.all(self.input_lower <= self.input_upper))


def _stack(matrices, name: str, shape_tail: tuple[int, ...] | None = None) -> np.ndarray:
    array = np.asarray(matrices, dtype=float)
    if array.ndim != 3 or (shape_tail is not None and array.shape[1:] != shape_tail):
        want = "(N, n, n)" if shape_tail is None else f"(N, {shape_tail[0]}, {shape_tail[1]})"
        raise ValueError(f"{name} must be a sequence of matrices of shape {want}, got {array.shape}")
    return array


def tightened_bounds(
    A_K_sequence: Sequence[np.ndarray] | np.ndarray,
    K_sequence: Sequence[np.ndarray] | np.ndarray,
    W: Box,
    E: Box,
    V: Box,
) -> TightenedConstraints:
    """Ē_i = E ⊖ R_i (4.46) and V̄_i = V ⊖ K_i R_i (4.47) along the horizon, exactly.

    A_K_sequence: N closed-loop matrices A_K,0..A_K,N-1 (n × n), time-varying allowed: step i
        maps R_i to R_{i+1} by (4.43) (A_K,0 meets R_0 = {0} only, so R_1 = W whatever it is). K_sequence: N gains K_0..K_N-1 (m × n), or one gain for
        every step. W, E, V: boxes in R^n, R^n, R^m.
    Cost: one (n × n)·(n × i n) product per step, then one batched product for all the
    supports; O(N² n³) flops, no Python loop over rows or generators
    (0.1-0.3 ms for 10 states and N = 10, see `python -m benchmarks.sets`).
    """
    A = _stack(A_K_sequence, "A_K_sequence")
    N, n = A.shape[0], A.shape[1]
    if A.shape[2] != n:
        raise ValueError(f"A_K matrices must be square, got {A.shape[1:]}")
    K = np.asarray(K_sequence, dtype=float)
    if K.ndim == 2:
        K = np.broadcast_to(K, (N,) + K.shape)
    m = V.dim
    K = _stack(K, "K_sequence", (m, n))
    if K.shape[0] != N:
        raise ValueError(f"K_sequence has {K.shape[0]} gains for {N} closed-loop matrices")
    if W.dim != n or E.dim != n:
        raise ValueError(f"W and E must live in R^{n}, got {W.dim} and {E.dim}")

    r_W, c_W = W.half_widths, W.center
    shifted = bool(np.any(c_W != 0.0))
    # S[i] = [c_{i+1} | Φ_{i+1,0} … Φ_{i+1,i} | 0 …]: R_{i+1} = ⟨c_{i+1}, S[i][:, 1:] diag(r_W, …)⟩.
    # Only the products are formed in the loop (one numpy call per step); all supports are
    # taken afterwards in one batched call each, which is what makes this fast. A_K,0 acts on
    # R_0 = {0} and so never enters (R_1 = W).
    S = np.zeros((N, n, 1 + N * n))
    steps = np.arange(N)
    S[:, :, 1:].reshape(N, n, N, n)[steps, :, steps, :] = np.eye(n)  # the "⊕ W" blocks Φ_{i+1,i} = I
    if shifted:
        S[0, :, 0] = c_W
    for i in range(1, N):
        cols = 1 + i * n  # the centre column and the i disturbance blocks of R_i
        np.matmul(A[i], S[i - 1, :, :cols], out=S[i, :, :cols])  # R_{i+1} = A_K,i R_i ⊕ W (4.43)
        if shifted:
            S[i, :, 0] += c_W
    weights = np.empty(1 + N * n)  # [0, r_W, …, r_W]: the centre column is not a generator
    weights[0] = 0.0
    weights[1:].reshape(N, n)[:] = r_W
    state_center = S[:, :, 0]  # (N, n): c_1 … c_N
    state_margin = np.abs(S) @ weights  # (N, n): Σ_l |e_jᵀ Φ_{i,l}| r_W
    input_center = np.zeros((N, m))
    input_margin = np.zeros((N, m))
    if N > 1:  # K_i R_i for i = 1..N-1 (R_0 = {0}: V̄_0 = V)
        KS = K[1:] @ S[:-1]  # (N-1, m, 1 + N n)
        input_center[1:] = KS[:, :, 0]
        input_margin[1:] = np.abs(KS) @ weights

    generators = S[:, :, 1:] * weights[1:]  # (N, n, N n): R_1 .. R_N
    R_N = Zonotope.trusted(state_center[-1], generators[-1])
    return TightenedConstraints(
        state_lower=E.lower - state_center + state_margin,
        state_upper=E.upper - state_center - state_margin,
        input_lower=V.lower - input_center + input_margin,
        input_upper=V.upper - input_center - input_margin,
        R_N=R_N,
        reach_centres=state_center,
        reach_generators=generators,
        reach_half_widths=state_margin,
    )


def tightened_terminal(Omega: HPolytope, R_N: Zonotope) -> HPolytope:
    """The nominal terminal set Ω ⊖ R_N of (4.51): rows H_Ω x ≤ b_Ω - h_{R_N}(H_Ω).

    Exact for any dimension, with the rows of Ω unchanged (a QP sees a fixed matrix; only the
    right-hand side moves). The result may be empty if R_N is too large: check `is_empty()`
    offline, or that the right-hand side admits a point, before using it online.
    """
    return Omega.minus(R_N)


def reachable_sets(A_K_sequence: Sequence[np.ndarray] | np.ndarray, W: Box | Zonotope) -> list[Zonotope]:
    """R_0 = {0}, R_{i+1} = A_K,i R_i ⊕ W (4.43): the N + 1 zonotopes themselves.

    For diagnostics, plots and tests; the online path uses `tightened_bounds`, which never
    forms these generator matrices step by step.
    """
    A = _stack(A_K_sequence, "A_K_sequence")
    W_z = W.as_zonotope() if isinstance(W, Box) else W
    R = [Zonotope.point(np.zeros(W_z.dim))]
    for A_i in A:
        R.append(R[-1].linear_map(A_i).minkowski_sum(W_z))
    return R

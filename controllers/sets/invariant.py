"""Invariant sets: the terminal sets Ω of the LTI-MPC, the EMPC and the tube MPCs.

How the thesis's iteration is computed here
-------------------------------------------
The thesis computes Ω by iterating the one-step operator (3.27),
    Q(Ω) = {Δx̄ ∈ Ê : ∃ δu ∈ V, Ā Δx̄ + B̄ δu ∈ Ω},
from Ω_0 = Ê ∩ {ω : K ω ∈ V} until Ω_{k+1} = Ω_k (or ∅). The "∃ δu" makes Q a projection
of a polytope in (Δx̄, δu) onto Δx̄, which needs Fourier-Motzkin elimination or vertex
enumeration: impossible at the 28 states of the load-perspective model. With the terminal law
fixed to δu = K Δx̄ (the law the initialisation Ω_0 already uses, and the one that makes the
terminal cost a Lyapunov function), the operator becomes a linear preimage,
    Q_K(Ω) = {x ∈ Ê ∩ {K x ∈ V} : A_K x ∈ Ω},  A_K = Ā + B̄ K,
and the iteration Ω_{k+1} = Ω_k ∩ Q_K(Ω_k) computes the maximal positively invariant (MPI) set
of x+ = A_K x inside X = Ê ∩ {K x ∈ V} (Definition 2.14; Gilbert & Tan 1991). It is a subset
of the thesis's maximal control invariant set and a valid terminal set: every state in it stays
in it under δu = K Δx̄ while satisfying the state and input constraints.

The same reading of the robust one-step operator (4.50), with the gain K(ζ) fixed per vertex of
the polytope Δ ((4.42), (4.101)-(4.102)), gives the maximal robust positively invariant set:
    Q̃(Ω) = {x ∈ X : A_K,i x + w ∈ Ω ∀ w ∈ W, ∀ vertices i}
         = X ∩ ⋂_i {x : H_Ω A_K,i x ≤ b_Ω - h_W(H_Ω)}           (Kolmanovsky & Gilbert 1998).

The algorithm (one routine for the three cases)
----------------------------------------------
O_0 = X with redundant rows removed. If O_k = O_{k-1} ∩ F_k, where F_k are the rows added at
step k, then Pre(O_k) ⊇ O_k ∩ Pre(F_k), because every older row r satisfies
Pre(r) ⊇ Pre(O_{k-1}) ⊇ O_k. So each one-step only maps the rows that were new in the last
one (the "front"), for every vertex A_K,i:
    candidates: (H_F A_K,i) x ≤ b_F - h_W(H_F),
and keeps the candidates that are irredundant for O_k. They form the next front; when none is
left, O_{k+1} = O_k and O_k is invariant (finite determination, Property 2.1 (iii)). With one
vertex and W = {0} this is Gilbert-Tan's O_{k+1} = O_k ∩ {x : H A_K^{k+1} x ≤ b} with redundant
rows never added, and with W ≠ {0} Kolmanovsky-Gilbert's b - Σ_{j≤k} h_W((A_K^j)ᵀ Hᵀ).

Deciding a candidate costs at most one LP over O_k (warm-started, dual simplex), and usually
none: a candidate is redundant if it is parallel to a tighter row or its support on the bounding
box of X is below its bound, and irredundant if a known point of O_k violates it (maximisers of
earlier LPs, and where rays from the Chebyshev centre along the candidate normals leave O_k).
Accepted rows join the LP model at once, so later candidates are tested against them too. Old
rows that newer ones make redundant are pruned when the row count doubles (and no more once a
pruning removes less than 10 %), and once at the end.

Measured (2 cores, `python -m benchmarks.sets`): 10 states with slow poles (ρ = 0.97), 37
one-steps, 402 rows, 1.1 s; 28 states with fast poles (ρ = 0.86), 6 one-steps, 258 rows, 0.6 s.
The row count is intrinsic, not an artefact: for slow poles (ρ = 0.996, 28 states) the MPI set
gains ~60 irredundant rows per one-step for hundreds of one-steps, and for a 10-state model with
4 distinct vertices the irredundant new rows grew 112 → 334 → 974 → 2588 per one-step even with
full redundancy removal at every step. `max_rows` bounds such runs; `polytopic_rpi_by_mismatch_bound`
is a sound, single-model alternative for the polytopic case.

Redundancy is decided with a tolerance (1e-8 on unit rows): the result is the exact MPI set up
to that margin, and the iteration always stops (after at most max_iter one-step applications).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from controllers.sets._lp import Backend, HalfspaceLP
from controllers.sets.box import Box
from controllers.sets.polytope import REDUNDANCY_TOLERANCE, HPolytope, SupportFunction, reduce_rows
from controllers.sets.zonotope import Zonotope

Status = Literal["converged", "empty", "max_iter", "max_rows"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class InvariantSetResult:
    """Outcome of an invariant-set iteration.

    polytope: the last iterate O_k (the invariant set if status == "converged"; the canonical
        empty set if "empty"; a superset of the invariant set if "max_iter").
    iterations: how many one-step operators were applied.
    status: "converged" (O_{k+1} = O_k), "empty" (the constraints admit no invariant set, the
        thesis's stop on Ω_{k+1} = ∅), "max_iter" (not finitely determined within max_iter) or
        "max_rows" (the iterate outgrew max_rows). In the last two cases the polytope is a
        superset of the invariant set: do not use it as a terminal set.
    seconds: wall-clock time of the computation.
    """

    polytope: HPolytope
    iterations: int
    status: Status
    seconds: float

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def is_empty(self) -> bool:
        return self.status == "empty"

    @property
    def n_rows(self) -> int:
        return self.polytope.n_rows


def closed_loop_constraints(E: Box | HPolytope, V: Box | HPolytope, K: np.ndarray | Sequence[np.ndarray]) -> HPolytope:
    """X = E ∩ {x : K_i x ∈ V for every gain K_i}: the initial set Ω_0 of (3.27) and of (4.50).

    E: state (error) constraint set in R^n; V: input constraint set in R^m; K: one gain (m × n)
    or a list of them (one per vertex of the polytope Δ).
    """
    E_poly = E.as_polytope() if isinstance(E, Box) else E
    V_poly = V.as_polytope() if isinstance(V, Box) else V
    gains = [np.asarray(K, dtype=float)] if np.ndim(K) == 2 else [np.asarray(k, dtype=float) for k in K]
    X = E_poly
    for gain in gains:
        if gain.shape != (V_poly.dim, E_poly.dim):
            raise ValueError(f"gain must have shape ({V_poly.dim}, {E_poly.dim}), got {gain.shape}")
        X = X.intersect(V_poly.linear_preimage(gain))
    return X


def maximal_positively_invariant(
    A_K: np.ndarray,
    X: HPolytope,
    max_iter: int = 200,
    tol: float = REDUNDANCY_TOLERANCE,
    backend: Backend = "auto",
    max_rows: int | None = None,
) -> InvariantSetResult:
    """The MPI set of x+ = A_K x inside X (Definition 2.14): the terminal set Ω of (3.27) for
    the fixed terminal law δu = K Δx̄, with A_K = Ā + B̄ K and X = Ê ∩ {K x ∈ V} (see the module
    docstring for why this is the tractable reading of the thesis's iteration)."""
    return _iterate([A_K], X, None, max_iter, tol, backend, max_rows)


def maximal_robust_positively_invariant(
    A_K: np.ndarray,
    X: HPolytope,
    W: SupportFunction,
    max_iter: int = 200,
    tol: float = REDUNDANCY_TOLERANCE,
    backend: Backend = "auto",
    max_rows: int | None = None,
) -> InvariantSetResult:
    """The maximal RPI set of x+ = A_K x + w, w ∈ W, inside X (Definition 2.21): the robust
    one-step operator (4.50) with a fixed gain; W is a Box or Zonotope (any support function)."""
    return _iterate([A_K], X, W, max_iter, tol, backend, max_rows)


def maximal_robust_positively_invariant_polytopic(
    A_vertices: Sequence[np.ndarray],
    X: HPolytope,
    W: SupportFunction | None = None,
    max_iter: int = 200,
    tol: float = REDUNDANCY_TOLERANCE,
    backend: Backend = "auto",
    max_rows: int | None = None,
) -> InvariantSetResult:
    """The maximal RPI set of x+ = A_K(ζ) x + w for every A_K(ζ) in the convex hull of the
    vertices A_K,i = A_i + B_i K_i ((4.101)-(4.102), gains (4.42)) and w ∈ W (W = None: no
    disturbance). A set invariant for every vertex is invariant for their convex hull, because
    the halfspace rows are linear in A. Iterates (4.50) with O_{k+1} = O_k ∩ ⋂_i Pre_i(O_k)."""
    if len(A_vertices) == 0:
        raise ValueError("need at least one vertex closed-loop matrix")
    return _iterate(list(A_vertices), X, W, max_iter, tol, backend, max_rows)


def polytopic_rpi_by_mismatch_bound(
    A_vertices: Sequence[np.ndarray],
    X: HPolytope,
    W: Box,
    A_nominal: np.ndarray | None = None,
    max_iter: int = 200,
    tol: float = REDUNDANCY_TOLERANCE,
    backend: Backend = "auto",
    max_rows: int | None = None,
) -> InvariantSetResult:
    """A robust positively invariant set for the polytopic family, computed with one model only.

    The exact polytopic iteration (4.50) can need ever more rows: for a 10-state, 4-vertex model
    shaped like the thesis's, the irredundant new rows grew 112 → 334 → 974 → 2588 per one-step
    (with redundancy removal at every step). This function trades maximality for tractability:
    writing A_K,i x + w = A_0 x + (A_K,i - A_0) x + w, every state of X sees the mismatch
    (A_K,i - A_0) x in the box B = hull ⋃_i (A_K,i - A_0) X (2n LPs per vertex), so the maximal RPI
    set of x+ = A_0 x + w', w' ∈ W ⊕ B, inside X is RPI for every vertex and their convex hull
    (sound, not maximal; status "empty" when the mismatch is too large for X).
    A_nominal defaults to the mean of the vertices, which keeps B small.
    """
    start = time.perf_counter()
    n = X.dim
    maps = [_square(A, n) for A in A_vertices]
    if not maps:
        raise ValueError("need at least one vertex closed-loop matrix")
    A_0 = np.mean(maps, axis=0) if A_nominal is None else _square(A_nominal, n)
    reduced = X.remove_redundancy(tol, backend=backend)
    if reduced.is_empty():
        return InvariantSetResult(HPolytope.empty(n), 0, "empty", 0.0)
    upper = np.full(n, -np.inf)
    lower = np.full(n, np.inf)
    for A in maps:
        delta = A - A_0  # h_{ΔX}(±e_j) = h_X(±Δᵀ e_j): the rows of ±Δ are the directions
        h = reduced.support_rows(np.vstack([delta, -delta]), backend)
        upper, lower = np.maximum(upper, h[:n]), np.minimum(lower, -h[n:])
    if not (np.all(np.isfinite(upper)) and np.all(np.isfinite(lower))):
        raise ValueError("X must be bounded to bound the model mismatch")
    mismatch = Box(W.lower + lower, W.upper + upper)
    result = _iterate([A_0], reduced, mismatch, max_iter, tol, backend, max_rows)
    return replace(result, seconds=time.perf_counter() - start)


def _iterate(
    A_list: list,
    X: HPolytope,
    W: SupportFunction | None,
    max_iter: int,
    tol: float,
    backend: Backend,
    max_rows: int | None = None,
) -> InvariantSetResult:
    start = time.perf_counter()
    n = X.dim
    maps = [_square(A, n) for A in A_list]
    if W is not None and W.dim != n:
        raise ValueError(f"W has dimension {W.dim}, the state has {n}")
    if max_iter < 1:
        raise ValueError("max_iter must be at least 1")

    def result(polytope: HPolytope, k: int, status: Status) -> InvariantSetResult:
        return InvariantSetResult(polytope, k, status, time.perf_counter() - start)

    initial = reduce_rows(X.H, X.b, tol, backend=backend)
    if initial.empty:
        return result(HPolytope.empty(n), 0, "empty")
    lower, upper = HPolytope(initial.H, initial.b).bounds()
    outer = Box(lower, upper) if np.all(np.isfinite(lower) & np.isfinite(upper)) else None
    O = _Iterate(initial.H, initial.b, HalfspaceLP(initial.H, initial.b, backend), np.zeros((0, n)))
    cleanup_at = 2 * O.H.shape[0]
    front_H, front_b = O.H, O.b
    for k in range(1, max_iter + 1):
        margin = front_b if W is None else front_b - W.support_rows(front_H)
        candidates_H = np.vstack([front_H @ A for A in maps])
        candidates_b = np.tile(margin, len(maps))
        room = np.inf if max_rows is None else max_rows - O.H.shape[0]
        screened = _screen_candidates(O, candidates_H, candidates_b, outer, tol, room)
        if screened is None:
            return result(HPolytope.empty(n), k, "empty")
        O, front_H, front_b = screened
        log.debug(
            "one-step %d: %d rows, %d new, %.2f s", k, O.H.shape[0], front_H.shape[0], time.perf_counter() - start
        )
        if front_H.shape[0] == 0:  # O_{k+1} = O_k: finitely determined
            final = reduce_rows(O.H, O.b, tol, outer, backend)
            if final.empty:
                return result(HPolytope.empty(n), k, "empty")
            return result(HPolytope(final.H, final.b), k, "converged")
        if max_rows is not None and O.H.shape[0] > max_rows:
            return result(HPolytope(O.H, O.b), k, "max_rows")
        if O.H.shape[0] > cleanup_at:
            # Old rows made redundant by newer ones slow the LPs down: prune them all (one LP
            # per row). If that removed less than 10 %, pruning does not pay: wait for the end.
            reduced = reduce_rows(O.H, O.b, tol, outer, backend)
            if reduced.empty:
                return result(HPolytope.empty(n), k, "empty")
            first_new = O.H.shape[0] - front_H.shape[0]
            new = reduced.index >= first_new
            front_H, front_b = reduced.H[new], reduced.b[new]
            pays = reduced.H.shape[0] < 0.9 * O.H.shape[0]
            log.debug("pruned %d of %d rows", O.H.shape[0] - reduced.H.shape[0], O.H.shape[0])
            O = _Iterate(reduced.H, reduced.b, HalfspaceLP(reduced.H, reduced.b, backend), O.witnesses)
            cleanup_at = 2 * O.H.shape[0] if pays else np.inf
    return result(HPolytope(O.H, O.b), max_iter, "max_iter")


@dataclass(frozen=True)
class _Iterate:
    """The current O_k: unit rows H x ≤ b, a warm LP model of them, and witness points in O_k."""

    H: np.ndarray
    b: np.ndarray
    lp: HalfspaceLP
    witnesses: np.ndarray


MAX_WITNESSES = 256
"""Points of O_k kept to certify candidate rows as irredundant without an LP."""


def _screen_candidates(O: _Iterate, H: np.ndarray, b: np.ndarray, outer: Box | None, tol: float, room: float = np.inf):
    """Split candidate rows into those redundant for O_k (dropped) and the others (added).

    Cheap tests first: zero rows; rows parallel to a row of O_k or to an earlier candidate and
    not tighter; rows whose support on a box containing O_k is below b (redundant); rows
    violated by a witness point of O_k (irredundant). Then one LP over O_k, plus the rows already
    accepted in this batch, per undecided candidate; its maximiser becomes a new witness.
    Stops early once more than `room` rows are accepted (the caller's max_rows guard).
    Returns (O_{k+1}, accepted H, accepted b), or None if O_k turned out empty.
    """
    norms = np.linalg.norm(H, axis=1)
    zero = norms <= 1e-14
    if np.any(b[zero] < -tol):
        return None
    H, b = H[~zero] / norms[~zero, None], b[~zero] / norms[~zero]
    if H.shape[0] == 0:
        return O, H, b
    # parallel to an existing row that is at least as tight: redundant
    same_normal = (H @ O.H.T) >= 1.0 - 1e-12
    existing = np.where(same_normal, O.b[None, :], np.inf).min(axis=1)
    keep = b < existing - tol
    if outer is not None:
        box_support = H @ outer.center + np.abs(H) @ outer.half_widths
        keep &= box_support > b + tol
    H, b = H[keep], b[keep]
    if H.shape[0] == 0:
        return O, H, b
    merged, b = _merge_parallel(H, b, tol)
    H = H[merged]

    lp = O.lp
    witnesses = np.vstack([O.witnesses, _ray_exits(O, H)])
    found = []
    accepted = np.zeros(H.shape[0], dtype=bool)
    for i in range(H.shape[0]):
        if witnesses.shape[0] and np.any(witnesses @ H[i] > b[i] + tol):
            accepted[i] = True
        else:
            solution = lp.maximize(H[i])
            if solution.status == "infeasible":
                return None
            if solution.status == "optimal" and solution.value <= b[i] + tol:
                continue
            accepted[i] = True
            if solution.x is not None:
                found.append(solution.x)
        lp.add_rows(H[i], b[i])
        if accepted.sum() > room:
            break
    new_H, new_b = H[accepted], b[accepted]
    if found:
        witnesses = np.vstack([witnesses, found])
    if witnesses.shape[0] and new_H.shape[0]:  # keep the witnesses that are still in O_{k+1}
        witnesses = witnesses[np.all(witnesses @ new_H.T <= new_b + tol, axis=1)]
    witnesses = witnesses[-MAX_WITNESSES:]
    O_next = _Iterate(np.vstack([O.H, new_H]), np.concatenate([O.b, new_b]), lp, witnesses)
    return O_next, new_H, new_b


def _ray_exits(O: _Iterate, directions: np.ndarray) -> np.ndarray:
    """Boundary points of O_k where rays from its Chebyshev centre along `directions` leave it.

    The exit point along a candidate's normal c is a cheap guess of O_k's maximiser of c·x:
    when it violates the candidate, the candidate is irredundant and needs no LP. Directions
    along which O_k is unbounded give far points (10⁶ from the centre), which violate the
    candidate as they should (its support is +∞).
    """
    try:
        center, radius = HPolytope(O.H, O.b).chebyshev_ball(max_radius=1.0)
    except ValueError:  # empty (EmptySetError): the LPs will report it
        return np.zeros((0, O.H.shape[1]))
    if radius <= 0.0:
        return np.zeros((0, O.H.shape[1]))
    slack = O.b - O.H @ center
    HD = O.H @ directions.T  # (rows, directions)
    with np.errstate(divide="ignore"):
        t = np.where(HD > 1e-14, slack[:, None] / HD, np.inf).min(axis=0)
    t = np.minimum(t, 1e6)
    return center + t[:, None] * directions


def _merge_parallel(H: np.ndarray, b: np.ndarray, tol: float):
    from controllers.sets.polytope import _merge_parallel_rows

    return _merge_parallel_rows(H, b, tol)


def _square(A, n: int) -> np.ndarray:
    A = np.asarray(A, dtype=float)
    if A.shape != (n, n):
        raise ValueError(f"closed-loop matrix must have shape ({n}, {n}), got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError("closed-loop matrix must be finite")
    return A


# ---------------------------------------------------------------------- minimal RPI
@dataclass(frozen=True)
class MinimalRPIResult:
    """An outer ε-approximation F = (1-α)⁻¹ F_s of the minimal RPI set F_∞ of x+ = A_K x + w.

    Guarantee (Raković et al. 2005): F_∞ ⊆ F ⊆ F_∞ ⊕ {‖x‖∞ ≤ eps}, and F is itself robust
    positively invariant. zonotope: F with s·p generators (p those of W); s: number of terms of
    F_s = ⊕_{i<s} A_K^i W; alpha: the α with A_K^s W ⊆ α W.
    """

    zonotope: Zonotope
    s: int
    alpha: float
    eps: float


def minimal_rpi_outer(A_K: np.ndarray, W: Box, eps: float = 1e-3, max_s: int = 500) -> MinimalRPIResult:
    """Zonotopic outer ε-approximation of the minimal RPI set (the smallest tube cross-section
    for a fixed gain; the limit of the reachable sets (4.43) for a time-invariant A_K).

    Raković, Kerrigan, Kouramas & Mayne (2005): for the smallest s with α(s) ≤ ε / (ε + M(s)),
    α(s) = max_i h_W((A_K^s)ᵀ f_i) / g_i over the facets f_i x ≤ g_i of W and
    M(s) = max_j h_{F_s}(±e_j), the set (1-α)⁻¹ F_s is RPI and within ε (∞-norm, units of x) of
    F_∞. W must be a box with the origin in its interior; A_K must be strictly stable.
    """
    n = W.dim
    A = _square(A_K, n)
    if not (np.all(W.lower < 0.0) and np.all(W.upper > 0.0)):
        raise ValueError("W must contain the origin in its interior")
    if eps <= 0:
        raise ValueError("eps must be positive")
    if max(abs(np.linalg.eigvals(A))) >= 1.0:
        raise ValueError("A_K is not strictly stable: the minimal RPI set is unbounded")
    facet_bound = np.concatenate([W.upper, -W.lower])  # W = {[I; -I] w ≤ g}
    power = np.eye(n)  # A_K^i
    reach_support = np.zeros(2 * n)  # h_{F_s}(±e_j), accumulated
    blocks = []
    for s in range(1, max_s + 1):
        blocks.append(power)
        reach_support += W.support_rows(np.vstack([power, -power]))
        power = A @ power
        # h_{A^s W}(±e_j) = h_W(±(A^s)ᵀ e_j): the rows of ±A^s are the directions
        alpha = float(np.max(W.support_rows(np.vstack([power, -power])) / facet_bound))
        M = float(reach_support.max())
        if alpha <= eps / (eps + M):
            F_s = Zonotope(  # F_s = ⊕_{i<s} A^i W
                sum(block @ W.center for block in blocks),
                np.hstack([block @ np.diag(W.half_widths) for block in blocks]),
            )
            return MinimalRPIResult(F_s.scale(1.0 / (1.0 - alpha)), s, alpha, eps)
    raise ValueError(f"no ε-approximation within s ≤ {max_s} terms (A_K too slow?)")

"""H-polytopes P = {x : H x ≤ b}: terminal sets Ω and the sets the invariance iterations build.

The thesis represents the terminal set by its H-representation H_Ω Δx̄ ≤ b (3.28)-(3.29), and
every set operation the MPCs need on Ω has an exact, dimension-independent H-form:

- intersection: stack the rows;
- linear preimage {x : A x ∈ P} = {x : H A x ≤ b} (the one-step sets (3.27), (4.50) with a
  fixed terminal law);
- Pontryagin difference P ⊖ S = {x : x + S ⊆ P} = {x : H_i x ≤ b_i - h_S(H_i)} (Definition
  2.11; (4.46), (4.47), (4.51)) for any S with a support function h_S (box, zonotope,
  polytope).

What is deliberately missing is the Minkowski sum P ⊕ S of an H-polytope (Definition 2.10):
its H-form needs vertex/facet enumeration, whose size explodes with the dimension (24 / 308 /
4096 vertices after 6 tube steps in 2 / 3 / 4 states), hopeless at the 10 states of the tube
MPC. Minkowski sums are done on zonotopes instead (`Zonotope.minkowski_sum`), and only their
support functions meet H-polytopes, through `minus`.

Linear programs (support functions, emptiness, Chebyshev ball, redundancy) run on HiGHS,
warm-started across objectives (see `_lp.py`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from controllers.sets._lp import Backend, HalfspaceLP
from controllers.sets.box import Box

REDUNDANCY_TOLERANCE = 1e-8
"""A row is redundant if dropping it lets the set grow by at most this much along its unit
normal (same units as b after row normalisation)."""

MAX_VERTEX_DIM = 3
"""`vertices()` enumerates vertices only in 2-D/3-D (for tests and plots)."""


class EmptySetError(ValueError):
    """The operation needs a non-empty set."""


class UnboundedSetError(ValueError):
    """The operation needs a bounded set."""


class SupportFunction(Protocol):
    """Anything with a vectorised support function: Box, Zonotope, HPolytope."""

    @property
    def dim(self) -> int: ...

    def support_rows(self, D: np.ndarray) -> np.ndarray: ...


class ChebyshevBall(NamedTuple):
    """The largest Euclidean ball {x : ‖x - center‖₂ ≤ radius} inside a polytope."""

    center: np.ndarray
    radius: float


@dataclass(frozen=True, eq=False)
class HPolytope:
    """P = {x ∈ R^n : H x ≤ b}, H of shape (m, n), b of shape (m,); m = 0 is R^n.

    Bounded and non-empty is not required at construction (iterations create empty and
    unbounded intermediate sets); methods that need it say so and raise EmptySetError /
    UnboundedSetError.
    """

    H: np.ndarray
    b: np.ndarray

    def __post_init__(self) -> None:
        H = np.array(self.H, dtype=float)
        b = np.array(self.b, dtype=float)
        if H.ndim != 2 or H.shape[1] == 0:
            raise ValueError(f"H must have shape (m, n) with n ≥ 1, got {H.shape}")
        if b.shape != (H.shape[0],):
            raise ValueError(f"b must have shape ({H.shape[0]},), got {b.shape}")
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(b))):
            raise ValueError("H and b must be finite")
        H.flags.writeable = False
        b.flags.writeable = False
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "b", b)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_box(cls, lower, upper) -> HPolytope:
        """{lower ≤ x ≤ upper} as [I; -I] x ≤ [upper; -lower]."""
        return Box(lower, upper).as_polytope()

    @classmethod
    def empty(cls, n: int) -> HPolytope:
        """The canonical empty set of R^n: 0·x ≤ -1."""
        return cls(np.zeros((1, n)), np.array([-1.0]))

    @classmethod
    def universe(cls, n: int) -> HPolytope:
        """R^n (no rows)."""
        return cls(np.zeros((0, n)), np.zeros(0))

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        return self.H.shape[1]

    @property
    def n_rows(self) -> int:
        return self.H.shape[0]

    def _lp(self, backend: Backend = "auto") -> HalfspaceLP:
        return HalfspaceLP(self.H, self.b, backend)

    # ------------------------------------------------------------------ membership
    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool | np.ndarray:
        """H x ≤ b + tol; x of shape (n,) gives a bool, (k, n) gives (k,) bools (vectorised)."""
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.dim,) or x.ndim > 2:
            raise ValueError(f"points must have shape ({self.dim},) or (k, {self.dim}), got {x.shape}")
        inside = np.all(x @ self.H.T <= self.b + tol, axis=-1)
        return bool(inside) if x.ndim == 1 else inside

    # ------------------------------------------------------------------ support function
    def support_rows(self, D: np.ndarray, backend: Backend = "auto") -> np.ndarray:
        """h_P(d_i) = max_{x∈P} d_i·x for every row of D (k × n), one warm-started LP each.

        +inf where P is unbounded along d_i; -inf everywhere if P is empty.
        """
        D = np.asarray(D, dtype=float)
        if D.ndim != 2 or D.shape[1] != self.dim:
            raise ValueError(f"directions must have shape (k, {self.dim}), got {D.shape}")
        lp = self._lp(backend)
        values = np.empty(D.shape[0])
        for i, d in enumerate(D):
            result = lp.maximize(d)
            if result.status == "infeasible":
                return np.full(D.shape[0], -np.inf)
            values[i] = result.value
        return values

    def support(self, d: np.ndarray, backend: Backend = "auto") -> float | np.ndarray:
        """h_P(d); d of shape (n,) gives a float, (k, n) gives (k,). See `support_rows`."""
        d = np.asarray(d, dtype=float)
        values = self.support_rows(np.atleast_2d(d), backend)
        return float(values[0]) if d.ndim == 1 else values

    # ------------------------------------------------------------------ basic queries
    def is_empty(self) -> bool:
        """True if no x satisfies H x ≤ b (up to the LP feasibility tolerance 1e-9)."""
        return self._lp().maximize(np.zeros(self.dim)).status == "infeasible"

    def chebyshev_ball(self, max_radius: float = np.inf) -> ChebyshevBall:
        """Centre and radius of the largest ball in P: max r s.t. H_i x + ‖H_i‖ r ≤ b_i, r ≥ 0.

        The radius is capped at max_radius (handy to get an interior point of an unbounded
        set). Raises EmptySetError if P is empty, UnboundedSetError if P holds balls of any
        radius and no cap is given. Radius 0 means P is flat (no interior).
        """
        n = self.dim
        norms = np.linalg.norm(self.H, axis=1)
        rows = [np.hstack([self.H, norms[:, None]]), np.eye(1, n + 1, n) * -1.0]
        rhs = [self.b, [0.0]]
        if np.isfinite(max_radius):
            rows.append(np.eye(1, n + 1, n))
            rhs.append([max_radius])
        result = HalfspaceLP(np.vstack(rows), np.concatenate(rhs)).maximize(np.eye(n + 1)[n])
        if result.status == "infeasible":
            raise EmptySetError("the polytope is empty: it has no Chebyshev ball")
        if result.status == "unbounded":
            raise UnboundedSetError("the polytope contains balls of any radius")
        return ChebyshevBall(result.x[:n], float(max(result.x[n], 0.0)))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of the bounding box by 2n LPs; entries may be ±inf if unbounded."""
        eye = np.eye(self.dim)
        h = self.support_rows(np.vstack([eye, -eye]))
        if np.all(np.isneginf(h)):
            raise EmptySetError("the polytope is empty: it has no bounding box")
        return -h[self.dim :], h[: self.dim]

    def bounding_box(self) -> Box:
        """The smallest axis-aligned box containing P (2n LPs)."""
        lower, upper = self.bounds()
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise UnboundedSetError("the polytope is unbounded: no bounding box")
        return Box(lower, np.maximum(upper, lower))

    def is_bounded(self) -> bool:
        lower, upper = self.bounds()
        return bool(np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)))

    # ------------------------------------------------------------------ exact operations
    def intersect(self, other: HPolytope) -> HPolytope:
        """P ∩ Q: the rows of both (no redundancy removal)."""
        self._same_dim(other)
        return HPolytope(np.vstack([self.H, other.H]), np.concatenate([self.b, other.b]))

    def linear_preimage(self, A: np.ndarray) -> HPolytope:
        """{x ∈ R^q : A x ∈ P} = {x : H A x ≤ b}, A of shape (n, q); exact for any A."""
        A = np.asarray(A, dtype=float)
        if A.ndim != 2 or A.shape[0] != self.dim:
            raise ValueError(f"A must have shape ({self.dim}, q), got {A.shape}")
        return HPolytope(self.H @ A, self.b)

    def affine_map(self, A: np.ndarray, t: np.ndarray | None = None) -> HPolytope:
        """A P + t = {A x + t : x ∈ P} (Definition 2.12) for an invertible square A:
        {y : H A⁻¹ y ≤ b + H A⁻¹ t}. Non-invertible maps project, which needs vertex
        enumeration; use zonotopes for those."""
        A = np.asarray(A, dtype=float)
        if A.shape != (self.dim, self.dim):
            raise ValueError(f"A must be square ({self.dim}, {self.dim}), got {A.shape}")
        if np.linalg.cond(A) > 1e12:
            raise ValueError("affine_map needs an invertible A (condition number > 1e12)")
        HA_inv = np.linalg.solve(A.T, self.H.T).T
        t = np.zeros(self.dim) if t is None else np.asarray(t, dtype=float)
        return HPolytope(HA_inv, self.b + HA_inv @ t)

    def translate(self, t: np.ndarray) -> HPolytope:
        """P + t = {x : H x ≤ b + H t}."""
        return HPolytope(self.H, self.b + self.H @ np.asarray(t, dtype=float))

    def minus(self, S: SupportFunction) -> HPolytope:
        """Pontryagin difference P ⊖ S = {x : x + s ∈ P ∀ s ∈ S} = {x : H_i x ≤ b_i - h_S(H_i)}.

        Exact, row by row, in any dimension (Kolmanovsky & Gilbert 1998); S is a Box, a
        Zonotope (closed-form support) or an HPolytope (LP support). This is (4.46), (4.47) and
        (4.51) of the thesis; its Definition 2.11 also intersects with P, which changes nothing
        when 0 ∈ S (the case of every reachable set R_i, since 0 ∈ W). The rows are kept as
        they are (no redundancy removal), so that an MPC sees a fixed number of rows.
        Returns the canonical empty set if S is unbounded along some row.
        """
        if S.dim != self.dim:
            raise ValueError(f"dimensions differ: {self.dim} vs {S.dim}")
        if self.n_rows == 0:
            return self
        h = S.support_rows(self.H)
        if np.any(np.isneginf(h)):
            raise EmptySetError("P ⊖ ∅ is not a polytope: the subtracted set is empty")
        if np.any(np.isposinf(h)):
            return HPolytope.empty(self.dim)
        return HPolytope(self.H, self.b - h)

    # ------------------------------------------------------------------ comparisons
    def is_subset(self, other: HPolytope, tol: float = 1e-7) -> bool:
        """P ⊆ Q, by support functions: h_P(H_Q,i) ≤ b_Q,i + tol‖H_Q,i‖ for every row of Q."""
        self._same_dim(other)
        if other.n_rows == 0 or self.is_empty():
            return True
        h = self.support_rows(other.H)
        slack = other.b + tol * np.linalg.norm(other.H, axis=1) - h
        return bool(np.all(slack >= 0.0))

    def equals(self, other: HPolytope, tol: float = 1e-7) -> bool:
        """Set equality by mutual containment (P ⊆ Q and Q ⊆ P), to tol along every row."""
        return self.is_subset(other, tol) and other.is_subset(self, tol)

    def _same_dim(self, other) -> None:
        if other.dim != self.dim:
            raise ValueError(f"dimensions differ: {self.dim} vs {other.dim}")

    # ------------------------------------------------------------------ redundancy
    def remove_redundancy(
        self,
        tol: float = REDUNDANCY_TOLERANCE,
        outer_box: Box | None = None,
        backend: Backend = "auto",
    ) -> HPolytope:
        """The same set with only irredundant rows, each scaled to a unit normal.

        Returns the canonical empty set `HPolytope.empty(n)` if P is empty. See `reduce_rows`
        for the steps (cheap filters first, one warm-started LP per undecided row last).
        """
        reduced = reduce_rows(self.H, self.b, tol, outer_box, backend)
        if reduced.empty:
            return HPolytope.empty(self.dim)
        return HPolytope(reduced.H, reduced.b)

    # ------------------------------------------------------------------ sampling
    def sample(self, k: int, rng: np.random.Generator, steps: int | None = None) -> np.ndarray:
        """k points of P (k × n), approximately uniform, by hit-and-run.

        k independent chains start at the Chebyshev centre and take `steps` moves each
        (default 50 + 10 n): a random direction, then a uniform point on the chord of P
        through the current point. Vectorised over the chains. Needs P bounded with interior.
        """
        n = self.dim
        center, radius = self.chebyshev_ball()
        if radius <= 0.0:
            raise ValueError("cannot sample a flat polytope (no interior)")
        steps = 50 + 10 * n if steps is None else steps
        X = np.tile(center, (k, 1))
        for step in range(steps):
            if step % 25 == 0:  # the slacks b - H x are updated incrementally; refresh them
                slack = self.b - X @ self.H.T
            np.maximum(slack, 0.0, out=slack)
            D = rng.standard_normal((k, n))
            D /= np.linalg.norm(D, axis=1, keepdims=True)
            HD = D @ self.H.T
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = slack / HD
            t_max = np.where(HD > 0, ratio, np.inf).min(axis=1)
            t_min = np.where(HD < 0, ratio, -np.inf).max(axis=1)
            if not (np.all(np.isfinite(t_max)) and np.all(np.isfinite(t_min))):
                raise UnboundedSetError("cannot sample an unbounded polytope")
            t = rng.uniform(t_min, t_max)
            X += t[:, None] * D
            slack -= t[:, None] * HD
        return X

    # ------------------------------------------------------------------ small dimensions
    def vertices(self) -> np.ndarray:
        """Vertices of a bounded, full-dimensional P in 2-D or 3-D (counter-clockwise in 2-D).

        Vertex enumeration explodes with the dimension; it is offered for tests and plots only.
        """
        from scipy.spatial import ConvexHull, HalfspaceIntersection

        if self.dim > MAX_VERTEX_DIM:
            raise ValueError(f"vertex enumeration is limited to {MAX_VERTEX_DIM}-D, got {self.dim}-D")
        if not self.is_bounded():
            raise UnboundedSetError("an unbounded polytope has no vertex representation")
        center, radius = self.chebyshev_ball()
        if radius <= 1e-12:
            raise ValueError("vertex enumeration needs an interior point (flat polytope)")
        if self.dim == 1:
            lower, upper = self.bounds()
            return np.array([lower, upper])
        hs = HalfspaceIntersection(np.hstack([self.H, -self.b[:, None]]), center)
        points = hs.intersections
        hull = ConvexHull(points)
        return points[hull.vertices]

    def __repr__(self) -> str:
        return f"HPolytope(dim={self.dim}, rows={self.n_rows})"


# ---------------------------------------------------------------------- row helpers
class ReducedRows(NamedTuple):
    """Irredundant unit-normal rows H x ≤ b of a polytope, with `index` the position of each
    kept row in the input (for merged parallel rows, the earliest of the tightest)."""

    H: np.ndarray
    b: np.ndarray
    index: np.ndarray
    empty: bool


def reduce_rows(
    H: np.ndarray,
    b: np.ndarray,
    tol: float = REDUNDANCY_TOLERANCE,
    outer_box: Box | None = None,
    backend: Backend = "auto",
) -> ReducedRows:
    """Irredundant rows of {x : H x ≤ b}, cheap steps first, LPs last.

    1. rows 0·x ≤ β are dropped (β ≥ -tol) or make the set empty (β < -tol);
    2. rows with the same unit normal keep only the tightest (earlier rows win ties within tol);
    3. if m > 4n, rows with h_box(H_i) < b_i - tol for a box containing P are dropped (the
       bounding box by 2n LPs, or `outer_box` if the caller knows one): such a row is never
       active on P, and an inactive row of a convex set is redundant;
    4. rays shot from an interior point along every normal and in 2m random directions
       certify the rows they first hit (alone) as irredundant: one matrix product, no LP;
    5. every still undecided row gets one LP, max H_i x over P without row i, warm-started on
       one HiGHS model; a row is redundant if that maximum is ≤ b_i + tol, and it is then left
       out of the following LPs. Rows are LP-tested from the last to the first, so that of two
       rows equal within tol the earlier one is kept (the invariant-set iterations rely on this:
       old rows win over new candidates, so the iteration can stop).
    """
    H = np.asarray(H, dtype=float)
    b = np.asarray(b, dtype=float)
    m, n = H.shape
    nothing = ReducedRows(H[:0], b[:0], np.zeros(0, dtype=int), True)
    norms = np.linalg.norm(H, axis=1)
    zero = norms <= 1e-14 * max(1.0, float(norms.max(initial=0.0)))
    if np.any(b[zero] < -tol):
        return nothing
    index = np.flatnonzero(~zero)
    Hn, bn = H[index] / norms[index, None], b[index] / norms[index]
    keep, bn = _merge_parallel_rows(Hn, bn, tol)
    index, Hn, bn = index[keep], Hn[keep], bn
    if index.size == 0:
        return ReducedRows(Hn, bn, index, False)
    try:
        center, radius = HPolytope(Hn, bn).chebyshev_ball(max_radius=1.0)
    except EmptySetError:
        return nothing
    if index.size > 4 * n:
        if outer_box is None:
            lower, upper = HPolytope(Hn, bn).bounds()
        else:
            lower, upper = outer_box.lower, outer_box.upper
        if np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)):
            box_support = Hn @ (0.5 * (upper + lower)) + np.abs(Hn) @ (0.5 * (upper - lower))
            active = ~(box_support < bn - tol)
            index, Hn, bn = index[active], Hn[active], bn[active]
    if radius > 1e3 * tol:
        certified = _ray_shooting_certificates(Hn, bn, center, np.random.default_rng(index.size))
    else:
        certified = np.zeros(index.size, dtype=bool)
    lp = HalfspaceLP(Hn, bn, backend)
    keep = np.ones(index.size, dtype=bool)
    for i in np.flatnonzero(~certified)[::-1]:
        lp.set_row_upper(i, np.inf)
        result = lp.maximize(Hn[i])
        if result.status == "infeasible":  # cannot happen for a non-empty set; be safe
            return nothing
        if result.status == "optimal" and result.value <= bn[i] + tol:
            keep[i] = False
        else:
            lp.set_row_upper(i, bn[i])
    return ReducedRows(Hn[keep], bn[keep], index[keep], False)


def _merge_parallel_rows(H: np.ndarray, b: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Among unit rows with the same normal (to 1e-12), keep one carrying the tightest bound:
    the earliest row whose own bound is within tol of it. Returns (kept mask, their bounds)."""
    m = H.shape[0]
    if m < 2:
        return np.ones(m, dtype=bool), b
    _, group = np.unique(np.round(H, 12) + 0.0, axis=0, return_inverse=True)  # +0.0: no -0.0
    group = group.ravel()
    tightest = np.full(group.max() + 1, np.inf)
    np.minimum.at(tightest, group, b)
    rows = np.flatnonzero(b <= tightest[group] + tol)
    first = np.full(group.max() + 1, m)
    np.minimum.at(first, group[rows], rows)
    keep = np.zeros(m, dtype=bool)
    keep[first[first < m]] = True
    return keep, tightest[group[keep]]


def _ray_shooting_certificates(
    H: np.ndarray, b: np.ndarray, interior: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Rows certainly irredundant: the unique first row hit by a ray from an interior point.

    If the ray z + t d leaves P through row i alone, the exit point satisfies row i with
    equality and all others strictly, so removing row i enlarges P. Rays go along every row
    normal and in 2m random directions; ties (within a relative 1e-9) certify nothing.
    """
    m, n = H.shape
    slack = b - H @ interior
    if np.any(slack <= 0):
        return np.zeros(m, dtype=bool)
    directions = np.vstack([H, rng.standard_normal((2 * m, n))])
    HD = H @ directions.T  # (m, rays)
    with np.errstate(divide="ignore"):
        t = np.where(HD > 1e-14, slack[:, None] / HD, np.inf)
    if m == 1:
        return np.isfinite(t[0]).any(keepdims=True)
    first = np.argmin(t, axis=0)
    two = np.partition(t, 1, axis=0)[:2]
    unique = np.isfinite(two[0]) & (two[1] > two[0] * (1 + 1e-9))
    certified = np.zeros(m, dtype=bool)
    certified[first[unique]] = True
    return certified

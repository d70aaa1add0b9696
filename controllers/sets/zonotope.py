"""Zonotopes Z = ⟨c, G⟩ = {c + G ξ : ‖ξ‖∞ ≤ 1}: the reachable sets of the tube MPC.

With R_0 = {0} and a box W, every reachable set of the recursion (4.43),
R_{i+1} = A_K,i R_i ⊕ W, is a zonotope: linear maps act on the generators (A c, A G) and
Minkowski sums concatenate them, both exact and cheap in any dimension, where the same
operations on H-polytopes need vertex or facet enumeration (hopeless at 10 states).
The support function has the closed form h_Z(d) = d·c + Σ_j |d·g_j|, which is all the
Pontryagin differences (4.46), (4.47), (4.51) need.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from math import comb

import numpy as np
from scipy.optimize import linprog

from controllers.sets.box import Box

MAX_FACET_CANDIDATES = 20000
"""Facet enumeration looks at C(p, n-1) generator subsets; refused above this count."""


@dataclass(frozen=True, eq=False)
class Zonotope:
    """Z = {center + generators @ ξ : ξ ∈ [-1, 1]^p}; center (n,), generators (n × p), p ≥ 0.

    Units are those of the state the set lives in (the thesis's Δx: metres, radians, and
    their rates).
    """

    center: np.ndarray
    generators: np.ndarray

    def __post_init__(self) -> None:
        c = np.array(self.center, dtype=float)
        G = np.array(self.generators, dtype=float)
        if c.ndim != 1 or c.size == 0:
            raise ValueError(f"center must be a non-empty 1-D array, got shape {c.shape}")
        if G.ndim == 1 and G.size == 0:
            G = G.reshape(c.size, 0)
        if G.ndim != 2 or G.shape[0] != c.size:
            raise ValueError(f"generators must have shape ({c.size}, p), got {G.shape}")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(G))):
            raise ValueError("center and generators must be finite")
        c.flags.writeable = False
        G.flags.writeable = False
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "generators", G)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def trusted(cls, center: np.ndarray, generators: np.ndarray) -> Zonotope:
        """Construct without validation or copy, for hot paths whose arrays are known to be
        well-formed (center (n,), generators (n × p), finite, float) and not used elsewhere."""
        zonotope = object.__new__(cls)
        object.__setattr__(zonotope, "center", center)
        object.__setattr__(zonotope, "generators", generators)
        return zonotope

    @classmethod
    def point(cls, x) -> Zonotope:
        """{x}, e.g. R_0 = {0}."""
        x = np.asarray(x, dtype=float)
        return cls(x, np.zeros((x.size, 0)))

    @classmethod
    def from_box(cls, box: Box) -> Zonotope:
        return box.as_zonotope()

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        return self.center.size

    @property
    def G(self) -> np.ndarray:
        return self.generators

    @property
    def n_generators(self) -> int:
        return self.generators.shape[1]

    @property
    def order(self) -> float:
        """p / n, the usual measure of a zonotope's complexity."""
        return self.n_generators / self.dim

    # ------------------------------------------------------------------ support function
    def support_rows(self, D: np.ndarray) -> np.ndarray:
        """h_Z(d_i) = d_i·c + Σ_j |d_i·g_j| for every row d_i of D (m × n) -> (m,).

        The hot path of the tube tightenings: two matrix products and one absolute sum,
        no Python loop over rows.
        """
        D = np.asarray(D, dtype=float)
        if D.ndim != 2 or D.shape[1] != self.dim:
            raise ValueError(f"directions must have shape (m, {self.dim}), got {D.shape}")
        return D @ self.center + np.abs(D @ self.generators).sum(axis=1)

    def support(self, d: np.ndarray) -> float | np.ndarray:
        """h_Z(d); d of shape (n,) gives a float, (k, n) gives (k,)."""
        d = np.asarray(d, dtype=float)
        values = self.support_rows(np.atleast_2d(d))
        return float(values[0]) if d.ndim == 1 else values

    # ------------------------------------------------------------------ exact operations
    def linear_map(self, A: np.ndarray) -> Zonotope:
        """A Z = ⟨A c, A G⟩ for any A (q × n) (Definition 2.12 with b = 0)."""
        A = np.asarray(A, dtype=float)
        if A.ndim != 2 or A.shape[1] != self.dim:
            raise ValueError(f"map must have shape (q, {self.dim}), got {A.shape}")
        return Zonotope(A @ self.center, A @ self.generators)

    def translate(self, t: np.ndarray) -> Zonotope:
        return Zonotope(self.center + np.asarray(t, dtype=float), self.generators)

    def minkowski_sum(self, other: Zonotope | Box) -> Zonotope:
        """Z ⊕ Y (Definition 2.10) = ⟨c_Z + c_Y, [G_Z G_Y]⟩, exact."""
        if isinstance(other, Box):
            other = other.as_zonotope()
        if other.dim != self.dim:
            raise ValueError(f"dimensions differ: {self.dim} vs {other.dim}")
        return Zonotope(self.center + other.center, np.hstack([self.generators, other.generators]))

    def scale(self, alpha: float) -> Zonotope:
        """α Z = ⟨α c, α G⟩."""
        return Zonotope(alpha * self.center, alpha * self.generators)

    # ------------------------------------------------------------------ over-approximations
    def interval_hull(self) -> Box:
        """The smallest box containing Z: c ± Σ_j |g_j| (the bounding box, exact)."""
        r = np.abs(self.generators).sum(axis=1)
        return Box(self.center - r, self.center + r)

    def reduce_order(self, max_generators: int) -> Zonotope:
        """A zonotope with at most max_generators generators that contains Z (sound).

        Girard (2005): keep the max_generators - n generators with the largest
        ‖g‖₁ - ‖g‖∞ (the ones a box would over-approximate worst) and replace the others by
        their interval hull, diag(Σ|g|). Needs max_generators ≥ n.
        """
        n = self.dim
        if max_generators < n:
            raise ValueError(f"max_generators must be at least the dimension {n}")
        G = self.generators[:, np.any(self.generators != 0.0, axis=0)]
        if G.shape[1] <= max_generators:
            return Zonotope(self.center, G)
        score = np.abs(G).sum(axis=0) - np.abs(G).max(axis=0)
        order = np.argsort(score)[::-1]
        kept = G[:, order[: max_generators - n]]
        boxed = np.diag(np.abs(G[:, order[max_generators - n :]]).sum(axis=1))
        return Zonotope(self.center, np.hstack([kept, boxed]))

    # ------------------------------------------------------------------ membership (LP)
    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool | np.ndarray:
        """x ∈ Z, decided by one LP per point: min t s.t. G ξ = x - c, |ξ| ≤ t; inside iff t ≤ 1.

        Meant for tests and diagnostics (one LP per point), not for hot paths.
        """
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.dim,) or x.ndim > 2:
            raise ValueError(f"points must have shape ({self.dim},) or (k, {self.dim}), got {x.shape}")
        points = np.atleast_2d(x)
        inside = np.array([self._gauge(p) <= 1.0 + tol for p in points])
        return bool(inside[0]) if x.ndim == 1 else inside

    def _gauge(self, x: np.ndarray) -> float:
        """min ‖ξ‖∞ with c + G ξ = x (+inf when x is off the zonotope's affine hull)."""
        p = self.n_generators
        offset = x - self.center
        if p == 0:
            return 0.0 if np.allclose(offset, 0.0, atol=1e-12) else np.inf
        # variables (ξ, t): minimise t s.t. G ξ = offset, ξ - t ≤ 0, -ξ - t ≤ 0
        cost = np.zeros(p + 1)
        cost[-1] = 1.0
        eye = np.eye(p)
        A_ub = np.block([[eye, -np.ones((p, 1))], [-eye, -np.ones((p, 1))]])
        A_eq = np.hstack([self.generators, np.zeros((self.dim, 1))])
        res = linprog(
            cost, A_ub=A_ub, b_ub=np.zeros(2 * p), A_eq=A_eq, b_eq=offset, bounds=(None, None), method="highs"
        )
        return float(res.x[-1]) if res.status == 0 else np.inf

    # ------------------------------------------------------------------ small dimensions
    def as_polytope(self):
        """Exact H-representation by facet enumeration (small n and p only).

        Each facet normal is orthogonal to n-1 linearly independent generators, so there are at
        most 2·C(p, n-1) facets: fine in 2-D/3-D, hopeless for the 10-state tube (use support
        functions there). Raises for flat zonotopes (rank G < n).
        """
        from controllers.sets.polytope import HPolytope

        n = self.dim
        G = self.generators[:, np.any(self.generators != 0.0, axis=0)]
        if G.shape[1] == 0 or np.linalg.matrix_rank(G) < n:
            raise ValueError("the zonotope is flat (rank G < n): no full-dimensional H-representation")
        if n == 1:
            return self.interval_hull().as_polytope()
        if comb(G.shape[1], n - 1) > MAX_FACET_CANDIDATES:
            raise ValueError(f"facet enumeration needs C({G.shape[1]}, {n - 1}) subsets: too many")
        subsets = np.array(list(itertools.combinations(range(G.shape[1]), n - 1)))
        blocks = np.transpose(G[:, subsets], (1, 2, 0))  # (k, n-1, n): rows are generators
        _, s, vh = np.linalg.svd(blocks)
        independent = s[:, -1] > 1e-12 * max(1.0, s[:, 0].max())
        normals = vh[independent, -1, :]
        normals = np.vstack([normals, -normals])  # duplicates are merged by remove_redundancy
        return HPolytope(normals, self.support_rows(normals)).remove_redundancy()

    def __repr__(self) -> str:
        return f"Zonotope(dim={self.dim}, generators={self.n_generators})"

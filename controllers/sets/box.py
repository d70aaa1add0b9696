"""Axis-aligned boxes: the thesis's constraint sets E, V and the disturbance set W.

The state-error and input sets of the MPCs are boxes, Ê = {Δx̄min ≤ Δx̄ ≤ Δx̄max} (3.23),
E and V of (4.44)-(4.45), and the disturbance set W of (4.43) is a box of bounds on the
additive disturbance. Boxes have a closed-form support function, which is what makes the
tube tightenings (4.46), (4.47), (4.51) exact and cheap.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # imported lazily at run time: polytope.py and zonotope.py import this module
    from controllers.sets.polytope import HPolytope
    from controllers.sets.zonotope import Zonotope

MAX_VERTEX_DIM = 16
"""Vertex enumeration of a box makes 2^n points; refused above this dimension."""


def _frozen_vector(values, name: str) -> np.ndarray:
    array = np.array(values, dtype=float)  # a copy: callers keep their arrays
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array}")
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class Box:
    """B = {x ∈ R^n : lower ≤ x ≤ upper} (bounds in the units of the state they bound).

    Degenerate boxes (lower_j = upper_j) are allowed: R_0 = {0} is one.
    """

    lower: np.ndarray
    upper: np.ndarray
    center: np.ndarray = field(init=False, repr=False)  # (lower + upper) / 2
    half_widths: np.ndarray = field(init=False, repr=False)  # (upper - lower) / 2

    def __post_init__(self) -> None:
        lower = _frozen_vector(self.lower, "lower")
        upper = _frozen_vector(self.upper, "upper")
        if lower.shape != upper.shape:
            raise ValueError(f"lower and upper differ in shape: {lower.shape} vs {upper.shape}")
        if np.any(lower > upper):
            bad = np.flatnonzero(lower > upper)
            raise ValueError(f"lower > upper in coordinates {bad.tolist()}: the box is empty")
        center, half_widths = 0.5 * (lower + upper), 0.5 * (upper - lower)
        center.flags.writeable = False
        half_widths.flags.writeable = False
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "half_widths", half_widths)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def symmetric(cls, half_widths) -> Box:
        """{x : |x_j| ≤ half_widths_j}, e.g. E = {|Δx| ≤ e}."""
        h = np.asarray(half_widths, dtype=float)
        if np.any(h < 0):
            raise ValueError("half widths must be non-negative")
        return cls(-h, h)

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        return self.lower.size

    # ------------------------------------------------------------------ support function
    def support_rows(self, D: np.ndarray) -> np.ndarray:
        """h_B(d_i) = d_i·c + |d_i|·r for every row d_i of D (m×n) -> (m,), closed form."""
        D = self._directions(D)
        return D @ self.center + np.abs(D) @ self.half_widths

    def support(self, d: np.ndarray) -> float | np.ndarray:
        """h_B(d) = max_{x∈B} d·x; d of shape (n,) gives a float, (k, n) gives (k,)."""
        d = np.asarray(d, dtype=float)
        values = self.support_rows(np.atleast_2d(d))
        return float(values[0]) if d.ndim == 1 else values

    def _directions(self, D) -> np.ndarray:
        D = np.asarray(D, dtype=float)
        if D.ndim != 2 or D.shape[1] != self.dim:
            raise ValueError(f"directions must have shape (m, {self.dim}), got {D.shape}")
        return D

    # ------------------------------------------------------------------ membership
    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool | np.ndarray:
        """x ∈ B (within tol); x of shape (n,) gives a bool, (k, n) gives (k,) bools."""
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.dim,) or x.ndim > 2:
            raise ValueError(f"points must have shape ({self.dim},) or (k, {self.dim}), got {x.shape}")
        inside = np.all((x >= self.lower - tol) & (x <= self.upper + tol), axis=-1)
        return bool(inside) if x.ndim == 1 else inside

    # ------------------------------------------------------------------ operations
    def scale(self, alpha: float) -> Box:
        """α B = {α x : x ∈ B} (scaling about the origin, as in Minkowski algebra)."""
        a, b = alpha * self.lower, alpha * self.upper
        return Box(np.minimum(a, b), np.maximum(a, b))

    def translate(self, t: np.ndarray) -> Box:
        t = np.asarray(t, dtype=float)
        return Box(self.lower + t, self.upper + t)

    def vertices(self) -> np.ndarray:
        """The 2^n corners (2^n × n); only for n ≤ MAX_VERTEX_DIM."""
        if self.dim > MAX_VERTEX_DIM:
            raise ValueError(f"refusing to enumerate 2^{self.dim} vertices")
        corners = np.array(list(itertools.product((0.0, 1.0), repeat=self.dim)))
        return self.lower + corners * (self.upper - self.lower)

    def sample(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """k points drawn uniformly in B (k × n)."""
        return rng.uniform(self.lower, self.upper, size=(k, self.dim))

    def as_polytope(self) -> HPolytope:
        """H-representation [I; -I] x ≤ [upper; -lower]."""
        from controllers.sets.polytope import HPolytope

        eye = np.eye(self.dim)
        return HPolytope(np.vstack([eye, -eye]), np.concatenate([self.upper, -self.lower]))

    def as_zonotope(self) -> Zonotope:
        """Z = ⟨c, diag(r)⟩ (generators of zero width are dropped)."""
        from controllers.sets.zonotope import Zonotope

        r = self.half_widths
        keep = r > 0
        return Zonotope(self.center, np.diag(r)[:, keep])

    def linear_image(self, A: np.ndarray) -> Zonotope:
        """A B = {A x : x ∈ B} = ⟨A c, A diag(r)⟩, exact, for any A (p × n)."""
        return self.as_zonotope().linear_map(A)

    def __repr__(self) -> str:
        return f"Box(dim={self.dim}, lower={self.lower}, upper={self.upper})"

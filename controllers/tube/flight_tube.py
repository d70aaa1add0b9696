"""The reachable set of the tube MPCs' mismatch error along a flight, and what it is checked against.

The mismatch e_k = Delta x_hat_k - Delta x_hat^nom_k (4.113) of the RMPC and REMPC follows, on the
linear model, e_{k+1} = A_K,k e_k + w_k with A_K,k = A(zeta_k) + B(zeta_k) K(zeta_k) (4.26), (4.42).
With R_0 = {0} and w_k in the box W, e_k lies in

    R_k = ⊕_{j=0}^{k-1} Phi_{k,j+1} W,        Phi_{k,j} = A_K,k-1 ... A_K,j  (Phi_{k,k} = I)     (4.43)

`FlightTube` holds R_k and decides at each outer step (`check`) three things (`TubeCheck`):

- `in_reachable_set`: e_k in R_k (the flight summary's `tube_containment`, `Diagnostics.in_tube`).
- `in_first_section`: e_k in R_1 = W, the cross-section the previous step's tightening (4.46) gave
  the state now. The tightening takes R_0 = {0} at every step, i.e. assumes the error starts at
  zero each step; with the nominal of Algorithm 4.2 (started at 0, propagated by (4.54)) it does
  not, and this says how often the real error is outside what the constraints were tightened for
  (`tube_first_section_containment`).
- `disturbance_in_W`: the one-step residual w_{k-1} = e_k - A_K,k-1 e_{k-1} lies in W: the
  assumption behind (4.43) itself, measured (`tube_disturbance_in_W`). A tube re-initialised from
  the measured error at every step (R_0 = {e_{k-1}}) contains e_k exactly when this holds.

Representation (decision, docs/decisions.md "Tube containment against the exact reachable set"):
the exact R_k has 10 k generators (5,000 after a minute); a fixed-order reduction at every step
(Girard's, the first version of this class) is sound but compounds: the re-boxed part is mapped
and re-boxed again each step, and |A_K| has row sums above 4 here, so its x half-width reached
0.81 m at step 40 and 42 m at step 199 against 0.30 m and 0.32 m for the exact set, and the
containment it reported (0.996) meant nothing. Here

    R~_k = ⊕_{j=k-L}^{k-1} Phi_{k,j+1} W  ⊕  Phi_{k,k-L} box(R~_{k-L})

keeps the last L = `window` disturbance blocks exactly and bounds the older ones by the image of
the interval hull of the set L steps back (sound: R_k ⊆ R~_k by induction). The boxing nests once
per L steps with the factor |Phi_{k,k-L}| (row sums 0.73 at L = 40 for the ch4 tuning, where the
closed loop's slowest mode is 0.948 per 120 ms), so the over-approximation stays bounded instead of
compounding: within 1.3x of the exact half-widths along ch4_square_yaw (tested on the outer
model). Membership is decided exactly for R~_k: outside its interval hull -> no; the least-norm
coefficients G^+ (e - c) within [-1, 1] -> yes; otherwise one LP (HiGHS).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers.base import TubeCheck
from controllers.sets import Box, Zonotope

DEFAULT_WINDOW = 40
"""Disturbance blocks kept exactly (40 outer steps = 4.8 s at 120 ms); see the module docstring."""


@dataclasses.dataclass(frozen=True)
class TubeCounts:
    """Outer steps checked and how many passed each test of `TubeCheck` (residuals from the second)."""

    steps: int = 0
    in_reachable_set: int = 0
    in_first_section: int = 0
    residuals: int = 0
    disturbance_in_W: int = 0


class FlightTube:
    """R~_k ⊇ R_k (4.43) of the mismatch error along a flight, and the checks of `TubeCheck`.

    W: the disturbance box of (4.43) in the outer state's units (m, rad, m/s, rad/s, m s);
    window: L, the disturbance blocks kept exactly (>= 1). Use: `check(e_k)` then `advance(A_K,k)`
    at every outer step.
    """

    def __init__(self, W: Box, window: int = DEFAULT_WINDOW):
        if window < 1:
            raise ValueError(f"window must be at least 1, got {window}")
        self.W = W
        self.window = int(window)
        n = W.dim
        self._active = np.flatnonzero(W.half_widths > 0.0)  # W's flat directions add no generator
        self._r_W = W.half_widths[self._active]
        self._phis = np.zeros((0, n, n))  # Phi_{k,j+1}, j = k-m .. k-1 (oldest first), m = min(k, L)
        self._maps = np.zeros((0, n, n))  # A_K,j for the same j
        self._hulls = [np.zeros(n)]  # centred interval-hull half-widths of R~_j, j = k-m .. k
        self._center = np.zeros(n)  # centre of R_k (exact: c_{k+1} = A_K,k c_k + c_W)
        self._generators = np.zeros((n, 0))
        self._previous_e: np.ndarray | None = None
        self._previous_A: np.ndarray | None = None
        self._counts = TubeCounts()
        self.history: tuple[list, list] | None = None  # (e_k, A_K,k) per step once `keep_history()`

    def keep_history(self) -> None:
        """From now on keep every checked e_k and every A_K,k (`history`), for offline analysis
        (`python -m benchmarks.tube_containment`); off by default (a flight may be long)."""
        self.history = ([], [])

    # ------------------------------------------------------------------ the set
    @property
    def R(self) -> Zonotope:
        """R~_k as a zonotope (centre, (n, <= (L + 1) n) generators)."""
        return Zonotope(self._center, self._generators)

    @property
    def half_widths(self) -> np.ndarray:
        """The interval-hull half-widths of R~_k (n,), in the state's units."""
        return self._hulls[-1].copy()

    def advance(self, A_K: np.ndarray) -> None:
        """R_{k+1} = A_K,k R_k ⊕ W (4.43), as R~ (see the module docstring)."""
        A_K = np.asarray(A_K, dtype=float)
        n = self.W.dim
        self._phis = np.concatenate([np.matmul(A_K, self._phis), np.eye(n)[None]], axis=0)
        self._maps = np.concatenate([self._maps, A_K[None]], axis=0)
        self._center = A_K @ self._center + self.W.center
        if len(self._phis) > self.window:  # the oldest block leaves the window into the tail
            self._phis, self._maps = self._phis[1:], self._maps[1:]
            self._hulls.pop(0)
        blocks = self._phis[:, :, self._active] * self._r_W  # (m, n, |active|): Phi_{k,j+1} W
        parts = [np.transpose(blocks, (1, 0, 2)).reshape(n, -1)]
        tail_box = self._hulls[0]
        if np.any(tail_box > 0.0):  # Phi_{k,k-L} box(R~_{k-L}); zero until the window is full
            parts.append((self._phis[0] @ self._maps[0]) * tail_box)
        self._generators = np.hstack(parts)
        self._hulls.append(np.abs(self._generators).sum(axis=1))
        self._previous_A = A_K
        if self.history is not None:
            self.history[1].append(A_K.copy())

    # ------------------------------------------------------------------ the checks
    def check(self, e: np.ndarray) -> TubeCheck:
        """The verdicts of `TubeCheck` for the mismatch e_k (n,), counted for the flight's fractions."""
        e = np.asarray(e, dtype=float)
        in_set = zonotope_contains_fast(self._center, self._generators, self._hulls[-1], e)
        in_first = bool(self.W.contains(e, tol=1e-9))
        residual_ok = None
        if self._previous_e is not None and self._previous_A is not None:
            residual_ok = bool(self.W.contains(e - self._previous_A @ self._previous_e, tol=1e-9))
        c = self._counts
        self._counts = TubeCounts(
            steps=c.steps + 1,
            in_reachable_set=c.in_reachable_set + int(in_set),
            in_first_section=c.in_first_section + int(in_first),
            residuals=c.residuals + int(residual_ok is not None),
            disturbance_in_W=c.disturbance_in_W + int(bool(residual_ok)),
        )
        self._previous_e = e.copy()
        if self.history is not None:
            self.history[0].append(e.copy())
        return TubeCheck(in_reachable_set=in_set, in_first_section=in_first, disturbance_in_W=residual_ok)

    @property
    def counts(self) -> TubeCounts:
        return self._counts

    @property
    def containment(self) -> float | None:
        """Fraction of the checked steps at which e_k was in R_k (None before the first)."""
        c = self._counts
        return c.in_reachable_set / c.steps if c.steps else None


def zonotope_contains_fast(
    center: np.ndarray, G: np.ndarray, hull: np.ndarray, x: np.ndarray, tol: float = 1e-6
) -> bool:
    """x ∈ ⟨center, G⟩, exactly, cheap tests first: outside the interval hull (half-widths `hull`)
    -> False; the least-norm coefficients G^+ (x - c) in [-1, 1] -> True; else the LP."""
    offset = x - center
    if np.any(np.abs(offset) > hull + tol):
        return False
    if G.shape[1] == 0:
        return True  # {center}, and x is within tol of it
    xi, *_ = np.linalg.lstsq(G, offset, rcond=None)
    if np.max(np.abs(xi)) <= 1.0 and np.allclose(G @ xi, offset, atol=tol):
        return True
    return zonotope_contains(Zonotope.trusted(center, G), x, tol)


def zonotope_contains(Z: Zonotope, x: np.ndarray, tol: float = 1e-6) -> bool:
    """x ∈ Z = {c + G xi : |xi|_inf <= 1}: the feasibility LP  G xi = x - c, -1 - tol <= xi <= 1 + tol
    (n equality rows, bounds on the p columns), on HiGHS's core binding; `Zonotope.contains`
    (scipy, min |xi|_inf) when highspy is missing. About 10x cheaper than the scipy call here."""
    try:
        from highspy import _core as core
    except ImportError:  # pragma: no cover - highspy is a dependency
        return bool(Z.contains(x, tol=tol))
    G = Z.generators
    offset = x - Z.center
    n, p = G.shape
    if p == 0:
        return bool(np.allclose(offset, 0.0, atol=tol))
    h = core._Highs()
    for name, value in (("output_flag", False), ("threads", 1), ("presolve", "off")):
        h.setOptionValue(name, value)
    # the array form of passModel (a HighsLp built field by field costs ~6x more in the binding)
    h.passModel(
        p,
        n,
        n * p,
        int(core.MatrixFormat.kColwise),
        int(core.ObjSense.kMinimize),
        0.0,
        np.zeros(p),
        np.full(p, -1.0 - tol),
        np.full(p, 1.0 + tol),
        offset - tol,
        offset + tol,
        np.arange(0, n * p, n, dtype=np.int32),
        np.tile(np.arange(n, dtype=np.int32), p),
        np.ascontiguousarray(G.T, dtype=float).ravel(),
        np.zeros(p, dtype=np.int32),
    )
    h.run()
    return h.getModelStatus() == core.HighsModelStatus.kOptimal

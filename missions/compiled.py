"""The reference compiled into one table of polynomials, so that evaluating any window is one
search, one Vandermonde matrix and one matrix product per interval the window touches.

Each piece of the reference (its exact evaluators: polynomials, arcs, sinusoids, head-on yaw; see
`missions.paths`) is cut into intervals, and on each interval [a, b] position and yaw are replaced
by the degree-9 polynomial that matches, exactly, the derivatives 0..4 at a, the derivatives 1..4
at b and the velocity at the middle. (Matching the position at b instead of the middle velocity
would be the textbook Hermite interpolant, but then the rounding of the absolute positions,
about 1e-16 |p|, comes back amplified by 1/h^4 in the snap of short intervals.) Hence:

- at every cut the derivatives 1..4 are equal, and the position agrees to the tolerance below;
- polynomials of degree <= 9 in time (holds, take-offs, landings, lines, square legs, yaw ramps,
  user polynomials up to degree 9) are reproduced exactly (to rounding) on a single interval;
- other pieces (arcs, sinusoids, head-on yaw, higher-degree polynomials) are cut in halves until
  the polynomial agrees with the exact evaluators at 5 points of every interval (its end included)
  within tol_k (1 + max |k-th derivative over the piece|), tol_k = 1e-9 for the orders 0..2, 1e-8
  for the jerk and 1e-7 for the snap (on short intervals the snap of a degree-9 polynomial is
  limited by rounding to about 1e-8 of its size).

The cuts also fall where an exact evaluator changes formula (the end of a partial yaw ramp, the
ends of a sinusoid's ramp), so that no interval straddles a kink of a higher derivative.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from missions.paths import YawRamp
from missions.timing import ORDERS, RampedTime

DEGREE = 2 * ORDERS - 1  # 9: ten conditions fix a degree-9 polynomial
CHANNELS = 4  # x, y, z, psi
TOLERANCE = np.array([1e-9, 1e-9, 1e-9, 1e-8, 1e-7])  # relative, per derivative order 0..4
TOLERANCE.setflags(write=False)
_TEST_U = np.array([0.15, 0.35, 0.65, 0.85, 1.0])
_TEST_U.setflags(write=False)
_MAX_INTERVALS = 20_000
log = logging.getLogger(__name__)


def _fit_matrix() -> np.ndarray:
    """F (10 x 10): the coefficients c (ascending powers of u in [0, 1]) are F @ d, where d holds
    q and its derivatives 1..4 at u = 0, the derivatives 1..4 at u = 1 and q' at u = 1/2."""

    def row(point: float, k: int) -> list[float]:
        return [math.perm(j, k) * point ** (j - k) if j >= k else 0.0 for j in range(DEGREE + 1)]

    rows = [row(0.0, k) for k in range(ORDERS)] + [row(1.0, k) for k in range(1, ORDERS)] + [row(0.5, 1)]
    matrix = np.linalg.inv(np.array(rows))
    matrix.setflags(write=False)
    return matrix


_FIT = _fit_matrix()
_DERIVATIVE_FACTORS = np.array([[math.perm(j, k) for j in range(DEGREE + 1)] for k in range(ORDERS)], dtype=float)
_DERIVATIVE_FACTORS.setflags(write=False)


def compile_pieces(pieces) -> tuple[np.ndarray, np.ndarray]:
    """(starts (K,) [s], matrices (K, DEGREE+1, 5 * CHANNELS)) of the reference's intervals.

    Row j of a matrix multiplies u^j, u = (t - start) / length; column k * CHANNELS + c is the k-th
    time derivative of channel c (x, y, z [m/s^k], psi [rad/s^k]).
    """
    starts: list[np.ndarray] = []
    matrices: list[np.ndarray] = []
    for piece in pieces:
        s, m = _compile_piece(piece)
        starts.append(piece.t0 + s)
        matrices.append(m)
    starts_all = np.concatenate(starts)
    matrices_all = np.concatenate(matrices)
    starts_all.setflags(write=False)
    matrices_all.setflags(write=False)
    return starts_all, matrices_all


def _exact(piece, tau: np.ndarray) -> np.ndarray:
    """Exact derivatives (n, 5, 4) of [x, y, z, psi] at times tau since the piece started."""
    p_d, psi_d = piece.evaluate(tau)
    return np.concatenate([p_d, psi_d[:, :, None]], axis=2)


def _natural_cuts(piece) -> list[float]:
    cuts = {0.0, piece.T}
    yaw = piece.yaw
    if isinstance(yaw, YawRamp):
        cuts.update((-yaw.offset, yaw.T_r - yaw.offset))
    for law in (getattr(piece.path, "law", None), getattr(piece.yaw, "law", None)):
        if isinstance(law, RampedTime):
            cuts.update((law.T_r, law.T - law.T_r))
    return sorted(c for c in cuts if 0.0 <= c <= piece.T)


def _fit(start: np.ndarray, end: np.ndarray, middle: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Coefficients (m, DEGREE+1, 4) in u of the fits, from the exact derivatives in tau (m, 5, 4)
    at a (start), b (end) and (a + b) / 2 (middle) of each interval."""
    scale = (lengths[:, None] ** np.arange(ORDERS))[:, :, None]  # d/du = length * d/dtau
    data = np.concatenate([start * scale, (end * scale)[:, 1:], (middle * scale)[:, 1:2]], axis=1)
    return np.einsum("ij,mjc->mic", _FIT, data)


def _derivative_values(coeffs: np.ndarray, lengths: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Time derivatives (m, len(u), 5, 4) of the polynomials at normalised points u."""
    powers = np.zeros((ORDERS, len(u), DEGREE + 1))
    for k in range(ORDERS):
        for j in range(k, DEGREE + 1):
            powers[k, :, j] = _DERIVATIVE_FACTORS[k, j] * u ** (j - k)
    values = np.einsum("kpj,mjc->mpkc", powers, coeffs)
    return values / (lengths[:, None, None, None] ** np.arange(ORDERS)[None, None, :, None])


def _compile_piece(piece) -> tuple[np.ndarray, np.ndarray]:
    grid = np.linspace(0.0, piece.T, 65)
    size = np.abs(_exact(piece, grid))
    scale = np.stack([size[:, :, :3].max(axis=(0, 2)), size[:, :, 3].max(axis=0)], axis=1)  # (5, 2)
    tol = TOLERANCE[:, None] * (1.0 + scale)
    cuts = _natural_cuts(piece)
    pending = [(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=False) if b - a > 1e-12]
    done: list[tuple[float, np.ndarray]] = []
    while pending:
        if len(done) + len(pending) > _MAX_INTERVALS:
            raise RuntimeError(f"reference piece {piece.label!r} cannot be tabulated to the tolerance")
        a = np.array([p[0] for p in pending])
        b = np.array([p[1] for p in pending])
        lengths = b - a
        m = len(pending)
        tau_test = (a[:, None] + lengths[:, None] * _TEST_U).ravel()
        exact = _exact(piece, np.concatenate([a, b, 0.5 * (a + b), tau_test]))
        start, end, middle = exact[:m], exact[m : 2 * m], exact[2 * m : 3 * m]
        test = exact[3 * m :].reshape(m, len(_TEST_U), ORDERS, CHANNELS)
        coeffs = _fit(start, end, middle, lengths)
        error = np.abs(_derivative_values(coeffs, lengths, _TEST_U) - test)  # (m, points, 5, 4)
        worst = np.stack([error[..., :3].max(axis=(1, 3)), error[..., 3].max(axis=1)], axis=2)  # (m, 5, 2)
        ok = np.all(worst <= tol[None], axis=(1, 2))
        next_pending = []
        for i, (lo, hi) in enumerate(pending):
            if ok[i] or hi - lo < piece.T / 4096:
                if not ok[i]:
                    log.warning(
                        "reference piece %r: interval at %.6g s tabulated with relative error %.3g",
                        piece.label,
                        lo,
                        float(np.max(worst[i] / (1.0 + scale))),
                    )
                done.append((lo, _matrix(coeffs[i], hi - lo)))
            else:
                mid = 0.5 * (lo + hi)
                next_pending += [(lo, mid), (mid, hi)]
        pending = next_pending
    done.sort(key=lambda item: item[0])
    return np.array([s for s, _ in done]), np.stack([m for _, m in done])


def _matrix(coeffs: np.ndarray, length: float) -> np.ndarray:
    """(DEGREE+1, 5 * CHANNELS): power basis of u -> all time derivatives of all channels."""
    out = np.zeros((DEGREE + 1, ORDERS, CHANNELS))
    for k in range(ORDERS):
        out[: DEGREE + 1 - k, k] = coeffs[k:] * _DERIVATIVE_FACTORS[k, k:, None] / length**k
    return out.reshape(DEGREE + 1, ORDERS * CHANNELS)

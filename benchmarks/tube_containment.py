"""What the tube MPCs' mismatch did in a flight, against W and the reachable sets (4.43) (not shipped).

Run from the repository root: `python -m benchmarks.tube_containment [--mission M] [--controller C]`.
It flies the mission in process, keeps the flight tube's history (every mismatch e_k and A_K,k of
the outer steps, `FlightTube.keep_history`) and prints, as JSON:

- `summary`: the flight summary's tube fractions (`tube_containment` against the flight tube R~_k,
  `tube_first_section_containment`, `tube_disturbance_in_W`);
- `exact_containment`: e_k in the exact R_k (all 10 k generators, one LP each: slow), and the
  interval-hull x half-width of R~_k and of R_k at a few steps;
- `residual_over_W`: the one-step residuals w_k = e_{k+1} - A_K,k e_k divided by W's half-widths,
  per component (p50, p99, max): what W would have to be to bound the mismatch;
- `reinitialised`: e_k in Phi_{k,k-L} e_{k-L} ⊕ R_L, the tube started from the measured error L
  steps back (L = 1: the residual in W; L = N_p: the horizon the constraints were tightened over);
- `tightened`: e_k in R_1 = W and in R_{N_p}, the first and last cross-sections the tightening
  (4.46) took off E at each step (it assumes the error starts at zero at every step);
- `measured_W_rpi`: the interval hull of the limit set R_inf of the mean A_K with W replaced by
  the residuals' p99 and max, against E's half-widths (does a robust invariant set fit in E?).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from controllers.sets import Box, Zonotope
from controllers.tube.flight_tube import zonotope_contains


class _KeepHistory:
    """A `bridge.flight.FlightObserver` that switches on the flight tube's history."""

    def __init__(self) -> None:
        self.tube = None
        self.tuning = None

    def flight_started(self, mission, vehicle, controller, seed, state) -> None:
        self.tube = controller.outer.tube
        self.tuning = controller.outer.tuning
        self.tube.keep_history()

    def control_step(self, t, state, command, u_cmd, diagnostics) -> None:
        pass

    def flight_ended(self, result) -> None:
        pass


def _percentiles(x: np.ndarray) -> dict:
    return {
        "p50": np.percentile(x, 50, axis=0).round(3).tolist(),
        "p99": np.percentile(x, 99, axis=0).round(3).tolist(),
        "max": x.max(axis=0).round(3).tolist(),
    }


def _reinitialised(e: np.ndarray, A: np.ndarray, W: Box, L: int) -> float:
    """Fraction of steps k >= L with e_k in Phi_{k,k-L} e_{k-L} ⊕ R_L (exact, L n generators)."""
    n, inside = W.dim, []
    for k in range(L, len(e)):
        G, phi = np.zeros((n, 0)), np.eye(n)
        for j in range(k - 1, k - L - 1, -1):
            G = np.hstack([G, phi @ np.diag(W.half_widths)])
            phi = phi @ A[j]
        inside.append(zonotope_contains(Zonotope(phi @ e[k - L], G), e[k]))
    return float(np.mean(inside))


def _limit_hull(A: np.ndarray, half_widths: np.ndarray, steps: int = 400) -> np.ndarray:
    """Interval hull half-widths of R_inf = ⊕_j A^j W for one A (the flight's mean A_K)."""
    hull, phi = np.zeros(len(half_widths)), np.eye(len(half_widths))
    for _ in range(steps):
        hull += np.abs(phi) @ half_widths
        phi = A @ phi
    return hull


def analyse(mission_name: str, controller: str) -> dict:
    from bridge.flight import fly
    from missions import load_mission, resolve_mission

    observer = _KeepHistory()
    result = fly(load_mission(resolve_mission(mission_name)), controller, observer=observer)
    e = np.array(observer.tube.history[0])
    A = np.array(observer.tube.history[1])
    E, _, W = observer.tuning.sets()
    N_p = observer.tuning.N_p
    n = W.dim
    # exact R_k (growing), containment and hulls
    G, exact_in, hull_x = np.zeros((n, 0)), [], {}
    for k in range(len(e)):
        exact_in.append(zonotope_contains(Zonotope(np.zeros(n), G), e[k]))
        if k in (40, 199, len(e) - 1):
            hull_x[k] = float(np.abs(G).sum(axis=1)[0])
        if k < len(A):
            G = np.hstack([A[k] @ G, np.diag(W.half_widths)])
    # R_Np of each step (the last cross-section of the tightening, with that step's A_K)
    in_R_Np = []
    for k in range(len(e)):
        G_N = np.zeros((n, 0))
        for _ in range(N_p):
            G_N = np.hstack([A[min(k, len(A) - 1)] @ G_N, np.diag(W.half_widths)])
        in_R_Np.append(zonotope_contains(Zonotope(np.zeros(n), G_N), e[k]))
    w = e[1:] - np.einsum("kij,kj->ki", A[: len(e) - 1], e[:-1])
    active = W.half_widths > 0
    ratio = np.abs(w[:, active]) / W.half_widths[active]
    A_mean = A.mean(axis=0)
    rpi = {}
    for label, scale in (("p99", np.percentile(ratio, 99, axis=0)), ("max", ratio.max(axis=0))):
        half = W.half_widths.copy()
        half[active] = half[active] * np.maximum(scale, 1.0)
        hull = _limit_hull(A_mean, half)
        rpi[label] = {"W_half": half.round(4).tolist(), "R_inf_over_E": (hull / E.half_widths).round(3).tolist()}
    rpi["ours"] = {
        "W_half": W.half_widths.round(4).tolist(),
        "R_inf_over_E": (_limit_hull(A_mean, W.half_widths) / E.half_widths).round(3).tolist(),
    }
    s = result.summary
    return {
        "mission": mission_name,
        "controller": controller,
        "outcome": s["outcome"],
        "outer_steps": len(e),
        "summary": {
            k: s.get(k) for k in ("tube_containment", "tube_first_section_containment", "tube_disturbance_in_W")
        },
        "exact_containment": float(np.mean(exact_in)),
        "window_x_half_width_m": {
            str(k): float(v) for k, v in zip((40, 199), _window_hulls(A, W, (40, 199)), strict=True)
        },
        "exact_x_half_width_m": {str(k): v for k, v in hull_x.items()},
        "residual_over_W": _percentiles(ratio),
        "reinitialised": {str(L): _reinitialised(e, A, W, L) for L in (1, N_p, 2 * N_p, 25)},
        "tightened": {
            "in_R_1 (= W)": float(np.mean(np.all(np.abs(e) <= W.half_widths + 1e-9, axis=1))),
            f"in_R_{N_p}": float(np.mean(in_R_Np)),
        },
        "mismatch_over_W": _percentiles(np.abs(e[:, active]) / W.half_widths[active]),
        "measured_W_rpi": rpi,
    }


def _window_hulls(A: np.ndarray, W: Box, steps) -> list[float]:
    from controllers.tube.flight_tube import FlightTube

    tube, out = FlightTube(W), []
    for k in range(max(steps) + 1):
        if k in steps:
            out.append(float(tube.half_widths[0]))
        tube.advance(A[k])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="ch4_square_yaw")
    parser.add_argument("--controller", default="rmpc")
    args = parser.parse_args()
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        print(json.dumps(analyse(args.mission, args.controller), indent=1))


if __name__ == "__main__":
    main()

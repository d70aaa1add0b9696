"""Micro-benchmarks of the set layer on problem shapes of the thesis (not timed unit tests).

Run from the repository root with `python -m benchmarks.sets` (add `--quick` for smaller problems). Each function
builds its own seeded random problem, so results are reproducible up to machine noise:

- `bench_tightened_bounds`: the online tube tightening (4.43), (4.46), (4.47) for 10 states,
  4 inputs, N = 10, time-varying A_K (the tube MPC's outer loop, (4.103)-(4.105));
- `bench_maximal_invariant`: the terminal set Ω (3.27) of a 28-state closed loop with box
  constraints on states and inputs (the load-perspective LTI-MPC's size);
- `bench_polytopic_rpi`: the robust terminal set (4.50) of a 10-state model with 4 vertices
  ((4.101)-(4.102)) and a box disturbance, exact or by the single-model mismatch bound.

Set OPENBLAS_NUM_THREADS=1 for stable numbers on a 2-core machine (the notes' convention).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.linalg import solve_discrete_are

from controllers.sets.box import Box
from controllers.sets.invariant import (
    closed_loop_constraints,
    maximal_positively_invariant,
    maximal_robust_positively_invariant_polytopic,
    polytopic_rpi_by_mismatch_bound,
)
from controllers.sets.tube import tightened_bounds
from tests.support.closed_loops import lqr_gain, mechanical_closed_loop, random_closed_loop


def _median_us(samples: list[float]) -> dict[str, float]:
    s = np.array(samples) * 1e6
    return {"median_us": float(np.median(s)), "p90_us": float(np.percentile(s, 90)), "max_us": float(s.max())}


def bench_tightened_bounds(n: int = 10, m: int = 4, N: int = 10, repeats: int = 2000, seed: int = 1) -> dict:
    """Time `tightened_bounds` with N different A_K,i and K_i (time-varying), box W, E, V."""
    rng = np.random.default_rng(seed)
    plants = [random_closed_loop(n, m, rng, open_loop_radius=0.99) for _ in range(N)]
    A_K = np.array([p.A_K for p in plants])
    K = np.array([p.K for p in plants])
    W, E, V = Box.symmetric(np.full(n, 0.01)), Box.symmetric(np.ones(n)), Box.symmetric(np.ones(m))
    tightened_bounds(A_K, K, W, E, V)  # warm-up
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tightened_bounds(A_K, K, W, E, V)
        samples.append(time.perf_counter() - t0)
    return {"n": n, "m": m, "N": N, **_median_us(samples)}


def bench_maximal_invariant(
    n: int = 28,
    m: int = 4,
    seed: int = 2,
    input_bound: float = 0.5,
    plant: str = "random",
    period_s: float = 0.05,
    max_iter: int = 500,
    max_rows: int | None = None,
) -> dict:
    """Ω (3.27) for an LQR closed loop in {|x| ≤ 1} ∩ {|K x| ≤ input_bound}.

    plant "random": `random_closed_loop` (fast poles); "mechanical": `mechanical_closed_loop`
    sampled at period_s (slow poles, like the thesis's models; at its T_s = 12 ms the poles are so
    close to 1 that the iteration needs thousands of steps)."""
    rng = np.random.default_rng(seed)
    if plant == "random":
        loop = random_closed_loop(n, m, rng)
    elif plant == "mechanical":
        loop = mechanical_closed_loop(n, m, rng, period_s=period_s)
    else:
        raise ValueError(f"unknown plant {plant!r}")
    X = closed_loop_constraints(Box.symmetric(np.ones(n)), Box.symmetric(np.full(m, input_bound)), loop.K)
    result = maximal_positively_invariant(loop.A_K, X, max_iter=max_iter, max_rows=max_rows)
    return {
        "n": n,
        "plant": plant,
        "rows_of_X": X.n_rows,
        "spectral_radius": float(max(abs(np.linalg.eigvals(loop.A_K)))),
        "status": result.status,
        "iterations": result.iterations,
        "rows": result.n_rows,
        "seconds": result.seconds,
    }


def bench_polytopic_rpi(
    n: int = 10,
    m: int = 4,
    vertices: int = 4,
    seed: int = 3,
    spread: float = 0.1,
    disturbance: float = 0.002,
    plant: str = "random",
    period_s: float = 0.05,
    method: str = "exact",
    max_rows: int | None = 4000,
) -> dict:
    """Robust Ω of (4.50) for `vertices` plants around a nominal one: the input matrix scaled by
    (1 ± spread) (a payload mass change, like ζ in (4.101)-(4.102)) and the acceleration rows of
    A perturbed, each vertex with its gain (4.42) from the nominal Riccati matrix P, in
    {|x| ≤ 1} ∩ {|K_i x| ≤ 1}, with W = {|w| ≤ disturbance}.

    plant: "random" (`random_closed_loop`, fast poles) or "mechanical" (`mechanical_closed_loop`
    at period_s, slow poles); method: "exact" (`maximal_robust_positively_invariant_polytopic`) or
    "mismatch" (`polytopic_rpi_by_mismatch_bound`)."""
    rng = np.random.default_rng(seed)
    if plant == "random":
        nominal = random_closed_loop(n, m, rng)
    elif plant == "mechanical":
        nominal = mechanical_closed_loop(n, m, rng, period_s=period_s)
    else:
        raise ValueError(f"unknown plant {plant!r}")
    P = solve_discrete_are(nominal.A, nominal.B, np.eye(n), np.eye(m))
    A_K, gains = [], []
    for i in range(vertices):
        scale = 1.0 + spread * (1.0 if i % 2 else -1.0)
        A_i = nominal.A + spread * period_s * rng.uniform(-1, 1, (n, n)) * (np.arange(n) >= n // 2)[:, None]
        B_i = nominal.B * scale
        K_i = lqr_gain(A_i, B_i, P, np.eye(m))
        gains.append(K_i)
        A_K.append(A_i + B_i @ K_i)
    X = closed_loop_constraints(Box.symmetric(np.ones(n)), Box.symmetric(np.ones(m)), gains)
    W = Box.symmetric(np.full(n, disturbance))
    if method == "exact":
        result = maximal_robust_positively_invariant_polytopic(A_K, X, W, max_iter=500, max_rows=max_rows)
    elif method == "mismatch":
        result = polytopic_rpi_by_mismatch_bound(A_K, X, W, max_iter=500, max_rows=max_rows)
    else:
        raise ValueError(f"unknown method {method!r}")
    return {
        "n": n,
        "vertices": vertices,
        "plant": plant,
        "method": method,
        "rows_of_X": X.n_rows,
        "worst_spectral_radius": float(max(max(abs(np.linalg.eigvals(a))) for a in A_K)),
        "status": result.status,
        "iterations": result.iterations,
        "rows": result.n_rows,
        "seconds": result.seconds,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller problems (seconds, not minutes)")
    args = parser.parse_args(argv)
    n_big = 12 if args.quick else 28
    for name, run in (
        ("tube tightening", lambda: bench_tightened_bounds(repeats=300 if args.quick else 2000)),
        ("polytopic RPI, random plant", lambda: bench_polytopic_rpi(n=6 if args.quick else 10)),
        (
            "polytopic RPI, mechanical plant",
            lambda: bench_polytopic_rpi(n=6 if args.quick else 10, plant="mechanical", spread=0.02),
        ),
        (
            "polytopic RPI by mismatch bound, mechanical plant",
            lambda: bench_polytopic_rpi(n=6 if args.quick else 10, plant="mechanical", spread=0.005, method="mismatch"),
        ),
        ("maximal invariant, random plant", lambda: bench_maximal_invariant(n=n_big)),
        (
            "maximal invariant, mechanical plant",
            lambda: bench_maximal_invariant(n=n_big, plant="mechanical", max_rows=3000),
        ),
    ):
        print(f"{name}: {run()}")


if __name__ == "__main__":
    main()

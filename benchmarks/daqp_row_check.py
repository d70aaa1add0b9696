"""How often DAQP's answers on hard chapter 3 QPs fail the row check of `controllers.linear.qp` (not shipped).

Run from the repository root: `python -m benchmarks.daqp_row_check [--seed S] [--samples N] [--no-check]`.
One LTI-MPC with hard state-error rows (3.48) (`soft_state_constraints=False`), one warm-started
DAQP workspace for all samples (as in a flight): each sample resets the MPC on a load hovering
0.8–1.3 m from its reference along x with a speed of ±0.4 m/s, and solves its first step. It
prints, as JSON, the count of each step outcome (the status detail before any parenthesis:
"optimal", "infeasible" (DAQP said so), "infeasible (rows violated ...)" counted as
"rows violated": DAQP said optimal and the row check refused). `--no-check` raises
`PRIMAL_TOLERANCE` out of reach: the same counts then mean the check changed nothing.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json

import numpy as np

import controllers.linear.qp as qp
from controllers.tracking.mpc import LtiMpc
from controllers.tracking.tuning import Chapter3Tuning
from missions import ConstantReference
from plant.coordinates import LOAD, Perspective
from plant.sensors import SensorNoise, measure
from plant.simulator import Simulator
from plant.vehicle import load_vehicle


def outcomes(seed: int, samples: int) -> dict[str, int]:
    """{outcome: count} of `samples` first steps (see the module docstring)."""
    vehicle = load_vehicle()
    simulator = Simulator(vehicle)
    rng = np.random.default_rng(seed)
    mpc = LtiMpc(vehicle, Chapter3Tuning(soft_state_constraints=False))
    counts: collections.Counter = collections.Counter()
    for _ in range(samples):
        offset, speed = rng.uniform(0.8, 1.3), rng.uniform(-0.4, 0.4)
        state = simulator.reset_hover((0, 0, 2), 0.0, Perspective.LOAD)
        reference = ConstantReference(state.xi_L + np.array([offset, 0.0, 0.0]), tracks="load")
        measurement = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
        x = measurement.x_load.copy()
        x[LOAD.qdot("x_L")] = speed
        measurement = dataclasses.replace(measurement, x_load=x)
        mpc.reset(measurement, reference)
        detail = mpc.update(measurement.t, measurement, reference).diagnostics.detail
        counts["rows violated" if "rows violated" in detail else (detail.split(" (")[0] or "optimal")] += 1
    return dict(counts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--no-check", action="store_true", help="disable the row check (PRIMAL_TOLERANCE = 1e9)")
    args = parser.parse_args()
    if args.no_check:
        qp.PRIMAL_TOLERANCE = 1e9
    print(json.dumps({"seed": args.seed, "check": not args.no_check, "outcomes": outcomes(args.seed, args.samples)}))


if __name__ == "__main__":
    main()

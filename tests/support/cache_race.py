"""One of two processes racing to fill an empty cache (run by tests/test_cache_concurrency.py).

    python cache_race.py CACHE_DIR GO_FILE COUNTER_FILE [--simulator]

Waits until GO_FILE exists (so both processes start together), then compiles a few CasADi
functions (or the whole simulator) into CACHE_DIR and computes one offline entry whose computation
appends a line to COUNTER_FILE; prints the results as one JSON line.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

from controllers.offline import cached_arrays
from plant.codegen import compile_function


def functions(n: int = 6) -> list[ca.Function]:
    x = ca.SX.sym("x", 4)
    return [ca.Function(f"race_{k}", [x], [ca.sin(x) * (k + 1) + ca.dot(x, x) ** (k % 3 + 1)]) for k in range(n)]


def main() -> None:
    cache, go, counter = (Path(a) for a in sys.argv[1:4])
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    while not go.exists():
        time.sleep(0.001)
    x = np.array([0.1, -0.2, 0.3, 0.4])
    values = [float(np.sum(compile_function(f, cache)(x)[0])) for f in functions()]

    def compute():
        with open(counter, "a") as f:
            f.write("computed\n")
        time.sleep(0.5)  # long enough for the other process to arrive while this one computes
        return {"P": np.arange(6.0).reshape(2, 3)}

    offline = cached_arrays("race", [x], compute, cache_dir=cache)
    out = {"values": values, "offline": offline["P"].tolist()}
    if "--simulator" in sys.argv:
        from plant.simulator import Simulator
        from plant.vehicle import load_vehicle

        sim = Simulator(load_vehicle(), cache_dir=cache)
        state = sim.reset_hover((0.0, 0.0, 2.0))
        for _ in range(10):
            state = sim.step(state.u + 0.1)
        out["state"] = state.x_uav.tolist()
    print(json.dumps(out))


if __name__ == "__main__":
    main()

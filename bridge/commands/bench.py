"""`tiltrotor bench`: timing of the real-time parts, medians and p99 with the machine noted."""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from plant.simulator import Simulator
from plant.vehicle import load_vehicle


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="measure step times and real-time factors",
                              description="Benchmarks; report medians and p99 with the machine noted.")
    p.add_argument("target", choices=["plant"], help="plant: the simulator alone at 1 kHz RK4, 12 ms steps")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle YAML (default: the shipped one)")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated time [s] (default 20)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def machine() -> str:
    """CPU model, core count and Python version of this machine."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def bench_plant(seconds: float, vehicle_file: str | None = None) -> dict:
    """Hover the plant at its trim for `seconds` and time every 12 ms step."""
    sim = Simulator(load_vehicle(vehicle_file))
    state = sim.reset_hover((0.0, 0.0, 2.0))
    u = state.u
    for _ in range(20):  # warm-up
        sim.step(u)
    n = max(1, int(round(seconds / sim.period)))
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        sim.step(u)
        times[k] = time.perf_counter() - t0
    median, p99 = float(np.median(times)), float(np.percentile(times, 99))
    return {
        "target": "plant",
        "machine": machine(),
        "period_s": sim.period,
        "integration_step_s": sim.dt,
        "steps": n,
        "step_median_ms": median * 1e3,
        "step_p99_ms": p99 * 1e3,
        "real_time_factor_median": sim.period / median,
        "real_time_factor_overall": n * sim.period / float(np.sum(times)),
    }


def run(args: argparse.Namespace) -> int:
    result = bench_plant(args.seconds, args.vehicle)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"plant: {result['steps']} steps of {result['period_s'] * 1e3:.0f} ms "
          f"(RK4 at {1 / result['integration_step_s']:.0f} Hz) on {result['machine']}")
    print(f"  step time median {result['step_median_ms']:.3f} ms, p99 {result['step_p99_ms']:.3f} ms")
    print(f"  real-time factor {result['real_time_factor_median']:.0f}x (median step), "
          f"{result['real_time_factor_overall']:.0f}x overall")
    return 0

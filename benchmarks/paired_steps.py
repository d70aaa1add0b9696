"""Two versions of the controllers stepped alternately on the same recorded states (not shipped).

Run from the repository root:
`python -m benchmarks.paired_steps --base DIR [--mission ch3_square] [--steps 1500] [--floor] empc rempc`.
DIR is a source tree of another commit (e.g. `git archive f591c8f | tar -x -C /tmp/base`): its
`controllers` package is imported first and kept, then this tree's, so both live in one process.
The states are recorded once (`bridge.commands.bench`, with the first controller of this tree) and
both versions are reset on the first one and stepped on every one, in alternating order (base
first on even steps), so that both see the same machine load: on a shared machine the ratios of
the two are the numbers to read, not the absolute times. Per version it prints the step (or the
cascade's outer step) wall and thread CPU p50 / p99 / max [ms], the solve p50 [ms], the time
outside the solver over the time inside it (sums over the timed steps, and of the medians), and
the largest difference of the two versions' commands.

`--floor` (EMPC only) also times the empty step of this tree's EMPC on the same states: what every
step does whatever its QP (the reference window, the UAV reference states, the feed-forward, one
`Diagnostics` and `Command`), against the DAQP solve of the same steps: the lowest outside / solver
ratio the EMPC can have with its forming taking no time at all.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

WARM_UP = 20


def _controllers_of(path: str | None):
    """`make_controller` of the `controllers` package under `path` (None: this tree's).

    The registry imports each controller's module when its factory is called, so the version's
    `controllers.*` modules are kept (a snapshot of `sys.modules`) and put back in place around
    every call of the returned factory: each version builds its controllers from its own modules."""

    def drop() -> None:
        for name in [k for k in sys.modules if k == "controllers" or k.startswith("controllers.")]:
            del sys.modules[name]

    drop()
    if path is not None:
        sys.path.insert(0, path)
    try:
        import controllers.registry as registry

        for module in ("controllers.economic.empc", "controllers.tube.rempc", "controllers.tube.rmpc"):
            __import__(module)
        modules = {k: m for k, m in sys.modules.items() if k == "controllers" or k.startswith("controllers.")}
    finally:
        if path is not None:
            sys.path.remove(path)

    def make(*args, **kwargs):
        drop()
        sys.modules.update(modules)
        if path is not None:
            sys.path.insert(0, path)
        try:
            return registry.make_controller(*args, **kwargs)
        finally:
            if path is not None:
                sys.path.remove(path)

    return make


def _summary(wall: np.ndarray, cpu: np.ndarray, solve: np.ndarray) -> dict:
    ms = 1e3
    return {
        "p50": ms * np.median(wall),
        "p99": ms * np.percentile(wall, 99),
        "max": ms * wall.max(),
        "cpu_p50": ms * np.median(cpu),
        "cpu_p99": ms * np.percentile(cpu, 99),
        "solve_p50": ms * np.median(solve),
        "ratio": float((wall.sum() - solve.sum()) / solve.sum()),
        "ratio_p50": float(np.median(wall - solve) / np.median(solve)),
    }


def paired(names, mission_name: str, steps: int, base: str) -> None:
    make_base = _controllers_of(base)
    make_new = _controllers_of(None)
    from bridge.commands import bench

    mission, vehicle, measurements = bench._recorded(mission_name, steps, names[0])
    for name in names:
        overrides = bench.mission_overrides(mission, name)
        versions = {
            "base": make_base(name, vehicle, dict(overrides), obstacles=mission.obstacles),
            "new": make_new(name, vehicle, dict(overrides), obstacles=mission.obstacles),
        }
        record = {v: {"wall": [], "cpu": [], "solve": [], "u": []} for v in versions}
        for c in versions.values():
            c.reset(measurements[0], mission.reference)
        for k, meas in enumerate(measurements):
            for v in ("base", "new") if k % 2 == 0 else ("new", "base"):
                t0, c0 = time.perf_counter(), time.thread_time()
                command = versions[v].update(meas.t, meas, mission.reference)
                versions[v].prepare()
                t1, c1 = time.perf_counter(), time.thread_time()
                d, r = command.diagnostics, record[v]
                r["u"].append(np.asarray(command.u, dtype=float))
                if k < WARM_UP:
                    continue
                if d.loops is not None:  # a cascade: its outer steps, with the outer loop's own times
                    if d.loops.outer_s is None:
                        continue
                    r["wall"].append(d.loops.outer_s)
                    r["cpu"].append(d.loops.outer_cpu_s)
                else:
                    r["wall"].append(t1 - t0)
                    r["cpu"].append(c1 - c0)
                r["solve"].append(d.solve_time_s or 0.0)
        du = float(np.max(np.abs(np.array(record["base"]["u"]) - np.array(record["new"]["u"]))))
        out = {v: _summary(*(np.array(record[v][key]) for key in ("wall", "cpu", "solve"))) for v in versions}
        for v, s in out.items():
            print(
                f"{name} {mission_name} {v}: {len(record[v]['wall'])} steps, wall p50 {s['p50']:.3f} p99 {s['p99']:.3f} "
                f"max {s['max']:.3f} ms, CPU p50 {s['cpu_p50']:.3f} p99 {s['cpu_p99']:.3f} ms, solve p50 "
                f"{s['solve_p50']:.4f} ms, outside/solver {s['ratio']:.2f} (of the medians {s['ratio_p50']:.2f})"
            )
        b, n = out["base"], out["new"]
        print(
            f"{name} {mission_name} new/base: wall p50 {n['p50'] / b['p50']:.2f}, p99 {n['p99'] / b['p99']:.2f}, "
            f"CPU p50 {n['cpu_p50'] / b['cpu_p50']:.2f}; max |u_new - u_base| {du:.2e}",
            flush=True,
        )
    return mission, vehicle, measurements


def floor(mission, vehicle, measurements) -> None:
    """The EMPC's empty step against its solve, on the same states (see the module docstring)."""
    from controllers.base import Command, Diagnostics, Status
    from controllers.reference import uav_reference_states
    from controllers.registry import make_controller

    empc = make_controller("empc", vehicle, {}, obstacles=mission.obstacles)
    empc.reset(measurements[0], mission.reference)
    reference, N_p, l = mission.reference, empc.L.N_p, vehicle.l
    step, solve, empty = [], [], []
    for k, meas in enumerate(measurements):
        t0 = time.perf_counter()
        command = empc.update(meas.t, meas, reference)
        t1 = time.perf_counter()
        window = reference.window(meas.t, empc.period_s, N_p + 1)
        Qr, Qdr, Qddr = uav_reference_states(window, empc.trim.q, reference.tracks, l)
        u_tr = np.asarray(empc._feedforward(Qr[:-1].T, Qdr[:-1].T, Qddr[:-1].T, l)[0]).reshape(4, N_p).T
        diagnostics = Diagnostics(status=Status.OPTIMAL, detail="", iterations=1, step_time_s=0.0, solve_time_s=0.0)
        Command(u=u_tr[0], diagnostics=diagnostics)
        t2 = time.perf_counter()
        if k >= WARM_UP:
            step.append(t1 - t0)
            solve.append(command.diagnostics.solve_time_s)
            empty.append(t2 - t1)
    s, v, e = (1e3 * np.median(x) for x in (step, solve, empty))
    print(
        f"empc {mission.name} floor: step p50 {s:.3f} ms, solve p50 {v:.4f} ms, empty step p50 {e:.3f} ms; "
        f"outside/solver of the medians {(s - v) / v:.1f}, floor (empty step / solve) {e / v:.1f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("controllers", nargs="+")
    parser.add_argument("--base", required=True, help="source tree of the other version")
    parser.add_argument("--mission", default="ch3_square")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--floor", action="store_true", help="also the EMPC's empty step against its solve")
    args = parser.parse_args()
    recorded = paired(args.controllers, args.mission, args.steps, args.base)
    if args.floor:
        floor(*recorded)


if __name__ == "__main__":
    main()

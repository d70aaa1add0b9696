"""Where the CPU time of `tiltrotor fly MISSION --controller NAME` goes, by phase.

    python -m benchmarks.fly_phases [MISSION] [CONTROLLER]      (default: ch3_square ltv-mpc)

Runs the command line's `fly` in this process with timers (thread CPU time, `time.thread_time`, so
that the other processes of a shared machine count as little as they can) wrapped around the
controller's `update` and `prepare`, the plant's `step` (and inside it the compiled RK4 call, the
sampling of d(t) and w(t) and the making of the `State`), the measurement, the reference's `at` (the log's
sample) and the start-up (controller and plant built, reset), and prints each phase's total and
per-call time, then the rest: imports and the argument parser before `_fly`, and `_fly`'s own loop
and summary. Counting is by wrapping, so each phase carries a wrapper's call (about 1 us).
"""

from __future__ import annotations

import collections
import functools
import sys
import time


def main(argv: list[str]) -> None:
    began = time.thread_time()
    mission = argv[0] if argv else "ch3_square"
    controller = argv[1] if len(argv) > 1 else "ltv-mpc"
    totals: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter = collections.Counter()

    def timed(label: str, function):
        @functools.wraps(function)
        def wrapper(*args, **kwargs):
            start = time.thread_time()
            try:
                return function(*args, **kwargs)
            finally:
                totals[label] += time.thread_time() - start
                calls[label] += 1

        return wrapper

    import bridge.cli
    import bridge.flight as flight
    import missions.reference as reference
    import plant.simulator as simulator

    for name, label in (
        ("step", "plant step"),
        ("_integrate", "  plant: compiled RK4"),
        ("_sampled", "  plant: d(t), w(t) samples"),
        ("_make_state", "  plant: State"),
    ):
        setattr(simulator.Simulator, name, timed(label, getattr(simulator.Simulator, name)))
    reference.Reference.at = timed("reference samples (at)", reference.Reference.at)
    flight.measure = timed("measurement", flight.measure)
    flight.mission_simulator = timed("start-up: plant built", flight.mission_simulator)
    flight.reset_to_initial = timed("start-up: plant reset", flight.reset_to_initial)
    flight._fly = timed("_fly (everything after the parser)", flight._fly)
    make_controller = flight.make_controller

    def built(*args, **kwargs):
        start = time.thread_time()
        made = make_controller(*args, **kwargs)
        totals["start-up: controller built"] += time.thread_time() - start
        calls["start-up: controller built"] += 1
        made.update = timed("controller update", made.update)
        made.prepare = timed("controller prepare", made.prepare)
        return made

    flight.make_controller = built
    code = bridge.cli.main(["fly", mission, "--controller", controller, "--no-report", "--quiet"])
    whole = time.thread_time() - began
    print(f"\nexit code {code}; this thread's CPU time {whole:.3f} s")
    inside = totals["_fly (everything after the parser)"]
    print(f"{'before _fly (imports, parser, mission file)':44s} {whole - inside:8.3f} s")
    for label, total in sorted(totals.items(), key=lambda item: -item[1]):
        print(f"{label:44s} {total:8.3f} s  {calls[label]:6d} calls  {1e3 * total / max(calls[label], 1):8.3f} ms/call")


if __name__ == "__main__":
    main(sys.argv[1:])

"""`tiltrotor bench campaign`: flights per minute with 1 and 2 workers on the same flights, in one run.

For each worker count the same flights (the first `limit` of a campaign file) go to a fresh embedded
LocalCluster whose workers have first imported the flight code (`_warm`, not timed). Measured:

- makespan: from the first submission to the last result [s]; flights per minute = flights / makespan;
  the speed-up is the 2-worker rate over the 1-worker rate (ideal: 2 on 2 free cores);
- per flight, from the rows' `task.*` times (worker clocks; one host): the task time (building the
  plant and controller from the cache, and flying) and, inside it, the flight loop (`wall_time_s`);
- engine overhead per flight: for each worker, the time from the first submission to its first
  task plus the gaps between its consecutive tasks (scheduling, transfer, result handling), summed
  over the workers and divided by the flights, as a fraction of the mean task time. The idle tail
  of a worker that has no flight left is reported apart (it is load imbalance, not engine cost).

The machine's load (`os.getloadavg`) is printed before and after: on a shared machine the speed-up
says as much about the other processes as about the engine.
"""

from __future__ import annotations

import os
import time

import numpy as np

from bridge.campaign.results import number
from bridge.campaign.run import engine
from bridge.campaign.spec import Campaign


def _warm() -> bool:
    """Import what a flight needs (run on every worker before timing)."""
    import bridge.campaign.task  # noqa: F401
    import bridge.flight  # noqa: F401
    import controllers.registry  # noqa: F401

    return True


def timeline(rows: list[dict], start: float, end: float) -> tuple[float, float, int]:
    """(engine time, idle tail, workers used) of rows flown between `start` and `end` (wall clock [s]):
    per worker, the wait before its first task plus the gaps between its tasks (the engine), and the
    time after its last task (the tail), summed over the workers."""
    by_worker: dict[str, list[dict]] = {}
    for row in rows:
        by_worker.setdefault(row["task.worker"], []).append(row)
    engine_s = tail_s = 0.0
    for mine in by_worker.values():
        mine = sorted(mine, key=lambda r: r["task.start"])
        engine_s += mine[0]["task.start"] - start
        engine_s += sum(b["task.start"] - a["task.end"] for a, b in zip(mine, mine[1:], strict=False))
        tail_s += max(0.0, end - mine[-1]["task.end"])
    return engine_s, tail_s, len(by_worker)


def run_flights(campaign: Campaign, limit: int, workers: int) -> dict:
    """Fly the first `limit` flights of `campaign` on `workers` fresh worker processes; the timings."""
    from distributed import as_completed

    from bridge.campaign.task import run_flight
    from bridge.campaign.worker import PlantBuildsPlugin

    tasks = campaign.flights()[:limit]
    t_start = time.perf_counter()
    with engine(workers, None) as client:
        client.wait_for_workers(workers)
        client.register_plugin(PlantBuildsPlugin())
        client.run(_warm)
        cluster_s = time.perf_counter() - t_start
        t0_wall, t0 = time.time(), time.perf_counter()
        futures = [client.submit(run_flight, t.as_dict(), pure=False) for t in tasks]
        rows = [f.result() for f in as_completed(futures)]
        makespan = time.perf_counter() - t0
    engine_s, tail_s, used = timeline(rows, t0_wall, t0_wall + makespan)
    task_times = np.array([r["task.time_s"] for r in rows])
    loops = np.array([number(r, "wall_time_s") for r in rows])
    return {
        "workers": workers,
        "flights": len(rows),
        "outcomes": {o: sum(1 for r in rows if r["outcome"] == o) for o in sorted({r["outcome"] for r in rows})},
        "cluster_start_s": cluster_s,
        "makespan_s": makespan,
        "flights_per_min": 60.0 * len(rows) / makespan,
        "task_time_s_mean": float(np.mean(task_times)),
        "flight_loop_s_mean": float(np.nanmean(loops)),
        "build_s_mean": float(np.nanmean(task_times - loops)),
        "engine_overhead_s_per_flight": engine_s / len(rows),
        "engine_overhead_fraction": engine_s / len(rows) / float(np.mean(task_times)),
        "idle_tail_s": tail_s,
        "workers_used": used,
    }


def bench_campaign(campaign: Campaign, limit: int, counts: tuple[int, ...] = (1, 2)) -> dict:
    """Both worker counts on the same flights, one after the other, with the load around them."""
    load_before = os.getloadavg()
    runs = [run_flights(campaign, limit, n) for n in counts]
    load_after = os.getloadavg()
    return {
        "target": "campaign",
        "campaign": campaign.name,
        "flights": min(limit, campaign.size),
        "runs": runs,
        "speed_up": runs[-1]["flights_per_min"] / runs[0]["flights_per_min"],
        "load_before": load_before,
        "load_after": load_after,
        "cores": os.cpu_count(),
    }

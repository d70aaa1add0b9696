"""One flight of a campaign on a worker: plain data in, one flat row out.

`run_flight(task)` is what Dask runs. `task` is `FlightTask.as_dict()`: the mission file's text and
path, the controller's name, the seed, the draw and the perturbation values. The worker builds the
mission, the plant and the controller from its own installation and on-disk cache (compiled plant,
offline sets), flies, and returns the flight summary flattened with dots
(`bridge.campaign.results.flatten`) plus `campaign`, `index`, `draw`, the `perturbation.NAME` values
and the engine's bookkeeping `task.*` (worker, start and end time, task time). It never raises: a
flight that cannot be built or crashes is a row with outcome `crashed` and the error as its detail.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import time
import traceback
from pathlib import Path

from bridge.campaign.results import flatten

LOG = logging.getLogger(__name__)

CRASHED = "crashed"  # the flight raised (the row's outcome_detail says what)
WORKER_LOST = "worker_lost"  # the worker running it died on every retry (set by the driver)


def fly_perturbed(mission, controller: str, seed: int, perturbation: dict, wall_limit_s: float | None = None, **kw):
    """Fly `mission` with `perturbation` (flight-level names -> values) applied; the summary gains
    `perturbation` (those values). The one path of campaign flights and `tiltrotor fly --set`."""
    from bridge.campaign.perturb import apply
    from bridge.flight import fly

    perturbed, plant = apply(mission, perturbation)
    result = fly(perturbed, controller, seed, wall_limit_s=wall_limit_s, plant=plant, **kw)
    result.summary["perturbation"] = {name: float(value) for name, value in perturbation.items()}
    return result


QUIET_LOGGERS = ("plant", "controllers", "missions", "bridge")  # their warnings: the row's outcome says it


@contextlib.contextmanager
def _quiet_flight_logs(level: int = logging.ERROR):
    """While a worker flies: the packages' warnings (controller fall-backs, ...) are not printed."""
    loggers = [logging.getLogger(name) for name in QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(max(level, lg.level))
    try:
        yield
    finally:
        for lg, previous in zip(loggers, levels, strict=True):
            lg.setLevel(previous)


def run_flight(task: dict) -> dict:
    """The row of one campaign flight (see module docstring)."""
    with _quiet_flight_logs():
        return _run_flight(task)


def _run_flight(task: dict) -> dict:
    started_wall, t0 = time.time(), time.perf_counter()
    spec = task["mission"]
    summary: dict = {
        "mission": spec["name"],
        "mission_file": spec["path"],
        "controller": task["controller"],
        "seed": task["seed"],
    }
    try:
        from bridge.campaign.worker import worker_builds
        from missions.loader import mission_from_data
        from missions.yamlio import parse_yaml

        path = Path(spec["path"])
        mission = mission_from_data(parse_yaml(spec["text"], path), path)
        result = fly_perturbed(
            mission,
            task["controller"],
            task["seed"],
            task["perturbation"],
            task["wall_limit_s"],
            builds=worker_builds(),
        )
        summary = result.summary
    except Exception as exc:  # noqa: BLE001 - a crashed flight is a row, never a lost campaign
        LOG.error("flight %s crashed: %s", task["index"], traceback.format_exc(limit=4))
        summary.update(
            outcome=CRASHED,
            outcome_detail=f"{type(exc).__name__}: {exc}",
            perturbation=dict(task["perturbation"]),
        )
    row = {"campaign": task["campaign"], "index": task["index"], "draw": task["draw"], **flatten(summary)}
    row.update(
        {
            "task.worker": f"{socket.gethostname()}:{os.getpid()}",
            "task.start": started_wall,
            "task.end": time.time(),
            "task.time_s": time.perf_counter() - t0,
        }
    )
    return row


def lost_row(task: dict, detail: str) -> dict:
    """The row of a flight whose worker died on every attempt."""
    spec = task["mission"]
    summary = {
        "mission": spec["name"],
        "mission_file": spec["path"],
        "controller": task["controller"],
        "seed": task["seed"],
        "outcome": WORKER_LOST,
        "outcome_detail": detail,
        "perturbation": dict(task["perturbation"]),
    }
    return {"campaign": task["campaign"], "index": task["index"], "draw": task["draw"], **flatten(summary)}

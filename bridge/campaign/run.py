"""Running a campaign on Dask distributed: an embedded LocalCluster, or a scheduler elsewhere.

`run_campaign(campaign, options)`:
- engine: without `scheduler`, an embedded `distributed.LocalCluster` of `workers` processes (default:
  the cores), one thread each, every BLAS library held to one thread through the nanny's pre-spawn
  environment (`ONE_THREAD_ENV`; the flight itself also runs under `threadpool_limits(1)`); with
  `scheduler` (tcp://HOST:PORT), the same tasks go to that scheduler and the workers started
  elsewhere with `dask worker` (docs/campaigns.md shows two hosts and Slurm).
- tasks: one `bridge.campaign.task.run_flight` per flight, its argument plain data; a worker that
  dies mid-flight has its flight rescheduled on another worker by the scheduler (up to
  `distributed.scheduler.allowed-failures` times, then the row says `worker_lost`).
- results: each finished flight's row is appended to `DIR/flights.jsonl` at once (`RowLog`);
  `DIR/results.parquet` and `DIR/report/` are written from all rows at the end, also after Ctrl-C
  (SIGINT) or SIGTERM, which cancel the flights in progress and stop the engine cleanly. `resume`
  runs only the flights missing from the row log; `DIR/campaign.json` pins the campaign's
  fingerprint so that a resume never mixes two campaigns.
- progress: flights done, failures (outcome not completed), flights per minute and the time left.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import signal
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from bridge.campaign.results import RowLog, ok, write_parquet
from bridge.campaign.spec import Campaign
from bridge.campaign.task import WORKER_LOST, lost_row, run_flight
from bridge.errors import UserError

LOG = logging.getLogger(__name__)

ONE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "BLIS_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "MALLOC_TRIM_THRESHOLD_": "65536",
}
ROWS_FILE = "flights.jsonl"
MANIFEST_FILE = "campaign.json"
RESULTS_FILE = "results.parquet"
REPORT_DIR = "report"
EXIT_INTERRUPTED = 130


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """How to run: output directory, engine (workers or scheduler address), resume, limit, progress."""

    out: Path
    workers: int | None = None
    scheduler: str | None = None
    resume: bool = False
    limit: int | None = None
    progress: bool = True
    report: bool = True


@dataclasses.dataclass(frozen=True)
class RunSummary:
    """What a run did: flights in the campaign (after --limit), done before, flown now, failed, wall time."""

    total: int
    done_before: int
    flown: int
    failed: int
    interrupted: bool
    wall_s: float
    engine_start_s: float
    rows: tuple[dict, ...]

    @property
    def exit_code(self) -> int:
        return EXIT_INTERRUPTED if self.interrupted else 0


class Progress:
    """A one-line progress bar on `stream`: flights done, failures, rate and time left."""

    def __init__(self, total: int, done: int, stream: TextIO | None):
        self.total, self.done, self.failed = total, done, 0
        self.flown, self.start = 0, time.perf_counter()
        self.stream = stream
        self._last_percent = -1

    def update(self, row: dict) -> None:
        self.done += 1
        self.flown += 1
        self.failed += 0 if ok(row) else 1
        self.show()

    def line(self) -> str:
        elapsed = time.perf_counter() - self.start
        rate = self.flown / elapsed * 60.0 if elapsed > 0 and self.flown else 0.0
        left = self.total - self.done
        eta = _duration(left / rate * 60.0) if rate > 0 else "?"
        width = 25
        filled = int(width * self.done / self.total) if self.total else width
        return (
            f"[{'#' * filled:<{width}}] {self.done}/{self.total} flights, {self.failed} failed, "
            f"{rate:.1f} flights/min, {eta} left"
        )

    def show(self) -> None:
        if self.stream is None:
            return
        if self.stream.isatty():
            self.stream.write("\r" + self.line())
            self.stream.flush()
            return
        percent = 100 * self.done // max(1, self.total)
        if percent // 10 != self._last_percent // 10 or self.done == self.total:
            self._last_percent = percent
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.stream.isatty():
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}"


@contextlib.contextmanager
def engine(workers: int | None, scheduler: str | None) -> Iterator[object]:
    """A `distributed.Client`: of an embedded LocalCluster, or connected to `scheduler`."""
    import dask
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise UserError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler ({exc})") from None
    else:
        n = workers or os.cpu_count() or 1
        environ = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **ONE_THREAD_ENV}
        with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
            cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        client = Client(cluster)
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close(timeout=10)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close(timeout=20)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (a batch system cancelling the job) stops the run like Ctrl-C."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def prepare_output(campaign: Campaign, options: RunOptions) -> RowLog:
    """The output directory with its manifest and row log; refuses to mix two campaigns."""
    out = options.out
    out.mkdir(parents=True, exist_ok=True)
    log = RowLog(out / ROWS_FILE)
    manifest_path = out / MANIFEST_FILE
    fingerprint = campaign.fingerprint()
    if manifest_path.exists():
        try:
            manifest = json.loads(manifest_path.read_text())
        except json.JSONDecodeError:
            raise UserError(f"{manifest_path}: not a campaign manifest (damaged JSON)") from None
        if manifest.get("fingerprint") != fingerprint:
            raise UserError(
                f"--out {out}: holds the results of another campaign ({manifest.get('campaign')!r}, or its "
                "files changed since); choose another --out"
            )
        if not options.resume and log.path.exists() and log.load():
            raise UserError(
                f"--out {out}: already holds results of this campaign; add --resume to fly the missing ones"
            )
    manifest = {
        "campaign": campaign.name,
        "source": str(campaign.source),
        "fingerprint": fingerprint,
        "flights": campaign.size,
    }
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    (out / "campaign.yaml").write_text(campaign.text, encoding="utf-8")
    return log


def run_campaign(campaign: Campaign, options: RunOptions, stream: TextIO | None = None) -> RunSummary:
    """Fly the campaign's flights that are missing (see module docstring)."""
    stream = sys.stderr if stream is None else stream
    log = prepare_output(campaign, options)
    tasks = campaign.flights()
    if options.limit is not None:
        tasks = tasks[: options.limit]
    wanted = {t.index for t in tasks}
    rows = {i: r for i, r in log.load().items() if i in wanted} if options.resume else {}
    pending = [t for t in tasks if t.index not in rows]
    progress = Progress(len(tasks), len(rows), stream if options.progress else None)
    interrupted = False
    start = time.perf_counter()
    engine_start = 0.0
    if pending:
        try:
            with _sigterm_as_interrupt(), engine(options.workers, options.scheduler) as client:
                engine_start = time.perf_counter() - start
                if options.scheduler and not client.scheduler_info().get("workers"):
                    stream.write(
                        f"waiting for workers to connect to {options.scheduler} (dask worker {options.scheduler})\n"
                    )
                _fly_all(client, pending, rows, log, progress)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            progress.close()
    wall = time.perf_counter() - start
    done_rows = [rows[i] for i in sorted(rows)]
    if done_rows:
        write_parquet(done_rows, options.out / RESULTS_FILE)
        if options.report:
            from bridge.campaign.report import write_report

            write_report(done_rows, campaign, options.out / REPORT_DIR)
    return RunSummary(
        len(tasks),
        len(tasks) - len(pending),
        progress.flown,
        progress.failed,
        interrupted,
        wall,
        engine_start,
        tuple(done_rows),
    )


def _fly_all(client, pending, rows: dict, log: RowLog, progress: Progress) -> None:
    """Submit every pending flight and record each row as it finishes (cancelled on interrupt)."""
    from distributed import as_completed

    from bridge.campaign.worker import PlantBuildsPlugin

    client.register_plugin(PlantBuildsPlugin())
    run = uuid.uuid4().hex[:8]
    futures = {
        client.submit(run_flight, task.as_dict(), key=f"flight-{task.index}-{run}", pure=False): task
        for task in pending
    }
    try:
        for future in as_completed(futures):
            task = futures[future]
            if future.status == "finished":
                row = future.result()
            else:  # the worker died on every attempt (distributed.scheduler.allowed-failures)
                exc = future.exception()
                row = lost_row(task.as_dict(), f"{type(exc).__name__}: {exc}")
                LOG.warning("flight %d: %s", task.index, row["outcome_detail"])
            log.append(row)
            rows[task.index] = row
            progress.update(row)
    except BaseException:
        client.cancel(list(futures))
        raise


def outcome_counts(rows) -> dict[str, int]:
    """How many rows have each outcome."""
    counts: dict[str, int] = {}
    for row in rows:
        counts[row.get("outcome", "?")] = counts.get(row.get("outcome", "?"), 0) + 1
    return counts


__all__ = ["RunOptions", "RunSummary", "run_campaign", "engine", "WORKER_LOST", "outcome_counts"]

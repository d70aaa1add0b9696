"""Campaigns on real Dask processes: an external `dask scheduler` with two `dask worker`s on loopback,
a worker killed mid-flight, and a campaign stopped by Ctrl-C and killed outright, then resumed."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest
from support.campaign_files import write_campaign

from bridge.campaign.results import flatten, is_timing
from bridge.campaign.run import ONE_THREAD_ENV

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
TILTROTOR = str(BIN / "tiltrotor")
DASK = str(BIN / "dask")


def _env() -> dict:
    return {**os.environ, **ONE_THREAD_ENV}


def _differences(a: list[dict], b: list[dict]) -> list[tuple]:
    assert [r["index"] for r in a] == [r["index"] for r in b]
    return [
        (r["index"], k, r.get(k), s.get(k))
        for r, s in zip(a, b, strict=True)
        for k in set(r) | set(s)
        if not is_timing(k) and r.get(k) != s.get(k)
    ]


@pytest.fixture(scope="module")
def embedded(tmp_path_factory):
    """The acceptance campaign flown once on the embedded cluster: (campaign file, its rows)."""
    directory = tmp_path_factory.mktemp("embedded")
    spec = write_campaign(directory)
    out = directory / "out"
    subprocess.run(
        [TILTROTOR, "campaign", str(spec), "--out", str(out), "--workers", "2", "--quiet"], check=True, env=_env()
    )
    return spec, pq.read_table(out / "results.parquet").to_pylist()


@pytest.fixture
def dask_cluster(tmp_path):
    """`dask scheduler` on 127.0.0.1 (a free port) and two single-threaded `dask worker`s without nannies."""
    scheduler_file = tmp_path / "scheduler.json"
    procs = [
        subprocess.Popen(
            [
                DASK,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(scheduler_file),
            ],
            env=_env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = time.time() + 60
        while not scheduler_file.exists() and time.time() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        for k in range(2):
            procs.append(
                subprocess.Popen(
                    [DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", f"w{k}"],
                    env=_env(),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address, procs
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_external_scheduler_gives_the_embedded_metrics_and_rows_re_fly_alone(embedded, dask_cluster, tmp_path):
    spec, rows = embedded
    address, _ = dask_cluster
    out = tmp_path / "external"
    subprocess.run(
        [TILTROTOR, "campaign", str(spec), "--out", str(out), "--scheduler", address, "--quiet"], check=True, env=_env()
    )
    external = pq.read_table(out / "results.parquet").to_pylist()
    assert _differences(rows, external) == []
    assert {r["task.worker"] for r in external} != {r["task.worker"] for r in rows}  # other processes flew them
    # re-fly single rows with the commands of the report
    report = (out / "report" / "report.md").read_text()
    commands = [line.split("`")[1] for line in report.splitlines() if "`tiltrotor fly" in line]
    by_command = {}
    for line in report.splitlines():
        if "`tiltrotor fly" in line:
            by_command[int(line.split("|")[1])] = line.split("`")[1]
    assert len(commands) == 10
    for index in (sorted(by_command)[0], sorted(by_command)[-1]):
        argv = shlex.split(by_command[index])
        summary_path = tmp_path / f"refly-{index}.json"
        subprocess.run(
            [TILTROTOR, *argv[1:], "--quiet", "--summary", str(summary_path)], env=_env(), stdout=subprocess.DEVNULL
        )
        alone = flatten(json.loads(summary_path.read_text()))
        row = next(r for r in external if r["index"] == index)
        assert {k: v for k, v in alone.items() if not is_timing(k) and row.get(k) != v} == {}


def test_a_worker_killed_mid_flight_has_its_flight_flown_elsewhere(embedded, dask_cluster, tmp_path):
    spec, rows = embedded
    address, procs = dask_cluster
    from distributed import Client

    out = tmp_path / "killed"
    campaign = subprocess.Popen(
        [TILTROTOR, "campaign", str(spec), "--out", str(out), "--scheduler", address, "--quiet", "--limit", "8"],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    killed = None
    with Client(address, timeout="30s") as client:
        deadline = time.time() + 300
        while killed is None and time.time() < deadline and campaign.poll() is None:
            done = len((out / "flights.jsonl").read_text().splitlines()) if (out / "flights.jsonl").exists() else 0
            busy = {w: keys for w, keys in client.processing().items() if keys}
            if done >= 1 and busy:  # a flight is in progress on this worker: kill it (no nanny restarts it)
                worker = next(iter(busy))
                pid = client.run(os.getpid, workers=[worker])[worker]
                os.kill(pid, signal.SIGKILL)
                killed = (pid, [int(str(key).split("-")[1]) for key in busy[worker]])  # keys flight-INDEX-RUN
            time.sleep(0.1)
    stdout, stderr = campaign.communicate(timeout=600)
    assert killed is not None and campaign.returncode == 0, stderr
    result = pq.read_table(out / "results.parquet").to_pylist()
    assert len(result) == 8 and all(r["outcome"] == "completed" for r in result)
    pid, lost = killed
    for index in lost:  # the flight in progress on the killed worker was flown again by the other one
        assert not result[index]["task.worker"].endswith(f":{pid}")
    assert _differences(rows[:8], result) == []


def _rows_done(out: Path) -> int:
    path = out / "flights.jsonl"
    return len(path.read_text().splitlines()) if path.exists() else 0


def _start(spec: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [TILTROTOR, "campaign", str(spec), "--out", str(out), "--workers", "2", "--quiet", *extra],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, like a campaign started from a terminal
    )


def _wait_rows(process: subprocess.Popen, out: Path, n: int, timeout: float = 600) -> None:
    deadline = time.time() + timeout
    while _rows_done(out) < n:
        assert process.poll() is None and time.time() < deadline, process.communicate()
        time.sleep(0.2)


def test_ctrl_c_and_kill_then_resume_give_the_uninterrupted_parquet(embedded, tmp_path):
    spec, rows = embedded
    out = tmp_path / "stopped"
    # Ctrl-C: the campaign stops cleanly (exit 130, partial results written, no worker left behind)
    process = _start(spec, out)
    _wait_rows(process, out, 3)
    children = psutil.Process(process.pid).children(recursive=True)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130 and "--resume" in stderr
    assert pq.read_table(out / "results.parquet").num_rows == _rows_done(out) >= 3
    time.sleep(2)
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
    # killed outright (SIGKILL to its whole process group, e.g. a batch system or the OOM killer)
    process = _start(spec, out, "--resume")
    _wait_rows(process, out, _rows_done(out) + 3)
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate(timeout=60)
    assert 6 <= _rows_done(out) < 32
    # resume: only the missing flights are flown, and the Parquet is the uninterrupted one
    before = _rows_done(out)
    process = _start(spec, out, "--resume")
    stdout, stderr = process.communicate(timeout=900)
    assert process.returncode == 0, stderr
    assert f"({32 - before} flown now, {before} before)" in stdout
    resumed = pq.read_table(out / "results.parquet")
    assert _differences(rows, resumed.to_pylist()) == []

"""Concurrent processes filling an EMPTY cache (campaign workers starting cold) do not corrupt it:
every entry is built once (a lock per entry) and appears whole (atomic renames of unique temporary files)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

RACER = Path(__file__).parent / "support" / "cache_race.py"


def _race(tmp_path: Path, *extra: str, timeout: float = 120.0) -> tuple[list[dict], list[str], Path]:
    cache, go, counter = tmp_path / "cache", tmp_path / "go", tmp_path / "computed.txt"
    procs = [
        subprocess.Popen(
            [sys.executable, str(RACER), str(cache), str(go), str(counter), *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    time.sleep(1.5)  # both processes imported and waiting
    go.touch()
    outputs = [p.communicate(timeout=timeout) for p in procs]
    for p, (_, err) in zip(procs, outputs, strict=True):
        assert p.returncode == 0, err
    results = [json.loads(out.strip().splitlines()[-1]) for out, _ in outputs]
    logs = [line for _, err in outputs for line in err.splitlines()]
    return results, logs, cache


def _compiled(logs: list[str]) -> list[str]:
    return sorted(line.split("compiling ", 1)[1].split(" ")[0] for line in logs if "plant.codegen: compiling" in line)


def test_two_processes_fill_an_empty_cache_once_and_whole(tmp_path):
    results, logs, cache = _race(tmp_path)
    assert results[0] == results[1]
    assert _compiled(logs) == [f"race_{k}" for k in range(6)]  # each library compiled by one process only
    assert (tmp_path / "computed.txt").read_text() == "computed\n"  # the offline entry computed once
    assert len(list(cache.glob("race_*.so"))) == 6 and len(list((cache / "offline").glob("race-*.npz"))) == 1
    assert not list(cache.rglob("*.part")) and not list(cache.rglob("*.tmp"))


@pytest.mark.slow
def test_two_simulators_start_on_an_empty_cache(tmp_path):
    """The whole plant (five libraries, ~25 s of compiling) built by two processes at once."""
    results, logs, cache = _race(tmp_path, "--simulator", timeout=600.0)
    assert results[0]["state"] == results[1]["state"]
    compiled = _compiled(logs)
    assert len(compiled) == len(set(compiled)) and any(name.startswith("tiltrotor_carried") for name in compiled)
    assert not list(cache.rglob("*.part"))

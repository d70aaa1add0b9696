"""`tiltrotor sitl --record`: a SITL flight (two processes, lockstep) recorded over Zenoh by a
`tiltrotor record` process, read back with the mcap library, reported like a `fly`."""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("bridge.sitl.autopilot")

from support.ports import instance_offset, sitl_arguments  # noqa: E402

from bridge.telemetry.mcap_io import read_messages, recover_messages, summary  # noqa: E402
from bridge.telemetry.topics import CONTROL_PERIOD_S, TOPICS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
INSTANCE = 38 + instance_offset()  # ports + 38: away from the other SITL tests' instances


@pytest.mark.slow
def test_sitl_record_has_every_topic_at_its_rate(tmp_path):
    out = tmp_path / "sitl.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "sitl",
            "--mission",
            "ch3_square",
            "--controller",
            "lti-mpc",
            "--autostart",
            "--lockstep",
            "--instance",
            str(INSTANCE),
            *sitl_arguments(INSTANCE),
            "--record",
            str(out),
        ],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 240
        flown = 0.0
        while time.monotonic() < deadline and flown < 4.0:  # at least 4 s of simulated flight recorded
            time.sleep(2.0)
            assert proc.poll() is None, proc.stdout.read()
            if out.exists():
                states = [r for r in recover_messages(out) if r.key.endswith("/state/uav")]
                flown = json.loads(states[-1].data)["t"] - json.loads(states[0].data)["t"] if len(states) > 1 else 0.0
        assert flown >= 4.0, "the SITL flight was not recorded"
    finally:
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=60)[0]
    assert proc.returncode == 0, output
    info = summary(out)
    assert info is not None  # the recorder was stopped cleanly: summary section present
    vehicle = f"sitl{INSTANCE}"
    channels = {c.topic: info.schemas[c.schema_id].name for c in info.channels.values()}
    assert channels == {t.key_for(vehicle, "lti-mpc"): t.schema for t in TOPICS}
    by_key = collections.defaultdict(list)
    for r in read_messages(out):
        by_key[r.key].append(r)
    last = {}
    for key, records in by_key.items():
        times = [r.log_time for r in records]
        assert times == sorted(times), key  # monotonic per channel
        last[key] = json.loads(records[-1].data)
    states = by_key[f"tiltrotor/{vehicle}/state/uav"]
    span = json.loads(states[-1].data)["t"] - json.loads(states[0].data)["t"]
    for t in TOPICS:
        key = t.key_for(vehicle, "lti-mpc")
        n = len(by_key.get(key, []))
        if t.period_s is None or t.name in ("tube", "goal"):
            continue
        expected = span / t.period_s + 1
        assert abs(n - expected) <= max(2, 0.02 * expected), (key, n, expected)
    ts = [json.loads(r.data)["t"] for r in states]
    assert all(
        b - a == pytest.approx(CONTROL_PERIOD_S, abs=1e-6) for a, b in zip(ts, ts[1:], strict=False)
    )  # lockstep: no gap

    report = tmp_path / "report"
    assert (
        subprocess.run(
            [sys.executable, "-m", "bridge.cli", "report", str(out), "--out", str(report)],
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
            capture_output=True,
            timeout=300,
        ).returncode
        == 0
    )
    assert (report / "metrics.md").read_text().count("MSE") == 1

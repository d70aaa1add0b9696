"""Combination matrix (issue 12), row `fly --record --zenoh`: every registered controller, through the
real command line, on a mission with obstacles.

For each controller of `controllers.registry.controller_names()`:

    tiltrotor fly MISSION --controller NAME --record out.mcap --zenoh --zenoh-connect tcp/127.0.0.1:P
                  --zenoh-wait 30 --summary summary.json --vehicle-name V --quiet

runs as a subprocess while this process holds a real Zenoh session (eclipse-zenoh, loopback, no
multicast; the flight's session connects to it) subscribed to `tiltrotor/V/**`.

What is checked, and what is not: the flight RAN TO ITS END and its RECORDING IS COMPLETE, whatever
its outcome. A controller that ignores obstacles flies into the sphere in front of it; it may end
`completed` with no-fly violations, or in an outcome such as `collision` once the flight loop ends
flights at an obstacle (issue 12, fault 5), exactly as a ground impact ends one. So the outcome is
not judged here; what is:
- the process exits 0 (outcome ok) or 1 (the flight ended in a failed outcome), never with a
  traceback or a user error, and writes its summary (no telemetry error);
- a `completed` flight lasted the mission's duration; any flight's summary equals the in-process
  `fly` of the same mission, controller and seed without telemetry (telemetry changes nothing);
- the MCAP file is closed (magic at both ends, summary section); its channels are exactly the
  topic table's for this vehicle and controller, each with the table's JSON schema (name, encoding
  "jsonschema", the schema file's text) and message encoding "json"; EVERY message validates
  against its channel's schema; state/uav has one message per control step flown, and the status
  topic ends with "flight ended: <outcome>";
- the Zenoh subscriber received every key that has messages in the recording.

The default suite flies a short mission (3 s of ch4_obstacles with its first sphere 1 m ahead of B,
which the reference goes through); the thesis's whole ch4_obstacles flights (40 s) are `slow`.
"""

from __future__ import annotations

import collections
import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from support.sitl_process import ROOT, child_env
from support.telemetry_checks import flight_metrics, validate_recording

from bridge.flight import fly
from bridge.telemetry.mcap_io import read_messages
from bridge.telemetry.topics import CONTROL_PERIOD_S, TOPICS, schema_json
from bridge.telemetry.zenoh_pub import open_session, subscribe
from controllers.registry import controller_names
from missions import load_mission, resolve_mission

SHORT_S = (
    3.0  # [s] of the default suite's flights (250 steps; a controller that ignores the sphere enters it at 2.04 s)
)


def _short_mission(directory: Path) -> Path:
    """ch4_obstacles with its first sphere 1 m ahead of B and a reference that goes through it at once."""
    data = yaml.safe_load(resolve_mission("ch4_obstacles").read_text())
    data["obstacles"][0]["centre"] = [1.0, 0.05, 1.5]
    data["reference"]["segments"] = [
        {"kind": "hold", "duration": 0.2},
        {"kind": "line", "to": [2.0, 0.0, 1.5], "duration": 4.0},
    ]
    data["duration"] = SHORT_S
    path = directory / "obstacle_ahead.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Subscriber:
    """A Zenoh session listening on its own loopback port, counting the samples of one vehicle."""

    def __init__(self, vehicle: str):
        self.port = _free_port()
        self.session = open_session(listen=[f"tcp/127.0.0.1:{self.port}"], connect=[])
        self.counts: collections.Counter = collections.Counter()
        self._lock = threading.Lock()
        self._subscriber = subscribe(self.session, f"tiltrotor/{vehicle}/**", self._on_sample)

    def _on_sample(self, key: str, payload: bytes, stamp) -> None:
        json.loads(payload)  # every sample is one JSON message
        with self._lock:
            self.counts[key] += 1

    def close(self) -> None:
        self._subscriber.undeclare()
        self.session.close()


def fly_recorded(mission: Path, controller: str, out: Path, timeout: float):
    """(summary, recording, vehicle name, samples per key on Zenoh) of `tiltrotor fly --record --zenoh`
    (module docstring)."""
    vehicle = f"matrix{_free_port()}"
    recording, summary = out / f"{controller}.mcap", out / f"{controller}.json"
    subscriber = Subscriber(vehicle)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "bridge.cli", "fly", str(mission), "--controller", controller, "--quiet"]
            + ["--record", str(recording), "--summary", str(summary), "--vehicle-name", vehicle]
            + ["--zenoh", "--zenoh-connect", f"tcp/127.0.0.1:{subscriber.port}", "--zenoh-wait", "30"],
            cwd=ROOT,
            env=child_env(),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    finally:
        subscriber.close()
    result = json.loads(summary.read_text()) if summary.exists() else None
    assert result is not None, f"no summary (exit {done.returncode}): {done.stderr[-3000:]}"
    ok = result["outcome"] == "completed"
    assert done.returncode == (0 if ok else 1), done.stderr[-3000:]
    assert "Traceback" not in done.stderr and "no Zenoh subscriber" not in done.stderr, done.stderr[-3000:]
    return result, recording, vehicle, subscriber.counts


def check_recording(recording: Path, summary: dict, vehicle_controller: tuple[str, str]) -> collections.Counter:
    """Every channel against the table's schema, every message against it (module docstring)."""
    with open(recording, "rb") as f:
        info = make_reader(f).get_summary()
    assert info is not None, "the recording has no summary section (not closed)"
    vehicle, controller = vehicle_controller
    expected = {t.key_for(vehicle, controller): t for t in TOPICS}
    channels = {c.topic: c for c in info.channels.values()}
    assert set(channels) == set(expected)
    for key, channel in channels.items():
        schema = info.schemas[channel.schema_id]
        assert channel.message_encoding == "json", key
        assert schema.name == expected[key].schema and schema.encoding == "jsonschema", key
        assert json.loads(schema.data) == schema_json(schema.name), key
    counts = validate_recording(recording)
    steps = round(summary["duration_s"] / CONTROL_PERIOD_S)
    state_key = next(k for k, t in expected.items() if t.name == "state_uav")
    assert counts[state_key] in (steps, steps + 1), (counts[state_key], steps)  # + the step at the crash
    status_key = next(k for k, t in expected.items() if t.name == "status")
    last = [r.json()["message"] for r in read_messages(recording, keys=[status_key])][-1]
    assert last.startswith(f"flight ended: {summary['outcome']}"), last
    return counts


def _check_flight(mission_path: Path, controller: str, tmp_path: Path, timeout: float) -> None:
    summary, recording, vehicle, heard = fly_recorded(mission_path, controller, tmp_path, timeout)
    mission = load_mission(mission_path)
    assert summary["controller"] == controller and summary["telemetry_errors"] == 0
    if summary["outcome"] == "completed":
        assert summary["duration_s"] == pytest.approx(mission.duration)
    counts = check_recording(recording, summary, (vehicle, controller))
    assert set(heard) == set(counts), set(counts) ^ set(heard)  # Zenoh carried every topic recorded
    plain = fly(mission, controller)  # in-process, no telemetry: the same flight
    assert flight_metrics(plain.summary) == flight_metrics(summary)
    print(
        f"{controller}: {summary['outcome']} after {summary['duration_s']:.2f} s, "
        f"{sum(counts.values())} messages on {len(counts)} keys recorded, {sum(heard.values())} heard on Zenoh, "
        f"no-fly violations {summary['no_fly_violations']}"
    )


@pytest.fixture(scope="module")
def short_mission(tmp_path_factory) -> Path:
    return _short_mission(tmp_path_factory.mktemp("matrix"))


@pytest.mark.parametrize("controller", controller_names())
def test_fly_record_zenoh_of_every_controller_runs_to_its_end_with_a_complete_recording(
    controller, short_mission, tmp_path
):
    _check_flight(short_mission, controller, tmp_path, timeout=900)


@pytest.mark.slow
@pytest.mark.parametrize("controller", controller_names())
def test_fly_record_zenoh_of_the_whole_ch4_obstacles_flight(controller, tmp_path):
    _check_flight(resolve_mission("ch4_obstacles"), controller, tmp_path, timeout=3600)

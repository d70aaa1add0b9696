"""Telemetry over real Zenoh peers (loopback TCP, no multicast) and a real `tiltrotor record` process.

Every test uses its own port and its own vehicle name (the key prefix), so tests never hear each other
(nor another process on the machine's default rendezvous port).
"""

from __future__ import annotations

import collections
import dataclasses
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from bridge.flight import fly
from bridge.telemetry.fly_telemetry import FlightTelemetry
from bridge.telemetry.mcap_io import McapSink, read_messages, recover_messages, summary
from bridge.telemetry.publisher import TeeSink, TelemetryPublisher
from bridge.telemetry.replay import ZenohOutput, replay
from bridge.telemetry.zenoh_pub import ZenohSink, open_session, subscribe
from missions import load_mission, resolve_mission

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _unique(name: str) -> str:
    return f"{name}{os.getpid()}x{_free_port()}"


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "bridge.cli", *args]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}


class Recorder:
    """`tiltrotor record` in its own process, listening on a port of its own."""

    def __init__(self, out: Path, vehicle: str, port: int):
        self.port = port
        self.proc = subprocess.Popen(
            _cli("record", str(out), "--keys", f"tiltrotor/{vehicle}/**", "--zenoh-listen", f"tcp/127.0.0.1:{port}"),
            cwd=ROOT,
            env=_env(),
            stderr=subprocess.PIPE,
            text=True,
        )
        line = self.proc.stderr.readline()  # "recording ... (Ctrl-C to stop)" once subscribed
        assert line.startswith("recording"), line

    def stop(self, sig=signal.SIGINT) -> int:
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=30)
        finally:
            self.proc.stderr.close()


def _wait_matched(publishers, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not all(p.matching_status.matching for p in publishers):
        assert time.monotonic() < deadline, "no Zenoh subscriber matched"
        time.sleep(0.02)


def _short_flight(seconds: float):
    mission = load_mission(resolve_mission("ch3_square"))
    return dataclasses.replace(mission, duration=seconds)


def _fly_published(vehicle: str, port: int, tmp_path: Path, seconds: float = 3.0):
    """Fly `seconds` of ch3_square publishing on Zenoh (connected to port) AND writing a local MCAP."""
    session = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    zsink = ZenohSink(session, owns_session=True)
    local = tmp_path / "local.mcap"
    publisher = TelemetryPublisher(vehicle, TeeSink([zsink, McapSink(local)]), controller="lti-mpc")
    _wait_matched(zsink._publishers)
    fly(_short_flight(seconds), "lti-mpc", observer=FlightTelemetry(publisher))
    return local


def test_zenoh_publish_record_round_trip_equals_the_local_recording(tmp_path):
    vehicle, port = _unique("rt"), _free_port()
    out = tmp_path / "zenoh.mcap"
    recorder = Recorder(out, vehicle, port)
    try:
        local = _fly_published(vehicle, port, tmp_path)
        time.sleep(1.0)  # let the last samples arrive
    finally:
        assert recorder.stop(signal.SIGINT) == 0
    info = summary(out)
    assert info is not None and info.statistics.message_count > 0  # SIGINT: complete file with its summary
    sent = collections.defaultdict(list)
    for r in read_messages(local):
        sent[r.key].append((r.data, r.publish_time))
    got = collections.defaultdict(list)
    for r in read_messages(out):
        got[r.key].append((r.data, r.publish_time))
        assert r.log_time >= r.publish_time - 5 * 10**9  # arrival (wall clock) near the publisher's stamp
    assert set(got) == {k for k, v in sent.items() if v}
    for key in sent:
        assert got.get(key, []) == sent[key], key  # every message, in order, payload and stamp intact
    schemas = {c.topic: info.schemas[c.schema_id].name for c in info.channels.values()}
    from bridge.telemetry.topics import TOPICS

    assert schemas == {t.key_for(vehicle, "lti-mpc"): t.schema for t in TOPICS}  # every topic, even without messages
    assert schemas[f"tiltrotor/{vehicle}/state/uav"] == "tiltrotor.UavState"
    assert schemas[f"tiltrotor/{vehicle}/scene/world"] == "foxglove.SceneUpdate"


def test_record_with_a_bad_key_expression_is_a_user_error(tmp_path):
    done = subprocess.run(
        _cli(
            "record",
            str(tmp_path / "x.mcap"),
            "--keys",
            "tiltrotor//x",
            "--zenoh-listen",
            f"tcp/127.0.0.1:{_free_port()}",
        ),
        cwd=ROOT,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and done.stderr.strip().startswith("tiltrotor: error: --keys"), done.stderr


def test_sigterm_also_closes_the_file_cleanly(tmp_path):
    vehicle, port = _unique("term"), _free_port()
    out = tmp_path / "term.mcap"
    recorder = Recorder(out, vehicle, port)
    _fly_published(vehicle, port, tmp_path, seconds=0.5)
    time.sleep(0.5)
    assert recorder.stop(signal.SIGTERM) == 0
    assert summary(out).statistics.message_count > 0


def test_sigkill_leaves_a_file_whose_completed_chunks_are_readable(tmp_path):
    vehicle, port = _unique("kill"), _free_port()
    out = tmp_path / "killed.mcap"
    recorder = Recorder(out, vehicle, port)
    session = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    try:
        zsink = ZenohSink(session)
        publisher = TelemetryPublisher(vehicle, zsink, controller="lti-mpc")
        _wait_matched(zsink._publishers)
        flight = threading.Thread(
            target=fly,
            args=(_short_flight(30.0), "lti-mpc"),
            kwargs={"observer": FlightTelemetry(publisher), "wall_limit_s": 7.0},
        )
        flight.start()
        time.sleep(4.0)  # a few flushes (every second) while the flight goes on
        recorder.proc.kill()
        recorder.proc.wait(timeout=10)
        recorder.proc.stderr.close()
        flight.join(timeout=60)
    finally:
        session.close()
    from mcap.exceptions import McapError

    with pytest.raises(McapError):
        list(read_messages(out))  # no summary, no footer: the indexed reader cannot open it
    got = recover_messages(out)
    assert len(got) > 100
    per_key = collections.defaultdict(list)
    for r in got:
        per_key[r.key].append(r.sequence)
        r.json()  # every recovered message is whole
    assert f"tiltrotor/{vehicle}/state/uav" in per_key
    assert all(seq == list(range(len(seq))) for seq in per_key.values())


def test_replay_to_zenoh_reproduces_order_and_timing_at_speed_1(tmp_path):
    vehicle = _unique("rp")
    recording = tmp_path / "fly.mcap"
    publisher = TelemetryPublisher(vehicle, McapSink(recording), controller="lti-mpc")
    fly(_short_flight(2.0), "lti-mpc", observer=FlightTelemetry(publisher))
    records = list(read_messages(recording))
    port = _free_port()
    listener = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    arrivals = []
    sub = subscribe(
        listener,
        f"tiltrotor/{vehicle}/**",
        lambda key, data, stamp: arrivals.append((time.perf_counter_ns(), key, data, stamp)),
    )
    sender = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    try:
        output = ZenohOutput(sender)
        assert output.wait_for_subscribers({r.key for r in records}, 20.0)
        _wait_matched([output._publisher(k) for k in {r.key for r in records}])
        assert replay(records, [output], speed=1.0) == len(records)
        time.sleep(0.5)
        output.close()
    finally:
        sub.undeclare()
        sender.close()
        listener.close()
    assert [(k, d, s) for _, k, d, s in arrivals] == [(r.key, r.data, r.publish_time) for r in records]
    recorded_t = np.array([r.log_time for r in records], dtype=float)
    arrived_t = np.array([a[0] for a in arrivals], dtype=float)
    span_rec, span_arr = recorded_t[-1] - recorded_t[0], arrived_t[-1] - arrived_t[0]
    assert span_arr == pytest.approx(span_rec, rel=0.10)
    # inter-arrival times of the 12 ms state stream: within 10 % of the recording (median over the flight)
    key = f"tiltrotor/{vehicle}/state/uav"
    d_rec = np.diff([r.log_time for r in records if r.key == key])
    d_arr = np.diff([a[0] for a in arrivals if a[1] == key])
    assert np.median(np.abs(d_arr - d_rec) / d_rec) < 0.10
    assert np.mean(d_arr) == pytest.approx(np.mean(d_rec), rel=0.10)


def test_replay_command_into_the_record_command(tmp_path):
    vehicle, port = _unique("cli"), _free_port()
    recording = tmp_path / "fly.mcap"
    publisher = TelemetryPublisher(vehicle, McapSink(recording), controller="lti-mpc")
    fly(_short_flight(1.0), "lti-mpc", observer=FlightTelemetry(publisher))
    out = tmp_path / "again.mcap"
    recorder = Recorder(out, vehicle, port)
    try:
        done = subprocess.run(
            _cli("replay", str(recording), "--speed", "4", "--wait", "20", "--zenoh-connect", f"tcp/127.0.0.1:{port}"),
            cwd=ROOT,
            env=_env(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, done.stderr
        time.sleep(1.0)
    finally:
        assert recorder.stop() == 0
    original = [(r.key, r.data) for r in read_messages(recording)]
    again = [(r.key, r.data) for r in sorted(read_messages(out), key=lambda r: (r.log_time, r.sequence))]
    assert collections.Counter(k for k, _ in again) == collections.Counter(k for k, _ in original)


def test_fly_zenoh_command_into_the_record_command(tmp_path):
    vehicle, port = _unique("flycli"), _free_port()
    out = tmp_path / "fly.mcap"
    mission = tmp_path / "m.yaml"
    mission.write_text(resolve_mission("ch3_square").read_text().replace("duration: ", "duration: 1.2 #", 1))
    assert load_mission(mission).duration == pytest.approx(1.2)
    recorder = Recorder(out, vehicle, port)
    try:
        done = subprocess.run(
            _cli(
                "fly",
                str(mission),
                "--controller",
                "lti-mpc",
                "--quiet",
                "--zenoh",
                "--zenoh-wait",
                "20",
                "--vehicle-name",
                vehicle,
                "--zenoh-connect",
                f"tcp/127.0.0.1:{port}",
            ),
            cwd=ROOT,
            env=_env(),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr
        time.sleep(1.0)
    finally:
        assert recorder.stop() == 0
    counts = collections.Counter(r.key for r in read_messages(out))
    assert counts[f"tiltrotor/{vehicle}/state/uav"] == 100  # every control step of 1.2 s
    assert counts[f"tiltrotor/{vehicle}/status"] == 2

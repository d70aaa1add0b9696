"""Issue 12, fault 1: a failing observer, publisher or recorder never ends a flight or a SITL process.

Every failure here is a real one: observers and sinks that raise, a sink whose disk is full
(OSError ENOSPC), a real file-size limit on a `tiltrotor fly --record` / `tiltrotor autopilot
--record` / `tiltrotor record` child (its writes fail with EFBIG mid-flight, as on a disk that
fills), /dev/full, a real Zenoh session closed under the publisher. Each time the flight runs to
its end with the summary it has without telemetry, the failures are counted (`telemetry_errors`,
the exit lines) and the first is logged once with its traceback, and a recording keeps what it
wrote as a closed MCAP file.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import logging
import re
import signal
import subprocess
import sys
import threading
import time

import pytest
from support.autopilot_process import FIRST_INSTANCE
from support.sitl_process import ROOT, child_env
from support.telemetry_checks import file_size_limit, flight_metrics, validate_recording

from bridge.flight import fly
from bridge.telemetry.fly_telemetry import FlightTelemetry
from bridge.telemetry.mcap_io import MCAP_MAGIC, McapSink, read_messages
from bridge.telemetry.publisher import TeeSink, TelemetryPublisher
from bridge.telemetry.topics import CONTROL_PERIOD_S
from missions import load_mission, resolve_mission

SECONDS = 1.2  # [s] of the in-process flights (100 control steps)
STEPS = round(SECONDS / CONTROL_PERIOD_S)
INSTANCE = FIRST_INSTANCE + 17  # the autopilot process of this module (ports + I)


def _mission(seconds: float = SECONDS):
    return dataclasses.replace(load_mission(resolve_mission("ch3_square")), duration=seconds)


@pytest.fixture(scope="module")
def reference():
    """The flight without any observer: what every faulty flight must reproduce."""
    result = fly(_mission(), "lti-mpc")
    assert result.outcome.ok and result.summary["telemetry_errors"] == 0
    return result.summary


def _tracebacks(caplog, logger: str) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.name == logger and r.exc_info]


class Raising:
    """An observer whose every call raises (and a progress / on_step callback that do too)."""

    def __init__(self):
        self.calls = 0

    def _fail(self, *args):
        self.calls += 1
        raise RuntimeError(f"observer call {self.calls} failed")

    flight_started = control_step = flight_ended = progress = on_step = _fail


def test_an_observer_that_raises_at_every_call_never_ends_the_flight(reference, caplog):
    observer = Raising()
    with caplog.at_level(logging.WARNING):
        result = fly(_mission(), "lti-mpc", observer=observer, progress=observer.progress, on_step=observer.on_step)
    assert result.outcome.ok
    assert flight_metrics(result.summary) == flight_metrics(reference)  # the same flight, to the last bit
    calls = 1 + 3 * STEPS + 1  # flight_started, (control_step, on_step, progress) per step, flight_ended
    assert observer.calls == calls and result.summary["telemetry_errors"] == calls
    (logged,) = _tracebacks(caplog, "bridge.flight")  # once, with its traceback
    assert "observer call 1 failed" in logged.getMessage() and logged.exc_info[0] is RuntimeError


class DiskFull:
    """A sink on a disk that fills after `capacity` messages: every later write raises ENOSPC."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.written = 0
        self.refused = 0

    def register(self, topic, key):
        return key

    def write(self, handle, payload, time_ns):
        if self.written >= self.capacity:
            self.refused += 1
            raise OSError(errno.ENOSPC, "No space left on device")
        self.written += 1

    def close(self):
        pass


def test_a_sink_whose_disk_fills_mid_flight_is_counted_and_the_other_sink_keeps_everything(reference, tmp_path, caplog):
    full, path = DiskFull(capacity=300), tmp_path / "kept.mcap"
    publisher = TelemetryPublisher("full", TeeSink([full, McapSink(path)]), controller="lti-mpc")
    with caplog.at_level(logging.WARNING):
        result = fly(_mission(), "lti-mpc", observer=FlightTelemetry(publisher))
    assert result.outcome.ok and flight_metrics(result.summary) == flight_metrics(reference)
    kept = sum(validate_recording(path).values())
    assert full.written == 300 and full.refused == kept - 300  # the disk took 300, refused the rest
    assert result.summary["telemetry_errors"] == full.refused  # one error per message it refused
    (logged,) = _tracebacks(caplog, "bridge.telemetry.publisher")
    assert "No space left on device" in logged.getMessage()


class RefusesToDeclare(DiskFull):
    """A sink that cannot even declare its topics (a transport that fails at once)."""

    def register(self, topic, key):
        raise ConnectionError(f"cannot declare {key}")


def test_a_sink_that_cannot_declare_its_topics_never_ends_the_flight(reference):
    publisher = TelemetryPublisher("nodecl", RefusesToDeclare(capacity=0), controller="lti-mpc")
    declared = len(publisher.topics)
    assert publisher.errors == declared  # every declaration counted, none raised
    result = fly(_mission(), "lti-mpc", observer=FlightTelemetry(publisher))
    assert result.outcome.ok and flight_metrics(result.summary) == flight_metrics(reference)
    assert result.summary["telemetry_errors"] > declared + STEPS  # and every message after


def test_a_zenoh_session_that_dies_mid_flight_is_counted_and_the_flight_goes_on(reference, tmp_path):
    from bridge.telemetry.zenoh_pub import ZenohSink, open_session

    session = open_session(listen=["tcp/127.0.0.1:0"], connect=[])
    path = tmp_path / "zenoh-died.mcap"
    publisher = TelemetryPublisher("zdied", TeeSink([ZenohSink(session, owns_session=True), McapSink(path)]))
    closed_at = []

    def kill_the_session(state, command):
        if state.t >= 0.5 and not closed_at:
            session.close()  # every later put raises zenoh.ZError("session closed")
            closed_at.append(state.t)

    result = fly(_mission(), "lti-mpc", observer=FlightTelemetry(publisher), on_step=kill_the_session)
    assert result.outcome.ok and flight_metrics(result.summary) == flight_metrics(reference)
    assert result.summary["telemetry_errors"] > 0
    states = [r for r in read_messages(path) if r.key.endswith("/state/uav")]
    assert len(states) == STEPS  # the recording went on without Zenoh


def _fly_command(*args: str, preexec_fn=None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "bridge.cli", "fly", *args],
        cwd=ROOT,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=preexec_fn,
    )


def test_fly_record_on_a_disk_that_fills_flies_on_and_keeps_a_closed_mcap(tmp_path):
    """`tiltrotor fly --record` whose file may not grow past 60 kB (EFBIG mid-flight): exit 0, the
    same summary as the flight without --record, one traceback, and a closed, valid MCAP file of
    the first chunks (every message valid against its schema)."""
    mission = tmp_path / "square3.yaml"
    mission.write_text(resolve_mission("ch3_square").read_text().replace("duration: 60.0", "duration: 3.0", 1))
    assert load_mission(mission).duration == pytest.approx(3.0)
    out, summary = tmp_path / "filled.mcap", tmp_path / "summary.json"
    common = (str(mission), "--controller", "lti-mpc", "--quiet", "--summary", str(summary))
    done = _fly_command(*common, "--record", str(out), preexec_fn=file_size_limit(60_000))
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stderr.count("Traceback") == 1 and "File too large" in done.stderr, done.stderr[-3000:]
    with_record = json.loads(summary.read_text())
    assert with_record["outcome"] == "completed" and with_record["telemetry_errors"] > 0
    assert f"telemetry errors {with_record['telemetry_errors']}" in done.stdout
    assert flight_metrics(with_record) == flight_metrics(fly(load_mission(mission), "lti-mpc").summary)
    assert out.stat().st_size <= 60_000
    counts = validate_recording(out)
    states = sorted(r.json()["t"] for r in read_messages(out) if r.key.endswith("/state/uav"))
    assert 0 < len(states) < round(3.0 / CONTROL_PERIOD_S)  # the first part of the flight, then the disk was full
    assert states[0] == 0.0 and all(b > a for a, b in zip(states, states[1:], strict=False))
    assert sum(counts.values()) > len(states)


def test_fly_record_on_a_full_device_is_refused_before_flying(tmp_path):
    """/dev/full takes no byte: the recording cannot even start, which is said in one line, exit 2."""
    done = _fly_command(str(resolve_mission("hover")), "--quiet", "--record", "/dev/full")
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == ["tiltrotor: error: /dev/full: cannot write (No space left on device)"]


def test_the_sitl_adapters_count_what_fails_and_never_raise(caplog):
    from bridge.telemetry.sitl import AutopilotTelemetry, CompanionTelemetry
    from plant.vehicle import load_vehicle

    full = DiskFull(capacity=0)
    autopilot = AutopilotTelemetry(TelemetryPublisher("ad", full, clock="wall"))
    companion = CompanionTelemetry(TelemetryPublisher("ad", full, controller="x", clock="wall"), load_vehicle())
    state = fly(_mission(0.024), "lti-mpc").log  # two real rows to publish
    with caplog.at_level(logging.WARNING):
        autopilot.step(0.0, None, "MISSION", True)  # not a state: counted
        autopilot.status(0.0, 6, "hello")  # the sink refuses: counted
        companion.started(0.0, _mission(), "lti-mpc", 0, CONTROL_PERIOD_S)
        companion.step(0.0, _mission().reference, 0.0, "load", state.u_cmd[0])
        companion.step(0.012, None, 0.012, "load", [1.0, 2.0])  # a setpoint of 2 values
        autopilot.close()
        companion.close()
    assert autopilot.errors >= 2 and companion.errors >= 3
    assert len(_tracebacks(caplog, "bridge.telemetry.publisher")) == 2  # once per publisher


def _autopilot(*args: str, preexec_fn=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "bridge.cli", "autopilot", "--instance", str(INSTANCE), *args],
        cwd=ROOT,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=preexec_fn,
    )


def test_an_autopilot_whose_recording_fills_the_disk_runs_to_its_end(tmp_path):
    """`tiltrotor autopilot --record` with a 100 kB file limit flies 4 s of hover in real time to the
    end: exit 0, the telemetry errors in its exit line, one traceback, a closed MCAP."""
    out = tmp_path / "autopilot.mcap"
    args = ("--realtime", "--mission", "hover", "--autostart", "--duration", "4", "--record", str(out))
    done = _autopilot(*args, preexec_fn=file_size_limit(100_000))
    assert done.returncode == 0, done.stderr[-3000:]
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("autopilot stopped at t = 4.0"), last
    errors = int(re.search(r"(\d+) telemetry errors", last).group(1))
    assert errors > 0 and done.stderr.count("Traceback") == 1, done.stderr[-3000:]
    assert sum(validate_recording(out).values()) > 0


def test_the_record_process_keeps_recording_what_it_can_and_stops_cleanly(tmp_path):
    """`tiltrotor record` with a 100 kB file limit, fed a 3 s flight over Zenoh: it stays up after
    its disk is full, says how many messages it could not write, exits 0 on SIGINT, and its file is
    a closed MCAP of what it wrote."""
    import socket

    from bridge.telemetry.zenoh_pub import ZenohSink, open_session

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    vehicle, out = f"rec{port}", tmp_path / "recorder.mcap"
    recorder = subprocess.Popen(
        [sys.executable, "-m", "bridge.cli", "record", str(out), "--keys", f"tiltrotor/{vehicle}/**"]
        + ["--zenoh-listen", f"tcp/127.0.0.1:{port}"],
        cwd=ROOT,
        env=child_env(),
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=file_size_limit(100_000),
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(recorder.stderr), daemon=True)
    try:
        first = recorder.stderr.readline()
        assert first.startswith("recording"), first
        reader.start()
        sink = ZenohSink(open_session(connect=[f"tcp/127.0.0.1:{port}"]), owns_session=True)
        publisher = TelemetryPublisher(vehicle, sink, controller="lti-mpc")
        assert sink.wait_for_subscribers(30)
        result = fly(_mission(3.0), "lti-mpc", observer=FlightTelemetry(publisher))
        assert result.summary["telemetry_errors"] == 0  # the publisher's side is healthy
        time.sleep(1.5)
        assert recorder.poll() is None, "".join(lines)  # still up with a full disk
    finally:
        recorder.send_signal(signal.SIGINT)
        code = recorder.wait(60)
        reader.join(10)
    assert code == 0, "".join(lines)
    text = "".join(lines)
    assert text.count("Traceback") == 1 and "File too large" in text, text[-3000:]
    assert re.search(r"recorded \d+ messages on \d+ channels to .*; \d+ not written: OSError", lines[-1]), lines[-1]
    assert sum(validate_recording(out).values()) > 0 and out.read_bytes().endswith(MCAP_MAGIC)


def test_a_companion_whose_telemetry_fails_answers_every_frame_as_without_it():
    """The companion process logic over real UDP, its telemetry sink refusing every message: it
    answers every state frame of a lockstep flight, and the flight is the one without telemetry."""
    from test_companion import Peer, lockstep, start_companion

    from bridge.flight import mission_vehicle
    from bridge.telemetry.sitl import CompanionTelemetry

    mission = _mission()
    vehicle = mission_vehicle(mission)
    flown = []
    for failing in (False, True):
        peer = Peer()
        companion, stop, thread, _ = start_companion(peer, controller_name="lti-mpc", mission=mission, seed=5)
        if failing:
            publisher = TelemetryPublisher("cfail", DiskFull(capacity=0), controller="lti-mpc", clock="wall")
            companion.telemetry = CompanionTelemetry(publisher, vehicle)
        try:
            rows, _ = lockstep(peer, mission, vehicle)
        finally:
            stop.set()
            thread.join(5)
        assert companion.stats.setpoints == companion.stats.frames == len(rows) == STEPS
        flown.append(rows)
    assert (flown[0] == flown[1]).all()
    assert companion.telemetry.errors >= STEPS  # every setpoint and stats message refused, counted

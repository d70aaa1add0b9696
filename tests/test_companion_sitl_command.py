"""`tiltrotor sitl` and `tiltrotor companion` as commands: bad input is one line and exit 2; if the
autopilot dies the companion is stopped and the exit code is non-zero; if the companion dies the
autopilot stays up, the wrapper says what died, and --restart-companion starts it again; SIGTERM
stops both with 0."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest
from support.sitl_process import FIRST_INSTANCE, ROOT, Sitl, child_env


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "bridge.cli", *args],
        cwd=ROOT,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (("sitl", "--instance", "-1"), "--instance -1: must not be negative"),
        (("sitl", "--controller", "nope"), "--controller 'nope': unknown"),
        (("sitl", "--mission", "no/such/mission.yaml"), "no/such/mission.yaml"),
        (("sitl", "--autostart"), "--autostart needs --mission"),
        (
            ("sitl", "--mission", "ch4_square_yaw", "--controller", "inner-loop"),
            "inner-loop does not control x, y (they drift): it cannot fly a mission that moves",
        ),
        (("sitl", "--mission", "ch4_square_yaw", "--controller", "lti-mpc"), "lti-mpc is linearised at yaw 0"),
        (
            ("companion", "--connect", "tcp:1.2.3.4:5"),
            "--connect: 'tcp:1.2.3.4:5' is not an address (expected HOST:PORT",
        ),
        (
            ("companion", "--connect", "udpout:127.0.0.1:99999"),
            "--connect: 'udpout:127.0.0.1:99999': port 99999 outside 1..65535",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message):
    result = cli(*args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tiltrotor: error:") and message in lines[0], result.stderr


def test_when_one_process_dies_the_other_is_stopped():
    sitl = Sitl(FIRST_INSTANCE + 2, "--lockstep", "--controller", "stabiliser")
    try:
        pids = re.search(r"pids companion (\d+) autopilot (\d+)", "".join(sitl.stdout))
        companion, autopilot = int(pids.group(1)), int(pids.group(2))
        os.kill(autopilot, signal.SIGKILL)
        sitl.proc.wait(30)
    finally:
        sitl.stop()
    assert sitl.proc.returncode not in (0, None)
    time.sleep(0.5)
    with pytest.raises(ProcessLookupError):
        os.kill(companion, 0)  # the companion was stopped (and reaped) too


def test_sigterm_stops_both_with_exit_0():
    sitl = Sitl(FIRST_INSTANCE + 3, "--lockstep", "--controller", "stabiliser")
    pids = [int(p) for p in re.search(r"pids companion (\d+) autopilot (\d+)", "".join(sitl.stdout)).groups()]
    assert sitl.stop() == 0
    time.sleep(0.5)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert any("autopilot stopped at" in line for line in sitl.stderr)
    assert any(line.startswith("[companion] {") for line in sitl.stderr)


def _pids(sitl: Sitl) -> tuple[int, int]:
    pids = re.search(r"pids companion (\d+) autopilot (\d+)", "".join(sitl.stdout))
    return int(pids.group(1)), int(pids.group(2))


def _wait_for(sitl: Sitl, text: str, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        lines = [line for line in sitl.stderr if text in line]
        if lines:
            return lines[0]
        time.sleep(0.2)
    raise AssertionError(f"never saw {text!r}:\n{sitl.log()}")


def test_when_the_companion_dies_the_autopilot_stays_up():
    from support.mavlink_client import Client

    sitl = Sitl(FIRST_INSTANCE + 2, "--lockstep", "--controller", "stabiliser")
    try:
        companion, autopilot = _pids(sitl)
        gcs = Client("udpin", sitl.gcs_port)
        os.kill(companion, signal.SIGKILL)
        line = _wait_for(sitl, "the companion (pid")
        assert f"the companion (pid {companion}) was killed by SIGKILL" in line, line
        assert "the autopilot stays up" in line and "--restart-companion" in line, line
        time.sleep(2.0)
        os.kill(autopilot, 0)  # still running
        assert sitl.proc.poll() is None
        assert gcs.recv("HEARTBEAT", 5, lambda m: m.get_srcComponent() == 1) is not None  # the vehicle is still there
        gcs.close()
        assert sum("the companion (pid" in line for line in sitl.stderr) == 1  # said once
    finally:
        assert sitl.stop() == 0
    time.sleep(0.5)
    with pytest.raises(ProcessLookupError):
        os.kill(autopilot, 0)


@pytest.mark.slow
def test_restart_companion_starts_a_new_one():
    sitl = Sitl(FIRST_INSTANCE + 3, "--lockstep", "--controller", "stabiliser", "--restart-companion")
    try:
        companion, autopilot = _pids(sitl)
        os.kill(companion, signal.SIGKILL)
        line = _wait_for(sitl, "restarted the companion (pid")
        new = int(re.search(r"restarted the companion \(pid (\d+)\)", line).group(1))
        assert new != companion
        os.kill(new, 0)
        os.kill(autopilot, 0)
        deadline = time.monotonic() + 120
        while sum("companion ready:" in line for line in sitl.stderr) < 2:  # the new one built its controller
            assert time.monotonic() < deadline, sitl.log()
            time.sleep(0.2)
    finally:
        assert sitl.stop() == 0
    time.sleep(0.5)
    for pid in (new, autopilot):
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)

"""`tiltrotor sitl` and `tiltrotor companion` as commands: bad input is one line and exit 2; if one
process dies the other is stopped and the exit code is non-zero; SIGTERM stops both with 0."""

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

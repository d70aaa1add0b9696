"""MAVProxy (a real ground station) against `tiltrotor sitl --lockstep`: it connects on
udpin:127.0.0.1:14550+I (the test instance's GCS port) without a human, and sees the vehicle, its mode, its parameters and the
mission (commands written to its stdin, answers read from its stdout)."""

from __future__ import annotations

import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from support.sitl_process import FIRST_INSTANCE, Sitl, child_env

from bridge.sitl.protocol import system_id_for_instance

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


class Console:
    """A MAVProxy process driven through stdin, its stdout searched like `expect`."""

    def __init__(self, port: int, state_dir: Path):
        self.proc = subprocess.Popen(
            [
                sys.executable,
                str(MAVPROXY),
                f"--master=udpin:127.0.0.1:{port}",
                f"--state-basedir={state_dir}",
                "--nowait",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            env=child_env(),
            cwd=state_dir,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line)

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 30.0) -> re.Match:
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                continue
            self.seen.append(line)
            match = regex.search(line)
            if match:
                return match
        raise AssertionError(f"MAVProxy never printed /{pattern}/; it printed:\n{''.join(self.seen[-60:])}")

    def ask(self, command: str, pattern: str, tries: int = 10) -> re.Match:
        """Send `command` until MAVProxy answers /pattern/ (answers that depend on a round trip)."""
        for k in range(tries):
            self.send(command)
            try:
                return self.expect(pattern, timeout=2.0)
            except AssertionError:
                if k == tries - 1:
                    raise

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(10)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


@pytest.mark.skipif(not MAVPROXY.exists() and shutil.which("mavproxy.py") is None, reason="MAVProxy not installed")
def test_mavproxy_sees_vehicle_mode_parameters_and_mission(tmp_path):
    with Sitl(
        FIRST_INSTANCE, "--lockstep", "--mission", "missions/examples/sample_plan.yaml", "--controller", "ltv-mpc"
    ) as sitl:
        console = Console(sitl.gcs_port, tmp_path)
        try:
            system = system_id_for_instance(FIRST_INSTANCE)  # MAV_SYS_ID = 1 + I
            console.expect(rf"Detected vehicle {system}:1")
            console.expect(rf"online system {system}")
            console.expect(r"Received (\d+) parameters")
            console.send("param show MIS_TAKEOFF_ALT")
            assert float(console.expect(r"MIS_TAKEOFF_ALT\s+([-0-9.]+)").group(1)) == pytest.approx(2.5)
            console.send("param set MIS_TAKEOFF_ALT 3.25")
            console.ask("param show MIS_TAKEOFF_ALT", r"MIS_TAKEOFF_ALT\s+3\.25")
            console.send("wp list")
            assert int(console.expect(r"Saved (\d+) waypoints").group(1)) == 9  # the sample plan's items
            console.send("arm throttle")  # ("mode LOITER" trips over MAVProxy's own PX4 mode table)
            console.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
            console.expect(r"Mode LOITER")  # armed on the ground: PX4's AUTO.LOITER (HOLD)
            console.send("status HEARTBEAT")
            custom_mode = int(console.expect(r"HEARTBEAT \{.*custom_mode : (\d+)").group(1))
            assert (custom_mode >> 16) & 0xFF == 4 and (custom_mode >> 24) & 0xFF == 3  # PX4 AUTO.LOITER
            console.send("disarm")
            console.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
        finally:
            console.close()
        assert sitl.proc.poll() is None, sitl.log()

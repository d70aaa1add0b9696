"""`tiltrotor replay --to-mavlink`: a recorded flight seen by MAVProxy (a real ground station) as a
vehicle that moves, through the autopilot's own MAVLink builders (`bridge.sitl.streams`)."""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("bridge.sitl.streams")
from pymavlink import mavutil  # noqa: E402

from bridge.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def moving_recording(tmp_path_factory):
    """6 s of ch4_obstacles with the LTI-MPC shifted so that B moves from the start (1.0 m along x)."""
    from missions import resolve_mission

    out = tmp_path_factory.mktemp("mav")
    text = resolve_mission("ch4_obstacles").read_text()
    text = text.replace("duration: 40.0", "duration: 6.0").replace(
        "      duration: 3.0                 # [s]\n    - kind: line",
        "      duration: 0.5                 # [s]\n    - kind: line",
    )
    text = text.replace(
        "to: [10.0, 0.0, 1.5]          # [m]\n      duration: 30.0",
        "to: [1.0, 0.0, 1.5]          # [m]\n      duration: 5.0",
    )
    (out / "m.yaml").write_text(text)
    path = out / "flight.mcap"
    assert main(["fly", str(out / "m.yaml"), "--controller", "lti-mpc", "--quiet", "--record", str(path)]) == 0
    return path


def test_replay_to_mavlink_is_a_moving_vehicle_for_mavproxy(moving_recording, tmp_path):
    if not Path(MAVPROXY).exists():
        pytest.skip("mavproxy.py is not installed")
    master, out_port = _free_udp_port(), _free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out_port}", dialect="common")
    mavproxy = subprocess.Popen(
        [
            MAVPROXY,
            f"--master=udpin:127.0.0.1:{master}",
            f"--out=udp:127.0.0.1:{out_port}",
            "--daemon",
            "--non-interactive",
            "--default-modules=",
            f"--state-basedir={tmp_path}",
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        time.sleep(2.0)  # MAVProxy listening
        replay = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "bridge.cli",
                "replay",
                str(moving_recording),
                "--speed",
                "2",
                "--to-mavlink",
                f"udp:127.0.0.1:{master}",
            ],
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        positions, kinds = [], set()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (replay.poll() is None or positions == []):
            msg = listener.recv_match(blocking=True, timeout=0.5)
            if msg is None:
                continue
            kinds.add(msg.get_type())
            if msg.get_type() == "GLOBAL_POSITION_INT":
                positions.append((msg.lat * 1e-7, msg.lon * 1e-7, msg.relative_alt * 1e-3))
        assert replay.wait(timeout=30) == 0
    finally:
        mavproxy.terminate()
        console = mavproxy.communicate(timeout=20)[0]
        listener.close()
    assert "Detected vehicle 1:1" in console and "ARMED" in console, console
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"} <= kinds
    (lat0, lon0, alt0), (lat1, lon1, alt1) = positions[0], positions[-1]
    east = math.radians(lon1 - lon0) * 6_378_137.0 * math.cos(math.radians(lat0))
    north = math.radians(lat1 - lat0) * 6_378_137.0
    assert east == pytest.approx(1.0, abs=0.1) and abs(north) < 0.1  # the 1 m flight along x (east)
    assert alt0 == pytest.approx(1.5, abs=0.05) and alt1 == pytest.approx(1.5, abs=0.05)

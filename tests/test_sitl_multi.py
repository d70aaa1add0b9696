"""Several vehicles the PX4 way: `tiltrotor sitl --count 3`.

- one listener on the (shared) GCS port sees systems 1, 2, 3, each at its own home (5 m apart);
- a ground station that talks to one of them on the shared port changes only that one (every
  vehicle hears every message a ground station sends there; each obeys only its own system id);
- three MAVSDK scripts fly a mission each at the same time (slow);
- the companion adopts its autopilot's system id and addresses its setpoints to it.

The GCS port is this checkout's own (`support.ports`: 14550 + the first instance), never the real
14550 other checkouts' tests and users share.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support.mavlink_client import Client
from support.ports import gcs_port, instance_offset
from support.sitl_process import Sitl, run_example

from bridge.sitl import protocol
from bridge.sitl.companion import Companion, companion_link, run
from bridge.sitl.params import encode_value
from missions.geodesy import LocalFrame

FIRST = 100 + instance_offset()  # instances 100..102 (ports + I: see support.ports)
COUNT = 3
SPACING_M = 5.0


def _positions(listener: Client, systems: set[int], timeout: float = 60.0) -> dict:
    """The latest HEARTBEAT and GLOBAL_POSITION_INT of each of `systems` on the shared port."""
    beats, positions = {}, {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not (systems <= set(beats) and systems <= set(positions)):
        msg = listener.recv(("HEARTBEAT", "GLOBAL_POSITION_INT"), 2.0, lambda m: m.get_srcComponent() == 1)
        if msg is None:
            continue
        (beats if msg.get_type() == "HEARTBEAT" else positions)[msg.get_srcSystem()] = msg
    return beats, positions


def test_one_ground_station_port_sees_three_vehicles():
    with Sitl(FIRST, "--count", str(COUNT), "--sys-id", "1", "--lockstep", "--controller", "stabiliser") as sitl:
        assert "Ctrl-C stops all 3 vehicles" in "".join(sitl.stdout)
        listener = Client("udpin", gcs_port(FIRST))
        try:
            beats, positions = _positions(listener, {1, 2, 3})
            assert set(beats) == set(positions) == {1, 2, 3}, sitl.log()
            for hb in beats.values():
                assert hb.type == M.MAV_TYPE_VTOL_TILTROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
            home = LocalFrame(positions[1].lat * 1e-7, positions[1].lon * 1e-7, positions[1].alt * 1e-3)
            for system, pos in positions.items():
                east, north, _ = home.to_local(pos.lat * 1e-7, pos.lon * 1e-7, pos.alt * 1e-3)
                assert float(east) == pytest.approx((system - 1) * SPACING_M, abs=0.05), system
                assert abs(float(north)) < 0.05 and pos.relative_alt == pytest.approx(100, abs=5)  # on its gear
            # the ground station sets MIS_TAKEOFF_ALT of system 2 only; all three hear it (QGroundControl's
            # UDP link writes every message to every address it heard from)
            assert len(listener.peers) == COUNT
            listener.drain()
            listener.send_to_all(listener.mav.param_set_encode(2, 1, b"MIS_TAKEOFF_ALT", encode_value(4.0, 9), 9))
            reply = listener.recv("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
            assert reply is not None and reply.get_srcSystem() == 2 and reply.param_value == pytest.approx(4.0)
            values = {}
            for system in (1, 2, 3):
                listener.send_to_all(listener.mav.param_request_read_encode(system, 1, b"MIS_TAKEOFF_ALT", -1))
                msg = listener.recv(
                    "PARAM_VALUE", 5, lambda m, s=system: m.get_srcSystem() == s and m.param_id == "MIS_TAKEOFF_ALT"
                )
                values[system] = msg.param_value
                assert (
                    listener.recv("PARAM_VALUE", 0.5, lambda m: m.param_id == "MIS_TAKEOFF_ALT") is None
                )  # only one answers
            assert values == {1: pytest.approx(2.5), 2: pytest.approx(4.0), 3: pytest.approx(2.5)}
        finally:
            listener.close()
        assert sitl.proc.poll() is None
    assert sitl.proc.returncode == 0, sitl.log()


@pytest.mark.slow
def test_three_mavsdk_scripts_fly_a_mission_each_at_the_same_time():
    with Sitl(FIRST, "--count", str(COUNT), "--lockstep", "--controller", "stabiliser") as sitl:
        results = [None] * COUNT

        def fly(k: int) -> None:
            results[k] = run_example(
                "mission_square", "--url", sitl.api_url_of(k), "--side", "1.0", "--altitude", "1.5", timeout=900
            )

        threads = [threading.Thread(target=fly, args=(k,)) for k in range(COUNT)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        for k, result in enumerate(results):
            assert result.returncode == 0, f"vehicle {k}:\n{result.stdout}\n{result.stderr}\n{sitl.log()}"
            assert "mission finished" in result.stdout and "landed" in result.stdout, result.stdout
        assert sitl.stop() == 0
    summaries = [
        json.loads(line.split("] ", 1)[1]) for line in sitl.stderr if line.startswith("[companion") and "] {" in line
    ]
    assert len(summaries) == COUNT
    for summary in summaries:  # each companion downloaded its own vehicle's mission and flew it
        assert summary["downloads"] == 1 and summary["download_failures"] == 0 and summary["mission_frames"] > 500


def test_companion_adopts_the_autopilot_system_id():
    from test_companion import Peer

    peer = Peer()
    companion = Companion(companion_link(f"udpout:127.0.0.1:{peer.port}"), controller_name="stabiliser")
    stop = threading.Event()
    thread = threading.Thread(target=run, args=(companion, stop), daemon=True)
    thread.start()
    try:
        assert peer.wait_heartbeat().get_srcSystem() == 1  # its own default
        autopilot = protocol.new_mavlink(protocol.AUTOPILOT_COMPONENT_ID, 7)
        peer.send_raw(autopilot.heartbeat_encode(21, 12, 0, 0, 3).pack(autopilot))
        seen = {}  # the companion now speaks as system 7 and reads the controller parameters of system 7
        deadline = time.monotonic() + 10
        while not {"HEARTBEAT", "PARAM_REQUEST_READ"} <= set(seen) and time.monotonic() < deadline:
            data, _ = peer.sock.recvfrom(65535)
            for msg in peer.mav.parse_buffer(data) or []:
                if msg.get_type() != "HEARTBEAT" or msg.get_srcSystem() == 7:
                    seen.setdefault(msg.get_type(), msg)
        assert seen["HEARTBEAT"].get_srcSystem() == 7 and companion.target_system == 7
        assert seen["PARAM_REQUEST_READ"].target_system == 7
        frame = protocol.StateFrame(
            12_000, np.zeros(20), np.zeros(20), 1.0, 0.0, "carried", protocol.FlightMode.HOLD, math.nan
        )
        for msg in protocol.encode_state_frame(peer.mav, frame):
            peer.send(msg)
        assert peer.setpoint(12_000).target_system == 7  # the setpoint is for system 7's autopilot
    finally:
        stop.set()
        thread.join(5)


@pytest.mark.parametrize(
    "args, message",
    [
        (("--count", "0"), "--count 0: outside 1..20"),
        (("--count", "21"), "--count 21: outside 1..20"),
        (("--count", "3", "--mission", "hover", "--mission", "hover"), "--mission: given 2 times for --count 3"),
        (("--count", "2", "--controller", "stabiliser", "--controller", "nope"), "--controller 'nope': unknown"),
        (("--count", "3", "--sys-id", "249"), "--sys-id 249: the system ids of 3 vehicles must stay in 1..250"),
        (("--count", "2", "--api-port", "14580"), "sends to port 14580, where vehicle 0 (instance 0) listens"),
        (("--spacing", "-1"), "--spacing -1.0: must not be negative"),
    ],
)
def test_bad_multi_vehicle_options(args, message):
    from bridge.cli import build_parser
    from bridge.commands.sitl import plan_vehicles
    from bridge.errors import UserError

    with pytest.raises(UserError, match=re.escape(message)):
        plan_vehicles(build_parser().parse_args(["sitl", *args]))


def test_vehicle_plans_spread_homes_and_ports():
    from bridge.cli import build_parser
    from bridge.commands.sitl import child_commands, plan_vehicles

    args = build_parser().parse_args(["sitl", "--count", "3", "--instance", "4", "--api-port", "15000"])
    plans = plan_vehicles(args)
    assert [(p.instance, p.system_id, p.ports.api_remote.port, p.ports.gcs_remote.port) for p in plans] == [
        (4, 5, 15000, 14550),
        (5, 6, 15001, 14550),
        (6, 7, 15002, 14550),
    ]
    frame = LocalFrame(*plans[0].home)
    east = [float(frame.to_local(*p.home)[0]) for p in plans]
    assert east == pytest.approx([0.0, SPACING_M, 2 * SPACING_M], abs=1e-6)
    companion, autopilot = child_commands(args, plans[2])
    assert companion[companion.index("--sys-id") + 1] == "7" and autopilot[autopilot.index("--api-url") + 1].endswith(
        ":15002"
    )


def test_bad_count_is_one_line_and_exit_2():
    import subprocess
    import sys

    from support.sitl_process import ROOT, child_env

    result = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "sitl", "--count", "21"],
        cwd=ROOT,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and lines == ["tiltrotor: error: --count 21: outside 1..20"], result.stderr

"""After a crash the autopilot says so as PX4 does, stops without a busy loop, refuses to fly, and a
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN restarts the simulation at its initial state (bridge.sitl.crash).

The real autopilot runs in this process on its UDP links (instance 147), in lockstep with a minimal
companion played by the test (it answers every state frame with the hover trim, as the companion
does outside MISSION/OFFBOARD); a pymavlink ground station on the GCS link forces a disarm in the air
(PX4's kill: param2 21196), the aircraft falls 2 m and hits the ground."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE
from support.mavlink_client import Client, statustext
from support.ports import remotes

from bridge.sitl import protocol
from bridge.sitl.autopilot import Autopilot, AutopilotConfig
from bridge.sitl.protocol import FlightMode
from missions import load_mission, resolve_mission
from plant.coordinates import Perspective
from plant.model import Model
from plant.outcome import RunOutcome
from plant.trim import hover_trim

INSTANCE = FIRST_INSTANCE + 7


class TrimCompanion:
    """Answers every state frame with the hover trim (the companion outside MISSION), counting frames."""

    def __init__(self, port: int, vehicle):
        self.client = Client("udpout", port, system_id=1, component_id=protocol.COMPANION_COMPONENT_ID)
        self.vehicle = vehicle
        self.u = hover_trim(Model(vehicle, Perspective.UAV), (0.0, 0.0, 0.0), 0.0).u
        self.frames = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        last_beat = 0.0
        mav = self.client.mav
        while not self.stop.is_set():
            if time.monotonic() - last_beat > 0.5:
                self.client.send(mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4))
                last_beat = time.monotonic()
            msg = self.client.recv("DEBUG_FLOAT_ARRAY", 0.1)
            if msg is not None:
                self.frames += 1
                self.client.send(protocol.encode_setpoint(mav, msg.time_usec, self.u, self.vehicle))

    def close(self):
        self.stop.set()
        self.thread.join(5)
        self.client.close()


@pytest.fixture
def running():
    mission = load_mission(resolve_mission("hover"))  # B hovers at 2 m, armed in HOLD
    autopilot = Autopilot(AutopilotConfig(instance=INSTANCE, **remotes(INSTANCE), mission=mission, lockstep=True))
    autopilot.open_links()
    gcs = Client("udpin", autopilot.ports.gcs_remote.port)
    companion = TrimCompanion(autopilot.ports.companion.port, autopilot.vehicle)
    stop = threading.Event()
    thread = threading.Thread(target=autopilot.run, args=(stop,), daemon=True)
    thread.start()
    try:
        assert gcs.recv("HEARTBEAT", 10) is not None
        yield autopilot, gcs, companion
    finally:
        stop.set()
        thread.join(10)
        companion.close()
        gcs.close()
        autopilot.close()


def _texts(gcs, seconds: float) -> list[tuple[int, str]]:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        msg = gcs.recv("STATUSTEXT", end - time.monotonic())
        if msg is not None:
            out.append((msg.severity, msg.text))
    return out


def test_a_crash_is_reported_the_loop_idles_and_a_reboot_flies_again(running):
    autopilot, gcs, companion = running
    deadline = time.monotonic() + 30
    while companion.frames < 50:  # lockstep with the companion is running
        assert time.monotonic() < deadline, "no state frames"
        time.sleep(0.05)
    assert autopilot.logic.armed and autopilot.logic.mode is FlightMode.HOLD
    kill = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    assert kill.result == M.MAV_RESULT_ACCEPTED
    emergency = gcs.recv("STATUSTEXT", 20, lambda m: m.severity == M.MAV_SEVERITY_EMERGENCY)
    assert emergency is not None and "ground_impact" in emergency.text, emergency
    assert autopilot.state.outcome is RunOutcome.GROUND_IMPACT
    beat = gcs.recv("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1)
    assert beat.system_status == M.MAV_STATE_EMERGENCY and not beat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    landed = gcs.recv("EXTENDED_SYS_STATE", 3)
    assert landed is not None and landed.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    # stopped: no plant steps, no state frames, no busy loop (CPU of this whole process, 3 s)
    steps, frames, t_crash = autopilot.stats.steps, companion.frames, autopilot.state.t
    cpu0, wall0 = time.process_time(), time.monotonic()
    time.sleep(3.0)
    cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
    assert autopilot.stats.steps == steps and companion.frames == frames and autopilot.state.t == t_crash
    print(f"CPU after the crash: {cpu:.1%} of a core (autopilot + test companion + test)")
    assert cpu < 0.15  # a spinning loop takes a whole core
    # flying is refused with the reason; the reboot is accepted and restarts at the initial state
    land = gcs.command(M.MAV_CMD_NAV_LAND)
    assert land.result == M.MAV_RESULT_DENIED
    assert "reboot" in (statustext(gcs) or "")
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == M.MAV_RESULT_ACCEPTED
    beat = gcs.recv("HEARTBEAT", 5, lambda m: m.system_status != M.MAV_STATE_EMERGENCY)
    assert beat is not None and beat.system_status == M.MAV_STATE_ACTIVE  # armed in HOLD: the hover start
    assert autopilot.stats.reboots == 1 and autopilot.state.outcome is None
    deadline = time.monotonic() + 30
    while companion.frames < frames + 50:  # the plant runs again, in lockstep
        assert time.monotonic() < deadline, "no state frames after the reboot"
        time.sleep(0.05)
    assert autopilot.state.t < t_crash  # time restarted
    assert np.allclose(autopilot.state.xi_B, [0.0, 0.0, 2.0], atol=0.05)  # hovering where it started
    assert autopilot.logic.mode is FlightMode.HOLD and autopilot.logic.armed
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED  # and it flies again


def test_reboot_is_refused_while_flying_and_only_param1_1_reboots(running):
    autopilot, gcs, _ = running
    assert gcs.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == M.MAV_RESULT_DENIED  # armed, in the air
    assert gcs.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2).result == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0).result == M.MAV_RESULT_ACCEPTED
    assert autopilot.stats.reboots == 0 and autopilot.logic.armed

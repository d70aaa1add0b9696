"""Lockstep stepping and the offboard-loss failsafe, with a pymavlink companion speaking the contract.

The companion here is the smallest real one: it sends its HEARTBEAT (component 191), decodes each
state frame with `bridge.sitl.protocol`, flies the aircraft with a `Stabiliser` of its own and
answers with SET_ACTUATOR_CONTROL_TARGET for the frame's time_usec. The autopilot runs in this
process (instance 141) so the test can read its simulated clock and mode changes exactly.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE
from support.mavlink_client import Client
from support.ports import remotes

from bridge.sitl.autopilot import Autopilot, AutopilotConfig
from bridge.sitl.protocol import (
    COMPANION_COMPONENT_ID,
    CONTROL_PERIOD_S,
    FlightMode,
    decode_state_frame,
    encode_setpoint,
    is_state_array,
)
from controllers.stabiliser import Setpoint, Stabiliser
from missions import load_mission, resolve_mission
from plant.coordinates import UAV
from plant.sensors import Measurement

INSTANCE = FIRST_INSTANCE + 1


class PymavlinkCompanion(threading.Thread):
    """Answers every state frame until `stop_answering` is set (then stays silent, like a killed process)."""

    def __init__(self, port: int, vehicle, wobble: float = 0.0, delay_s: float = 0.0, first_delay_s: float = 0.0):
        super().__init__(daemon=True)
        self.client = Client("udpout", port, system_id=1, component_id=COMPANION_COMPONENT_ID)
        self.vehicle = vehicle
        self.stabiliser = Stabiliser(vehicle)
        self.wobble = wobble  # [N] deterministic thrust perturbation, so the trajectory is not trivial
        self.delay_s = delay_s  # [s] wall time before each answer (a slow controller)
        self.first_delay_s = first_delay_s  # [s] wall time before the first answer (a controller's reset)
        self.stop_answering = threading.Event()
        self.done = threading.Event()
        self.answered = 0
        self.frames: dict[int, list] = {}
        self.setpoint: Setpoint | None = None
        self.started = False

    def heartbeat(self) -> None:
        self.client.send(
            self.client.mav.heartbeat_encode(
                M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
            )
        )

    def run(self) -> None:
        last_beat = 0.0
        while not self.done.is_set():
            if self.stop_answering.is_set():
                time.sleep(0.01)
                continue
            if time.monotonic() - last_beat > 0.5:
                self.heartbeat()
                last_beat = time.monotonic()
            msg = self.client.recv(("ODOMETRY", "DEBUG_FLOAT_ARRAY"), 0.05)
            if msg is None:
                continue
            if msg.get_type() == "DEBUG_FLOAT_ARRAY" and not is_state_array(msg):
                continue
            halves = self.frames.setdefault(msg.time_usec, [None, None])
            halves[0 if msg.get_type() == "ODOMETRY" else 1] = msg
            if None in halves or self.stop_answering.is_set():
                continue
            del self.frames[msg.time_usec]
            frame = decode_state_frame(*halves)
            meas = Measurement(frame.t, frame.x_uav, frame.x_load, frame.rope_length)
            if not self.started:
                self.stabiliser.reset(meas)
                self.started = True
            if self.setpoint is not None:
                self.stabiliser.set_setpoint(self.setpoint)
            u = np.asarray(self.stabiliser.update(frame.t, meas).u, dtype=float)
            u[:2] += self.wobble * math.sin(7.0 * frame.t)
            if self.delay_s:
                time.sleep(self.delay_s)
            if self.first_delay_s and not self.answered:
                time.sleep(self.first_delay_s)
            self.client.send(
                encode_setpoint(self.client.mav, frame.time_usec, u, self.vehicle, self.client.target_system)
            )
            self.answered += 1

    def close(self) -> None:
        self.done.set()
        self.join(2)
        self.client.close()


def _start(config: AutopilotConfig):
    autopilot = Autopilot(config)
    autopilot.open_links()
    stop = threading.Event()
    thread = threading.Thread(target=autopilot.run, args=(stop,), daemon=True)
    return autopilot, stop, thread


def _run_hover_lockstep(
    until_t: float, lockstep: bool = True, delay_s: float = 0.0, first_delay_s: float = 0.0
) -> tuple[np.ndarray, Autopilot]:
    mission = load_mission(resolve_mission("hover"))
    autopilot = Autopilot(
        AutopilotConfig(mission=mission, lockstep=lockstep, instance=INSTANCE, **remotes(INSTANCE), autostart=True)
    )
    autopilot.open_links()
    companion = PymavlinkCompanion(
        autopilot.ports.companion.port, autopilot.vehicle, wobble=0.3, delay_s=delay_s, first_delay_s=first_delay_s
    )
    companion.start()
    try:
        deadline = time.monotonic() + 10
        while not autopilot.companion_connected() or autopilot.companion_link.remote is None:
            autopilot.poll(0.05)
            assert time.monotonic() < deadline, "the companion's heartbeat did not arrive"
        autopilot.run(threading.Event(), until_t=until_t)
    finally:
        companion.close()
        autopilot.close()
    return autopilot.state.x_uav.copy(), autopilot


def test_lockstep_is_deterministic_and_flown_by_the_companion():
    x1, ap1 = _run_hover_lockstep(3.0)
    x2, ap2 = _run_hover_lockstep(3.0)
    steps = round(3.0 / CONTROL_PERIOD_S)
    for ap in (ap1, ap2):
        assert ap.stats.lockstep_timeouts == 0
        assert ap.stats.lockstep_steps == ap.stats.steps == steps
        assert ap.stats.companion_steps == steps  # MISSION mode: every period flown by the companion's setpoint
        assert ap.logic.mode is FlightMode.MISSION and ap.logic.armed
    assert np.array_equal(x1, x2)  # bit for bit
    # the wobble moved it, the companion's stabiliser held it near B's hover point (load at 1 m, rope 1 m)
    assert abs(x1[UAV.q("z")] - 2.0) < 0.1 and np.linalg.norm(x1[UAV.qs("x", "y")]) < 0.1
    assert np.any(np.abs(x1[UAV.qdots("x", "y", "z")]) > 1e-4)


def test_realtime_applies_the_answer_of_each_frame():
    """--realtime: paced by the wall clock, each frame answered within the period is applied at once
    (no period of delay); a late answer is held. The companion flies every period of the mission."""
    x, ap = _run_hover_lockstep(2.0, lockstep=False)
    assert ap.stats.lockstep_steps == 0 and ap.state.outcome is None
    assert ap.stats.steps == round(2.0 / CONTROL_PERIOD_S)
    assert ap.stats.companion_steps >= ap.stats.steps - 3  # the first frames may come before any answer
    assert ap.stats.realtime_answered > 0
    assert ap.stats.realtime_frames == ap.stats.steps  # every period sent its frame
    assert ap.stats.realtime_late == ap.stats.realtime_frames - ap.stats.realtime_answered
    assert abs(x[UAV.q("z")] - 2.0) < 0.1 and np.linalg.norm(x[UAV.qs("x", "y")]) < 0.1


def test_realtime_counts_the_late_answers_of_a_slow_companion():
    """A companion that answers each frame 15 ms after it came (more than the 9 ms it has, 3/4 of the
    12 ms period): every real-time frame is counted late (`AutopilotStats.realtime_late`)."""
    _, ap = _run_hover_lockstep(1.0, lockstep=False, delay_s=0.015)
    assert ap.stats.realtime_frames == ap.stats.steps
    assert ap.stats.realtime_late >= ap.stats.realtime_frames - 2


def test_realtime_autostart_waits_for_the_answer_of_its_first_frame():
    """--realtime --autostart: the first frame (the companion's controller reset, here 150 ms, more than
    12 periods) waits for its answer as a lockstep frame would, and the wall clock of the pacing starts
    then: that frame is answered and the next ones are not late because of it."""
    _, ap = _run_hover_lockstep(0.6, lockstep=False, first_delay_s=0.15)
    assert ap.stats.realtime_frames == ap.stats.steps == round(0.6 / CONTROL_PERIOD_S)
    assert ap.stats.companion_steps == ap.stats.steps  # flown by the companion from the first period
    # the first frame was answered, not late (later frames may be late on a loaded machine: a CI run
    # had 5 in a row at 0.19-0.24 s; their count is wall-clock, not asserted here)
    assert not ap.stats.late_runs or ap.stats.late_runs[0][0] > 0.0


def test_offboard_loss_holds_then_lands():
    autopilot, stop, thread = _start(AutopilotConfig(lockstep=True, instance=INSTANCE, **remotes(INSTANCE)))
    companion = PymavlinkCompanion(autopilot.ports.companion.port, autopilot.vehicle)
    api = Client("udpin", autopilot.ports.api_remote.port)
    thread.start()
    companion.start()
    try:
        assert api.recv("HEARTBEAT", 10) is not None
        assert api.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert api.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == M.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 60
        while autopilot.logic.mode is not FlightMode.HOLD:
            assert time.monotonic() < deadline, "take-off did not end in HOLD"
            time.sleep(0.05)
        x, y, z = (float(v) for v in autopilot.state.xi_B)
        assert z == pytest.approx(2.5, abs=0.2)
        companion.setpoint = Setpoint((x + 0.5, y, z), 0.0)
        ack = api.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        t_offboard = autopilot.state.t
        while autopilot.state.t < t_offboard + 4.0:
            time.sleep(0.05)
        assert autopilot.logic.mode is FlightMode.OFFBOARD
        assert autopilot.state.xi_B[0] > x + 0.3  # flown by the companion toward its own setpoint
        assert autopilot.stats.companion_steps > 200
        # the companion dies
        companion.stop_answering.set()
        deadline = time.monotonic() + 60
        while not (autopilot.mode_changes[-1][1] is FlightMode.READY and not autopilot.logic.armed):
            assert time.monotonic() < deadline, f"no landing after the loss: {autopilot.mode_changes}"
            assert autopilot.state.outcome is None, autopilot.state.detail
            time.sleep(0.05)
    finally:
        stop.set()
        thread.join(5)
        companion.close()
        api.close()
        autopilot.close()
    last_setpoint = autopilot._u_companion_usec * 1e-6
    modes = [mode for _, mode, _ in autopilot.mode_changes]
    k = modes.index(FlightMode.OFFBOARD)
    (t_hold, hold, _), (t_land, land, _) = autopilot.mode_changes[k + 1], autopilot.mode_changes[k + 2]
    assert (hold, land) == (FlightMode.HOLD, FlightMode.LAND)
    loss_t = autopilot.params["COM_OF_LOSS_T"]
    # HOLD within COM_OF_LOSS_T + one control period of the last setpoint (the mode shows one period later)
    assert loss_t < t_hold - last_setpoint <= loss_t + 2 * CONTROL_PERIOD_S + 1e-9
    assert t_land - t_hold == pytest.approx(autopilot.params["COM_OBL_HOLD_T"], abs=2 * CONTROL_PERIOD_S)
    assert autopilot.stats.lockstep_timeouts >= 1
    assert autopilot.state.uav_on_ground and autopilot.state.outcome is None  # landed, not crashed

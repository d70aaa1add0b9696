"""Link-loss failsafes with PX4's semantics (bridge.sitl.failsafes).

Over UDP against the real `tiltrotor autopilot` process (real-time pacing): a ground station that
stops sending sticks (RC loss) and one that stops its HEARTBEAT (data-link loss); the action and its
timing are read in simulated time from the autopilot's own telemetry (ATTITUDE.time_boot_ms on the
API link, every control period). In-process: the exceptions, the arming rule and the clearing rule.
"""

from __future__ import annotations

import math
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE, AutopilotProcess
from support.mavlink_client import Client
from test_sitl_sticks import hover_autopilot

from bridge.sitl.params import encode_value
from bridge.sitl.protocol import FlightMode, custom_mode

INSTANCE = FIRST_INSTANCE + 4
T_S = 0.012
STAMP = 2 * T_S  # a telemetry stamp is the period of the event or the next one


class Recorder(threading.Thread):
    """Listens on the API link without speaking (so it is no ground station): the simulated time of
    every STATUSTEXT and mode change, stamped with the ATTITUDE of the same control period."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.client = Client("udpin", port)
        self.t = -math.inf  # simulated time of the latest ATTITUDE [s]
        self.texts: list[tuple[float, str]] = []
        self.modes: list[tuple[float, int]] = []
        self._pending: list = []
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> the chunks so far (MAVLink 2 chunking)
        self._halt = threading.Event()
        self.lock = threading.Lock()

    def _text(self, msg) -> str | None:
        """The whole text once its last chunk arrived (None before)."""
        if msg.id == 0:
            return msg.text
        parts = self._chunks.setdefault(msg.id, [])
        parts.append(msg.text)
        if len(msg.text.encode()) < 50:
            return "".join(self._chunks.pop(msg.id))
        return None

    def run(self) -> None:
        while not self._halt.is_set():
            msg = self.client.recv(("ATTITUDE", "STATUSTEXT", "HEARTBEAT"), 0.2)
            if msg is None:
                continue
            with self.lock:
                if msg.get_type() == "ATTITUDE":
                    self.t = msg.time_boot_ms / 1000.0
                    for pending in self._pending:
                        if pending.get_type() == "STATUSTEXT":
                            text = self._text(pending)
                            if text is not None:
                                self.texts.append((self.t, text))
                        elif not self.modes or self.modes[-1][1] != pending.custom_mode:
                            self.modes.append((self.t, pending.custom_mode))
                    self._pending.clear()
                elif msg.get_type() == "STATUSTEXT" or msg.get_srcComponent() == 1:
                    self._pending.append(msg)

    def text_time(self, needle: str, timeout: float = 15.0) -> float:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                for t, text in self.texts:
                    if needle in text:
                        return t
            time.sleep(0.05)
        raise AssertionError(f"no STATUSTEXT {needle!r}: {self.texts}")

    def mode_time(self, mode: FlightMode, after: float = -math.inf, timeout: float = 15.0) -> float:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                for t, value in self.modes:
                    if value == custom_mode(mode) and t >= after:
                        return t
            time.sleep(0.05)
        raise AssertionError(f"never in {mode.name}: {self.modes}")

    def close(self) -> None:
        self._halt.set()
        self.join(2)
        self.client.close()


class Station(Client):
    """A ground station on the GCS link: HEARTBEAT (MAV_TYPE_GCS) at 1 Hz and, when asked, sticks at
    20 Hz; each can be stopped. `last_heartbeat_t` / `last_sticks_t`: the recorder's simulated time
    when each was last sent."""

    def __init__(self, port: int, recorder: Recorder):
        super().__init__("udpin", port)
        self.recorder = recorder
        self.heartbeats, self.sticks = threading.Event(), threading.Event()
        self.last_heartbeat_t = self.last_sticks_t = -math.inf
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        assert self.recv("HEARTBEAT", 10) is not None  # learn the autopilot's address and system id
        self.heartbeats.set()
        self._thread.start()

    def _run(self) -> None:
        next_beat = 0.0
        while not self._stop.wait(0.05):
            now = time.monotonic()
            with self._lock:
                if self.heartbeats.is_set() and now >= next_beat:
                    self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
                    self.last_heartbeat_t, next_beat = self.recorder.t, now + 1.0
                if self.sticks.is_set():
                    self.send(self.mav.manual_control_encode(self.target_system, 0, 0, 500, 0, 0))
                    self.last_sticks_t = self.recorder.t

    def stop_sending(self, what: threading.Event) -> None:
        with self._lock:  # nothing of it leaves after this returns
            what.clear()

    def set_param(self, name: str, value, param_type) -> None:
        with self._lock:
            self.send(
                self.mav.param_set_encode(
                    self.target_system, 1, name.encode(), encode_value(value, param_type), param_type
                )
            )
        assert self.recv("PARAM_VALUE", 3, lambda m: m.param_id == name) is not None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        super().close()


@pytest.fixture
def vehicle():
    """A fresh autopilot hovering in HOLD (the hover mission), a recorder on its API link and a
    station on its GCS link."""
    proc = AutopilotProcess(INSTANCE, "--realtime", "--mission", "hover")
    try:
        recorder = Recorder(proc.api_port)
        recorder.start()
        station = Station(proc.gcs_port, recorder)
        try:
            station.start()
            yield proc, recorder, station
        finally:
            station.close()
            recorder.close()
    finally:
        code = proc.stop()
    assert code == 0, "".join(proc.stderr)[-3000:]


def test_rc_loss_holds_then_lands_after_com_fail_act_t(vehicle):
    proc, recorder, station = vehicle
    station.set_param("NAV_RCL_ACT", 3, M.MAV_PARAM_TYPE_INT32)  # land
    station.set_param("COM_FAIL_ACT_T", 1.5, M.MAV_PARAM_TYPE_REAL32)
    station.sticks.set()
    time.sleep(0.5)
    ack = station.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0)  # PX4 POSCTL
    assert ack.result == M.MAV_RESULT_ACCEPTED
    t_posctl = recorder.mode_time(FlightMode.POSCTL)
    time.sleep(2.0)
    station.stop_sending(station.sticks)
    t_last = station.last_sticks_t
    t_lost = recorder.text_time("Manual control lost")
    t_hold = recorder.text_time("Failsafe: manual control lost for 0.5 s: holding 1.5 s, then landing")
    t_land = recorder.text_time("Failsafe: manual control lost: landing")
    print(f"last sticks {t_last:.3f} s, lost {t_lost:.3f} s, hold {t_hold:.3f} s, land {t_land:.3f} s")
    assert t_lost - t_last == pytest.approx(0.5, abs=0.03 + STAMP)  # COM_RC_LOSS_T
    assert t_hold == t_lost  # the same control period: the delay holds first
    assert t_land - t_hold == pytest.approx(1.5, abs=STAMP)  # COM_FAIL_ACT_T, then NAV_RCL_ACT = 3
    # the HEARTBEAT (1 Hz) shows the modes in that order
    assert t_posctl < recorder.mode_time(FlightMode.HOLD, after=t_posctl) <= recorder.mode_time(FlightMode.LAND)


def test_ground_station_loss_returns_and_regaining_does_not_undo_it(vehicle):
    proc, recorder, station = vehicle
    station.set_param("COM_DL_LOSS_T", 2, M.MAV_PARAM_TYPE_INT32)
    station.set_param("NAV_DLL_ACT", 2, M.MAV_PARAM_TYPE_INT32)  # return
    station.set_param("COM_FAIL_ACT_T", 0.0, M.MAV_PARAM_TYPE_REAL32)  # at once
    time.sleep(2.5)  # a few heartbeats in HOLD
    station.stop_sending(station.heartbeats)
    t_last = station.last_heartbeat_t
    t_lost = recorder.text_time("Connection to ground station lost")
    t_rtl = recorder.text_time("Failsafe: ground station lost for 2 s: returning")
    print(f"last heartbeat {t_last:.3f} s, lost {t_lost:.3f} s, RTL {t_rtl:.3f} s")
    assert t_lost - t_last == pytest.approx(2.0, abs=0.03 + STAMP)  # COM_DL_LOSS_T
    assert t_rtl == t_lost  # NAV_DLL_ACT = 2 at once (COM_FAIL_ACT_T = 0)
    t_rtl = recorder.mode_time(FlightMode.RTL)  # the HEARTBEAT says so (within its second)
    station.heartbeats.set()
    t_back = recorder.text_time("Data link regained")
    time.sleep(1.0)
    with recorder.lock:
        assert recorder.modes[-1][1] == custom_mode(FlightMode.RTL) and t_back > t_rtl  # still returning


# ---------------------------------------------------------------------------------------- in-process rules
def _run(autopilot, seconds: float, beat: bool = True, sticks: bool = False) -> None:
    """Step `seconds` of simulated time with GCS heartbeats at 1 Hz and/or centred sticks at 25 Hz."""
    from test_sitl_sticks import manual_control

    t_end = autopilot.state.t + seconds
    next_beat = next_sticks = autopilot.state.t
    while autopilot.state.t < t_end - 1e-9:
        if beat and autopilot.state.t >= next_beat - 1e-9:
            autopilot.failsafes.gcs_heartbeat(autopilot.state.t)
            next_beat += 1.0
        if sticks and autopilot.state.t >= next_sticks - 1e-9:
            autopilot.handle(None, manual_control())
            next_sticks += 0.04
        autopilot.step()


@pytest.mark.parametrize(
    "mode, except_mask, acts",
    [
        (FlightMode.HOLD, 0, True),
        (FlightMode.HOLD, 2, False),  # bit 1: the auto modes
        (FlightMode.LAND, 0, False),  # PX4 ignores the loss while landing
        (FlightMode.POSCTL, 7, True),  # never excepted
    ],
)
def test_data_link_loss_exceptions(mode, except_mask, acts):
    autopilot = hover_autopilot()
    for name, value in (("COM_DL_LOSS_T", 1), ("NAV_DLL_ACT", 1), ("COM_DLL_EXCEPT", except_mask)):
        assert autopilot.params.set(name, value, armed=True)[0]
    sticks = mode.manual  # POSCTL needs them (and their loss would be the other failsafe)
    _run(autopilot, 0.1, sticks=sticks)
    assert autopilot.logic.set_mode(mode)[0] == M.MAV_RESULT_ACCEPTED
    _run(autopilot, 1.5, sticks=sticks)
    serial = autopilot.logic.mode_serial
    _run(autopilot, 2.0, beat=False, sticks=sticks)
    assert (autopilot.logic.mode_serial != serial) is acts
    assert [e.cause for e in autopilot.failsafes.events] == (["ground station"] if acts else [])
    if acts:
        assert autopilot.logic.mode is FlightMode.HOLD


def test_rc_loss_rules_arming_and_user_takeover():
    autopilot = hover_autopilot()
    assert autopilot.params.set("NAV_RCL_ACT", 2, armed=True)[0]  # return
    assert autopilot.params.set("COM_FAIL_ACT_T", 2.0, armed=True)[0]
    logic = autopilot.logic
    # armed without sticks (the hover start) and sticks never sent: no failsafe
    _run(autopilot, 1.0, beat=False)
    assert logic.mode is FlightMode.HOLD and not autopilot.failsafes.events
    # sticks, POSCTL, sticks stop: hold for COM_FAIL_ACT_T; the user chooses a mode meanwhile: cleared
    _run(autopilot, 0.2, sticks=True)
    assert logic.set_mode(FlightMode.POSCTL)[0] == M.MAV_RESULT_ACCEPTED
    _run(autopilot, 1.0, sticks=True)
    _run(autopilot, 0.7)
    assert [e.action for e in autopilot.failsafes.events] == ["delay"] and logic.mode is FlightMode.HOLD
    assert logic.set_mode(FlightMode.LAND)[0] == M.MAV_RESULT_ACCEPTED  # the user's choice
    assert logic.set_mode(FlightMode.HOLD)[0] == M.MAV_RESULT_ACCEPTED
    _run(autopilot, 3.0)
    assert logic.mode is FlightMode.HOLD and [e.action for e in autopilot.failsafes.events] == ["delay"]
    # the delay runs out: the return (NAV_RCL_ACT = 2)
    _run(autopilot, 0.2, sticks=True)
    logic.set_mode(FlightMode.POSCTL)
    _run(autopilot, 0.5, sticks=True)
    _run(autopilot, 3.0)
    assert [e.action for e in autopilot.failsafes.events] == ["delay", "delay", "return"]
    assert logic.mode is FlightMode.RTL
    # excepted in the auto modes (bit 1): sticks lost in HOLD do nothing
    assert autopilot.params.set("COM_RCL_EXCEPT", 2, armed=True)[0]
    logic.set_mode(FlightMode.HOLD)
    _run(autopilot, 0.5, sticks=True)
    _run(autopilot, 2.0)
    assert len(autopilot.failsafes.events) == 3 and logic.mode is FlightMode.HOLD

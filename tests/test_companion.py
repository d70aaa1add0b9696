"""The companion process logic over real UDP MAVLink, the test playing the autopilot's lockstep loop
with the real Simulator: it flies like `fly`, answers every frame, survives bad packets."""

from __future__ import annotations

import dataclasses
import math
import socket
import threading
import time

import numpy as np
import pytest
import yaml

from bridge.errors import UserError
from bridge.flight import fly, mission_simulator, mission_vehicle, reset_to_initial
from bridge.sitl import protocol
from bridge.sitl.companion import Companion, companion_link, run
from controllers.metrics import mse
from missions import ConstantReference, load_mission
from missions.catalog import resolve_mission


@pytest.fixture(scope="module")
def short_square(tmp_path_factory):
    """ch3_square cut to 4 s, with the thesis's measurement noise on (so the seed matters)."""
    data = yaml.safe_load(resolve_mission("ch3_square").read_text())
    data["duration"] = 4.0
    data["noise"] = {"enabled": True}
    path = tmp_path_factory.mktemp("missions") / "short_square.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_mission(path)


class Peer:
    """The autopilot side of the companion link: a bound UDP socket and a MAVLink codec."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.port = self.sock.getsockname()[1]
        self.mav = protocol.new_mavlink()
        self.address = None

    def wait_heartbeat(self):
        while True:
            data, self.address = self.sock.recvfrom(65535)
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT":
                    return msg

    def send_raw(self, data: bytes):
        self.sock.sendto(data, self.address)

    def send(self, msg):
        self.send_raw(msg.pack(self.mav))

    def setpoint(self, time_usec: int):
        while True:
            data, _ = self.sock.recvfrom(65535)
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and msg.time_usec == time_usec:
                    return msg


def start_companion(peer, **kwargs):
    companion = Companion(companion_link(f"udpout:127.0.0.1:{peer.port}"), **kwargs)
    stop = threading.Event()
    thread = threading.Thread(target=run, args=(companion, stop), daemon=True)
    thread.start()
    heartbeat = peer.wait_heartbeat()
    return companion, stop, thread, heartbeat


def file_plan(mission) -> protocol.PlanStamp:
    """The plan stamp of an autopilot flying the mission file (bridge.sitl.mission_owner)."""
    source = protocol.PlanSource.FILE
    return protocol.PlanStamp(0, source, source, protocol.plan_file_id(mission.source))


def lockstep(peer, mission, vehicle, mode=protocol.FlightMode.MISSION, on_step=None):
    simulator = mission_simulator(mission, vehicle, protocol.CONTROL_PERIOD_S)
    state = reset_to_initial(simulator, mission)
    rows, refs = [], []
    plan = file_plan(mission)
    while state.t < mission.duration - 1e-9:
        mission_time = state.t if mode is protocol.FlightMode.MISSION else math.nan
        frame = protocol.state_frame(state, mode, mission_time, plan)
        for msg in protocol.encode_state_frame(peer.mav, frame):
            peer.send(msg)
        if on_step is not None:
            on_step(state)
        u = protocol.decode_setpoint(peer.setpoint(frame.time_usec), vehicle)
        sample = mission.reference.at(state.t)
        rows.append(np.r_[state.xi_L, state.x_load[5]])
        refs.append(np.r_[sample.p_d[0], sample.psi_d[0]])
        state = simulator.step(u)
        assert state.outcome is None, state.detail
    return np.array(rows), np.array(refs)


def test_companion_identity_and_url_errors():
    peer = Peer()
    companion, stop, thread, heartbeat = start_companion(peer, controller_name="stabiliser")
    try:
        assert heartbeat.type == 18 and heartbeat.autopilot == 8  # ONBOARD_CONTROLLER, AUTOPILOT_INVALID
        assert heartbeat.get_srcSystem() == 1 and heartbeat.get_srcComponent() == 191
    finally:
        stop.set()
        thread.join(5)
    with pytest.raises(UserError, match="--connect: 'tcp:127.0.0.1:5760' is not an address"):
        companion_link("tcp:127.0.0.1:5760")
    with pytest.raises(UserError, match="--connect: .* is not a number"):
        companion_link("udpout:127.0.0.1:x")
    with pytest.raises(UserError, match="--connect: .* outside 1..65535"):
        companion_link("udpout:127.0.0.1:70000")


def test_companion_flies_like_fly_with_the_same_seed(short_square):
    """The same mission, controller and seed: the lockstep flight over MAVLink and `fly` agree
    (float32 wire rounding only), MSE within 1e-5 (measured 1.2e-7)."""
    vehicle = mission_vehicle(short_square)
    peer = Peer()
    companion, stop, thread, _ = start_companion(peer, controller_name="lti-mpc", mission=short_square, seed=7)
    try:
        rows, refs = lockstep(peer, short_square, vehicle)
    finally:
        stop.set()
        thread.join(5)
    sitl = mse(rows, refs)
    flown = fly(short_square, "lti-mpc", seed=7).summary
    direct = flown["mse"]
    reported = companion.stats.summary()
    for key in ("input_limit_violations", "saturated_steps", "saturated_steps_by_input"):
        assert reported[key] == flown[key], key
    for axis in ("x", "y", "z"):
        assert sitl[axis] == pytest.approx(direct[axis], rel=1e-5), axis  # measured: 1.2e-7 (float32 wire)
    assert companion.stats.controller_errors == 0 and companion.stats.bad_frames == 0
    assert companion.stats.setpoints == companion.stats.frames == len(rows)


def test_bad_packets_do_not_stop_it_and_offboard_holds(short_square):
    vehicle = mission_vehicle(short_square)
    peer = Peer()
    companion, stop, thread, _ = start_companion(peer, controller_name="stabiliser", mission=short_square)
    sent = []

    def garbage(state):
        if len(sent) % 50 == 0:
            peer.send_raw(b"\xfd\x09garbage-not-mavlink")
            bad = protocol.state_frame(state, protocol.FlightMode.OFFBOARD)
            x = bad.x_uav.copy()
            x[0] = np.nan
            frame = protocol.StateFrame(
                bad.time_usec + 1,
                x,
                bad.x_load,
                bad.rope_length,
                bad.rope_tension,
                bad.contact_mode,
                bad.flight_mode,
                bad.mission_time_s,
            )
            for msg in protocol.encode_state_frame(peer.mav, frame):
                peer.send(msg)
        sent.append(state.t)

    try:
        lockstep(peer, short_square, vehicle, mode=protocol.FlightMode.OFFBOARD, on_step=garbage)
    finally:
        stop.set()
        thread.join(5)
    assert thread.is_alive() is False
    assert companion.stats.bad_frames == len(range(0, len(sent), 50))  # the NaN frames, every one
    assert companion.link.bad_packets >= len(sent) // 50  # the garbage
    assert isinstance(companion._reference, ConstantReference)


def test_companion_reports_the_mse_of_what_it_flew(short_square):
    """The companion's own MSE (from the truth frames, over the MISSION frames) is fly's MSE."""
    vehicle = mission_vehicle(short_square)
    peer = Peer()
    companion, stop, thread, _ = start_companion(peer, controller_name="stabiliser", mission=short_square, seed=3)
    try:
        rows, refs = lockstep(peer, short_square, vehicle)
    finally:
        stop.set()
        thread.join(5)
    reported = companion.stats.summary()["mse"]
    expected = mse(rows, refs)
    for axis in ("x", "y", "z", "psi"):
        assert reported[axis] == pytest.approx(expected[axis], rel=1e-4, abs=1e-12), axis


def test_companion_follows_the_controller_parameters(vehicle):
    """It announces its controller in TR_CTRL and rebuilds when TR_CTRL / TR_MPC_* change (not mid-flight)."""
    from bridge.sitl.params import CONTROLLER_OVERRIDES, INT32, REAL32, decode_value, encode_value
    from controllers.registry import controller_names
    from plant.simulator import Simulator

    names = controller_names()
    peer = Peer()
    companion, stop, thread, _ = start_companion(peer, controller_name="stabiliser")

    def received(kind):
        while True:
            data, _ = peer.sock.recvfrom(65535)
            found = [m for m in peer.mav.parse_buffer(data) or [] if m.get_type() == kind]
            if found:
                return found

    def value(name, v, param_type):
        peer.send(peer.mav.param_value_encode(name.encode(), encode_value(v, param_type), param_type, 13, 0))

    try:
        peer.send(peer.mav.heartbeat_encode(19, 12, 0, 0, 3))  # the autopilot shows up
        asked = set()
        wanted = {"TR_CTRL", "TR_ROPE_LEN", *CONTROLLER_OVERRIDES}  # TR_MPC_NP, _NC, _POS_ERR, ...
        while len(asked) < len(wanted):
            asked |= {m.param_id for m in received("PARAM_REQUEST_READ")}
        assert asked == wanted and "TR_MPC_POS_ERR" in wanted
        value("TR_CTRL", names.index("ltv-mpc"), INT32)  # the autopilot's default differs: the companion sets it
        announced = received("PARAM_SET")[0]
        assert announced.param_id == "TR_CTRL"
        assert decode_value(announced.param_value, INT32) == names.index("stabiliser")
        value("TR_CTRL", names.index("stabiliser"), INT32)  # the echo of the set: no change
        value("TR_MPC_NP", 100, INT32)
        value("TR_MPC_NC", 10, INT32)
        value("TR_MPC_POS_ERR", 1.0, REAL32)
        value("TR_MPC_ANG_ERR", 0.8, REAL32)  # a default, as float32 carries it: no override
        # a user sets TR_CTRL = lti-mpc-short and N_p = 5: rebuilt at the next frame outside MISSION/OFFBOARD
        value("TR_CTRL", names.index("lti-mpc-short"), INT32)
        value("TR_MPC_NP", 5, INT32)
        deadline = time.monotonic() + 5
        while companion._rebuild is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert companion.controller_name == "stabiliser"  # not before a frame outside the companion's modes
        state = Simulator(vehicle).reset_hover((0.0, 0.0, 2.0), 0.0)
        frame = protocol.state_frame(state, protocol.FlightMode.HOLD)
        for msg in protocol.encode_state_frame(peer.mav, frame):
            peer.send(msg)
        peer.setpoint(frame.time_usec)
        assert companion.controller_name == "lti-mpc-short"
        assert companion.controller.tuning.N_p == 5 and companion.controller.tuning.N_c == 1
        assert companion._overrides == {"N_p": 5}
        # the plant's rope changed (the autopilot takes TR_ROPE_LEN on the ground): the model follows
        value("TR_CTRL", names.index("stabiliser"), INT32)
        value("TR_ROPE_LEN", 1.3, REAL32)
        time.sleep(0.3)
        frame = protocol.state_frame(state, protocol.FlightMode.HOLD)
        frame = dataclasses.replace(frame, time_usec=frame.time_usec + 12000)
        for msg in protocol.encode_state_frame(peer.mav, frame):
            peer.send(msg)
        peer.setpoint(frame.time_usec)
    finally:
        stop.set()
        thread.join(30)
    assert companion.controller_name == "stabiliser"
    assert companion.vehicle.l == pytest.approx(1.3) and companion.controller.vehicle.l == pytest.approx(1.3)


def test_a_controller_that_raises_does_not_stop_it(short_square, monkeypatch):
    """Every 10th step the controller raises: the previous command is sent, the error counted."""
    import dataclasses

    from controllers import registry
    from controllers.stabiliser import Stabiliser

    class Flaky(Stabiliser):
        calls = 0

        def update(self, t, measurement, reference=None):
            Flaky.calls += 1
            if Flaky.calls % 10 == 0:
                raise RuntimeError("solver failed")
            return super().update(t, measurement, reference)

    monkeypatch.setitem(
        registry.REGISTRY,
        "flaky",
        dataclasses.replace(registry.REGISTRY["stabiliser"], name="flaky", factory=lambda v, o, obs: Flaky(v)),
    )
    vehicle = mission_vehicle(short_square)
    peer = Peer()
    companion, stop, thread, _ = start_companion(peer, controller_name="flaky", mission=short_square)
    try:
        rows, refs = lockstep(peer, short_square, vehicle)
    finally:
        stop.set()
        thread.join(5)
    assert companion.stats.controller_errors == Flaky.calls // 10 > 30
    assert companion.stats.setpoints == companion.stats.frames == len(rows)
    assert max(mse(rows, refs)[a] for a in ("x", "y", "z")) < 0.01  # it still flew the mission


def test_the_companion_counts_the_limits_it_hits_as_fly_does(tmp_path):
    """Pushed down by 15 N (more than the thrust can carry), the hover saturates: the companion's
    summary counts the same requests beyond the limits and saturated steps as `fly` (lti-mpc with the
    thesis's hard state rows, whose infeasible QPs fall back beyond the thrust limit: 7, 26; with the
    default soft rows no request leaves the limits, tests/test_limit_metrics.py)."""
    data = yaml.safe_load(resolve_mission("hover").read_text())
    data["duration"] = 0.6
    data["controller_overrides"] = {"soft_state_constraints": False}
    data["disturbance"] = [{"kind": "constant", "body": "uav", "force": [0.0, 0.0, -15.0]}]
    path = tmp_path / "pushed.yaml"
    path.write_text(yaml.safe_dump(data))
    pushed = load_mission(path)
    peer = Peer()
    companion, stop, thread, _ = start_companion(peer, controller_name="lti-mpc", mission=pushed, seed=0)
    try:
        lockstep(peer, pushed, mission_vehicle(pushed))
    finally:
        stop.set()
        thread.join(5)
    reported, flown = companion.stats.summary(), fly(pushed, "lti-mpc", seed=0).summary
    assert flown["saturated_steps"] > 0 and flown["input_limit_violations"] > 0
    for key in ("input_limit_violations", "saturated_steps", "saturated_steps_by_input"):
        assert reported[key] == flown[key], key

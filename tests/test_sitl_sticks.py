"""Sticks (MANUAL_CONTROL) flying POSCTL and ALTCTL with the built-in stabiliser, on the real plant
stepped in-process (no links, no pacing), and the COM_RC_IN_MODE gating.

Known answers: a stick deflection s gives the velocity MPC_VEL_MANUAL * (s - MAN_DEADZONE) /
(1 - MAN_DEADZONE) along the heading (PX4's stick shaping), full throttle climbs at
MPC_Z_VEL_MAX_UP, the yaw stick turns at MPC_MAN_Y_MAX; POSCTL holds its position against a steady
push, ALTCTL holds only its altitude and drifts with it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from bridge.sitl.autopilot import Autopilot, AutopilotConfig
from bridge.sitl.manual_control import dead_zone, decode
from bridge.sitl.protocol import FlightMode, new_mavlink
from missions import load_mission, resolve_mission
from plant.coordinates import UAV

T_S = 0.012


def manual_control(x=0, y=0, z=500, r=0, target=0, source=(255, 190)):
    """A MANUAL_CONTROL as it arrives from a ground station (packed and parsed: it has a header)."""
    sender = new_mavlink(source[1], source[0])
    buf = sender.manual_control_encode(target, x, y, z, r, 0).pack(sender)
    return new_mavlink().parse_buffer(buf)[0]


class Pilot:
    """Steps an autopilot and sends the same sticks every 40 ms of simulated time (QGroundControl's
    virtual joystick sends at 25 Hz)."""

    def __init__(self, autopilot: Autopilot):
        self.ap = autopilot
        self.sticks = {}
        self._next = -math.inf

    def fly(self, seconds: float, **sticks) -> list:
        self.sticks = sticks
        states = []
        t_end = self.ap.state.t + seconds
        while self.ap.state.t < t_end - 1e-9:
            if self.ap.state.t >= self._next - 1e-9:
                self.ap.handle(None, manual_control(**self.sticks))
                self._next = self.ap.state.t + 0.04
            self.ap.step()
            assert self.ap.state.outcome is None, self.ap.state.detail
            states.append(self.ap.state)
        return states


def hover_autopilot(tmp_path=None, push_east_n: float = 0.0, push_start_s: float = 0.0) -> Autopilot:
    """The hover mission (armed, HOLD, B at 2 m), optionally with a constant eastward force on the aircraft."""
    path = resolve_mission("hover")
    if push_east_n:
        data = yaml.safe_load(path.read_text())
        data["disturbance"] = [
            {"kind": "constant", "body": "uav", "force": [push_east_n, 0.0, 0.0], "start": push_start_s}
        ]
        data["name"] = "hover_pushed"
        path = tmp_path / "hover_pushed.yaml"
        path.write_text(yaml.safe_dump(data))
    autopilot = Autopilot(AutopilotConfig(mission=load_mission(path)))
    assert autopilot.logic.armed and autopilot.logic.mode is FlightMode.HOLD
    return autopilot


def _velocity(states) -> np.ndarray:
    return np.mean([s.x_uav[UAV.qdots("x", "y", "z")] for s in states], axis=0)


def test_decoding_and_dead_zone():
    sticks = decode(manual_control(x=1000, y=-500, z=1000, r=250))
    assert (sticks.forward, sticks.right, sticks.throttle, sticks.yaw) == (1.0, -0.5, 1.0, 0.25)
    assert decode(manual_control(z=0)).throttle == -1.0 and decode(manual_control(z=500)).throttle == 0.0
    assert decode(manual_control(x=32767)).forward == 0.0  # INT16_MAX: axis invalid
    assert dead_zone(0.05, 0.1) == 0.0 and dead_zone(1.0, 0.1) == 1.0 and dead_zone(-0.55, 0.1) == pytest.approx(-0.5)


def test_posctl_sticks_are_velocity_setpoints():
    autopilot = hover_autopilot()
    pilot = Pilot(autopilot)
    logic = autopilot.logic
    assert logic.set_mode(FlightMode.POSCTL)[0] == M.MAV_RESULT_DENIED  # no sticks yet: PX4 refuses the mode
    pilot.fly(0.2)  # centred sticks
    assert logic.set_mode(FlightMode.POSCTL)[0] == M.MAV_RESULT_ACCEPTED
    psi0 = float(autopilot.state.x_uav[UAV.q("psi")])
    start = autopilot.state.xi_B.copy()
    # half stick forward: v = MPC_VEL_MANUAL * (0.5 - 0.1) / 0.9 along the heading (psi0, ENU)
    states = pilot.fly(6.0, x=500)
    v_expected = float(autopilot.params["MPC_VEL_MANUAL"]) * (0.5 - 0.1) / 0.9
    v = _velocity(states[-100:])
    assert v[:2] == pytest.approx(v_expected * np.array([math.cos(psi0), math.sin(psi0)]), abs=0.03)
    assert abs(v[2]) < 0.02
    # centred: it stops and holds where the reference stopped
    pilot.fly(4.0)
    held = autopilot.state.xi_B.copy()
    pilot.fly(3.0)
    assert np.linalg.norm(autopilot.state.xi_B - held) < 0.03
    assert held[2] == pytest.approx(start[2], abs=0.05)
    # full throttle: climb at MPC_Z_VEL_MAX_UP; half throttle down: descend at (0.5 - 0.1)/0.9 MPC_Z_VEL_MAX_DN
    states = pilot.fly(4.0, z=1000)
    assert _velocity(states[-100:])[2] == pytest.approx(float(autopilot.params["MPC_Z_VEL_MAX_UP"]), abs=0.03)
    pilot.fly(2.0)
    states = pilot.fly(4.0, z=250)
    assert _velocity(states[-100:])[2] == pytest.approx(
        -float(autopilot.params["MPC_Z_VEL_MAX_DN"]) * 0.4 / 0.9, abs=0.03
    )
    # yaw stick half right: clockwise (psi decreasing) at MPC_MAN_Y_MAX * 0.4 / 0.9
    pilot.fly(2.0)
    states = pilot.fly(3.0, r=500)
    rate = np.mean([s.x_uav[UAV.qdot("psi")] for s in states[-80:]])
    assert rate == pytest.approx(-math.radians(float(autopilot.params["MPC_MAN_Y_MAX"])) * 0.4 / 0.9, abs=0.03)
    assert logic.mode is FlightMode.POSCTL


def test_altctl_holds_the_altitude_not_the_position(tmp_path):
    """A steady 0.3 N push east from t = 1 s: POSCTL stays put (integral action on the position), ALTCTL
    is pushed away (it controls the velocity only) and keeps its altitude in both cases."""
    drift = {}
    for mode in (FlightMode.POSCTL, FlightMode.ALTCTL):
        autopilot = hover_autopilot(tmp_path, push_east_n=0.3, push_start_s=1.0)
        pilot = Pilot(autopilot)
        pilot.fly(0.1)
        assert autopilot.logic.set_mode(mode)[0] == M.MAV_RESULT_ACCEPTED
        start = autopilot.state.xi_B.copy()
        pilot.fly(12.0)
        drift[mode] = autopilot.state.xi_B - start
        assert abs(drift[mode][2]) < 0.05, mode
    assert np.linalg.norm(drift[FlightMode.POSCTL][:2]) < 0.05
    assert drift[FlightMode.ALTCTL][0] > 0.3  # downwind
    print({m.name: np.round(d, 3).tolist() for m, d in drift.items()})


def test_sticks_land_and_disarm():
    autopilot = hover_autopilot()
    pilot = Pilot(autopilot)
    pilot.fly(0.1)
    autopilot.logic.set_mode(FlightMode.ALTCTL)
    states = pilot.fly(12.0, z=0)  # full down: MPC_Z_VEL_MAX_DN (0.5 m/s, below the 1 m/s touchdown limit)
    touchdown = next(k for k, s in enumerate(states) if s.uav_on_ground)
    assert -min(s.x_uav[UAV.qdot("z")] for s in states[:touchdown]) < 1.0
    pilot.fly(3.0, z=0)
    assert not autopilot.logic.armed  # COM_DISARM_LAND after touchdown


@pytest.mark.parametrize(
    "rc_in_mode, second_source_taken, taken",
    [(0, False, False), (1, True, True), (2, True, True), (3, False, True), (4, False, False)],
)
def test_com_rc_in_mode_gates_manual_control(rc_in_mode, second_source_taken, taken):
    autopilot = hover_autopilot()
    assert autopilot.params.set("COM_RC_IN_MODE", rc_in_mode, armed=True)[0]
    manual = autopilot.manual
    autopilot.handle(None, manual_control(x=300, source=(255, 190)))
    assert manual.fresh(autopilot.state.t) is taken
    autopilot.handle(None, manual_control(x=900, source=(254, 190)))  # another ground station
    assert (manual.sticks.forward == 0.9) is second_source_taken
    result = autopilot.logic.set_mode(FlightMode.POSCTL)[0]
    assert result == (M.MAV_RESULT_ACCEPTED if taken else M.MAV_RESULT_DENIED)
    assert manual.receive(manual_control(target=autopilot.system_id + 1), autopilot.state.t) == "for another system"

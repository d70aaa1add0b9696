"""The companion-link contract: state frames and setpoints survive the wire (pymavlink packing)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bridge.frames import (
    body_rates_from_euler_rates,
    euler_rates_from_body_rates,
    quaternion_ned,
    quaternion_to_attitude,
    velocity_enu_to_frd,
    velocity_frd_to_enu,
)
from bridge.sitl import protocol as p
from plant.coordinates import LOAD, UAV
from plant.rotations import euler_rate_matrix, rot_zyx, wrap_angle
from plant.vehicle import load_vehicle


def test_euler_rate_conversions(rng):
    for _ in range(50):
        phi, theta, psi = rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
        eta_dot = rng.normal(size=3)
        pqr = body_rates_from_euler_rates(phi, theta, eta_dot)
        assert np.allclose(euler_rates_from_body_rates(phi, theta, pqr), eta_dot)
        # known answer: omega^B from R^T R_dot (numerical derivative of R), FLU -> FRD
        h = 1e-6
        eta = np.array([phi, theta, psi])
        R_dot = (rot_zyx(*(eta + h * eta_dot)) - rot_zyx(*(eta - h * eta_dot))) / (2 * h)
        S = rot_zyx(*eta).T @ R_dot
        omega_flu = np.array([S[2, 1], S[0, 2], S[1, 0]])
        assert np.allclose(pqr, omega_flu * [1, -1, -1], atol=1e-6)
    # level, pure yaw rate about z up: r (about z down) has the opposite sign
    assert np.allclose(body_rates_from_euler_rates(0, 0, [0, 0, 0.5]), [0, 0, -0.5])
    assert np.allclose(euler_rate_matrix(0, 0), np.eye(3))


def test_velocity_and_quaternion_conversions(rng):
    # facing north (psi = pi/2), moving north: forward in FRD
    assert np.allclose(velocity_enu_to_frd(0, 0, np.pi / 2, [0, 1, 0]), [1, 0, 0], atol=1e-12)
    assert np.allclose(velocity_enu_to_frd(0, 0, 0, [0, 0, 1]), [0, 0, -1])  # climbing: -z in FRD
    for _ in range(20):
        eta = rng.uniform(-1, 1, size=3)
        v = rng.normal(size=3)
        assert np.allclose(velocity_frd_to_enu(*eta, velocity_enu_to_frd(*eta, v)), v)
        assert np.allclose(wrap_angle(quaternion_to_attitude(quaternion_ned(*eta)) - eta), 0, atol=1e-10)


def test_yaw_conversions():
    from bridge.frames import attitude_to_ned, psi_from_yaw_ned, yaw_ned_from_psi

    for psi in np.linspace(-3.1, 3.1, 13):
        assert yaw_ned_from_psi(psi) == pytest.approx(attitude_to_ned(0.0, 0.0, psi)[2])
        assert psi_from_yaw_ned(yaw_ned_from_psi(psi)) == pytest.approx(psi)
    assert yaw_ned_from_psi(0.0) == pytest.approx(np.pi / 2)  # facing east
    assert psi_from_yaw_ned(0.0) == pytest.approx(np.pi / 2)  # facing north


def test_custom_modes():
    assert p.custom_mode(p.FlightMode.HOLD) == (4 << 16) | (3 << 24)
    assert p.custom_mode(p.FlightMode.OFFBOARD) == 6 << 16
    for mode in p.FlightMode:
        assert p.flight_mode_of_px4(*p.decode_custom_mode(p.custom_mode(mode))) is mode
    assert p.flight_mode_of_px4(4, 0) is p.FlightMode.MISSION
    assert p.flight_mode_of_px4(1, 0) is None  # MANUAL: not supported


def _numbers(ports):
    return (
        ports.gcs_remote.port,
        ports.gcs_local.port,
        ports.api_remote.port,
        ports.api_local.port,
        ports.companion.port,
    )


def test_ports_follow_px4s_multi_vehicle_layout():
    """px4-rc.mavlink: GCS link to 14550 from 18570+I for every instance, API 14540+I from 14580+I, API
    of instances above 9 to 14549; rcS: MAV_SYS_ID = 1 + I."""
    assert _numbers(p.Ports.for_instance(0)) == (14550, 18570, 14540, 14580, 14600)
    assert _numbers(p.Ports.for_instance(2)) == (14550, 18572, 14542, 14582, 14602)
    assert _numbers(p.Ports.for_instance(9)) == (14550, 18579, 14549, 14589, 14609)
    assert _numbers(p.Ports.for_instance(10)) == (14550, 18580, 14549, 14590, 14610)  # not 14550: the GCS port
    assert _numbers(p.Ports.for_instance(3, gcs_port=15000))[0] == 15000
    # the old layout's flaw: instance I's GCS port was instance I+10's API port
    for i in range(30):
        assert p.Ports.for_instance(i + 10).api_remote != p.Ports.for_instance(i).gcs_remote
    assert [p.system_id_for_instance(i) for i in (0, 1, 2, 249, 250, 251, 1890)] == [1, 2, 3, 250, 1, 2, 141]


def test_check_ports_names_the_clash():
    twenty = {f"instance {i}": p.Ports.for_instance(i) for i in range(20)}
    assert p.check_ports(twenty) is None
    clash = p.check_ports({**twenty, "instance 20": p.Ports.for_instance(20)})
    assert clash == "instance 20 and instance 0 both listen on port 14600"  # API local 14580+20 = companion 14600
    bad_remote = dataclasses.replace(p.Ports.for_instance(1), api_remote=p.Endpoint("127.0.0.1", 14580))
    assert "sends to port 14580, where instance 0 listens" in p.check_ports(
        {"instance 0": twenty["instance 0"], "x": bad_remote}
    )


def _pack_unpack(mav, msg):
    buf = msg.pack(mav)
    out = p.new_mavlink(p.COMPANION_COMPONENT_ID).parse_buffer(buf)
    assert len(out) == 1
    return out[0]


def test_state_frame_round_trip(rng):
    mav = p.new_mavlink()
    x_uav = rng.normal(scale=0.3, size=UAV.n_x)
    x_uav[UAV.qs("x", "y", "z")] = [12.0, -3.5, 4.25]
    x_load = rng.normal(size=LOAD.n_x)
    frame = p.StateFrame(p.time_usec_of(123.456), x_uav, x_load, 1.0, 4.9, "tethered", p.FlightMode.MISSION, 3.5)
    odo, dbg = (_pack_unpack(mav, m) for m in p.encode_state_frame(mav, frame))
    assert odo.time_usec == dbg.time_usec == 123456000
    back = p.decode_state_frame(odo, dbg)
    assert np.allclose(back.x_uav, x_uav, rtol=1e-5, atol=1e-6)
    assert np.allclose(back.x_load, x_load, rtol=1e-6, atol=1e-6)
    assert (back.contact_mode, back.flight_mode, back.mission_time_s) == ("tethered", p.FlightMode.MISSION, 3.5)
    assert back.rope_length == pytest.approx(1.0) and back.rope_tension == pytest.approx(4.9, rel=1e-6)
    assert math.isnan(odo.pose_covariance[0]) and odo.frame_id == 1 and odo.child_frame_id == 12


def test_setpoint_round_trip():
    vehicle = load_vehicle()
    mav = p.new_mavlink(p.COMPANION_COMPONENT_ID)
    u = np.array([7.5, 15.0, -2.0, 0.5])
    msg = _pack_unpack(mav, p.encode_setpoint(mav, 12000, u, vehicle))
    assert np.allclose(msg.controls[:4], [0.5, 1.0, -1.0, 0.25]) and msg.time_usec == 12000
    assert np.allclose(p.decode_setpoint(msg, vehicle), u)
    bad = _pack_unpack(mav, p.encode_setpoint(mav, 12000, [np.nan, 1, 0, 0], vehicle))
    with pytest.raises(p.BadPacket):
        p.decode_setpoint(bad, vehicle)


def test_fast_geodetic_matches_pymap3d(rng):
    from bridge.sitl.streams import GeodeticConverter
    from missions.geodesy import LocalFrame

    for home in ((-19.8697, -43.9640, 800.0), (52.0, 4.3, -3.0), (-89.0, 179.0, 4000.0)):
        frame, fast = LocalFrame(*home), GeodeticConverter(LocalFrame(*home))
        for east, north, up in rng.uniform(-2000, 2000, size=(20, 3)):
            lat, lon, alt = (float(v) for v in frame.to_geodetic(east, north, up))
            f_lat, f_lon, f_alt = fast.to_geodetic(east, north, up)
            assert abs(f_lat - lat) < 1e-9 and abs(f_lon - lon) < 1e-9 and abs(f_alt - alt) < 1e-6


def test_controller_parameters_are_chapter3_overrides(vehicle):
    """TR_MPC_* parameters map onto Chapter3Tuning fields; the weights scale Q's positions and R."""
    import dataclasses

    from bridge.sitl.params import ParamStore, autopilot_params, controller_overrides
    from controllers.registry import controller_names
    from controllers.tracking.tuning import Chapter3Tuning

    store = ParamStore(autopilot_params(vehicle, controller_names(), "lti-mpc"))
    assert controller_overrides(store) == {}
    assert store.set("TR_MPC_QPOS", 2.0, armed=False)[0] and store.set("TR_MPC_NP", 50, armed=False)[0]
    overrides = controller_overrides(store)
    assert overrides == {"position_weight": 2.0, "N_p": 50}
    fields = {f.name for f in dataclasses.fields(Chapter3Tuning)}
    assert set(overrides) <= fields
    from controllers.linear.augmented import IncrementalLayout
    from plant.coordinates import LOAD as LOAD_COORDS

    layout = IncrementalLayout(LOAD_COORDS, ("x_L", "y_L", "z_L", "psi_L"))
    u_eq = np.array([10.0, 10.0, 0.0, 0.0])
    Q1, R1 = Chapter3Tuning().weights(u_eq, layout)
    Q2, R2 = dataclasses.replace(Chapter3Tuning(), position_weight=2.0, input_weight=3.0).weights(u_eq, layout)
    assert np.allclose(np.diag(Q2)[:3], 2 * np.diag(Q1)[:3]) and np.allclose(np.diag(Q2)[3:-4], np.diag(Q1)[3:-4])
    assert np.allclose(R2, 3 * R1) and np.allclose(np.diag(Q2)[-4:], 3 * np.diag(Q1)[-4:])

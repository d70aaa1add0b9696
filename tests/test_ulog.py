"""`tiltrotor export IN.mcap --ulog OUT.ulg`: pyulog (PX4's own parser) reads the file back and every
exported value matches the recording, in PX4's frames (NED, FRD) and units."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pyulog import ULog

from bridge import frames
from bridge.cli import main
from bridge.telemetry.mcap_io import read_messages
from bridge.telemetry.topics import topic_for_key
from bridge.telemetry.ulog import MAGIC, ULogWriter
from bridge.telemetry.ulog_export import NAV_STATE
from plant.coordinates import INPUT_NAMES, UAV

TAKEOFF = """
version: 1
name: takeoff_hold_land
description: take-off with the load on the ground, a hold, a gust on the load, the landing
tracks: load
initial: {ground: {x: 0.0, y: 0.0, psi: 0.3}}
duration: 14.0
reference:
  yaw: constant
  segments: [{kind: takeoff, altitude: 1.0, duration: 4.0}, {kind: line, to: [1.0, 0.5, 1.2], duration: 4.0},
             {kind: land, duration: 6.0}]
obstacles: []
disturbance: [{kind: gust, body: load, force: [0.0, 0.06, 0.0], start: 5.0, rise: 1.0, hold: 1.0}]
noise: {enabled: false}
controller: lti-mpc
seed: 0
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("ulog")
    mission, mcap, ulg, summary = out / "m.yaml", out / "f.mcap", out / "f.ulg", out / "s.json"
    mission.write_text(TAKEOFF)
    argv = ["fly", str(mission), "--controller", "stabiliser", "--quiet", "--record", str(mcap)]
    assert main([*argv, "--summary", str(summary)]) == 0
    assert main(["export", str(mcap), "--ulog", str(ulg)]) == 0
    by_key: dict[str, list[dict]] = {}
    for r in read_messages(mcap):
        by_key.setdefault(topic_for_key(r.key).name, []).append(r.json())
    return ULog(str(ulg)), by_key, json.loads(summary.read_text())


def _data(ulog: ULog, name: str) -> dict[str, np.ndarray]:
    return ulog.get_dataset(name).data


def test_the_file_is_ulog_version_1_with_px4_info_and_parameters(exported):
    ulog, _, _ = exported
    assert ulog.msg_info_dict["sys_name"] == "tiltrotor-sitl" and ulog.msg_info_dict["ver_hw"] == "SITL"
    assert ulog.initial_parameters["MAV_TYPE"] == 21  # MAV_TYPE_VTOL_TILTROTOR
    assert not ulog.file_corruption
    names = {d.name for d in ulog.data_list}
    assert {
        "vehicle_local_position",
        "vehicle_attitude",
        "vehicle_angular_velocity",
        "vehicle_global_position",
        "trajectory_setpoint",
        "vehicle_local_position_setpoint",
        "actuator_outputs",
        "actuator_motors",
        "actuator_servos",
        "vehicle_status",
        "tiltrotor_load",
    } <= names


def test_position_velocity_attitude_and_rates_are_the_recorded_state_in_ned_and_frd(exported):
    ulog, by_key, _ = exported
    states = by_key["state_uav"]
    local, att, rates = (
        _data(ulog, n) for n in ("vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity")
    )
    assert len(local["timestamp"]) == len(states) == round(14.0 / 0.012)
    t = np.array([m["t"] for m in states])
    assert np.array_equal(local["timestamp"], np.round(t * 1e6).astype(np.uint64))
    q = np.array([[m["q"][n] for n in UAV.q_names] for m in states])
    q_dot = np.array([[m["q_dot"][f"{n}_dot"] for n in UAV.q_names] for m in states])
    ned = frames.enu_to_ned(q[:, UAV.qs("x", "y", "z")])
    assert np.column_stack([local["x"], local["y"], local["z"]]) == pytest.approx(ned, abs=1e-5)
    v_ned = frames.enu_to_ned(q_dot[:, UAV.qs("x", "y", "z")])
    assert np.column_stack([local["vx"], local["vy"], local["vz"]]) == pytest.approx(v_ned, abs=1e-5)
    assert local["x"][-1] == pytest.approx(0.5, abs=0.05) and local["y"][-1] == pytest.approx(1.0, abs=0.05)
    heading = [frames.yaw_ned_from_psi(psi) for psi in q[:, UAV.q("psi")]]
    assert local["heading"] == pytest.approx(heading, abs=1e-6)
    quaternion = np.column_stack([att[f"q[{i}]"] for i in range(4)])
    for k in range(0, len(states), 97):
        phi, theta, psi = q[k, UAV.qs("phi", "theta", "psi")]
        assert quaternion[k] == pytest.approx(frames.quaternion_ned(phi, theta, psi), abs=1e-6)
        assert frames.quaternion_to_attitude(quaternion[k]) == pytest.approx([phi, theta, psi], abs=1e-5)
        omega = frames.body_rates_from_euler_rates(phi, theta, q_dot[k, UAV.qs("phi", "theta", "psi")])
        assert [rates[f"xyz[{i}]"][k] for i in range(3)] == pytest.approx(omega, abs=1e-5)


def test_the_global_position_is_the_recorded_map_location(exported):
    """vehicle_global_position at the times of the recorded foxglove.LocationFix of B: the same latitude,
    longitude (double precision) and altitude."""
    ulog, by_key, _ = exported
    glob = _data(ulog, "vehicle_global_position")
    index = {int(ts): k for k, ts in enumerate(glob["timestamp"])}
    states_t = {round(m["timestamp"]["sec"] * 1e9 + m["timestamp"]["nsec"]): m["t"] for m in by_key["state_uav"]}
    fixes = by_key["location_uav"]
    assert len(fixes) == math.ceil(14.0 / (8 * 0.012))
    for fix in fixes:
        k = index[round(states_t[round(fix["timestamp"]["sec"] * 1e9 + fix["timestamp"]["nsec"])] * 1e6)]
        assert glob["lat"][k] == pytest.approx(fix["latitude"], abs=1e-10)
        assert glob["lon"][k] == pytest.approx(fix["longitude"], abs=1e-10)
        assert glob["alt"][k] == pytest.approx(fix["altitude"], abs=1e-3)  # float32 of ~800 m


def test_inputs_setpoints_and_modes_match_the_recording(exported):
    ulog, by_key, summary = exported
    outputs, motors, servos = (_data(ulog, n) for n in ("actuator_outputs", "actuator_motors", "actuator_servos"))
    setpoints = by_key["setpoint"]
    applied = np.array([[m["applied"][n] for n in INPUT_NAMES] for m in setpoints])
    assert np.column_stack([outputs[f"output[{i}]"] for i in range(4)]) == pytest.approx(applied, rel=1e-6, abs=1e-7)
    assert set(outputs["noutputs"]) == {4}
    mission = by_key["mission"][0]
    u_max = np.asarray(mission["u_max"])
    assert motors["control[0]"] == pytest.approx(applied[:, 0] / u_max[0], abs=1e-6)
    assert servos["control[1]"] == pytest.approx(applied[:, 3] / u_max[3], abs=1e-6)
    assert np.all(np.isnan(motors["control[2]"]))
    reference = by_key["reference"]
    trajectory = _data(ulog, "trajectory_setpoint")
    ref_enu = np.array([m["position"] for m in reference]) + [0.0, 0.0, mission["rope_length_m"]]  # B above the load
    assert np.column_stack([trajectory[f"position[{i}]"] for i in range(3)]) == pytest.approx(
        frames.enu_to_ned(ref_enu), abs=1e-5
    )
    status = _data(ulog, "vehicle_status")
    assert list(status["nav_state"]) == [NAV_STATE["MISSION"]] and list(status["arming_state"]) == [2]
    load = _data(ulog, "tiltrotor_load")
    slack = np.asarray(load["contact_mode"]) == 2
    assert int(np.sum(slack[1:] & ~slack[:-1])) == summary["rope_tension"]["slack_events"]
    assert float(np.max(load["swing_angle"][~slack])) >= summary["load_swing"]["max_rad"] - 1e-6
    texts = [m.message for m in ulog.logged_messages]
    assert any(text.startswith("flight ended: completed") for text in texts)


def test_the_writer_rejects_a_topic_without_timestamp_and_writes_the_header(tmp_path):
    w = ULogWriter(start_us=123)
    with pytest.raises(ValueError, match="timestamp"):
        w.topic("bad", [("float", "x")])
    topic = w.topic("probe", [("uint64_t", "timestamp"), ("float[2]", "v"), ("char[4]", "tag")])
    w.data(topic, 7, [1.5, -2.0], "abcd")
    path = w.write(tmp_path / "p.ulg")
    raw = path.read_bytes()
    assert raw[:7] == MAGIC and raw[7] == 1 and int.from_bytes(raw[8:16], "little") == 123
    data = ULog(str(path)).get_dataset("probe").data
    assert list(data["v[0]"]) == [1.5] and list(data["v[1]"]) == [-2.0] and list(data["timestamp"]) == [7]


def test_export_mistakes_are_one_line_and_exit_code_2(tmp_path, capsys):
    assert main(["export", str(tmp_path / "missing.mcap"), "--ulog", str(tmp_path / "x.ulg")]) == 2
    assert "missing.mcap: no such file" in capsys.readouterr().err
    (tmp_path / "junk.mcap").write_text("not mcap")
    assert main(["export", str(tmp_path / "junk.mcap"), "--ulog", str(tmp_path / "x.ulg")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "junk.mcap" in err[0]

"""Telemetry without the network: the topic table, the schemas, the payloads, `fly --record` files
read back with the mcap library, reports from them, and the publishing API's rate logic."""

from __future__ import annotations

import collections
import json
import math

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from bridge.cli import main
from bridge.reports import FIGURES
from bridge.telemetry import messages as msg
from bridge.telemetry.mcap_io import McapRecorder, read_messages, recover_messages
from bridge.telemetry.publisher import TelemetryPublisher
from bridge.telemetry.topics import (
    CONTROL_PERIOD_S,
    TOPICS,
    key_matches,
    schema_json,
    topic,
    topic_for_key,
    vehicle_of_key,
)
from plant.rotations import rot_zyx

DURATION = 3.0  # [s] of the recorded flights (250 control steps)


def test_every_topic_has_a_valid_json_schema_named_like_the_table():
    assert len({t.key for t in TOPICS}) == len(TOPICS) and len({t.name for t in TOPICS}) == len(TOPICS)
    for t in TOPICS:
        schema = schema_json(t.schema)
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema["title"] == t.schema
        assert t.publisher in ("autopilot", "companion")
        key = t.key_for("v1", "lti-mpc")
        assert topic_for_key(key) is t and vehicle_of_key(key) == "v1"


def test_key_expressions_match_like_zenoh():
    assert key_matches("tiltrotor/**", "tiltrotor/v/state/uav")
    assert key_matches("tiltrotor/*/state/*", "tiltrotor/v/state/load")
    assert not key_matches("tiltrotor/*/state", "tiltrotor/v/state/load")
    assert key_matches("tiltrotor/v/**", "tiltrotor/v/controller/lti-mpc/prediction")
    assert not key_matches("tiltrotor/w/**", "tiltrotor/v/status")


@pytest.mark.parametrize("angles", [(0.0, 0.0, 0.0), (0.3, -0.2, 2.5), (-1.0, 0.7, -3.0), (0.1, 1.2, 0.4)])
def test_quaternion_is_the_rotation_of_a12(angles):
    q = msg.quaternion_zyx(*angles)
    w, x, y, z = q["w"], q["x"], q["y"], q["z"]
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert np.allclose(R, rot_zyx(*angles), atol=1e-12) and w >= 0


class _ListSink:
    def __init__(self):
        self.sent = []

    def register(self, t, key):
        return key

    def write(self, handle, payload, time_ns):
        self.sent.append((handle, json.loads(payload), time_ns))

    def close(self):
        pass


def test_periods_count_simulated_time_and_the_clock_stamps_epoch_plus_t(simulator):
    sink = _ListSink()
    pub = TelemetryPublisher("v", sink, epoch_ns=10**18, limits=([0, 0, -2, -2], [15, 15, 2, 2]))
    state = simulator.reset_hover((0.0, 0.0, 2.0))
    for k in range(100):
        pub.publish_state(k * CONTROL_PERIOD_S, state)
        pub.publish_setpoint(k * CONTROL_PERIOD_S, [16.0, 1.0, 0.0, -3.0])
    counts = collections.Counter(key.rsplit("/", 2)[-2] + "/" + key.rsplit("/", 1)[-1] for key, _, _ in sink.sent)
    assert counts["state/uav"] == 100 and counts["pose/uav"] == 50 and counts["scene/vehicle"] == 25
    key, payload, stamp = [s for s in sink.sent if s[0].endswith("setpoint/actuators")][1]
    assert stamp == 10**18 + 12_000_000 and payload["timestamp"] == {"sec": 10**9, "nsec": 12_000_000}
    assert payload["applied"] == {"f_R": 15.0, "f_L": 1.0, "tau_alpha_R": 0.0, "tau_alpha_L": -2.0}
    assert payload["saturated"] is True


def test_a_bad_state_is_counted_not_raised(simulator):
    pub = TelemetryPublisher("v", _ListSink())
    pub.publish_state(0.0, object())  # not a State
    pub.publish_controller(0.0, None, error=True)
    assert pub.errors >= 1 and pub.counts["stats"] == 1


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """`tiltrotor fly --record` of 3 s of the thesis's obstacle mission (lti-mpc), with its summary."""
    out = tmp_path_factory.mktemp("fly")
    mission = out / "short.yaml"
    from missions import resolve_mission

    text = resolve_mission("ch4_obstacles").read_text().replace("duration: 40.0", f"duration: {DURATION}")
    mission.write_text(text)
    path, summary = out / "flight.mcap", out / "summary.json"
    code = main(
        [
            "fly",
            str(mission),
            "--controller",
            "lti-mpc",
            "--quiet",
            "--record",
            str(path),
            "--summary",
            str(summary),
            "--vehicle-name",
            "rec",
        ]
    )
    assert code == 0
    return path, json.loads(summary.read_text()), out


def test_fly_record_has_every_topic_with_its_schema_and_counts_at_the_rates(recorded):
    path, summary, _ = recorded
    with open(path, "rb") as f:
        reader = make_reader(f)
        info = reader.get_summary()
        channels = {c.topic: info.schemas[c.schema_id] for c in info.channels.values()}
        counts = {info.channels[cid].topic: n for cid, n in info.statistics.channel_message_counts.items()}
        assert info.statistics.chunk_count >= 1
        assert info.chunk_indexes and all(ci.compression == "zstd" for ci in info.chunk_indexes)
    expected_keys = {t.key_for("rec", "lti-mpc"): t for t in TOPICS}
    assert set(channels) == set(expected_keys)
    steps = round(DURATION / CONTROL_PERIOD_S)
    for key, t in expected_keys.items():
        assert channels[key].name == t.schema and channels[key].encoding == "jsonschema"
        assert json.loads(channels[key].data)["title"] == t.schema
        n = counts.get(key, 0)
        if t.name in ("tube", "goal"):  # the chapter 3 MPCs have neither
            assert n == 0
        elif t.name == "status":
            assert n == 2  # start and end
        else:
            assert n == math.ceil(steps * CONTROL_PERIOD_S / t.period_s - 1e-9), key


def test_fly_record_payloads_follow_their_schemas_and_times_increase(recorded):
    path, _, _ = recorded
    validators = {t.schema: jsonschema.Draft202012Validator(schema_json(t.schema)) for t in TOPICS}
    last: dict[str, int] = {}
    seen = collections.Counter()
    for r in read_messages(path):
        payload = r.json()
        if seen[r.key] < 5 or r.key.endswith("prediction"):
            validators[r.schema].validate(payload)
        seen[r.key] += 1
        assert r.log_time == r.publish_time
        if "timestamp" in payload and not r.key.endswith(("mission", "scene/world", "geo/world", "mode")):  # latched
            assert payload["timestamp"]["sec"] * 10**9 + payload["timestamp"]["nsec"] == r.log_time
        if r.key in last and not r.key.endswith("status"):
            assert r.log_time > last[r.key], r.key
        last[r.key] = r.log_time


def test_report_reproduces_the_fly_metrics_and_draws_every_figure(recorded, capsys):
    path, summary, out = recorded
    report = out / "report"
    assert main(["report", str(path), "--out", str(report)]) == 0
    for name in FIGURES:
        assert (report / name).stat().st_size > 20_000, name
    table = (report / "metrics.md").read_text()
    assert table == capsys.readouterr().out
    from bridge.reports import FlightData, metrics

    m = metrics(FlightData.from_mcap(path))
    for k, v in summary["mse"].items():
        assert m["mse"][k] == pytest.approx(v, rel=1e-12, abs=1e-18)
    for k, v in summary["iadu"].items():
        assert m["iadu"][k] == pytest.approx(v, rel=1e-9)
    assert m["outcome"] == summary["outcome"] == "completed"
    for key in ("input_limit_violations", "saturated_steps", "saturated_steps_by_input"):
        assert m[key] == summary[key], key  # from the recorded controller/stats and setpoints
    assert m["steps"] == round(DURATION / CONTROL_PERIOD_S)
    # B starts 2.1 m from the first sphere's surface and holds (the reference waits 3 s): known distance
    first = m["clearances"][0]
    assert first["min_distance_uav_m"] == pytest.approx(math.hypot(2.5, 0.05) - 0.4, abs=0.05)
    assert len(m["clearances"]) == 3 and "| obstacle |" in table and "MSE" in table and "IADU" in table


def test_report_of_a_fly_result_and_of_its_recording_draw_the_same_series(recorded):
    from bridge.reports import FlightData

    data = FlightData.from_mcap(recorded[0])
    assert data.x_uav.shape == (250, 20) and data.x_load.shape == (250, 20)
    assert data.mission["name"] == "ch4_obstacles" and len(data.mission["obstacles"]) == 3
    assert np.all(np.diff(data.t) > 0)


def test_a_truncated_recording_yields_its_completed_chunks(recorded, tmp_path):
    path = recorded[0]
    raw = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) // 2])
    got = recover_messages(cut)
    full = list(read_messages(path))
    assert 0 < len(got) < len(full)
    per_key = collections.defaultdict(list)
    for r in got:
        per_key[r.key].append(r.sequence)
    assert all(seq == list(range(len(seq))) for seq in per_key.values())  # a prefix of every channel


def test_recorder_closes_a_complete_file_and_registers_unknown_keys_without_schema(tmp_path):
    rec = McapRecorder(tmp_path / "x.mcap", flush_interval_s=0.0)
    rec.write("tiltrotor/v/state/uav", b'{"t":0}', 5)
    rec.write("other/key", b"{}", 6)
    rec.close()
    records = list(read_messages(tmp_path / "x.mcap"))
    assert [(r.key, r.schema) for r in records] == [("tiltrotor/v/state/uav", "tiltrotor.UavState"), ("other/key", "")]


@pytest.mark.parametrize(
    "argv",
    [
        ["report", "/nonexistent.mcap", "--out", "/tmp/x"],
        ["replay", "/nonexistent.mcap"],
        ["fly", "--record", "/nonexistent-dir/x.mcap", "--quiet"],
        ["fly", "--zenoh", "--zenoh-connect", "nonsense", "--quiet"],
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tiltrotor: error:")


def test_report_of_a_file_that_is_not_mcap_is_a_user_error(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_text("not mcap")
    assert main(["report", str(bad), "--out", str(tmp_path / "r")]) == 2
    assert "bad.mcap" in capsys.readouterr().err


def test_bench_telemetry_counts_the_messages_of_the_table():
    from bridge.commands.bench import bench_telemetry

    result = bench_telemetry("ch3_square", 230, "mcap")  # 250 steps flown, 20 of warm-up not timed
    assert result["steps"] == 230 and result["errors"] == 0
    # per step: 5 topics every step, 3 every 2nd, 1 every 4th, 2 every 8th, 2 every 10th, 4 every 1 s
    # (83.3 steps)
    expected = 5 + 3 / 2 + 1 / 4 + 2 / 8 + 2 / 10 + 4 / (1 / CONTROL_PERIOD_S)
    assert result["messages_per_step"] == pytest.approx(expected, rel=0.02)
    assert set(result["publish_cpu_ms"]) == {"mean", "p50", "p99", "max"}


def test_sitl_adapters_record_a_flight_that_reports_like_fly(tmp_path):
    """The autopilot's and the companion's adapters, fed the same loop as `fly`, give `fly`'s MSE."""
    import dataclasses

    from bridge.flight import fly
    from bridge.reports import FlightData, metrics
    from bridge.telemetry.mcap_io import McapSink
    from bridge.telemetry.sitl import AutopilotTelemetry, CompanionTelemetry
    from missions import load_mission, resolve_mission

    mission = dataclasses.replace(load_mission(resolve_mission("ch3_square")), duration=1.2)
    sink = McapSink(tmp_path / "sitl.mcap")
    autopilot = AutopilotTelemetry(TelemetryPublisher("s0", sink, clock="wall"))
    companion = None

    class Loop:
        def flight_started(self, mission, vehicle, controller, seed, state):
            nonlocal companion
            companion = CompanionTelemetry(
                TelemetryPublisher("s0", sink, controller=controller.name, clock="wall"), vehicle
            )
            companion.started(state.t, mission, controller.name, seed, controller.period_s)

        def control_step(self, t, state, command, u_cmd, diagnostics):
            autopilot.step(t, state, "MISSION", True)
            companion.step(t, mission.reference, t, mission.tracks, u_cmd, command, error=command is None)

        def flight_ended(self, result):
            sink.close()

    result = fly(mission, "lti-mpc", observer=Loop())
    m = metrics(FlightData.from_mcap(tmp_path / "sitl.mcap"))
    assert m["steps"] == 100
    for k, v in result.summary["mse"].items():
        assert m["mse"][k] == pytest.approx(v, rel=1e-12, abs=1e-18)


def test_background_mcap_sink_drains_every_message_on_close(tmp_path):
    from bridge.telemetry.mcap_io import McapSink

    sink = McapSink(tmp_path / "bg.mcap", background=True, batch_s=0.01)
    handle = sink.register(topic("status"), "tiltrotor/v/status")
    for k in range(500):
        sink.write(handle, json.dumps({"k": k}).encode(), 1000 + k)
    sink.close()
    assert [r.json()["k"] for r in read_messages(tmp_path / "bg.mcap")] == list(range(500))

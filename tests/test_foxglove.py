"""The live view: a real Foxglove WebSocket server (foxglove-sdk) read by a real WebSocket client
(`websockets`) speaking the Foxglove protocol — serverInfo, advertised channels with the topic
table's JSON Schemas, subscribe, binary message data that validates against the advertised schema.

Foxglove's protocol (https://github.com/foxglove/ws-protocol, spec v1): text frames are JSON
control messages; a binary frame with opcode 0x01 is message data: uint32 subscription id, uint64
log time [ns], then the message (here JSON), all little-endian.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import time

import jsonschema
import numpy as np
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from bridge.cli import main
from bridge.telemetry import messages as msg
from bridge.telemetry.foxglove_ws import LEGACY_SUBPROTOCOL, SUBPROTOCOL, FoxgloveSink
from bridge.telemetry.mcap_io import McapSink, read_messages
from bridge.telemetry.publisher import TeeSink, TelemetryPublisher
from bridge.telemetry.topics import TOPICS, schema_text, topic_for_key
from missions import load_mission, resolve_mission

MESSAGE_DATA = 0x01


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """A Foxglove WebSocket client: the control messages it got, subscriptions, message data."""

    def __init__(self, url: str, subprotocols=(SUBPROTOCOL, LEGACY_SUBPROTOCOL)):
        self._connection = connect(url, subprotocols=list(subprotocols), open_timeout=10)
        self.ws = self._connection.__enter__()
        self.server_info = None
        self.channels: dict[int, dict] = {}
        self.subscriptions: dict[int, int] = {}  # subscription id -> channel id
        self.follow = False  # subscribe to every channel advertised later too
        self._validators: dict[int, jsonschema.protocols.Validator] = {}

    def read(self, timeout_s: float):
        """One frame: ("json", dict) or ("data", (channel, log_time_ns, payload bytes)); None on timeout."""
        try:
            frame = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return None
        if isinstance(frame, str):
            message = json.loads(frame)
            if message["op"] == "serverInfo":
                self.server_info = message
            elif message["op"] == "advertise":
                self.channels.update({c["id"]: c for c in message["channels"]})
                if self.follow:
                    self._subscribe([c["id"] for c in message["channels"]])
            return "json", message
        assert frame[0] == MESSAGE_DATA, f"unexpected binary opcode {frame[0]}"
        subscription, log_time = struct.unpack_from("<IQ", frame, 1)
        return "data", (self.channels[self.subscriptions[subscription]], log_time, bytes(frame[13:]))

    def wait_for_channels(self, keys: set[str], timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not keys <= {c["topic"] for c in self.channels.values()}:
            assert time.monotonic() < deadline, f"not advertised: {keys - {c['topic'] for c in self.channels.values()}}"
            self.read(0.5)

    def subscribe_all(self, follow: bool = False) -> None:
        """Subscribe to every advertised channel (and with `follow`, to those advertised later)."""
        self.follow = follow
        self._subscribe(list(self.channels))

    def _subscribe(self, channel_ids) -> None:
        subs = [{"id": 100 + cid, "channelId": cid} for cid in channel_ids if 100 + cid not in self.subscriptions]
        self.subscriptions.update({s["id"]: s["channelId"] for s in subs})
        if subs:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def validate(self, channel: dict, payload: bytes) -> dict:
        """The message, validated against its channel's advertised JSON Schema."""
        validator = self._validators.get(channel["id"])
        if validator is None:
            validator = self._validators[channel["id"]] = jsonschema.Draft202012Validator(json.loads(channel["schema"]))
        message = json.loads(payload)
        validator.validate(message)
        return message

    def close(self) -> None:
        self._connection.__exit__(None, None, None)


def test_server_advertises_the_table_and_streams_messages_that_validate_against_it(simulator):
    """A publisher with a Foxglove sink: serverInfo, every topic of the table advertised with its JSON
    Schema, and after subscribing, messages of a real plant state and mission that validate against the
    advertised schemas, stamped with the publisher's clock."""
    sink = FoxgloveSink(port=0)
    assert sink.server is not None and sink.url.startswith("ws://127.0.0.1:")
    pub = TelemetryPublisher("fox", sink, controller="lti-mpc", epoch_ns=1_700_000_000 * 10**9)
    client = Client(sink.url)
    try:
        assert client.ws.subprotocol == SUBPROTOCOL
        expected = {t.key_for("fox", "lti-mpc"): t for t in TOPICS}
        client.wait_for_channels(set(expected))
        assert client.server_info is not None and client.server_info["name"] == "tiltrotor-sitl"
        for channel in client.channels.values():
            row = expected[channel["topic"]]
            assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
            assert channel["schemaName"] == row.schema and json.loads(channel["schema"]) == json.loads(
                schema_text(row.schema)
            )
        client.subscribe_all()
        assert sink.wait_for_client(5.0)
        mission = load_mission(resolve_mission("ch4_obstacles"))
        state = simulator.reset_hover((0.5, -0.2, 1.5), 0.3)
        pub.publish_mission(0.0, mission, simulator.vehicle, "lti-mpc", 0, 0.012)
        pub.publish_mode(0.0, "MISSION", True)
        for k in range(40):
            pub.publish_state(k * 0.012, state)
        got: dict[str, list] = {}
        deadline = time.monotonic() + 10
        wanted = {"state_uav", "location_uav", "location_load", "geo_world", "scene_world", "mission", "mode"}
        while time.monotonic() < deadline:  # until the server has nothing more to say for 1 s
            frame = client.read(1.0)
            if frame is None and wanted <= set(got):
                break
            if frame and frame[0] == "data":
                channel, log_time, payload = frame[1]
                got.setdefault(topic_for_key(channel["topic"]).name, []).append((channel, log_time, payload))
        assert wanted <= set(got), f"missing {wanted - set(got)}"
        for name, frames in got.items():
            for channel, log_time, payload in frames:
                message = client.validate(channel, payload)
                stamp = message["timestamp"]["sec"] * 10**9 + message["timestamp"]["nsec"]
                assert log_time == stamp, name
        assert len(got["state_uav"]) == 40 and len(got["location_uav"]) == 5  # 40 steps at 8 T_s
        fix = json.loads(got["location_load"][0][2])
        lat, lon, alt = mission.origin.to_geodetic(*state.xi_L) if mission.origin else (None, None, None)
        if mission.origin is not None:
            assert (fix["latitude"], fix["longitude"], fix["altitude"]) == pytest.approx((lat, lon, alt), abs=1e-9)
        features = json.loads(json.loads(got["geo_world"][0][2])["geojson"])["features"]
        assert len(features) == 2 * len(mission.obstacles)  # each obstacle and its safe zone
    finally:
        client.close()
        pub.close()


def test_the_server_refuses_only_the_legacy_subprotocol_name():
    """foxglove-sdk names the protocol foxglove.sdk.v1; a client offering only the older name
    foxglove.websocket.v1 is refused (HTTP 400) — documented in docs/visualisation.md."""
    sink = FoxgloveSink(port=0)
    try:
        with pytest.raises(InvalidStatus):
            connect(sink.url, subprotocols=[LEGACY_SUBPROTOCOL], open_timeout=10)
    finally:
        sink.close()


def test_fly_foxglove_streams_the_flight_live(tmp_path, capsys):
    """`tiltrotor fly --foxglove PORT --foxglove-wait S`: the flight waits for the client, streams
    every step's state, and ends normally; the map topics place the load l below B."""
    port = _free_port()
    mission = tmp_path / "hover.yaml"
    mission.write_text(resolve_mission("hover").read_text().replace("duration: 20.0", "duration: 1.2"))
    codes = []
    argv = ["fly", str(mission), "--controller", "stabiliser", "--quiet", "--foxglove", str(port)]
    flight = threading.Thread(target=lambda: codes.append(main([*argv, "--foxglove-wait", "30"])))
    flight.start()
    client = None
    deadline = time.monotonic() + 60
    while client is None:
        try:
            client = Client(f"ws://127.0.0.1:{port}")
        except OSError:
            assert time.monotonic() < deadline, "the fly's Foxglove server did not come up"
            time.sleep(0.2)
    fixes: dict[str, list] = {"uav": [], "load": []}
    states = 0
    try:
        client.wait_for_channels({"tiltrotor/provant2_load/state/uav"})
        client.subscribe_all()
        while True:
            try:
                frame = client.read(1.0)
            except Exception:  # noqa: BLE001 - the server closed at the end of the flight
                break
            if frame is None and not flight.is_alive():
                break
            if frame and frame[0] == "data":
                channel, _, payload = frame[1]
                name = topic_for_key(channel["topic"]).name
                states += name == "state_uav"
                if name.startswith("location_"):
                    fixes[name.removeprefix("location_")].append(json.loads(payload))
    finally:
        client.close()
        flight.join(60)
    assert codes == [0]
    assert states == 100  # 1.2 s at T_s = 12 ms: every step, none lost
    assert len(fixes["uav"]) == len(fixes["load"]) == 13
    uav, load = fixes["uav"][-1], fixes["load"][-1]
    assert uav["altitude"] - load["altitude"] == pytest.approx(1.0, abs=1e-3)  # the rope hangs plumb in hover
    assert uav["latitude"] == pytest.approx(load["latitude"], abs=1e-7)


def test_a_foxglove_failure_never_ends_a_flight(tmp_path, caplog):
    """A port already taken: the flight flies and records without the live view (exit 0); a sink that
    raises on every message costs the other sinks of a TeeSink nothing."""
    taken = FoxgloveSink(port=0)
    mission = tmp_path / "hover.yaml"
    mission.write_text(resolve_mission("hover").read_text().replace("duration: 20.0", "duration: 0.6"))
    out = tmp_path / "f.mcap"
    try:
        argv = ["fly", str(mission), "--controller", "stabiliser", "--quiet", "--record", str(out)]
        assert main([*argv, "--foxglove", str(taken.port)]) == 0
    finally:
        taken.close()
    assert "cannot serve Foxglove" in caplog.text
    assert sum(1 for r in read_messages(out) if r.key.endswith("state/uav")) == 50

    class Broken:
        def register(self, topic, key):
            return key

        def write(self, handle, payload, time_ns):
            raise ConnectionError("viewer gone")

        def close(self):
            raise ConnectionError("viewer gone")

    path = tmp_path / "tee.mcap"
    pub = TelemetryPublisher("tee", TeeSink([Broken(), McapSink(path)]), epoch_ns=0)
    pub.publish_mode(0.0, "MISSION", True)
    pub.publish_status(0.0, "info", "hello")
    pub.close()
    assert pub.errors == 3  # the two writes and the close of the broken sink, counted
    assert [r.key for r in read_messages(path)] == ["tiltrotor/tee/mode", "tiltrotor/tee/status"]


def test_geojson_rings_close_counter_clockwise_around_the_origin():
    """The GeoJSON of a prism and a cylinder: closed rings, exterior counter-clockwise (RFC 7946),
    vertices at the geodetic positions of their local coordinates."""
    from missions.geodesy import LocalFrame

    origin = LocalFrame(-19.8697, -43.9640, 800.0)
    square = {"kind": "prism", "vertices_xy": [[0, 0], [0, 2], [2, 2], [2, 0]], "z_min": None, "z_max": None}
    records = [
        {**square, "d_star": 0.0},
        {"kind": "cylinder", "centre_xy": [5, 5], "radius": 1.0, "z_min": 0.0, "z_max": 3.0, "d_star": 0.5},
    ]
    features = json.loads(msg.obstacles_geojson(origin, records)["geojson"])["features"]
    assert [f["properties"]["role"] for f in features] == ["obstacle", "safe zone", "obstacle"]
    assert features[0]["properties"]["fence"] and not features[2]["properties"]["fence"]
    for f in features:
        ring = np.array(f["geometry"]["coordinates"][0])
        assert np.array_equal(ring[0], ring[-1])
        east, north, _ = origin.to_local(ring[:, 1], ring[:, 0], np.full(len(ring), origin.alt0))
        area2 = np.sum(east[:-1] * north[1:] - east[1:] * north[:-1])
        assert area2 > 0  # counter-clockwise
    east, north, _ = origin.to_local(*np.array(features[0]["geometry"]["coordinates"][0])[:, ::-1].T, origin.alt0)
    corners = {(round(float(e), 6) + 0.0, round(float(n), 6) + 0.0) for e, n in zip(east, north, strict=True)}
    assert corners == {(0.0, 0.0), (0.0, 2.0), (2.0, 2.0), (2.0, 0.0)}
    radius = np.hypot(
        *(np.array(origin.to_local(*np.array(features[1]["geometry"]["coordinates"][0])[:, ::-1].T, 800.0))[:2] - 5)
    )
    assert radius == pytest.approx(1.5, abs=1e-6)  # the safe zone: r + d*


@pytest.mark.slow
def test_sitl_foxglove_serves_both_processes_on_one_server():
    """`tiltrotor sitl --foxglove PORT`: one Foxglove server (the `tiltrotor foxglove` relay fed by Zenoh)
    shows the autopilot's plant topics and the companion's controller topics of a MISSION flight, and
    their messages validate against the advertised schemas."""
    from support.sitl_process import FIRST_INSTANCE, Sitl

    port = _free_port()
    args = ("--lockstep", "--mission", "ch3_square", "--controller", "stabiliser", "--autostart")
    with Sitl(FIRST_INSTANCE - 1, *args, "--foxglove", str(port)) as sitl:
        assert f"ws://127.0.0.1:{port}" in "".join(sitl.stdout)
        client = Client(f"ws://127.0.0.1:{port}")
        try:
            client.subscribe_all(follow=True)  # every channel as soon as it is advertised
            seen: dict[str, int] = {}
            deadline = time.monotonic() + 60
            while not {"state_uav", "location_load", "reference", "setpoint", "mode"} <= set(seen):
                assert time.monotonic() < deadline, f"seen only {seen}"
                frame = client.read(1.0)
                if frame and frame[0] == "data":
                    channel, _, payload = frame[1]
                    client.validate(channel, payload)
                    name = topic_for_key(channel["topic"]).name
                    seen[name] = seen.get(name, 0) + 1
        finally:
            client.close()


def test_the_shipped_layout_is_the_generated_one_and_its_paths_exist_in_the_schemas():
    """docs/foxglove/layout.json = `tiltrotor foxglove --layout` for provant2_load; every topic it names
    is a key of the table and every plotted field is a property of that topic's JSON Schema."""
    import re
    from pathlib import Path

    from bridge.telemetry.foxglove_layout import layout_json
    from bridge.telemetry.topics import schema_json

    text = layout_json("provant2_load")
    assert (Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "layout.json").read_text() == text
    panels = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.append(node)
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(json.loads(text))
    assert sorted(p["panelType"] for p in panels) == ["Log", "Map", "Plot", "Plot", "Plot", "Plot", "ThreeDee"]
    paths = re.findall(r'"\\"(tiltrotor/[^"\\]+)\\"\.([^"]+)"', text)
    assert len(paths) >= 10
    for key, field in paths:
        row = topic_for_key(key)
        assert row is not None, key
        node = schema_json(row.schema)
        for part in re.split(r"\.", field):
            name, index = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", part).groups()
            node = node["properties"][name]
            if index is not None:
                node = node["items"] if "items" in node else node["prefixItems"][int(index)]
    for topic_key in re.findall(r'"(tiltrotor/provant2_load/[a-z/_-]+)"', text):
        assert topic_for_key(topic_key) is not None, topic_key


def test_a_goal_per_horizon_step_is_drawn_and_never_ends_a_flight(tmp_path):
    """The EMPC's goal is one point per horizon step (N, 3) (it crashed `fly ch4_obstacles
    --record` before): the goal topic carries the first, the scene draws all, and nothing raises."""
    from controllers.base import Diagnostics, Point, Prediction

    path = tmp_path / "goal.mcap"
    pub = TelemetryPublisher("g", McapSink(path), controller="empc", epoch_ns=0)
    goals = np.column_stack([np.linspace(0, 1, 5), np.zeros(5), np.ones(5)])
    pub.publish_controller(0.0, Diagnostics(goal=goals, prediction=Prediction(goals[1:], Point.AIRCRAFT, 0.012)))
    pub.close()
    assert pub.errors == 0
    by_name = {topic_for_key(r.key).name: r.json() for r in read_messages(path)}
    assert by_name["goal"]["position"] == [0.0, 0.0, 1.0]
    (goal_entity,) = [e for e in by_name["scene_controller"]["entities"] if e["id"] == "controller/goal"]
    assert len(goal_entity["spheres"]) == 5


@pytest.mark.slow
def test_sitl_flies_without_the_live_view_when_the_foxglove_port_is_taken():
    """`tiltrotor sitl --foxglove PORT` with PORT taken: one warning, and SITL starts and flies anyway."""
    from support.sitl_process import FIRST_INSTANCE, Sitl

    taken = FoxgloveSink(port=0)
    try:
        args = ("--lockstep", "--mission", "hover", "--controller", "stabiliser", "--autostart")
        with Sitl(FIRST_INSTANCE - 1, *args, "--foxglove", str(taken.port)) as sitl:
            assert "Foxglove (WebSocket)" not in "".join(sitl.stdout)
            assert "flying without the live view" in "".join(sitl.stderr)
            assert sitl.proc.poll() is None
    finally:
        taken.close()


def test_the_controller_scene_is_drawn_from_typed_world_positions(tmp_path):
    """Diagnostics with the typed fields (prediction, tube, goal as world positions): the scene's
    path is the prediction thinned to at most 25 points (every 2nd of 40, dt doubled), one tube box per
    cross-section, the goal ball; the prediction topic carries the same points."""
    from controllers.base import Diagnostics, Point, Prediction, Tube

    points = np.column_stack([np.linspace(0.1, 4.0, 40), np.zeros(40), np.full(40, 1.5)])
    diagnostics = Diagnostics(
        prediction=Prediction(points, Point.AIRCRAFT, 0.06),
        tube=Tube(points[:10], np.full((10, 3), 0.05), None, Point.AIRCRAFT, 0.06),
        goal=points[-1],
    )
    path = tmp_path / "typed.mcap"
    pub = TelemetryPublisher("t", McapSink(path), controller="rempc", epoch_ns=0)
    pub.publish_controller(0.0, diagnostics)
    pub.close()
    assert pub.errors == 0
    by_name = {topic_for_key(r.key).name: r.json() for r in read_messages(path)}
    assert np.allclose(by_name["prediction"]["positions"], points[1::2], atol=1e-5)
    assert by_name["prediction"]["dt"] == pytest.approx(0.12) and by_name["prediction"]["point"] == "aircraft"
    entities = {e["id"]: e for e in by_name["scene_controller"]["entities"]}
    assert len(entities["controller/prediction"]["lines"][0]["points"]) == 20
    assert len(entities["controller/tube"]["cubes"]) == 10
    assert entities["controller/tube"]["cubes"][0]["size"] == {"x": 0.1, "y": 0.1, "z": 0.1}
    assert entities["controller/goal"]["spheres"][0]["pose"]["position"] == {"x": 4.0, "y": 0.0, "z": 1.5}

"""`tiltrotor autopilot` against a pymavlink client over UDP: identity, commands, parameters, missions,
message intervals, TIMESYNC/PING/FTP, bad packets (the real process, instance 140)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE, ROOT, AutopilotProcess, child_env
from support.mavlink_client import MAVLINK_INT_RANGES, Client, statustext

from bridge.sitl.mission_reference import items_from_plan_file
from bridge.sitl.params import decode_value, encode_value
from bridge.sitl.protocol import FlightMode, custom_mode, system_id_for_instance

INSTANCE = FIRST_INSTANCE


@pytest.fixture(scope="module")
def autopilot():
    proc = AutopilotProcess(INSTANCE, "--realtime")
    yield proc
    assert proc.stop() == 0, "".join(proc.stderr)


@pytest.fixture(scope="module")
def api(autopilot):
    client = Client("udpin", autopilot.api_port)
    assert client.recv("HEARTBEAT", 10) is not None
    yield client
    client.close()


def test_heartbeat_identity_and_version(api):
    hb = api.recv("HEARTBEAT", 3)
    assert hb.get_srcSystem() == system_id_for_instance(INSTANCE) and hb.get_srcComponent() == 1  # MAV_SYS_ID = 1 + I
    assert api.target_system == hb.get_srcSystem()
    assert hb.type == M.MAV_TYPE_VTOL_TILTROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == custom_mode(FlightMode.READY) == (4 << 16) | (1 << 24)
    ack = api.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED and ack.target_system == 255 and ack.target_component == 190
    version = api.recv("AUTOPILOT_VERSION", 3)
    for capability in (
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    ):
        assert version.capabilities & capability
    assert api.command(M.MAV_CMD_GET_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
    home = api.recv("HOME_POSITION", 5)
    assert home.latitude == round(-19.8697e7) and home.longitude == round(-43.9640e7) and home.altitude == 800_000


def test_telemetry_streams_on_the_ground(api):
    seen = {}
    wanted = {
        "SYS_STATUS",
        "EXTENDED_SYS_STATE",
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT",
        "ODOMETRY",
        "GPS_RAW_INT",
        "BATTERY_STATUS",
        "VFR_HUD",
    }
    while not wanted <= set(seen):
        msg = api.recv(tuple(wanted), 5)
        assert msg is not None, f"missing {wanted - set(seen)}"
        seen[msg.get_type()] = msg
    assert seen["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert seen["LOCAL_POSITION_NED"].z == pytest.approx(-0.10, abs=1e-6)  # B at the gear height, z down
    gpi = seen["GLOBAL_POSITION_INT"]
    assert gpi.relative_alt == 100 and gpi.lat == round(-19.8697e7) and gpi.hdg == 9000  # facing east
    assert seen["ATTITUDE"].yaw == pytest.approx(math.pi / 2)
    status = seen["SYS_STATUS"]
    assert status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert status.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS
    assert seen["GPS_RAW_INT"].fix_type == M.GPS_FIX_TYPE_3D_FIX


def test_command_acks(api):
    # unsupported commands, long and int
    assert api.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500).result == M.MAV_RESULT_UNSUPPORTED
    assert api.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500, use_int=True).result == M.MAV_RESULT_UNSUPPORTED
    # PX4 MANUAL is not a mode of this autopilot
    assert (
        api.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1, 0).result == M.MAV_RESULT_UNSUPPORTED
    )
    # take-off while disarmed on the ground: accepted, it waits for arming (PX4; QGroundControl arms after it)
    assert api.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == M.MAV_RESULT_ACCEPTED
    assert api.recv("HEARTBEAT", 3, lambda m: m.custom_mode == custom_mode(FlightMode.TAKEOFF)) is not None
    # mission without a mission, offboard without setpoints: denied
    assert api.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_DENIED
    assert api.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0).result == M.MAV_RESULT_DENIED
    # HOLD is accepted and shows in the heartbeat
    assert (
        api.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, use_int=True).result
        == M.MAV_RESULT_ACCEPTED
    )
    hb = api.recv("HEARTBEAT", 3, lambda m: m.custom_mode == custom_mode(FlightMode.HOLD))
    assert hb is not None
    # arm, the heartbeat says SAFETY_ARMED; disarm on the ground
    assert api.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert api.recv("HEARTBEAT", 3, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    assert api.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    assert api.recv("HEARTBEAT", 3, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    # landing while disarmed is refused
    assert api.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_DENIED


def _params(client) -> dict:
    client.drain()
    client.send(client.mav.param_request_list_encode(client.target_system, 1))
    values = {}
    first = client.recv("PARAM_VALUE", 3)
    values[first.param_id] = first
    while len(values) < first.param_count:
        msg = client.recv("PARAM_VALUE", 3)
        assert msg is not None, f"{len(values)} of {first.param_count} parameters"
        values[msg.param_id] = msg
    return values


def _param_set(client, name, value, param_type, timeout: float = 3.0):
    client.send(
        client.mav.param_set_encode(client.target_system, 1, name.encode(), encode_value(value, param_type), param_type)
    )
    return client.recv("PARAM_VALUE", timeout, lambda m: m.param_id == name)


def test_parameters_bytewise(api):
    values = _params(api)
    for name in ("MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "TR_ROPE_LEN", "TR_CTRL", "TR_MPC_NP"):
        assert name in values
    act = values["COM_OBL_RC_ACT"]
    assert act.param_type == M.MAV_PARAM_TYPE_INT32
    assert decode_value(act.param_value, act.param_type) == 4  # land: the bytes of int 4, not 4.0
    assert act.param_value != 4.0
    assert values["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.5)
    assert values["TR_ROPE_LEN"].param_value == pytest.approx(1.0)
    assert decode_value(values["TR_MPC_NP"].param_value, M.MAV_PARAM_TYPE_INT32) == 100
    # set an integer the PX4 way, read it back by name
    reply = _param_set(api, "COM_OBL_RC_ACT", 3, M.MAV_PARAM_TYPE_INT32)
    assert decode_value(reply.param_value, M.MAV_PARAM_TYPE_INT32) == 3
    api.send(api.mav.param_request_read_encode(api.target_system, 1, b"COM_OBL_RC_ACT", -1))
    assert decode_value(api.recv("PARAM_VALUE", 3).param_value, M.MAV_PARAM_TYPE_INT32) == 3
    # an unsupported value is refused with a STATUSTEXT, the value stays
    api.drain()
    reply = _param_set(api, "COM_OBL_RC_ACT", 6, M.MAV_PARAM_TYPE_INT32)
    assert decode_value(reply.param_value, M.MAV_PARAM_TYPE_INT32) == 3
    text = statustext(api)  # longer than 50 characters: sent in MAVLink 2 chunks
    assert text == "Parameter refused: COM_OBL_RC_ACT: 6 not supported (supported: 0, 3, 4, 5)"
    # a float, out of range: refused; in range: taken
    assert _param_set(api, "MIS_TAKEOFF_ALT", 500.0, M.MAV_PARAM_TYPE_REAL32).param_value == pytest.approx(2.5)
    assert _param_set(api, "MIS_TAKEOFF_ALT", 3.0, M.MAV_PARAM_TYPE_REAL32).param_value == pytest.approx(3.0)
    # the rope length rebuilds the plant while disarmed on the ground
    # (rebuilding the plant and the stabiliser takes ~4 s of wall time on a loaded machine)
    assert _param_set(api, "TR_ROPE_LEN", 1.2, M.MAV_PARAM_TYPE_REAL32, timeout=30).param_value == pytest.approx(1.2)
    # read by index
    index = values["TR_CTRL"].param_index
    api.send(api.mav.param_request_read_encode(api.target_system, 1, b"", index))
    assert api.recv("PARAM_VALUE", 3).param_id == "TR_CTRL"
    _param_set(api, "COM_OBL_RC_ACT", 4, M.MAV_PARAM_TYPE_INT32)
    _param_set(api, "TR_ROPE_LEN", 1.0, M.MAV_PARAM_TYPE_REAL32, timeout=30)
    _param_set(api, "MIS_TAKEOFF_ALT", 2.5, M.MAV_PARAM_TYPE_REAL32)


def _upload(client, items, mission_type):
    client.drain()
    client.send(client.mav.mission_count_encode(client.target_system, 1, len(items), mission_type))
    while True:
        msg = client.recv(("MISSION_REQUEST_INT", "MISSION_ACK"), 3)
        assert msg is not None, "no answer to the upload"
        if msg.get_type() == "MISSION_ACK":
            assert msg.mission_type == mission_type
            return msg.type
        assert msg.mission_type == mission_type
        item = items[msg.seq]
        if hasattr(item, "encode"):  # a MissionItem
            item = item.encode(client.mav, client.target_system)
        else:  # a message built for system 1: address it to this autopilot
            item.target_system = client.target_system
        client.send(item)


def _download(client, mission_type):
    client.drain()
    client.send(client.mav.mission_request_list_encode(client.target_system, 1, mission_type))
    count = client.recv("MISSION_COUNT", 3)
    assert count.mission_type == mission_type
    items = []
    for seq in range(count.count):
        client.send(client.mav.mission_request_int_encode(client.target_system, 1, seq, mission_type))
        item = client.recv("MISSION_ITEM_INT", 3, lambda m, seq=seq: m.seq == seq)
        assert item is not None and item.mission_type == mission_type
        items.append(item)
    client.send(client.mav.mission_ack_encode(client.target_system, 1, M.MAV_MISSION_ACCEPTED, mission_type))
    return items


def _clear(client, mission_type):
    client.drain()
    client.send(client.mav.mission_clear_all_encode(client.target_system, 1, mission_type))
    return client.recv("MISSION_ACK", 3).type


def test_missions_fences_rally_upload_download_clear(api):
    mission, fence, _ = items_from_plan_file(ROOT / "missions" / "examples" / "sample.plan")
    assert mission and fence
    # the plan's exclusion circle lies across its first leg: the stabiliser (no companion here) does not
    # avoid it, so that fence would be refused (bridge.sitl.feasibility); moved 2 m north, off the path
    fence = [dataclasses.replace(fence[0], x=fence[0].x + round(2.0 / 111_320 * 1e7))]
    rally = [
        api.mav.mission_item_int_encode(
            1,
            1,
            0,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            M.MAV_CMD_NAV_RALLY_POINT,
            0,
            0,
            0,
            0,
            0,
            0,
            -198690000,
            -439640000,
            5.0,
            M.MAV_MISSION_TYPE_RALLY,
        )
    ]
    for items, mission_type in ((mission, 0), (fence, 1), (rally, 2)):
        assert _upload(api, items, mission_type) == M.MAV_MISSION_ACCEPTED
        down = _download(api, mission_type)
        assert len(down) == len(items)
        for sent, got in zip(items, down, strict=False):
            sent_cmd = sent.command
            assert got.command == sent_cmd
            assert (got.x, got.y) == (sent.x, sent.y)
            assert got.z == pytest.approx(sent.z, abs=1e-6)
    # the uploaded mission becomes the reference: MISSION mode is possible now (starts as MISSION_CURRENT says)
    api.send(api.mav.mission_set_current_encode(api.target_system, 1, 1))
    current = api.recv("MISSION_CURRENT", 3, lambda m: m.seq == 1)
    assert current is not None and current.total == len(mission)
    assert current.mission_state == M.MISSION_STATE_NOT_STARTED
    # a mission that does not convert is refused, the stored one stays
    bad = [
        api.mav.mission_item_int_encode(
            1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_SET_SERVO, 0, 1, 1, 1500, 0, 0, 0, 0, 0.0, 0
        )
    ]
    assert _upload(api, bad, 0) == M.MAV_MISSION_INVALID
    assert len(_download(api, 0)) == len(mission)
    # clear each type
    for mission_type in (0, 1, 2):
        assert _clear(api, mission_type) == M.MAV_MISSION_ACCEPTED
        assert _download(api, mission_type) == []
    assert api.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_DENIED


def test_set_message_interval(api):
    attitude = M.MAVLINK_MSG_ID_ATTITUDE
    assert api.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, 200_000).result == M.MAV_RESULT_ACCEPTED
    ack = api.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, attitude)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert api.recv("MESSAGE_INTERVAL", 3).interval_us == 200_000
    api.drain()
    stamps = []
    while len(stamps) < 11:
        stamps.append(api.recv("ATTITUDE", 5).time_boot_ms)
    gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
    # simulated ms: each gap a whole number of 12 ms periods within one period of 200 ms, 200 ms on average
    assert all(188 <= g <= 212 and g % 12 == 0 for g in gaps), gaps
    assert sum(gaps) / len(gaps) == pytest.approx(200, abs=6), gaps
    # disabled, then back to the default (100 Hz asked: every control period)
    assert api.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, -1).result == M.MAV_RESULT_ACCEPTED
    api.drain()
    assert api.recv("ATTITUDE", 1.5) is None
    assert api.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, 0).result == M.MAV_RESULT_ACCEPTED
    a, b = api.recv("ATTITUDE", 3), api.recv("ATTITUDE", 3)
    assert b.time_boot_ms - a.time_boot_ms == 12
    # a message this autopilot does not stream
    assert (
        api.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_WIND_COV, 100_000).result
        == M.MAV_RESULT_UNSUPPORTED
    )


def test_timesync_ping_ftp_and_bad_packets(api, autopilot):
    api.drain()
    api.send(api.mav.timesync_encode(0, 123456789))
    reply = api.recv("TIMESYNC", 3)
    assert reply.ts1 == 123456789 and reply.tc1 > 0
    api.send(api.mav.ping_encode(42_000, 7, 0, 0))
    pong = api.recv("PING", 3)
    assert (pong.time_usec, pong.seq, pong.target_system, pong.target_component) == (42_000, 7, 255, 190)
    request = bytearray(251)
    request[0:2] = (5).to_bytes(2, "little")
    request[3] = 4  # OpenFileRO
    api.send(api.mav.file_transfer_protocol_encode(0, api.target_system, 1, list(request)))
    nak = api.recv("FILE_TRANSFER_PROTOCOL", 3)
    assert nak.payload[3] == 129 and nak.payload[5] == 4 and int.from_bytes(bytes(nak.payload[0:2]), "little") == 6
    # garbage, a truncated frame, a frame with a bad checksum: the autopilot keeps going
    good = api.mav.command_long_encode(api.target_system, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(
        api.mav
    )
    api.send_raw(b"\xfd\x09garbage" * 5)
    api.send_raw(good[: len(good) // 2])
    api.send_raw(good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]))
    api.send(api.mav.set_actuator_control_target_encode(0, 0, api.target_system, 1, [math.nan] * 8))
    assert api.recv("HEARTBEAT", 3) is not None
    assert api.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    assert autopilot.alive()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--gcs-url", "nowhere"], "--gcs-url"),
        (["--api-url", "127.0.0.1:99999"], "--api-url"),
        (["--companion-url", "udp://127.0.0.1:notaport"], "--companion-url"),
        (["--home", "95", "0", "0"], "--home"),
        (["--autostart"], "--autostart"),
        (["--mission", "/nonexistent/mission.yaml"], "/nonexistent/mission.yaml"),
        (["--signed-links", "gcs,radio"], "--signed-links"),
        (["--instance", "-3"], "--instance"),
    ],
)
def test_bad_arguments_one_line_exit_2(argv, needle):
    out = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "autopilot", *argv],
        cwd=ROOT,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("tiltrotor: error:"), out.stderr


def test_port_in_use_one_line_exit_2(autopilot):
    out = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "autopilot", "--instance", str(INSTANCE)],
        cwd=ROOT,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "cannot listen" in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_two_instances_side_by_side(autopilot, api):
    """A second autopilot on instance 145 runs on its own ports next to the module's (140)."""
    other = AutopilotProcess(INSTANCE + 5, "--realtime", "--home", "-19.8", "-43.9", "850")
    try:
        client = Client("udpin", other.api_port)
        try:
            assert client.recv("HEARTBEAT", 10) is not None
            assert client.recv("HOME_POSITION", 5).altitude == 850_000
        finally:
            client.close()
        assert api.recv("HOME_POSITION", 5).altitude == 800_000
    finally:
        import signal

        assert other.stop(sig=signal.SIGTERM) == 0  # SIGTERM stops as cleanly as Ctrl-C
    assert "autopilot stopped at t =" in other.stderr[-1]
    assert autopilot.alive()


FUZZED = (
    "COMMAND_LONG",
    "COMMAND_INT",
    "PARAM_SET",
    "PARAM_REQUEST_READ",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_SET_CURRENT",
    "MISSION_CLEAR_ALL",
    "MISSION_REQUEST_LIST",
    "SET_ACTUATOR_CONTROL_TARGET",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_MODE",
    "TIMESYNC",
    "PING",
    "FILE_TRANSFER_PROTOCOL",
    "HEARTBEAT",
)


def _random_value(rng, fieldtype: str, length: int):
    if fieldtype == "char":
        return bytes(rng.integers(0, 128, size=length).tolist())
    if fieldtype in ("float", "double"):
        specials = [math.nan, math.inf, -math.inf, 1e30, -1.0, 0.0, 1.0]

        def pick():
            return float(rng.choice([*specials, float(rng.normal(0, 100))]))
    else:
        lo, hi = MAVLINK_INT_RANGES[fieldtype]
        small = [0, 1, 2, 3, 4, 5, 6, 176, 400, 22, 21, 20, 300, 511, 512, 1, 255]

        def pick():
            return int(rng.choice(small)) if rng.random() < 0.6 else int(rng.integers(lo, hi, endpoint=True))

    return [pick() for _ in range(length)] if length else pick()


def test_fuzzed_messages_never_stop_the_autopilot():
    """Hundreds of handled message types with hostile field values (NaN, inf, huge, random ids) and
    random bytes: the autopilot keeps answering, counts the bad packets and exits cleanly."""
    import numpy as np

    rng = np.random.default_rng(6)
    other = AutopilotProcess(INSTANCE + 6, "--realtime")
    client = Client("udpin", other.api_port)
    try:
        assert client.recv("HEARTBEAT", 10) is not None
        for k in range(600):
            name = FUZZED[k % len(FUZZED)]
            cls = getattr(M, f"MAVLink_{name.lower()}_message")
            values = [_random_value(rng, t, n) for t, n in zip(cls.fieldtypes, cls.array_lengths, strict=False)]
            ordered = [values[cls.fieldnames.index(f)] for f in cls.fieldnames]
            try:
                msg = cls(*ordered)
                client.send(msg)
            except Exception:  # noqa: BLE001 - pymavlink refuses to pack some values itself
                pass
            if k % 7 == 0:
                client.send_raw(bytes(rng.integers(0, 256, size=int(rng.integers(1, 300))).tolist()))
        client.drain()
        assert client.recv("HEARTBEAT", 5) is not None
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert other.alive()
    finally:
        client.close()
        code = other.stop()
    assert code == 0, "".join(other.stderr)[-3000:]
    summary = other.stderr[-1]
    bad = int(summary.split(" bad packets")[0].rsplit(" ", 1)[1])
    assert bad > 0, summary


def test_signed_gcs_link():
    """--signing-key: the GCS link signs what it sends and ignores unsigned commands; the API link
    (MAVSDK cannot sign) stays unsigned."""
    import time

    from bridge.sitl.links import SIGNING_EPOCH, signing_key

    other = AutopilotProcess(INSTANCE + 7, "--realtime", "--signing-key", "tilt rotor")
    gcs, api = Client("udpin", other.gcs_port), Client("udpin", other.api_port)
    try:
        key = signing_key("tilt rotor")
        for mav in (gcs.mav, gcs.parser):
            mav.signing.secret_key, mav.signing.link_id = key, 7
            mav.signing.timestamp = int((time.time() - SIGNING_EPOCH) * 100_000)  # an old one is refused
        gcs.mav.signing.sign_outgoing = True
        hb = gcs.recv("HEARTBEAT", 10)
        assert hb is not None and hb._signed
        assert (
            gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
        )
        unsigned = Client("udpout", gcs.peer[1])
        try:
            assert unsigned.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=1.5) is None
        finally:
            unsigned.close()
        hb = api.recv("HEARTBEAT", 5)
        assert hb is not None and not hb._signed
        assert (
            api.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
        )
    finally:
        gcs.close()
        api.close()
        assert other.stop() == 0

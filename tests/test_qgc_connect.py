"""QGroundControl's connect sequence to a PX4 vehicle, played with pymavlink against the real
`tiltrotor autopilot` process (QGroundControl itself cannot run here). docs/qgroundcontrol.md says
where in QGroundControl's source each step and each parameter comes from; this test holds the
autopilot to that contract with QGroundControl's own numbers (time-outs, batch sizes), not ours.
"""

from __future__ import annotations

import math
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as M
from support.autopilot_process import FIRST_INSTANCE, AutopilotProcess
from support.mavlink_client import Client

from bridge.sitl.params import decode_value
from bridge.sitl.protocol import system_id_for_instance
from missions.geodesy import LocalFrame

INSTANCE = FIRST_INSTANCE + 8
QGC_SYSTEM, QGC_COMPONENT = 255, 190  # QGroundControl's own ids (MAV_COMP_ID_MISSIONPLANNER)
QGC_ACK_TIMEOUT_S = 3.0  # Vehicle.h _mavCommandAckTimeoutMSecs: a command unanswered this long is sent again
QGC_HEARTBEAT_TIMEOUT_S = 3.5  # VehicleLinkManager: a link without heartbeat this long is lost
QGC_PARAM_WAIT_S = 1.0  # ParameterManager _waitingParamTimeoutTimer: then missing indices are asked again
QGC_PARAM_BATCH = 10  # ParameterManager::_waitingParamTimeout: at most this many re-requests per round
# message ids QGroundControl asks for and expects refused (not in pymavlink's common dialect 2.4.50)
PROTOCOL_VERSION, COMPONENT_INFORMATION, COMPONENT_METADATA, AVAILABLE_MODES = 300, 395, 397, 435

# The PX4 parameters QGroundControl's PX4 pages and indicators read without checking that they
# exist (each raises "Parameters are missing from firmware" when absent), by the file that reads them.
QGC_READS = {
    "AirframeComponentSummary.qml": ("MAV_SYS_ID", "SYS_AUTOSTART"),
    "PX4RadioComponent.cc": ("COM_RC_IN_MODE", "RC_MAP_ROLL", "RC_MAP_PITCH", "RC_MAP_YAW", "RC_MAP_THROTTLE"),
    "PX4RadioComponentSummary.qml": ("RC_MAP_FLAPS", "RC_MAP_AUX1", "RC_MAP_AUX2"),
    "Sensors/SensorsComponent.cc": ("CAL_GYRO0_ID", "CAL_ACC0_ID", "CAL_MAG0_ID", "SYS_HAS_NUM_ASPD", "SENS_DPRES_OFF"),
    "Sensors/SensorsComponentSummary.qml": ("CAL_MAG1_ID", "CAL_MAG2_ID"),
    "FlightModesComponentSummary.qml": ("RC_MAP_MODE_SW", *(f"COM_FLTMODE{k}" for k in range(1, 7))),
    "PowerComponentSummary.qml / BatteryParams.qml": ("BAT1_SOURCE",),
    "SafetyComponentSummary.qml": (
        "RTL_RETURN_ALT",
        "RTL_DESCEND_ALT",
        "RTL_LAND_DELAY",
        "COM_RC_LOSS_T",
        "COM_LOW_BAT_ACT",
        "NAV_RCL_ACT",
        "NAV_DLL_ACT",
    ),
    "PX4BatteryIndicator.qml": ("COM_LOW_BAT_ACT", "BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR"),
    "PX4FlightModeIndicator.qml": ("RTL_RETURN_ALT", "NAV_ACC_RAD"),
    "PX4MainStatusIndicatorContentItem.qml": ("NAV_DLL_ACT", "COM_DL_LOSS_T"),
    "PX4FirmwarePlugin.h (autoDisarmParameter)": ("COM_DISARM_LAND",),
    "GeoFenceController (_px4ParamCircularFence)": ("GF_MAX_HOR_DIST",),
}
# present, these make PX4AutoPilotPlugin::parametersReadyPreChecks refuse vehicle setup (old firmware)
OLD_FIRMWARE_MARKERS = ("SENS_GYRO_XOFF", "COM_DL_LOSS_EN")
# PX4's "normal" MAVLink mode rates of the GCS link [Hz] (mavlink_main.cpp), what a ground station gets
GCS_RATES_HZ = {
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "GPS_RAW_INT": 1.0,
    "BATTERY_STATUS": 0.5,
    "VFR_HUD": 4.0,
    "ATTITUDE": 15.0,
    "GLOBAL_POSITION_INT": 5.0,
    "HOME_POSITION": 0.5,
}


class Qgc(Client):
    """A pymavlink ground station on the GCS link that sends QGroundControl's 1 Hz HEARTBEAT."""

    def __init__(self, port: int):
        super().__init__("udpin", port, system_id=QGC_SYSTEM, component_id=QGC_COMPONENT)
        self._stop = threading.Event()
        self._heartbeats = threading.Thread(target=self._beat, daemon=True)

    def start_heartbeats(self) -> None:
        self._heartbeats.start()

    def _beat(self) -> None:
        while not self._stop.wait(1.0):
            if self.peer is not None:
                self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE))

    def close(self) -> None:
        self._stop.set()
        super().close()

    def request_message(self, msg_id: int, *params: float):
        """REQUEST_MESSAGE as Vehicle::requestMessage sends it: (ACK, wall seconds to the ACK)."""
        start = time.monotonic()
        ack = self.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id, *params, timeout=QGC_ACK_TIMEOUT_S)
        return ack, time.monotonic() - start


@pytest.fixture(scope="module")
def autopilot():
    proc = AutopilotProcess(INSTANCE, "--realtime", "--mission", "sample_plan")
    yield proc
    assert proc.stop() == 0, "".join(proc.stderr)


@pytest.fixture(scope="module")
def qgc(autopilot):
    client = Qgc(autopilot.gcs_port)
    assert client.recv("HEARTBEAT", 10, lambda m: m.get_srcComponent() == 1) is not None
    client.start_heartbeats()
    yield client
    client.close()


def test_1_heartbeat_identifies_a_px4_tiltrotor_of_its_system_id(qgc):
    beats = []
    deadline = time.monotonic() + 4.5
    while time.monotonic() < deadline:
        hb = qgc.recv("HEARTBEAT", 1.5, lambda m: m.get_srcComponent() == 1)
        assert hb is not None, "no HEARTBEAT for 1.5 s"
        beats.append((time.monotonic(), hb))
    hb = beats[-1][1]
    assert hb.get_srcSystem() == system_id_for_instance(INSTANCE) == qgc.target_system  # MAV_SYS_ID = 1 + I
    assert hb.type == M.MAV_TYPE_VTOL_TILTROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4  # PX4 plugin, VTOL pages
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # PX4FirmwarePlugin::flightMode decodes custom_mode
    gaps = [b[0] - a[0] for a, b in zip(beats, beats[1:], strict=False)]
    assert len(beats) >= 3 and max(gaps) < QGC_HEARTBEAT_TIMEOUT_S, gaps


def test_2_autopilot_version_by_request_message(qgc):
    ack, _ = qgc.request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (QGC_SYSTEM, QGC_COMPONENT)
    version = qgc.recv("AUTOPILOT_VERSION", 3)
    assert version is not None
    for capability in (
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    ):
        assert version.capabilities & capability, capability
    assert not version.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP  # no MAVLink FTP parameter download
    sw = version.flight_sw_version
    major, minor, patch, kind = sw >> 24 & 0xFF, sw >> 16 & 0xFF, sw >> 8 & 0xFF, sw & 0xFF
    assert (major, minor, patch) >= (1, 4, 1)  # PX4FirmwarePlugin::_handleAutopilotVersion warns below 1.4.1
    assert kind == M.FIRMWARE_VERSION_TYPE_OFFICIAL


@pytest.mark.parametrize(
    "name, msg_id, params",
    [
        ("PROTOCOL_VERSION", PROTOCOL_VERSION, ()),  # _stateRequestProtocolVersion: MAVLink 2 then comes from the link
        ("AVAILABLE_MODES", AVAILABLE_MODES, (1,)),  # StandardModes::requestMode(1)
        ("COMPONENT_METADATA", COMPONENT_METADATA, ()),  # RequestMetaDataTypeStateMachine::_requestCompInfo
        ("COMPONENT_INFORMATION", COMPONENT_INFORMATION, ()),  # its deprecated fallback
    ],
)
def test_3_requests_qgc_expects_refused_are_refused_at_once(qgc, name, msg_id, params):
    ack, seconds = qgc.request_message(msg_id, *params)
    assert ack is not None, f"REQUEST_MESSAGE({name}) unanswered: QGroundControl would wait and retry"
    assert ack.result in (M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED), ack.result
    assert seconds < QGC_ACK_TIMEOUT_S
    print(f"{name}: refused ({ack.result}) after {seconds * 1e3:.1f} ms")


def _parameter_download(qgc, drop_every: int):
    """PARAM_REQUEST_LIST to all components, dropping every `drop_every`-th PARAM_VALUE (a lossy link),
    then ParameterManager's gap filling: the missing indices by PARAM_REQUEST_READ, a batch per wait."""
    qgc.drain()
    qgc.send(qgc.mav.param_request_list_encode(qgc.target_system, M.MAV_COMP_ID_ALL))
    values: dict[int, object] = {}
    count, received, dropped = None, 0, 0
    while True:
        msg = qgc.recv("PARAM_VALUE", QGC_PARAM_WAIT_S)
        if msg is None:
            break
        count = msg.param_count
        received += 1
        if received % drop_every == 0:
            dropped += 1
            continue
        values[msg.param_index] = msg
    assert count is not None and dropped > 0
    rounds = 0
    while len(values) < count:
        rounds += 1
        assert rounds <= 3 * math.ceil(count / QGC_PARAM_BATCH), f"gap filling stuck at {len(values)}/{count}"
        missing = [k for k in range(count) if k not in values][:QGC_PARAM_BATCH]
        for index in missing:
            qgc.send(qgc.mav.param_request_read_encode(qgc.target_system, 1, b"", index))
        while True:
            msg = qgc.recv("PARAM_VALUE", QGC_PARAM_WAIT_S)
            if msg is None:
                break
            values[msg.param_index] = msg
    return count, values, dropped, rounds


def test_4_parameters_with_gap_filling_and_every_name_qgc_reads(qgc):
    count, values, dropped, rounds = _parameter_download(qgc, drop_every=7)
    assert sorted(values) == list(range(count))
    by_name = {msg.param_id: msg for msg in values.values()}
    assert len(by_name) == count  # one name per index
    missing = {f"{name} ({where})" for where, names in QGC_READS.items() for name in names if name not in by_name}
    assert not missing, f"QGroundControl would report missing parameters: {sorted(missing)}"
    assert not set(OLD_FIRMWARE_MARKERS) & set(by_name)

    def value(name):
        msg = by_name[name]
        return decode_value(msg.param_value, msg.param_type)

    ints = (
        "MAV_SYS_ID",
        "SYS_AUTOSTART",
        "COM_RC_IN_MODE",
        "RC_MAP_ROLL",
        "CAL_GYRO0_ID",
        "NAV_DLL_ACT",
        "COM_DL_LOSS_T",
    )
    for name in ints:  # PX4's types: integers bytewise in INT32
        assert by_name[name].param_type == M.MAV_PARAM_TYPE_INT32, name
    for name in ("COM_RC_LOSS_T", "RTL_RETURN_ALT", "BAT_LOW_THR", "GF_MAX_HOR_DIST", "NAV_ACC_RAD"):
        assert by_name[name].param_type == M.MAV_PARAM_TYPE_REAL32, name
    assert value("MAV_SYS_ID") == qgc.target_system
    assert value("SYS_AUTOSTART") != 0  # AirframeComponent: "Setup required" at 0
    for name in ("CAL_GYRO0_ID", "CAL_ACC0_ID", "CAL_MAG0_ID"):
        assert value(name) != 0, name  # SensorsComponent::setupComplete
    for name in ("RC_MAP_ROLL", "RC_MAP_PITCH", "RC_MAP_YAW", "RC_MAP_THROTTLE"):
        assert value(name) != 0, name  # PX4RadioComponent::setupComplete (COM_RC_IN_MODE != 1)
    assert value("SYS_HAS_NUM_ASPD") == 0  # no airspeed calibration asked of a VTOL
    assert value("COM_RC_LOSS_T") == pytest.approx(0.5) and value("COM_DL_LOSS_T") == 10
    print(f"{count} parameters; {dropped} dropped and filled in {rounds} rounds of <= {QGC_PARAM_BATCH}")


def _download(qgc, mission_type: int) -> list:
    qgc.drain()
    qgc.send(qgc.mav.mission_request_list_encode(qgc.target_system, 1, mission_type))
    count = qgc.recv("MISSION_COUNT", 3, lambda m: m.mission_type == mission_type)
    assert count is not None, f"no MISSION_COUNT for mission_type {mission_type}"
    items = []
    for seq in range(count.count):
        qgc.send(qgc.mav.mission_request_int_encode(qgc.target_system, 1, seq, mission_type))
        item = qgc.recv("MISSION_ITEM_INT", 3, lambda m, seq=seq: m.seq == seq and m.mission_type == mission_type)
        assert item is not None, f"no MISSION_ITEM_INT {seq} of mission_type {mission_type}"
        items.append(item)
    qgc.send(qgc.mav.mission_ack_encode(qgc.target_system, 1, M.MAV_MISSION_ACCEPTED, mission_type))
    return items


def test_5_mission_fence_and_rally_download(qgc):
    mission = _download(qgc, M.MAV_MISSION_TYPE_MISSION)  # _stateRequestMission
    assert (
        len(mission) >= 3 and mission[0].command == M.MAV_CMD_NAV_TAKEOFF and mission[-1].command == M.MAV_CMD_NAV_LAND
    )
    assert all(item.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for item in mission)
    assert _download(qgc, M.MAV_MISSION_TYPE_FENCE) == []  # _stateRequestGeoFence
    assert _download(qgc, M.MAV_MISSION_TYPE_RALLY) == []  # _stateRequestRallyPoints


def test_6_home_position_streamed_and_on_request(qgc):
    home = qgc.recv("HOME_POSITION", 5)
    assert home is not None and home.latitude != 0 and home.longitude != 0
    ack, _ = qgc.request_message(M.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    again = qgc.recv("HOME_POSITION", 3)
    assert (again.latitude, again.longitude, again.altitude) == (home.latitude, home.longitude, home.altitude)


def test_7_streams_at_px4s_rates(qgc):
    """Every stream Vehicle::_mavlinkMessageReceived and its fact groups consume, at PX4's GCS rates,
    measured in simulated time between ATTITUDE stamps (the rate a ground station sees per flown second)."""
    qgc.drain()
    counts = {name: 0 for name in GCS_RATES_HZ}
    first = qgc.recv("ATTITUDE", 3)
    last = first
    samples = {}
    while last.time_boot_ms - first.time_boot_ms < 8000:
        msg = qgc.recv(tuple(GCS_RATES_HZ), 3)
        assert msg is not None
        kind = msg.get_type()
        samples[kind] = msg
        if kind == "ATTITUDE":
            last = msg
        counts[kind] += 1
    seconds = (last.time_boot_ms - first.time_boot_ms) / 1000.0
    for name, hz in GCS_RATES_HZ.items():
        if name == "ATTITUDE":
            assert counts[name] == pytest.approx(hz * seconds, abs=2), name
        else:
            assert counts[name] == pytest.approx(hz * seconds, abs=1.5), (name, counts[name], seconds)
    status = samples["SYS_STATUS"]
    assert status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK  # "Ready To Fly"
    assert 0 <= samples["BATTERY_STATUS"].battery_remaining <= 100
    assert samples["GPS_RAW_INT"].fix_type >= M.GPS_FIX_TYPE_3D_FIX  # Vehicle::_handleGpsRawInt takes 3D fixes
    assert samples["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert samples["GLOBAL_POSITION_INT"].lat != 0
    print({name: round(count / seconds, 2) for name, count in counts.items()}, f"over {seconds:.1f} simulated s")


def test_8_takeoff_the_px4_plugin_way_then_pause(qgc):
    """PX4FirmwarePlugin::guidedModeTakeoff: NAV_TAKEOFF (AMSL altitude) while disarmed, then arm once it is
    accepted; pauseVehicle: DO_REPOSITION with NaN position (hold here)."""
    home = qgc.recv("HOME_POSITION", 5)
    takeoff_amsl = home.altitude / 1000.0 + 1.5
    ack = qgc.command(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, takeoff_amsl)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert qgc.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    climbing = qgc.recv("GLOBAL_POSITION_INT", 30, lambda m: m.relative_alt > 800)
    assert climbing is not None, "did not climb"
    ack = qgc.command(
        M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan, math.nan, math.nan, math.nan
    )
    assert ack.result == M.MAV_RESULT_ACCEPTED
    hold = (4 << 16) | (3 << 24)
    assert qgc.recv("HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1 and m.custom_mode == hold) is not None
    # guidedModeGotoLocation: COMMAND_INT, MAV_FRAME_GLOBAL, lat/lon degE7, the current AMSL altitude
    frame = LocalFrame(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3)
    lat, lon, _ = frame.to_geodetic(2.0, 1.0, 0.0)
    here = qgc.recv("GLOBAL_POSITION_INT", 3)
    ack = qgc.command(
        M.MAV_CMD_DO_REPOSITION,
        -1,
        M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
        0,
        math.nan,
        round(float(lat) * 1e7),
        round(float(lon) * 1e7),
        here.alt / 1000.0,
        use_int=True,
    )
    assert ack.result == M.MAV_RESULT_ACCEPTED

    def there(m):
        east, north, _ = frame.to_local(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
        return math.hypot(float(east) - 2.0, float(north) - 1.0) < 0.1

    assert qgc.recv("GLOBAL_POSITION_INT", 30, there) is not None, "did not fly to the location"
    assert qgc.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    landed = qgc.recv("EXTENDED_SYS_STATE", 60, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
    assert landed is not None


def test_px4_parameter_table_is_consistent(vehicle):
    """Every served parameter's default passes its own checks, and a set to every allowed value or to
    the bounds of its range is taken (a spec error would swallow QGroundControl's PARAM_SET)."""
    from bridge.sitl.params import ParamStore, autopilot_params
    from bridge.sitl.px4_params import px4_parameters
    from controllers.registry import controller_names

    specs = autopilot_params(vehicle, controller_names(), None) + px4_parameters(7)
    store = ParamStore(specs)  # raises on a name listed twice
    for spec in px4_parameters(7):
        assert spec.problem(spec.default) is None, spec.name
        values = spec.allowed or tuple(v for v in (spec.minimum, spec.maximum) if math.isfinite(v) and abs(v) < 1e8)
        for value in values:
            assert store.set(spec.name, value, armed=False)[0] or spec.name == "MAV_SYS_ID", (spec.name, value)

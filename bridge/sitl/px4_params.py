"""The PX4 parameters a ground station reads from a PX4 vehicle, served by the autopilot.

QGroundControl's PX4 plugin builds its toolbar indicators and its Vehicle Setup pages from PX4
parameters; a parameter it asks for that the vehicle does not have raises the "Parameters are
missing from firmware" dialog (`ParameterManager::getParameter` -> `reportMissingParameter`). The
table below serves every parameter those pages read without first checking that it exists, each with
PX4's name and type and a value plausible for this vehicle. Names, types and most values follow
QGroundControl's PX4 mock vehicle (`src/Comms/MockLink/PX4MockLink.params`, PX4 1.17); where this
vehicle differs (a tilt-rotor carrying a load, slower than a quadrotor) the value is this vehicle's.
`docs/qgroundcontrol.md` lists which QGroundControl file reads which parameter.

Two kinds of entries:
- parameters with an effect here (`EFFECTIVE`): the manual-control and link-loss failsafe ones
  (COM_RC_IN_MODE, COM_RC_LOSS_T, NAV_RCL_ACT, COM_RCL_EXCEPT, COM_DL_LOSS_T, NAV_DLL_ACT,
  COM_DLL_EXCEPT, COM_FAIL_ACT_T), the stick scaling of POSCTL/ALTCTL (MPC_VEL_MANUAL,
  MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN, MPC_MAN_Y_MAX, MAN_DEADZONE) and MAV_SYS_ID (fixed at start);
- parameters served so the pages build (calibration ids, RC mapping, battery, geofence, ...): their
  description says "(served for ground stations; no effect here)". A ground station may set them;
  the value is kept and reported, nothing else changes.

Enumerations accept only the values this autopilot implements (`allowed`); a PARAM_SET of another
value is refused with a STATUSTEXT naming the supported ones (as `bridge.sitl.params` does).
"""

from __future__ import annotations

from bridge.sitl.params import INT32, REAL32, Apply, ParamSpec

NO_EFFECT = "(served for ground stations; no effect here)"

# PX4 enumerations (PX4-Autopilot src/modules/commander/commander_params.c, navigator_params.c)
RC_IN_MODE_RC_ONLY, RC_IN_MODE_MAVLINK_ONLY, RC_IN_MODE_FALLBACK, RC_IN_MODE_KEEP_FIRST, RC_IN_MODE_DISABLED = range(5)
LINK_LOSS_DISABLED, LINK_LOSS_HOLD, LINK_LOSS_RETURN, LINK_LOSS_LAND = 0, 1, 2, 3  # NAV_RCL_ACT, NAV_DLL_ACT
EXCEPT_MISSION, EXCEPT_AUTO_MODES, EXCEPT_OFFBOARD = 1, 2, 4  # COM_RCL_EXCEPT / COM_DLL_EXCEPT bits

AIRFRAME_TILTROTOR = 1042  # PX4 SITL's tilt-rotor airframe (ROMFS/px4fmu_common/init.d-posix/airframes/1042_tiltrotor)
SIM_IMU_DEVICE_ID = 1310988  # PX4 SITL: DRV_IMU_DEVTYPE_SIM on bus 1 (init.d-posix/rcS: CAL_ACC0_ID, CAL_GYRO0_ID)
SIM_MAG_DEVICE_ID = 197388  # PX4 SITL's simulated magnetometer (PX4MockLink.params CAL_MAG0_ID)

EFFECTIVE = (
    "MAV_SYS_ID",
    "COM_RC_IN_MODE",
    "COM_RC_LOSS_T",
    "NAV_RCL_ACT",
    "COM_RCL_EXCEPT",
    "COM_DL_LOSS_T",
    "NAV_DLL_ACT",
    "COM_DLL_EXCEPT",
    "COM_FAIL_ACT_T",
    "MPC_VEL_MANUAL",
    "MPC_Z_VEL_MAX_UP",
    "MPC_Z_VEL_MAX_DN",
    "MPC_MAN_Y_MAX",
    "MAN_DEADZONE",
)


def _int(name: str, value: int, description: str, *, allowed=None, minimum=-(2**31), maximum=2**31 - 1) -> ParamSpec:
    return ParamSpec(name, INT32, value, minimum, maximum, allowed=allowed, description=description)


def _real(name: str, value: float, description: str, minimum: float = -1e9, maximum: float = 1e9) -> ParamSpec:
    return ParamSpec(name, REAL32, value, minimum, maximum, description=description)


def px4_parameters(system_id: int) -> tuple[ParamSpec, ...]:
    """The PX4 parameters of the table (module docstring) for the vehicle of `system_id`."""
    link_loss = (LINK_LOSS_DISABLED, LINK_LOSS_HOLD, LINK_LOSS_RETURN, LINK_LOSS_LAND)
    specs = [
        # identity and airframe (AirframeComponentSummary.qml)
        ParamSpec(
            "MAV_SYS_ID",
            INT32,
            int(system_id),
            1,
            250,
            apply=Apply.DISARMED,
            description="MAVLink system id (1 + instance; fixed at start: tiltrotor autopilot --sys-id)",
        ),
        _int("MAV_COMP_ID", 1, "MAVLink component id of the autopilot " + NO_EFFECT, allowed=(1,)),
        _int("MAV_TYPE", 21, "MAV_TYPE_VTOL_TILTROTOR " + NO_EFFECT),
        _int("SYS_AUTOSTART", AIRFRAME_TILTROTOR, "airframe: PX4 SITL tilt-rotor " + NO_EFFECT),
        _int("SYS_PARAM_VER", 1, "parameter set version " + NO_EFFECT),
        # sensors (Sensors/SensorsComponent.cc, SensorsComponentSummary.qml): calibrated simulated sensors
        _int("CAL_GYRO0_ID", SIM_IMU_DEVICE_ID, "gyro 0 device id (calibrated) " + NO_EFFECT),
        _int("CAL_ACC0_ID", SIM_IMU_DEVICE_ID, "accelerometer 0 device id (calibrated) " + NO_EFFECT),
        _int("CAL_MAG0_ID", SIM_MAG_DEVICE_ID, "magnetometer 0 device id (calibrated) " + NO_EFFECT),
        _int("CAL_MAG1_ID", 0, "magnetometer 1 device id (none) " + NO_EFFECT),
        _int("CAL_MAG2_ID", 0, "magnetometer 2 device id (none) " + NO_EFFECT),
        _int("SYS_HAS_MAG", 1, "magnetometers present " + NO_EFFECT),
        _int("SYS_HAS_GPS", 1, "GNSS present " + NO_EFFECT),
        _int("SYS_HAS_BARO", 1, "barometer present " + NO_EFFECT),
        _int("SYS_HAS_NUM_ASPD", 0, "airspeed sensors (none: no airspeed calibration) " + NO_EFFECT),
        _real("SENS_DPRES_OFF", 0.001, "differential pressure offset [Pa] " + NO_EFFECT),
        _int("SENS_BOARD_ROT", 0, "board rotation (none) " + NO_EFFECT),
        # radio and flight modes (PX4RadioComponent.cc, PX4RadioComponentSummary.qml, FlightModesComponentSummary.qml)
        _int(
            "COM_RC_IN_MODE",
            RC_IN_MODE_KEEP_FIRST,
            "manual control input: 0 RC only (no RC here: sticks off), 1 MAVLink only, 2 RC and MAVLink "
            "with fallback, 3 RC or MAVLink, keep the first source, 4 disabled",
            allowed=tuple(range(5)),
        ),
        _int("RC_MAP_ROLL", 1, "RC channel of roll " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_PITCH", 2, "RC channel of pitch " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_THROTTLE", 3, "RC channel of throttle " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_YAW", 4, "RC channel of yaw " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_FLAPS", 0, "RC channel of flaps (off) " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_AUX1", 0, "RC channel of aux 1 (off) " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_AUX2", 0, "RC channel of aux 2 (off) " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_FLTMODE", 0, "RC channel of the flight mode switch (off) " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_MODE_SW", 0, "RC channel of the mode switch (off) " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_POSCTL_SW", 0, "RC channel of the position switch (off) " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_LOITER_SW", 0, "RC channel of the loiter switch (off) " + NO_EFFECT, minimum=0, maximum=18),
        _int("RC_MAP_RETURN_SW", 0, "RC channel of the return switch (off) " + NO_EFFECT, minimum=0, maximum=18),
        *(
            _int(f"COM_FLTMODE{k}", -1, f"flight mode of switch position {k} (unassigned) " + NO_EFFECT)
            for k in range(1, 7)
        ),
        # power (PowerComponentSummary.qml, BatteryParams.qml, PX4BatteryIndicator.qml): the 4S pack of streams.py
        _int("BAT1_SOURCE", 0, "battery 1 source: power module " + NO_EFFECT),
        _int("BAT1_N_CELLS", 4, "battery 1 cells " + NO_EFFECT),
        _real("BAT1_V_CHARGED", 4.2, "battery 1 full cell voltage [V] " + NO_EFFECT),
        _real("BAT1_V_EMPTY", 3.5, "battery 1 empty cell voltage [V] " + NO_EFFECT),
        _real("BAT1_CAPACITY", 2500.0, "battery 1 capacity [mAh] " + NO_EFFECT),
        _real("BAT_LOW_THR", 0.15, "low battery level [-] " + NO_EFFECT, 0.12, 0.5),
        _real("BAT_CRIT_THR", 0.07, "critical battery level [-] " + NO_EFFECT, 0.05, 0.5),
        _real("BAT_EMERGEN_THR", 0.05, "emergency battery level [-] " + NO_EFFECT, 0.03, 0.5),
        _int(
            "COM_LOW_BAT_ACT",
            0,
            "low battery action: warning (the battery never triggers a failsafe here)",
            allowed=(0,),
        ),
        # safety (SafetyComponentSummary.qml, PX4MainStatusIndicatorContentItem.qml): the link-loss failsafes
        _real("COM_RC_LOSS_T", 0.5, "manual control (RC/joystick) loss time-out [simulated s]", 0.1, 35.0),
        _int(
            "NAV_RCL_ACT",
            LINK_LOSS_RETURN,
            "manual control loss action: 0 disabled, 1 hold, 2 return, 3 land",
            allowed=link_loss,
        ),
        _int(
            "COM_RCL_EXCEPT",
            0,
            "manual control loss ignored in: bit 0 mission, 1 auto modes, 2 offboard",
            minimum=0,
            maximum=7,
        ),
        _int("COM_DL_LOSS_T", 10, "ground station (data link) loss time-out [simulated s]", minimum=1, maximum=300),
        _int(
            "NAV_DLL_ACT",
            LINK_LOSS_DISABLED,
            "ground station loss action: 0 disabled, 1 hold, 2 return, 3 land",
            allowed=link_loss,
        ),
        _int(
            "COM_DLL_EXCEPT",
            0,
            "ground station loss ignored in: bit 0 mission, 1 auto modes, 2 offboard",
            minimum=0,
            maximum=7,
        ),
        _real(
            "COM_FAIL_ACT_T",
            5.0,
            "hold this long [simulated s] before a link-loss return or landing (0: at once)",
            0.0,
            25.0,
        ),
        _real("RTL_DESCEND_ALT", 3.0, "return: loiter altitude [m] " + NO_EFFECT, 0.5, 100.0),
        _real("RTL_LAND_DELAY", 0.0, "return: land at once [s] " + NO_EFFECT, -1.0, 300.0),
        _int("RTL_TYPE", 0, "return to the closest of home and the rally points", allowed=(0,)),
        # geofence (GeoFenceController: GF_MAX_HOR_DIST): GF_ACTION is bridge.sitl.geofence's (it acts);
        # the geofence always predicts the breach (GF_PREDICT is kept for the ground stations)
        _real("GF_MAX_HOR_DIST", 0.0, "circular fence radius around home (0: none) [m] " + NO_EFFECT, 0.0, 10000.0),
        _real("GF_MAX_VER_DIST", 0.0, "fence height above home (0: none) [m] " + NO_EFFECT, 0.0, 10000.0),
        _int("GF_SOURCE", 0, "geofence position source " + NO_EFFECT),
        _int("GF_PREDICT", 0, "geofence breach prediction " + NO_EFFECT),
        # flight-mode indicator (PX4FlightModeIndicator.qml), the firmware plugin (maximum speed) and the sticks
        _real("NAV_ACC_RAD", 0.3, "mission acceptance radius [m] " + NO_EFFECT, 0.05, 200.0),
        _real("MPC_XY_VEL_MAX", 1.0, "largest horizontal speed [m/s] " + NO_EFFECT, 0.1, 20.0),
        _real("MPC_XY_CRUISE", 0.6, "mission cruise speed [m/s] " + NO_EFFECT, 0.1, 20.0),
        _real("MPC_VEL_MANUAL", 1.0, "POSCTL/ALTCTL horizontal speed at full stick [m/s]", 0.1, 3.0),
        _real("MPC_Z_VEL_MAX_UP", 0.6, "POSCTL/ALTCTL climb speed at full throttle [m/s]", 0.1, 2.0),
        _real(
            "MPC_Z_VEL_MAX_DN", 0.5, "POSCTL/ALTCTL descent speed at zero throttle [m/s] (< 1 m/s touchdown)", 0.1, 0.9
        ),
        _real("MPC_MAN_Y_MAX", 45.0, "POSCTL/ALTCTL yaw rate at full stick [deg/s]", 5.0, 180.0),
        _real("MAN_DEADZONE", 0.1, "stick dead zone [-]", 0.0, 0.5),
    ]
    return tuple(specs)

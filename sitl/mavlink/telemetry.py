"""Telemetry messages, each built from the VehicleState snapshot alone: `builder(mav, st)`.

No builder reads the physics or the autopilot, so the wire format can not reach into either;
`streams.py` decides when each goes out. Values that could overflow a field are clamped
(telemetry never raises on an extreme state).
"""
from __future__ import annotations

import math

from quadswarm.dialect import COPTER_MODES
from quadswarm.dialect import mavlink as M

# MAVLink message ids
HEARTBEAT, SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE = 0, 1, 2, 24, 30
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, MISSION_CURRENT, VFR_HUD = 32, 33, 42, 74
GPS_GLOBAL_ORIGIN, BATTERY_STATUS, AUTOPILOT_VERSION, HOME_POSITION, EXTENDED_SYS_STATE = 49, 147, 148, 242, 245

AUTO = COPTER_MODES["AUTO"]
FIRMWARE_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255   # reported as ArduCopter 4.5.0 "official"
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT |
                M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT |
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST |
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED |
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG |
           M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL |
           M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION |
           M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL |
           M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY)
GPS_BIT = M.MAV_SYS_STATUS_SENSOR_GPS
PREARM_BIT = M.MAV_SYS_STATUS_PREARM_CHECK
SENSORS_PRESENT = SENSORS | GPS_BIT | PREARM_BIT


def _i32(x: float) -> int:
    if not math.isfinite(x):
        return 0
    return int(max(-2147483648, min(2147483647, x)))


def _i16(x: float) -> int:
    if not math.isfinite(x):
        return 0
    return int(max(-32768, min(32767, x)))


def _u16(x: float) -> int:
    if not math.isfinite(x):
        return 0
    return int(max(0, min(65535, x)))


def heartbeat(mav, st) -> None:
    """The ArduCopter identity: a quadrotor, ArduPilot, the custom mode in force."""
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    if st.armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if st.failsafe:
        status = M.MAV_STATE_CRITICAL
    else:
        status = M.MAV_STATE_ACTIVE if st.armed else M.MAV_STATE_STANDBY
    mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, st.mode, status)


def sys_status(mav, st) -> None:
    # GEOFENCE: healthy though not present (no fence, never breached), as ArduPilot reports it
    health = SENSORS | M.MAV_SYS_STATUS_GEOFENCE | (GPS_BIT if st.gps_ok else 0) | (PREARM_BIT if st.healthy else 0)
    mav.sys_status_send(
        SENSORS_PRESENT, SENSORS_PRESENT, health, _u16(st.load_permille),
        _u16(st.batt_volts * 1000), _i16(st.batt_amps * 100), max(-1, min(100, int(st.batt_remaining))),
        0, _u16(st.bad_packets), 0, 0, 0, 0)


def extended_sys_state(mav, st) -> None:
    mav.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, st.landed_state)


def gps_raw_int(mav, st) -> None:
    vn, ve, _ = st.vel_ned
    gs = math.hypot(vn, ve)
    cog = (math.degrees(math.atan2(ve, vn)) % 360.0) * 100.0 if gs > 0.2 else 0.0
    fix = 3 if st.gps_ok else 0
    mav.gps_raw_int_send(int(st.t * 1e6), fix, _i32(st.lat * 1e7), _i32(st.lon * 1e7), _i32(st.alt_amsl * 1000),
                         80 if fix else 9999, 120 if fix else 9999, _u16(gs * 100), _u16(cog), 12 if fix else 0)


def mission_current(mav, st) -> None:
    auto = st.mode == AUTO
    if st.mission_count == 0:
        state = M.MISSION_STATE_NO_MISSION
    elif st.mission_done:
        state = M.MISSION_STATE_COMPLETE
    elif auto and st.armed:
        state = M.MISSION_STATE_ACTIVE
    elif st.mission_seq > 0:
        state = M.MISSION_STATE_PAUSED
    else:
        state = M.MISSION_STATE_NOT_STARTED
    mav.mission_current_send(st.mission_seq, st.mission_count, state, 1 if auto else 0)


def attitude(mav, st) -> None:
    r, p, y = st.euler
    wp, wq, wr = st.rates_body
    mav.attitude_send(st.time_boot_ms, r, p, y, wp, wq, wr)


def local_position_ned(mav, st) -> None:
    (x, y, z), (vx, vy, vz) = st.pos_ned, st.vel_ned
    mav.local_position_ned_send(st.time_boot_ms, x, y, z, vx, vy, vz)


def global_position_int(mav, st) -> None:
    vn, ve, vd = st.vel_ned
    hdg = (math.degrees(st.euler[2]) % 360.0) * 100.0
    mav.global_position_int_send(
        st.time_boot_ms, _i32(st.lat * 1e7), _i32(st.lon * 1e7), _i32(st.alt_amsl * 1000),
        _i32(st.alt_rel * 1000), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), _u16(hdg) % 36000)


def vfr_hud(mav, st) -> None:
    vn, ve, vd = st.vel_ned
    gs = math.hypot(vn, ve)
    hdg = int(math.degrees(st.euler[2]) % 360.0) % 360
    mav.vfr_hud_send(gs, gs, hdg, _u16(st.throttle_pct), st.alt_amsl, -vd)


def battery_status(mav, st) -> None:
    cells = [_u16(st.batt_volts * 1000 / 3)] * 3 + [65535] * 7
    mav.battery_status_send(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells, _i16(st.batt_amps * 100),
        _i32(st.batt_consumed_mah), _i32(st.batt_energy_hj), max(-1, min(100, int(st.batt_remaining))),
        0, M.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)


def system_time(mav, st) -> None:
    mav.system_time_send(st.time_unix_us, st.time_boot_ms)


def home_position(mav, st) -> None:
    hn, he, hd = st.home_ned
    mav.home_position_send(_i32(st.home_lat * 1e7), _i32(st.home_lon * 1e7), _i32(st.home_alt_amsl * 1000),
                           hn, he, hd, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(st.t * 1e6))


def gps_global_origin(mav, st) -> None:
    o = st.origin
    mav.gps_global_origin_send(_i32(o.lat * 1e7), _i32(o.lon * 1e7), _i32(o.alt * 1000), int(st.t * 1e6))


def autopilot_version(mav, st) -> None:
    uid2 = list(st.uid.to_bytes(8, "little")) + [st.sysid] + [0] * 9
    mav.autopilot_version_send(CAPABILITIES, FIRMWARE_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                               st.uid, uid2)


BUILDERS = {
    HEARTBEAT: heartbeat,
    SYS_STATUS: sys_status,
    EXTENDED_SYS_STATE: extended_sys_state,
    GPS_RAW_INT: gps_raw_int,
    MISSION_CURRENT: mission_current,
    ATTITUDE: attitude,
    LOCAL_POSITION_NED: local_position_ned,
    GLOBAL_POSITION_INT: global_position_int,
    VFR_HUD: vfr_hud,
    BATTERY_STATUS: battery_status,
    SYSTEM_TIME: system_time,
    HOME_POSITION: home_position,
    GPS_GLOBAL_ORIGIN: gps_global_origin,
    AUTOPILOT_VERSION: autopilot_version,
}

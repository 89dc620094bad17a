"""Telemetry streams: which message goes out how often (sim time), and how each is built.

Rates are per agent (all links share them) and settable by SET_MESSAGE_INTERVAL (per
message) and REQUEST_DATA_STREAM (ArduPilot's stream groups). All times are sim time: at
``--speedup 20`` a 10 Hz stream is 10 messages per simulated second, 200 per wall second.
A stream can not run faster than the agent wakes (one message per wake-up at most).

Builders read the vehicle-state snapshot (``agent.state``, a `sitl.autopilot.VehicleState`)
so the wire format never reaches into the physics.
"""
from __future__ import annotations

import math

from quadswarm.dialect import mavlink as M

# MAVLink message ids
HEARTBEAT, SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE = 0, 1, 2, 24, 30
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, MISSION_CURRENT, VFR_HUD = 32, 33, 42, 74
GPS_GLOBAL_ORIGIN, BATTERY_STATUS, AUTOPILOT_VERSION, HOME_POSITION, EXTENDED_SYS_STATE = 49, 147, 148, 242, 245

# default interval (sim s; 0 = off) of every streamable message
DEFAULT_INTERVALS = {
    HEARTBEAT: 1.0,
    SYS_STATUS: 1.0,
    EXTENDED_SYS_STATE: 1.0,
    GPS_RAW_INT: 1.0,
    MISSION_CURRENT: 1.0,
    ATTITUDE: 0.1,
    LOCAL_POSITION_NED: 0.25,
    GLOBAL_POSITION_INT: 0.25,
    VFR_HUD: 0.25,
    BATTERY_STATUS: 1.0,
    SYSTEM_TIME: 1.0,
    HOME_POSITION: 5.0,
    GPS_GLOBAL_ORIGIN: 5.0,
}

# REQUEST_DATA_STREAM groups (ArduPilot's MAV_DATA_STREAM assignment)
STREAM_GROUPS = {
    1: (),                                                           # RAW_SENSORS
    2: (SYS_STATUS, EXTENDED_SYS_STATE, GPS_RAW_INT, MISSION_CURRENT),  # EXTENDED_STATUS
    3: (), 4: (),                                                    # RC_CHANNELS, RAW_CONTROLLER
    6: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),                    # POSITION
    10: (ATTITUDE,),                                                 # EXTRA1
    11: (VFR_HUD,),                                                  # EXTRA2
    12: (SYSTEM_TIME, BATTERY_STATUS, HOME_POSITION, GPS_GLOBAL_ORIGIN),  # EXTRA3
}
STREAM_GROUPS[0] = tuple(m for g in STREAM_GROUPS.values() for m in g)

S = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG | \
    M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | \
    M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | \
    M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | \
    M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY
GPS_BIT = M.MAV_SYS_STATUS_SENSOR_GPS
PREARM_BIT = M.MAV_SYS_STATUS_PREARM_CHECK
SENSORS_PRESENT = S | GPS_BIT | PREARM_BIT


def _i32(x: float) -> int:
    """Clamp a finite float into int32 (telemetry never raises on an extreme state)."""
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


class Telemetry:
    def __init__(self, agent, min_interval: float):
        self.a = agent
        self.min_interval = min_interval
        self.interval = dict(DEFAULT_INTERVALS)
        self.next_due = {m: 0.0 for m in self.interval}
        self._next_any = 0.0
        self.builders = {
            HEARTBEAT: agent.send_heartbeat,
            SYS_STATUS: self.sys_status,
            EXTENDED_SYS_STATE: self.extended_sys_state,
            GPS_RAW_INT: self.gps_raw_int,
            MISSION_CURRENT: self.mission_current,
            ATTITUDE: self.attitude,
            LOCAL_POSITION_NED: self.local_position_ned,
            GLOBAL_POSITION_INT: self.global_position_int,
            VFR_HUD: self.vfr_hud,
            BATTERY_STATUS: self.battery_status,
            SYSTEM_TIME: self.system_time,
            HOME_POSITION: self.home_position,
            GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            AUTOPILOT_VERSION: agent.send_autopilot_version,
        }

    # -- scheduling
    def tick(self, now: float) -> None:
        if now < self._next_any:
            return
        nxt = math.inf
        for msgid, iv in self.interval.items():
            if iv <= 0.0:
                continue
            due = self.next_due[msgid]
            if now >= due:
                self.builders[msgid]()
                due += iv
                if due <= now:
                    due = now + iv
                self.next_due[msgid] = due
            if due < nxt:
                nxt = due
        self._next_any = nxt

    def set_interval(self, msgid: int, interval_s: float) -> bool:
        """interval_s < 0: off, 0: default, > 0: that interval (clamped to the wake period)."""
        if msgid not in DEFAULT_INTERVALS:
            return False
        if interval_s < 0:
            iv = 0.0
        elif interval_s == 0:
            iv = DEFAULT_INTERVALS[msgid]
        else:
            iv = max(interval_s, self.min_interval)
        self.interval[msgid] = iv
        self.next_due[msgid] = self.a.vehicle.t
        self._next_any = 0.0
        return True

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> bool:
        group = STREAM_GROUPS.get(stream_id)
        if group is None:
            return False
        for msgid in group:
            self.set_interval(msgid, 1.0 / rate_hz if (start and rate_hz > 0) else -1.0)
        return True

    def send_now(self, msgid: int) -> bool:
        b = self.builders.get(msgid)
        if b is None:
            return False
        b()
        return True

    # -- builders
    def sys_status(self):
        a, st = self.a, self.a.state
        # GEOFENCE: healthy though not present (no fence, never breached), as ArduPilot reports it
        health = S | M.MAV_SYS_STATUS_GEOFENCE | (GPS_BIT if st.gps_ok else 0) | (PREARM_BIT if st.healthy else 0)
        a.mav.sys_status_send(
            SENSORS_PRESENT, SENSORS_PRESENT, health, _u16(a.load_permille),
            _u16(st.batt_volts * 1000), _i16(st.batt_amps * 100), max(-1, min(100, int(st.batt_remaining))),
            0, _u16(a.link.bad_packets), 0, 0, 0, 0)

    def extended_sys_state(self):
        self.a.mav.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, self.a.state.landed_state)

    def gps_raw_int(self):
        a, st = self.a, self.a.state
        lat, lon, alt = st.lat, st.lon, st.alt_amsl
        vn, ve, _ = st.vel_ned
        gs = math.hypot(vn, ve)
        cog = (math.degrees(math.atan2(ve, vn)) % 360.0) * 100.0 if gs > 0.2 else 0.0
        fix = 3 if st.gps_ok else 0
        a.mav.gps_raw_int_send(int(st.t * 1e6), fix, _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000),
                               80 if fix else 9999, 120 if fix else 9999, _u16(gs * 100), _u16(cog),
                               12 if fix else 0)

    def mission_current(self):
        a, ap = self.a, self.a.ap
        n = len(ap.mission)
        if n == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif ap.mission_done:
            state = M.MISSION_STATE_COMPLETE
        elif ap.mode == 3 and ap.armed:
            state = M.MISSION_STATE_ACTIVE
        elif ap.mission_current > 0:
            state = M.MISSION_STATE_PAUSED
        else:
            state = M.MISSION_STATE_NOT_STARTED
        a.mav.mission_current_send(ap.mission_current, n, state, 1 if ap.mode == 3 else 0)

    def attitude(self):
        st = self.a.state
        r, p, y = st.euler
        wp, wq, wr = st.rates_body
        self.a.mav.attitude_send(st.time_boot_ms, r, p, y, wp, wq, wr)

    def local_position_ned(self):
        st = self.a.state
        (x, y, z), (vx, vy, vz) = st.pos_ned, st.vel_ned
        self.a.mav.local_position_ned_send(st.time_boot_ms, x, y, z, vx, vy, vz)

    def global_position_int(self):
        st = self.a.state
        vn, ve, vd = st.vel_ned
        hdg = (math.degrees(st.euler[2]) % 360.0) * 100.0
        self.a.mav.global_position_int_send(
            st.time_boot_ms, _i32(st.lat * 1e7), _i32(st.lon * 1e7), _i32(st.alt_amsl * 1000),
            _i32(st.alt_rel * 1000), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), _u16(hdg) % 36000)

    def vfr_hud(self):
        st = self.a.state
        vn, ve, vd = st.vel_ned
        gs = math.hypot(vn, ve)
        hdg = int(math.degrees(st.euler[2]) % 360.0) % 360
        self.a.mav.vfr_hud_send(gs, gs, hdg, _u16(st.throttle_pct), st.alt_amsl, -vd)

    def battery_status(self):
        st = self.a.state
        cells = [_u16(st.batt_volts * 1000 / 3)] * 3 + [65535] * 7
        self.a.mav.battery_status_send(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells, _i16(st.batt_amps * 100),
            _i32(st.batt_consumed_mah), _i32(st.batt_energy_hj), max(-1, min(100, int(st.batt_remaining))),
            0, M.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)

    def system_time(self):
        a, st = self.a, self.a.state
        a.mav.system_time_send(int(a.unix_epoch_us + st.t * 1e6), st.time_boot_ms)

    def home_position(self):
        a = self.a
        hn, he, hd = a.ap.home
        lat, lon, alt = a.ned_to_global(hn, he, hd)
        a.mav.home_position_send(_i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000), hn, he, hd,
                                 [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(a.state.t * 1e6))

    def gps_global_origin(self):
        a = self.a
        lat, lon, alt = a.origin.lat, a.origin.lon, a.origin.alt
        a.mav.gps_global_origin_send(_i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000), int(a.state.t * 1e6))

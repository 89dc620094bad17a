"""The ground station's MAVLink proxy of one vehicle: what it last said, and what we send it.

A `VehicleLink` keeps the latest heartbeat (mode, armed), position and velocity (in its own
LOCAL_NED and, once its frame is known, in the swarm frame), heading, origin and home,
command acks and the mission-protocol state of one vehicle, and sends it commands,
setpoints and missions. It is fed by `gcs.hub.Hub`, which routes decoded messages by
system id. Nothing here imports the simulator: the GCS knows vehicles only through MAVLink.

Protocol retries run on wall time: acks come back at once whatever the swarm's speedup.
Everything a link sends is signed when the hub has a signing key (gcs.hub, quadswarm.signing).
"""
from __future__ import annotations

import math
import time

import numpy as np

from quadswarm.dialect import mavlink
from quadswarm.geodesy import Geodetic, for_autopilot
from quadswarm.signing import MAVLink, share

from .frames import FrameMap

GCS_SYSID = 255
GCS_COMPID = 190
PARAM_RETRY_S, PARAM_TRIES = 1.0, 10     # an unanswered PARAM_REQUEST_READ is resent (wall s), this often

# SET_POSITION_TARGET_LOCAL_NED type_mask: position + velocity + acceleration + yaw, yaw rate ignored
# (2048; ArduCopter flies the acceleration as feed-forward, the FORCE bit 512 stays clear)
TYPE_MASK_POS_VEL_ACC_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


class _Writer:
    """File-like sink that pymavlink's encoder writes packed frames to (and the hub's --tlog, if open)."""

    __slots__ = ("sock", "addr", "hub")

    def __init__(self, sock, addr, hub=None):
        self.sock, self.addr, self.hub = sock, addr, hub

    def write(self, buf):
        log = self.hub.tlog if self.hub is not None else None
        if log is not None:
            log.write(buf)
        self.send_unlogged(buf)

    def send_unlogged(self, buf):
        """Send a packet already logged (the hub's one heartbeat to many)."""
        try:
            self.sock.sendto(buf, self.addr)
        except OSError:
            pass


class Command:
    """A COMMAND_LONG in flight: resent every `interval` wall s until acked or `max_tries`."""

    __slots__ = ("cmd", "params", "sent", "tries", "result", "interval", "max_tries")

    def __init__(self, cmd, params, interval, max_tries):
        self.cmd, self.params = cmd, params
        self.sent, self.tries, self.result = 0.0, 0, None
        self.interval, self.max_tries = interval, max_tries


def _column(name: str, convert, doc: str | None = None):
    """A read-only attribute that is this link's row of FleetTable column `name`."""
    return property(lambda self: convert(getattr(self._table, name)[self._row]), doc=doc)


class VehicleLink:
    """Telemetry state of one vehicle and the commands the GCS sends it.

    Vectors: `pos_local`/`vel_local` in the vehicle's LOCAL_NED (m, m/s), `pos_ned`/`vel_ned`
    in the swarm NED frame (None / zeros until both a position and the frame are known);
    `yaw` in the swarm frame, rad. Times: `t_boot` is the vehicle's time_boot of the last
    position (s), `pos_wall` and `last_heartbeat` the wall times (monotonic s) they arrived.
    What the fleet view reads (those, mode, armed, fresh) is kept in the hub's FleetTable.
    """

    def __init__(self, hub, sysid: int, compid: int, sock, addr):
        self.hub = hub
        self.sysid, self.compid = sysid, compid
        self.writer = _Writer(sock, addr, hub)
        self.mav = MAVLink(self.writer, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        share(hub.signing, self.mav)     # signed (when the hub has a key) on the hub's one timestamp
        self.first_seen = time.monotonic()
        # what the fleet view reads lives in the hub's FleetTable, this vehicle's row
        self._table, self._row = hub.table, hub.table.add(sysid)
        self.autopilot = None
        self.pos_local = None
        self.vel_local = np.zeros(3)
        self.t_boot = 0.0
        self.origin: Geodetic | None = None
        self.origin_source = None
        self.home: Geodetic | None = None
        self.home_local = None           # HOME_POSITION's x, y, z: home in the vehicle's LOCAL_NED, m (3,)
        self.global_pos: Geodetic | None = None
        self.frame: FrameMap | None = None
        self.sensors_present = 0
        self.sensors_health = 0
        self.have_sys_status = False
        self.battery_remaining = -1      # SYS_STATUS battery_remaining, % (-1: not reported)
        self.pending: dict[int, Command] = {}
        self.acks: dict[int, int] = {}
        self.mission_items: list = []
        self.mission_state = None        # None | 'uploading' | 'done' | 'failed'
        self.mission_result = None
        self.mission_sent = 0.0
        self.mission_current = -1
        self.mission_reached = -1
        self.setpoints_sent = 0
        self.params: dict[str, float] = {}     # PARAM_VALUEs heard, by name (gcs/fence.py asks for some)
        self.param_wants: dict[str, list] = {}  # name -> [wall s last asked, tries]

    # ---- the fleet table's row ---------------------------------------------------
    @property
    def pos_ned(self) -> np.ndarray | None:
        return self._table.pos_ned[self._row].copy() if self._table.has_pos[self._row] else None

    vel_ned = _column("vel_ned", np.copy)
    yaw = _column("yaw", float)
    custom_mode = _column("mode", int)
    armed = _column("armed", bool)
    last_heartbeat = _column("last_heartbeat", float)
    pos_wall = _column("pos_wall", float)
    fresh = _column("fresh", bool, "A position arrived since the last setpoint went out.")

    def _set_ned(self):
        tb, r, fr = self._table, self._row, self.frame
        tb.pos_ned[r] = fr.to_swarm(self.pos_local)
        tb.vel_ned[r] = fr.vec_to_swarm(self.vel_local)
        tb.has_pos[r] = True

    # ---- derived -----------------------------------------------------------------
    @property
    def geodesy(self):
        """How this vehicle converts lat/lon to its LOCAL_NED (ArduPilot's sphere, or WGS-84 for PX4)."""
        return for_autopilot(self.autopilot)

    def prearm_ok(self) -> bool:
        """PREARM_CHECK bit healthy when SYS_STATUS reports it (True if not reported)."""
        bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if not self.have_sys_status or not (self.sensors_present & bit):
            return True
        return bool(self.sensors_health & bit)

    def set_frame(self, swarm_origin: Geodetic | None, shared: bool = False):
        """Place this vehicle in the swarm frame (needs its origin), or assume it shares the swarm's."""
        if shared:
            self.frame = FrameMap.identity()
        elif swarm_origin is not None and self.origin is not None:
            self.frame = FrameMap.between(self.origin, swarm_origin, self.geodesy)
        if self.frame is not None and self.pos_local is not None:
            self._set_ned()

    # ---- sending -----------------------------------------------------------------
    def command(self, cmd: int, *params, interval: float = 0.5, max_tries: int = 10):
        """Send COMMAND_LONG (retried on wall time until acked or max_tries)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        c = Command(cmd, p, interval, max_tries)
        self.pending[cmd] = c
        self.acks.pop(cmd, None)
        self._send_command(c, time.monotonic())
        return c

    def request_params(self, names):
        """PARAM_REQUEST_READ for each name; the answers land in `params` (resent until answered)."""
        for name in names:
            self.param_wants[name] = [-math.inf, 0]
        self._request_params(time.monotonic())

    def _request_params(self, wall: float):
        for name, want in list(self.param_wants.items()):
            if name in self.params or want[1] >= PARAM_TRIES:
                del self.param_wants[name]
            elif wall - want[0] >= PARAM_RETRY_S:
                self.mav.param_request_read_send(self.sysid, self.compid, name.encode(), -1)
                want[0], want[1] = wall, want[1] + 1

    def _send_command(self, c: Command, wall: float):
        c.sent = wall
        c.tries += 1
        self.mav.command_long_send(self.sysid, self.compid, c.cmd, min(c.tries - 1, 255), *c.params)

    def set_mode(self, mode: int):
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def arm(self, arm: bool = True):
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1 if arm else 0)

    def takeoff(self, alt_m: float):
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, alt_m, max_tries=5)

    def request_message(self, msgid: int):
        """MAV_CMD_REQUEST_MESSAGE (512): one copy of a message now."""
        self.mav.command_long_send(self.sysid, self.compid, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                   float(msgid), 0, 0, 0, 0, 0, 0)

    def set_message_interval(self, msgid: int, hz: float):
        us = -1 if hz <= 0 else 1e6 / hz
        p = [float(msgid), float(us), 0, 0, 0, 0, 0]
        c = Command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, p, 0.5, 10)
        # several intervals may be pending at once, so each gets its own (negative) key
        self.pending[-(msgid + 1)] = c
        self._send_command(c, time.monotonic())

    def setpoint(self, pos_ned, vel_ned, acc_ned, yaw: float):
        """SET_POSITION_TARGET_LOCAL_NED from a swarm-frame target, converted into this vehicle's frame.

        pos_ned (3,) m, vel_ned (3,) m/s and acc_ned (3,) m/s^2 in the swarm frame, yaw rad in the swarm frame.
        """
        fr = self.frame or FrameMap.identity()
        p = fr.to_local(pos_ned)
        v = fr.vec_to_local(vel_ned)
        a = fr.vec_to_local(acc_ned)
        y = fr.yaw_to_local(yaw)
        self.mav.set_position_target_local_ned_send(
            int(self.t_boot * 1000) & 0xFFFFFFFF, self.sysid, self.compid, mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POS_VEL_ACC_YAW, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]),
            float(a[0]), float(a[1]), float(a[2]), float(y), 0.0)
        self.setpoints_sent += 1
        self._table.fresh[self._row] = False

    def upload_mission(self, items: list):
        """Start a mission upload: items are MAVLink_mission_item_int_message objects (seq 0..n-1)."""
        self.mission_items = items
        self.mission_state = "uploading"
        self.mission_result = None
        self._send_mission_count(time.monotonic())

    def _send_mission_count(self, wall):
        self.mission_sent = wall
        self.mav.mission_count_send(self.sysid, self.compid, len(self.mission_items), 0)

    # ---- receiving ---------------------------------------------------------------
    def handle(self, m, wall: float):
        mid = m.get_msgId()
        tb, r = self._table, self._row
        if mid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            self.pos_local = np.array((m.x, m.y, m.z))
            self.vel_local = np.array((m.vx, m.vy, m.vz))
            if self.frame is not None:
                self._set_ned()
            self.t_boot = m.time_boot_ms * 1e-3
            tb.pos_wall[r], tb.pos_boot[r] = wall, self.t_boot
            tb.fresh[r] = True
            self.hub.on_time(self, self.t_boot, wall)
            tb.heard_t[r] = self.hub.clock.running(wall)
        elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            tb.last_heartbeat[r] = wall
            tb.heard_t[r] = self.hub.clock.running(wall)
            tb.mode[r] = m.custom_mode
            tb.armed[r] = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.autopilot = m.autopilot
        elif mid == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            tb.yaw[r] = self.frame.yaw_to_swarm(m.yaw) if self.frame else m.yaw
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            self.acks[m.command] = m.result
            c = self.pending.get(m.command)
            if c is not None and m.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                c.result = m.result
                del self.pending[m.command]
            elif m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                # acks do not say which message; clear the oldest pending interval request
                keys = [k for k in self.pending if k < 0]
                if keys:
                    self.pending.pop(min(keys, key=lambda k: self.pending[k].sent)).result = m.result
        elif mid == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            o = Geodetic.from_mavlink(m.latitude, m.longitude, m.altitude)
            if o != self.origin:
                self.origin, self.origin_source = o, "GPS_GLOBAL_ORIGIN"
                self.hub.on_origin(self)
        elif mid == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            self.home = Geodetic.from_mavlink(m.latitude, m.longitude, m.altitude)
            self.home_local = np.array((m.x, m.y, m.z))
            if self.origin_source in (None, "GLOBAL_POSITION_INT"):
                # HOME_POSITION carries home in both frames, so the origin is home minus its local position
                self.origin = self.geodesy.to_geodetic(-self.home_local, self.home)
                self.origin_source = "HOME_POSITION"
                self.hub.on_origin(self)
        elif mid == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            self.global_pos = Geodetic.from_mavlink(m.lat, m.lon, m.alt)
            # the last resort: the global fix minus the local position of the same instant
            if (self.origin_source is None and self.pos_local is not None and wall - self.first_seen > 3.0
                    and abs(m.time_boot_ms * 1e-3 - self.t_boot) < 0.06):
                self.origin = self.geodesy.to_geodetic(-self.pos_local, self.global_pos)
                self.origin_source = "GLOBAL_POSITION_INT"
                self.hub.on_origin(self)
        elif mid == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            self.sensors_present = m.onboard_control_sensors_present
            self.sensors_health = m.onboard_control_sensors_health
            self.have_sys_status = True
            self.battery_remaining = m.battery_remaining
        elif mid in (mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST):
            if self.mission_state == "uploading" and 0 <= m.seq < len(self.mission_items):
                self.mission_sent = wall
                self.mav.send(self.mission_items[m.seq])
        elif mid == mavlink.MAVLINK_MSG_ID_MISSION_ACK:
            if self.mission_state == "uploading":
                self.mission_result = m.type
                self.mission_state = "done" if m.type == mavlink.MAV_MISSION_ACCEPTED else "failed"
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_VALUE:
            self.params[m.param_id] = float(m.param_value)
        elif mid == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            self.mission_current = m.seq
        elif mid == mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED:
            self.mission_reached = m.seq

    def service(self, wall: float):
        """Resend unacknowledged commands and stalled mission uploads."""
        for key, c in list(self.pending.items()):
            if wall - c.sent >= c.interval:
                if c.tries >= c.max_tries:
                    c.result = -1
                    del self.pending[key]
                else:
                    self._send_command(c, wall)
        if self.mission_state == "uploading" and wall - self.mission_sent > 1.0:
            self._send_mission_count(wall)
        if self.param_wants:
            self._request_params(wall)

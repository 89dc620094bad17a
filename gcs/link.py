"""MAVLink links from the ground station to N vehicles, and each vehicle's telemetry state.

One `Hub` owns a few UDP sockets and a MAVLink parser per remote address; every decoded
message is routed by its source system id to a `Vehicle`, which keeps the latest
heartbeat, position, velocity, attitude, origin, acks and mission-protocol state, and
knows how to send commands and setpoints to that vehicle. Nothing here imports the
simulator: the GCS knows vehicles only through MAVLink.

URLs:
  udpout:HOST:PORT   send to HOST:PORT first; the vehicle answers the sender (one vehicle)
  udpin:HOST:PORT    listen on HOST:PORT; vehicles that stream to it are learnt (any number)
  udp:HOST:PORT      same as udpin (pymavlink's meaning)
For `--count N --base-port P` the hub uses one socket sending to P .. P+N-1.

Time: sim time comes from the vehicles' time_boot_ms (see SimClock); protocol retries
run on wall time, since acks come back at once whatever the speedup.
"""
from __future__ import annotations

import collections
import math
import select
import socket
import time

import numpy as np

from quadswarm.dialect import COPTER_MODE_NAMES, mavlink
from quadswarm.geodesy import Geodetic, for_autopilot

from .frames import FrameMap

GCS_SYSID = 255
GCS_COMPID = 190

# SET_POSITION_TARGET_LOCAL_NED type_mask: use position + velocity + yaw, ignore accel, yaw rate
TYPE_MASK_POS_VEL_YAW = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


def parse_url(url: str) -> tuple[str, str, int]:
    """'udpout:H:P' / 'udpin:H:P' / 'udp:H:P' -> (mode 'out'|'in', host, port); ValueError otherwise."""
    try:
        scheme, rest = url.split(":", 1)
        if rest.startswith("//"):
            rest = rest[2:]
        host, port_s = rest.rsplit(":", 1)
        port = int(port_s)
    except ValueError:
        raise ValueError(f"bad MAVLink URL {url!r} (expected udpout:HOST:PORT or udpin:HOST:PORT)") from None
    scheme = scheme.lower()
    if scheme not in ("udpout", "udpin", "udp") or not 0 < port < 65536 or not host:
        raise ValueError(f"bad MAVLink URL {url!r} (expected udpout:HOST:PORT or udpin:HOST:PORT)")
    return ("out" if scheme == "udpout" else "in"), host, port


class _Writer:
    """File-like sink that pymavlink's encoder writes packed frames to."""

    __slots__ = ("sock", "addr", "sent")

    def __init__(self, sock, addr):
        self.sock, self.addr, self.sent = sock, addr, 0

    def write(self, buf):
        try:
            self.sock.sendto(buf, self.addr)
            self.sent += 1
        except OSError:
            pass


class SimClock:
    """Sim time estimated from a reference vehicle's time_boot_ms against the wall clock.

    now() = last sim sample + (wall - its wall) * rate, with the rate measured over the
    last few seconds of samples (falls back to `speedup_hint` until measured). The
    output is continuous when the reference vehicle changes, and never runs backwards.
    """

    def __init__(self, speedup_hint: float = 1.0):
        self.rate = float(speedup_hint)
        self.source = None
        self._offset = 0.0          # added to the source's time_boot to give clock time
        self._samples = collections.deque(maxlen=64)
        self._last_out = -math.inf
        self.valid = False

    def update(self, source, t_boot_s: float, wall: float):
        if source != self.source:
            cont = self.now(wall) if self.valid else t_boot_s
            self.source = source
            self._offset = cont - t_boot_s
            self._samples.clear()
        self._samples.append((wall, t_boot_s + self._offset))
        w0, s0 = self._samples[0]
        if wall - w0 > 0.3:
            r = (self._samples[-1][1] - s0) / (wall - w0)
            if r > 0:
                self.rate = r
        self.valid = True

    def now(self, wall: float | None = None) -> float:
        if not self._samples:
            return self._last_out if self.valid else 0.0
        wall = time.monotonic() if wall is None else wall
        w, s = self._samples[-1]
        # do not extrapolate more than 0.5 s of sim beyond the last sample
        out = s + min(max(wall - w, 0.0) * self.rate, 0.5)
        if out < self._last_out:
            out = self._last_out
        self._last_out = out
        return out

    def wall_at(self, t_sim: float, wall_now: float) -> float:
        """Wall time at which the clock will read t_sim (estimate)."""
        cur = self.now(wall_now)
        return wall_now + max(0.0, t_sim - cur) / max(self.rate, 1e-6)


class Command:
    __slots__ = ("cmd", "params", "sent", "tries", "result", "interval", "max_tries")

    def __init__(self, cmd, params, interval, max_tries):
        self.cmd, self.params = cmd, params
        self.sent, self.tries, self.result = 0.0, 0, None
        self.interval, self.max_tries = interval, max_tries


class Vehicle:
    """Telemetry state of one vehicle and the commands the GCS sends it."""

    def __init__(self, hub: "Hub", sysid: int, compid: int, sock, addr):
        self.hub = hub
        self.sysid, self.compid = sysid, compid
        self.writer = _Writer(sock, addr)
        self.mav = mavlink.MAVLink(self.writer, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        # heartbeat
        self.last_heartbeat = 0.0
        self.first_seen = time.monotonic()
        self.custom_mode = -1
        self.base_mode = 0
        self.armed = False
        self.mav_type = None
        self.autopilot = None
        self.system_status = 0
        # position (local frame as sent, swarm frame after the FrameMap)
        self.pos_local = None
        self.vel_local = np.zeros(3)
        self.pos_ned = None
        self.vel_ned = np.zeros(3)
        self.t_boot = 0.0           # s, vehicle time of the last position sample
        self.pos_wall = 0.0         # wall time the last position sample arrived
        self.pos_count = 0
        self.fresh = False          # a position arrived since the last setpoint went out
        self.yaw_local = 0.0
        self.yaw = 0.0              # swarm frame
        # geodetic
        self.origin: Geodetic | None = None
        self.origin_source = None
        self.home: Geodetic | None = None
        self.home_local = None
        self.global_pos: Geodetic | None = None
        self.global_t_boot = None
        self.frame: FrameMap | None = None
        # sys status
        self.sensors_present = 0
        self.sensors_health = 0
        self.have_sys_status = False
        # protocol
        self.pending: dict[int, Command] = {}
        self.acks: dict[int, int] = {}
        self.statustext = collections.deque(maxlen=20)
        self.mission_items: list = []
        self.mission_state = None        # None | 'uploading' | 'done' | 'failed'
        self.mission_result = None
        self.mission_sent = 0.0
        self.mission_current = -1
        self.mission_reached = -1
        self.setpoints_sent = 0

    # ---- derived -----------------------------------------------------------------
    @property
    def geodesy(self):
        """How this vehicle converts lat/lon to its LOCAL_NED (ArduPilot's sphere, or WGS-84 for PX4)."""
        return for_autopilot(self.autopilot)

    @property
    def mode_name(self) -> str:
        return COPTER_MODE_NAMES.get(self.custom_mode, str(self.custom_mode))

    def alive(self, wall: float, timeout: float = 3.5) -> bool:
        return wall - self.last_heartbeat < timeout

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
            self.pos_ned = self.frame.to_swarm(self.pos_local)
            self.vel_ned = self.frame.vec_to_swarm(self.vel_local)

    # ---- sending -----------------------------------------------------------------
    def command(self, cmd: int, *params, interval: float = 0.5, max_tries: int = 10):
        """Send COMMAND_LONG (retried on wall time until acked or max_tries)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        c = Command(cmd, p, interval, max_tries)
        self.pending[cmd] = c
        self.acks.pop(cmd, None)
        self._send_command(c, time.monotonic())
        return c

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
        # one pending entry per message id: key by (511, msgid) folded into an int
        p = [float(msgid), float(us), 0, 0, 0, 0, 0]
        c = Command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, p, 0.5, 10)
        self.pending[-(msgid + 1)] = c
        self._send_command(c, time.monotonic())

    def setpoint(self, pos_ned, vel_ned, yaw: float):
        """SET_POSITION_TARGET_LOCAL_NED from a swarm-frame target, converted into this vehicle's frame."""
        fr = self.frame or FrameMap.identity()
        p = fr.to_local(pos_ned)
        v = fr.vec_to_local(vel_ned)
        y = fr.yaw_to_local(yaw)
        self.mav.set_position_target_local_ned_send(
            int(self.t_boot * 1000) & 0xFFFFFFFF, self.sysid, self.compid, mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POS_VEL_YAW, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]),
            0.0, 0.0, 0.0, float(y), 0.0)
        self.setpoints_sent += 1
        self.fresh = False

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
        if mid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            self.pos_local = np.array((m.x, m.y, m.z))
            self.vel_local = np.array((m.vx, m.vy, m.vz))
            fr = self.frame
            if fr is not None:
                self.pos_ned = fr.to_swarm(self.pos_local)
                self.vel_ned = fr.vec_to_swarm(self.vel_local)
            self.t_boot = m.time_boot_ms * 1e-3
            self.pos_wall = wall
            self.pos_count += 1
            self.fresh = True
            self.hub.on_time(self, self.t_boot, wall)
        elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self.last_heartbeat = wall
            self.custom_mode = m.custom_mode
            self.base_mode = m.base_mode
            self.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.mav_type, self.autopilot, self.system_status = m.type, m.autopilot, m.system_status
        elif mid == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            self.yaw_local = m.yaw
            self.yaw = self.frame.yaw_to_swarm(m.yaw) if self.frame else m.yaw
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
                self.origin = self.geodesy.to_geodetic(-self.home_local, self.home)
                self.origin_source = "HOME_POSITION"
                self.hub.on_origin(self)
        elif mid == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            self.global_pos = Geodetic.from_mavlink(m.lat, m.lon, m.alt)
            self.global_t_boot = m.time_boot_ms * 1e-3
            if (self.origin_source is None and self.pos_local is not None and wall - self.first_seen > 3.0
                    and abs(self.global_t_boot - self.t_boot) < 0.06):
                self.origin = self.geodesy.to_geodetic(-self.pos_local, self.global_pos)
                self.origin_source = "GLOBAL_POSITION_INT"
                self.hub.on_origin(self)
        elif mid == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            self.sensors_present = m.onboard_control_sensors_present
            self.sensors_health = m.onboard_control_sensors_health
            self.have_sys_status = True
        elif mid == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            self.statustext.append(m.text)
        elif mid in (mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST):
            if self.mission_state == "uploading" and 0 <= m.seq < len(self.mission_items):
                self.mission_sent = wall
                self.mav.send(self.mission_items[m.seq])
        elif mid == mavlink.MAVLINK_MSG_ID_MISSION_ACK:
            if self.mission_state == "uploading":
                self.mission_result = m.type
                self.mission_state = "done" if m.type == mavlink.MAV_MISSION_ACCEPTED else "failed"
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


class Hub:
    """Sockets, parsers and the vehicle table."""

    def __init__(self, speedup_hint: float = 1.0):
        self.socks = []
        self._out_targets: list[tuple[socket.socket, tuple]] = []  # where to send GCS heartbeats
        self._parsers: dict = {}
        self.vehicles: dict[int, Vehicle] = {}
        self.clock = SimClock(speedup_hint)
        self.clock_sysid = None          # reference vehicle for sim time (the leader)
        self.swarm_origin: Geodetic | None = None
        self.shared_frame = False
        self.on_new_vehicle = None       # callback(Vehicle)
        self._hb_mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._last_hb = 0.0
        self.msgs_in = 0
        self.bad_frames = 0
        self._rbuf = bytearray(65536)

    # ---- sockets -----------------------------------------------------------------
    def _new_sock(self, bind=None):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError:
            pass
        if bind is not None:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(bind)
        else:
            s.bind(("0.0.0.0", 0))
        s.setblocking(False)
        self.socks.append(s)
        return s

    def add_ports(self, host: str, ports):
        """One socket sending to every host:port (the --count/--base-port form)."""
        s = self._new_sock()
        for p in ports:
            self._out_targets.append((s, (socket.gethostbyname(host), int(p))))
        return s

    def add_url(self, url: str):
        mode, host, port = parse_url(url)
        if mode == "out":
            return self.add_ports(host, [port])
        return self._new_sock((host, port))

    def close(self):
        for s in self.socks:
            s.close()
        self.socks.clear()

    # ---- callbacks from vehicles ---------------------------------------------------
    def on_time(self, v: Vehicle, t_boot: float, wall: float):
        if self.clock_sysid is None:
            self.clock_sysid = v.sysid
        if v.sysid == self.clock_sysid:
            self.clock.update(v.sysid, t_boot, wall)

    def on_origin(self, v: Vehicle):
        if self.swarm_origin is not None and not self.shared_frame:
            v.set_frame(self.swarm_origin)

    def set_swarm_origin(self, origin: Geodetic | None, shared: bool = False):
        """Fix the swarm frame's origin (or, shared=True, treat every LOCAL_NED as the swarm frame)."""
        self.swarm_origin = origin
        self.shared_frame = shared
        for v in self.vehicles.values():
            v.set_frame(origin, shared)

    # ---- I/O ---------------------------------------------------------------------
    def heartbeat(self, wall: float):
        """GCS HEARTBEAT to every configured target and every known vehicle (1 Hz sim time)."""
        self._last_hb = wall
        m = self._hb_mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                          mavlink.MAV_STATE_ACTIVE)
        buf = m.pack(self._hb_mav)
        sent = set()
        for s, addr in self._out_targets:
            try:
                s.sendto(buf, addr)
            except OSError:
                pass
            sent.add((id(s), addr))
        for v in self.vehicles.values():
            key = (id(v.writer.sock), v.writer.addr)
            if key not in sent:
                v.writer.write(buf)
                sent.add(key)

    def poll(self, timeout: float) -> int:
        """Wait up to `timeout` s for data, then drain every socket. Returns messages handled."""
        wall = time.monotonic()
        # 1 Hz of SIM time (a vehicle's GCS failsafe counts sim seconds), at most 20 per wall second
        if wall - self._last_hb >= min(1.0, max(0.05, 1.0 / max(self.clock.rate, 1e-6))):
            self.heartbeat(wall)
        if not self.socks:
            time.sleep(max(0.0, timeout))
            return 0
        try:
            ready, _, _ = select.select(self.socks, [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return 0
        n = 0
        for s in ready:
            while True:
                try:
                    data, addr = s.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                n += self._datagram(s, data, addr)
        if n:
            wall = time.monotonic()
            for v in self.vehicles.values():
                if v.pending or v.mission_state == "uploading":
                    v.service(wall)
        self.msgs_in += n
        return n

    def service(self):
        wall = time.monotonic()
        for v in self.vehicles.values():
            if v.pending or v.mission_state == "uploading":
                v.service(wall)

    def _datagram(self, s, data, addr) -> int:
        key = (id(s), addr)
        parser = self._parsers.get(key)
        if parser is None:
            parser = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
            parser.robust_parsing = True
            self._parsers[key] = parser
        try:
            msgs = parser.parse_buffer(data)
        except mavlink.MAVError:
            self.bad_frames += 1
            return 0
        if not msgs:
            return 0
        wall = time.monotonic()
        n = 0
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            sysid = m.get_srcSystem()
            if sysid == GCS_SYSID or m.get_srcComponent() != 1:
                continue
            v = self.vehicles.get(sysid)
            if v is None:
                if m.get_msgId() != mavlink.MAVLINK_MSG_ID_HEARTBEAT or m.type == mavlink.MAV_TYPE_GCS:
                    continue
                v = Vehicle(self, sysid, m.get_srcComponent(), s, addr)
                self.vehicles[sysid] = v
                if self.shared_frame:
                    v.set_frame(None, True)
                if self.on_new_vehicle:
                    self.on_new_vehicle(v)
            elif v.writer.addr != addr and m.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                v.writer.sock, v.writer.addr = s, addr   # the vehicle moved (restart on a new port)
            v.handle(m, wall)
            n += 1
        return n

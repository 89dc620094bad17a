"""The ground station's MAVLink proxy of one vehicle: what it last said, and what we send it.

A `VehicleLink` is one vehicle's sysid and compid, the socket address it talks from, its encoder, its
row of the hub's FleetTable and its frame in the swarm (gcs.frame_map); the MAVLink micro-services
it speaks are clients of their own (gcs.link): `telemetry`, `commands`, `params`, `mission`,
`origin_finder`. It is fed by `gcs.hub.Hub`, which routes decoded messages by system id, and sends
setpoints itself. Nothing here imports the simulator: the GCS knows vehicles only through MAVLink.

Everything a link sends is signed when the hub has a signing key (gcs.hub, quadswarm.signing).
"""
from __future__ import annotations

import time

import numpy as np

from quadswarm.dialect import mavlink
from quadswarm.geodesy import Geodetic, for_autopilot
from quadswarm.signing import MAVLink, share

from .frame_map import FrameMap
from .link.client import Registry, overrides
from .link.command_client import CommandClient
from .link.mission_client import MissionClient
from .link.origin_finder import OriginFinder
from .link.param_client import ParamClient
from .link.telemetry_client import TelemetryClient

GCS_SYSID = 255
GCS_COMPID = 190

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


def _column(name: str, convert, doc: str | None = None):
    """A read-only attribute that is this link's row of FleetTable column `name`."""
    return property(lambda self: convert(getattr(self.table, name)[self.row]), doc=doc)


def _of(client: str, name: str, doc: str | None = None):
    """A read-only attribute that is attribute `name` of this link's micro-service `client`."""
    return property(lambda self: getattr(getattr(self, client), name), doc=doc)


class VehicleLink:
    """One vehicle as the ground station knows it, and the way to talk to it.

    The micro-services: `telemetry` (gcs.link.telemetry_client), `commands` (command_client), `params`
    (param_client), `mission` (mission_client), `origin_finder` (origin_finder). What the fleet view reads
    is kept in the hub's FleetTable (`table`, row `row`), and read back here: `pos_ned`/`vel_ned` in the
    swarm NED frame (m, m/s; None / zeros until both a position and the frame are known), `yaw` in the
    swarm frame (rad), `pos_wall` and `last_heartbeat` the wall times (monotonic s) they arrived.
    `frame`: the vehicle's LOCAL_NED in the swarm frame (None until placed, `set_frame`).
    """

    def __init__(self, hub, sysid: int, compid: int, sock, addr):
        self.hub = hub
        self.sysid, self.compid = sysid, compid
        self.writer = _Writer(sock, addr, hub)
        self.mav = MAVLink(self.writer, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        share(hub.signing, self.mav)     # signed (when the hub has a key) on the hub's one timestamp
        self.first_seen = time.monotonic()
        self.table, self.row = hub.table, hub.table.add(sysid)
        self.frame: FrameMap | None = None
        self.setpoints_sent = 0
        self.telemetry = TelemetryClient(self)
        self.commands = CommandClient(self)
        self.params = ParamClient(self)
        self.mission = MissionClient(self)
        self.origin_finder = OriginFinder(self)
        clients = (self.telemetry, self.commands, self.params, self.mission, self.origin_finder)
        self.registry = Registry()
        for c in clients:
            c.register(self.registry)
        self._retrying = tuple(c for c in clients if overrides(c, "tick"))

    # ---- the fleet table's row ---------------------------------------------------
    @property
    def pos_ned(self) -> np.ndarray | None:
        return self.table.pos_ned[self.row].copy() if self.table.has_pos[self.row] else None

    vel_ned = _column("vel_ned", np.copy)
    yaw = _column("yaw", float)
    custom_mode = _column("mode", int)
    armed = _column("armed", bool)
    last_heartbeat = _column("last_heartbeat", float)
    pos_wall = _column("pos_wall", float)
    fresh = _column("fresh", bool, "A position arrived since the last setpoint went out.")

    # ---- what the rest of the service reads of the vehicle ------------------------
    autopilot = _of("telemetry", "autopilot", "HEARTBEAT's MAV_AUTOPILOT (None before one).")
    pos_local = _of("telemetry", "pos_local", "The last position in the vehicle's LOCAL_NED, m (3,), or None.")
    battery_remaining = _of("telemetry", "battery_remaining", "SYS_STATUS's battery, % (-1: not reported).")
    origin = _of("origin_finder", "origin", "The vehicle's LOCAL_NED origin (None until found).")
    origin_source = _of("origin_finder", "source", "The OriginSource the origin was found from.")
    home = _of("origin_finder", "home", "HOME_POSITION's home (None before one).")
    home_local = _of("origin_finder", "home_local", "Home in the vehicle's LOCAL_NED, m (3,), or None.")
    global_pos = _of("origin_finder", "global_pos", "The last GLOBAL_POSITION_INT fix, or None.")
    acks = _of("commands", "acks", "{command id: MAV_RESULT} of the last COMMAND_ACK of each.")

    @property
    def geodesy(self):
        """How this vehicle converts lat/lon to its LOCAL_NED (ArduPilot's sphere, or WGS-84 for PX4)."""
        return for_autopilot(self.telemetry.autopilot)

    def set_frame(self, swarm_origin: Geodetic | None, shared: bool = False):
        """Place this vehicle in the swarm frame (needs its origin), or assume it shares the swarm's."""
        if shared:
            self.frame = FrameMap.identity()
        elif swarm_origin is not None and self.origin is not None:
            self.frame = FrameMap.between(self.origin, swarm_origin, self.geodesy)
        if self.frame is not None:
            self.telemetry.place()

    # ---- the link's traffic -----------------------------------------------------------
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
            int(self.telemetry.t_boot * 1000) & 0xFFFFFFFF, self.sysid, self.compid, mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POS_VEL_ACC_YAW, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]),
            float(a[0]), float(a[1]), float(a[2]), float(y), 0.0)
        self.setpoints_sent += 1
        self.table.fresh[self.row] = False

    def handle(self, m, wall: float) -> None:
        """A message from this vehicle, arrived at wall (monotonic s): to the clients registered for it."""
        self.registry.dispatch(m, wall)

    @property
    def busy(self) -> bool:
        """A client waits for a reply (a command's ack, a parameter, a mission upload)."""
        for c in self._retrying:
            if c.busy:
                return True
        return False

    def tick(self, wall: float) -> None:
        """Resend what has waited too long: commands, parameter requests, a stalled mission upload."""
        for c in self._retrying:
            c.tick(wall)

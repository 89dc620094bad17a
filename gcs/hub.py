"""The ground station's MAVLink sockets: one `Hub` for N vehicles.

A `Hub` owns a few UDP sockets and a MAVLink parser per remote address; every decoded
message is routed by its source system id to that vehicle's `VehicleLink`
(gcs.vehicle_link), which is created on the vehicle's first heartbeat. The hub also
sends the GCS heartbeat, fixes the swarm frame for every link, and feeds the sim clock.

URLs:
  udpout:HOST:PORT   send to HOST:PORT first; the vehicle answers the sender (one vehicle)
  udpin:HOST:PORT    listen on HOST:PORT; vehicles that stream to it are learnt (any number)
  udp:HOST:PORT      same as udpin (pymavlink's meaning)
For `--count N --base-port P` the hub uses one socket sending to P .. P+N-1.
With `open_tlog(FILE)` every packet received and sent is also written to a telemetry log (gcs.tlog).
With a signing key (quadswarm.signing) everything the hub and its links send is signed, from one
shared timestamp, and telemetry that arrives unsigned or wrongly signed is dropped (`sign_refused`).
"""
from __future__ import annotations

import enum
import math
import select
import socket
import time
from dataclasses import dataclass, field

from quadswarm.dialect import mavlink
from quadswarm.geodesy import Geodetic
from quadswarm.ports import BASE_PORT
from quadswarm.signing import REFUSED, MAVLink, SigningState, share

from .fleet import FleetTable
from .sim_clock import SimClock
from .tlog import TelemetryLog
from .vehicle_link import GCS_COMPID, GCS_SYSID, VehicleLink

DRAIN_BUDGET_S = 0.02     # wall s one poll may spend receiving (see Hub.poll)


class Dial(enum.Enum):
    """How a URL's socket reaches its vehicles."""
    OUT = enum.auto()        # udpout: it sends to HOST:PORT first
    IN = enum.auto()         # udpin: (or udp:) it listens on HOST:PORT


def parse_url(url: str) -> tuple[Dial, str, int]:
    """'udpout:H:P' / 'udpin:H:P' / 'udp:H:P' -> (Dial, host, port); ValueError otherwise."""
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
    return (Dial.OUT if scheme == "udpout" else Dial.IN), host, port


@dataclass(frozen=True)
class LinkConfig:
    """Which vehicles the hub talks to.

    count, base_port, host : vehicles K = 1..count answer on host:(base_port + K - 1)
    urls : extra udpout:/udpin: URLs (see the module docstring)
    speedup_hint : sim s per wall s expected until the sim clock has measured it
    signing_key : 32-byte MAVLink 2 signing key (None: unsigned)
    """

    count: int = 0
    base_port: int = BASE_PORT
    host: str = "127.0.0.1"
    urls: tuple = field(default_factory=tuple)
    speedup_hint: float = 1.0
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "urls", tuple(self.urls))
        if not 0 <= self.count <= 250:
            raise ValueError("--count must be in 0..250")
        if not self.count and not self.urls:
            raise ValueError("give --count N or at least one --url")
        for u in self.urls:
            parse_url(u)
        if not 0 < self.base_port < 65536 or self.base_port + max(self.count, 1) - 1 > 65535:
            raise ValueError("--base-port out of range")
        if not (math.isfinite(self.speedup_hint) and self.speedup_hint > 0):
            raise ValueError(f"--speedup-hint must be > 0, got {self.speedup_hint:g}")

    @property
    def addressed(self) -> int:
        """Vehicles addressed directly (--count plus udpout URLs); listening URLs may add more."""
        return self.count + sum(1 for u in self.urls if parse_url(u)[0] is Dial.OUT)


class Hub:
    """Sockets, parsers and the table of vehicle links, by sysid (`vehicles`)."""

    def __init__(self, speedup_hint: float = 1.0, signing_key: bytes | None = None):
        self.socks = []
        self._out_targets: list[tuple[socket.socket, tuple]] = []  # where to send GCS heartbeats
        self._parsers: dict = {}
        self.vehicles: dict[int, VehicleLink] = {}
        self.table = FleetTable()           # the links' telemetry, for the fleet view
        self.clock = SimClock(speedup_hint)
        # sim time follows the first vehicle that reports a position, so it never jumps
        # when vehicles come and go (SimClock stays continuous if the source changes)
        self.clock_sysid = None
        self.swarm_origin: Geodetic | None = None
        self.shared_frame = False
        self.on_new_vehicle = None       # callback(VehicleLink)
        self.signing = SigningState()          # shared by every encoder and parser of the hub
        if signing_key is not None:
            self.signing.enable(signing_key)
        self.sign_refused = 0                   # frames dropped for a missing or wrong signature, or a replay
        self._hb_mav = MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        share(self.signing, self._hb_mav)
        self._last_hb = 0.0
        self._last_hb_t = -math.inf
        self.msgs_in = 0
        # wall s since which every poll has ended on its budget with datagrams still queued (None: drained):
        # telemetry arrives faster than this process reads it, and what it reads is late
        self.backlog_since: float | None = None
        self.tlog: TelemetryLog | None = None   # --tlog: every packet seen and sent

    @classmethod
    def connect(cls, cfg: LinkConfig) -> "Hub":
        """A hub with the sockets of `cfg` open."""
        hub = cls(cfg.speedup_hint, cfg.signing_key)
        for u in cfg.urls:
            hub.add_url(u)
        if cfg.count:
            hub.add_ports(cfg.host, range(cfg.base_port, cfg.base_port + cfg.count))
        return hub

    # ---- sockets -----------------------------------------------------------------
    def _new_sock(self, bind=None, local: str = "0.0.0.0"):
        """A UDP socket: listening on `bind` (host, port), or else on an ephemeral port of `local`."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            # 100 vehicles' telemetry arrives in bursts between two wake-ups of the loop
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError:
            pass
        if bind is not None:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(bind)
        else:
            s.bind((local, 0))
        s.setblocking(False)
        self.socks.append(s)
        return s

    def add_ports(self, host: str, ports):
        """One socket sending to every host:port (the --count/--base-port form)."""
        ip = socket.gethostbyname(host)
        # vehicles on loopback are talked to from loopback: nothing beyond this host can reach the socket
        s = self._new_sock(local="127.0.0.1" if ip.startswith("127.") else "0.0.0.0")
        for p in ports:
            self._out_targets.append((s, (ip, int(p))))
        return s

    def add_url(self, url: str):
        mode, host, port = parse_url(url)
        if mode is Dial.OUT:
            return self.add_ports(host, [port])
        return self._new_sock((host, port))

    def open_tlog(self, path: str) -> TelemetryLog:
        """Log every packet received and sent from now on to `path` (a .tlog; OSError if it cannot be written)."""
        self.tlog = TelemetryLog(path)
        return self.tlog

    def close(self):
        for s in self.socks:
            s.close()
        self.socks.clear()
        if self.tlog is not None:
            self.tlog.close()

    # ---- callbacks from vehicle links ----------------------------------------------
    def on_time(self, v: VehicleLink, t_boot: float, wall: float):
        # a silent source (dead, or its link lost) would stop the clock once it has extrapolated
        # MAX_EXTRAPOLATION_S: before that, the next vehicle heard carries it on, continuously
        if self.clock_sysid is None or (v.sysid != self.clock_sysid and self.clock.stalls(wall)):
            self.clock_sysid = v.sysid
        if v.sysid == self.clock_sysid:
            self.clock.update(v.sysid, t_boot, wall)

    def follow_clock(self, sysid: int):
        """Take sim time from this vehicle (the leader, whose time the plan runs on) once it reports a
        position; vehicles of different autopilots (an ArduCopter leading quadswarm agents) keep their own
        clocks, which run at slightly different rates. The clock stays continuous across the change."""
        v = self.vehicles.get(sysid)
        if v is not None and v.pos_local is not None:
            self.clock_sysid = sysid

    def on_origin(self, v: VehicleLink):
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
        """GCS HEARTBEAT to every configured target and every known vehicle."""
        self._last_hb, self._last_hb_t = wall, self.clock.now()
        self.signing.tick()
        m = self._hb_mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                          mavlink.MAV_STATE_ACTIVE)
        buf = m.pack(self._hb_mav)
        if self.tlog is not None:
            self.tlog.write(buf)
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
                v.writer.send_unlogged(buf)
                sent.add(key)

    def _heartbeat_due(self, wall: float) -> bool:
        """1 Hz of SIM time (a vehicle's GCS failsafe counts sim seconds): on a stepped clock (gcs.lockstep)
        exactly, else from the wall clock at the measured rate, at most 20 per wall second."""
        if self.clock.stepped:
            return self.clock.now() - self._last_hb_t >= 1.0 - 1e-9
        return wall - self._last_hb >= min(1.0, max(0.05, 1.0 / max(self.clock.rate, 1e-6)))

    def poll(self, timeout: float, budget: float = DRAIN_BUDGET_S) -> int:
        """Wait up to `timeout` wall s for data, then drain every socket for up to `budget` wall s (inf:
        until empty). Returns messages handled."""
        wall = time.monotonic()
        if self._heartbeat_due(wall):
            self.heartbeat(wall)
        if not self.socks:
            time.sleep(max(0.0, timeout))
            return 0
        try:
            ready, _, _ = select.select(self.socks, [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return 0
        n = 0
        # a budget, not "until empty": on a loaded machine the vehicles send as fast as the service drains,
        # and an unbounded drain held the loop for up to 6 s without a pass (what is left waits for the next)
        until = time.monotonic() + budget
        drained = True
        for s in ready:
            while True:
                if time.monotonic() >= until:
                    drained = False
                    break
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:          # includes BlockingIOError: drained
                    break
                n += self._datagram(s, data, addr)
        if drained:
            self.backlog_since = None
        elif self.backlog_since is None:
            self.backlog_since = wall
        if n:
            wall = time.monotonic()
            for v in self.vehicles.values():
                if v.busy:
                    v.tick(wall)
        self.msgs_in += n
        return n

    def _datagram(self, s, data, addr) -> int:
        key = (id(s), addr)
        parser = self._parsers.get(key)
        if parser is None:
            parser = MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
            parser.robust_parsing = True
            share(self.signing, parser)
            self._parsers[key] = parser
        try:
            msgs = parser.parse_buffer(data)
        except mavlink.MAVError:
            return 0
        if not msgs:
            return 0
        wall = time.monotonic()
        n = 0
        log = self.tlog
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.sign_refused += m.reason == REFUSED
                continue
            if log is not None:
                log.write(m.get_msgbuf())
            sysid = m.get_srcSystem()
            if sysid == GCS_SYSID or m.get_srcComponent() != 1:
                continue
            v = self.vehicles.get(sysid)
            if v is None:
                if m.get_msgId() != mavlink.MAVLINK_MSG_ID_HEARTBEAT or m.type == mavlink.MAV_TYPE_GCS:
                    continue
                v = VehicleLink(self, sysid, m.get_srcComponent(), s, addr)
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

"""The swarm's own MAVLink listener: every agent streams to it (one `--out`), so a test knows who heartbeats.

One UDP socket on 127.0.0.1 (a free port), read on a thread; each datagram is parsed by pymavlink
with a fresh parser state, as the agent's own transport does. Kept per sysid: the heartbeats
(count, last wall time, mode) and the last STATUSTEXTs (for the failure report). The cost is
pymavlink's ~6 µs per message: the default streams are about 30 messages per sim second per
agent, so 10 agents at --speedup 10 cost the test process about 2 % of a core.
"""
from __future__ import annotations

import collections
import socket
import threading
import time
from dataclasses import dataclass, field

from quadswarm.dialect import mavlink

STATUSTEXTS_KEPT = 20


@dataclass
class Heard:
    """What the monitor heard from one sysid (wall times: time.monotonic())."""
    heartbeats: int = 0
    last_heartbeat: float = 0.0
    custom_mode: int = 0
    armed: bool = False
    statustexts: collections.deque = field(default_factory=lambda: collections.deque(maxlen=STATUSTEXTS_KEPT))


class Monitor:
    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.endpoint = f"udp:127.0.0.1:{self.sock.getsockname()[1]}"
        self.heard: dict[int, Heard] = collections.defaultdict(Heard)
        self.bad_datagrams = 0
        self.cond = threading.Condition()
        self._running = True
        self._thread = threading.Thread(target=self._run, name="quadswarm-monitor", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        while self._running:
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                continue
            except OSError:
                if not self._running:
                    return
                continue
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:          # pymavlink raises on some malformed payloads even when robust
                msgs = []
                self.bad_datagrams += 1
            parser.buf, parser.buf_index = bytearray(), 0
            parser.expected_length = mavlink.HEADER_LEN_V1 + 2
            with self.cond:
                for m in msgs:
                    self._note(m)
                self.cond.notify_all()

    def _note(self, m) -> None:
        t = m.get_type()
        if t == "HEARTBEAT" and m.get_srcComponent() == 1:
            h = self.heard[m.get_srcSystem()]
            h.heartbeats += 1
            h.last_heartbeat = time.monotonic()
            h.custom_mode = m.custom_mode
            h.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "STATUSTEXT":
            self.heard[m.get_srcSystem()].statustexts.append((m.severity, m.text))
        elif t == "BAD_DATA":
            self.bad_datagrams += 1

    def heartbeats(self, sysid: int) -> int:
        with self.cond:
            return self.heard[sysid].heartbeats if sysid in self.heard else 0

    def statustexts(self, sysid: int) -> list[tuple[int, str]]:
        """The last STATUSTEXTs of sysid, oldest first, as (MAV_SEVERITY, text)."""
        with self.cond:
            return list(self.heard[sysid].statustexts) if sysid in self.heard else []

    def close(self) -> None:
        self._running = False
        self._thread.join(2)
        self.sock.close()

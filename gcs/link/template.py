"""A new ground-side micro-service starts here: copy this file and fill it in.

1. Handle a message: register it in `register`; the handler gets the message and the wall time it
   arrived (monotonic s). The hub routes by sysid, so every message is this vehicle's.
2. Send with `self.link.mav.<msg>_send(...)`, addressed to `self.link.sysid, self.link.compid`.
3. Wait for a reply: keep what is in flight typed (a small dataclass, as command_client.Command), say
   so in `busy`, and resend what is overdue in `tick(wall)`.
4. Add the client to VehicleLink (gcs/vehicle_link.py) and a fast test (tests/test_gcs_link.py runs a
   client without sockets).
"""
from __future__ import annotations

from dataclasses import dataclass

from .client import LinkClient

RESEND_S, MAX_TRIES = 1.0, 5


@dataclass(slots=True)
class Ping:
    """A PING awaiting its reply: its seq, when it was last sent (wall s), how many times."""

    seq: int
    sent: float
    tries: int = 1


class TemplateClient(LinkClient):
    """Keeps the NAMED_VALUE_FLOATs the vehicle sends (`values`, by name); `ping` measures the round trip
    (`rtt`, wall s; None until a reply came)."""

    def __init__(self, link):
        super().__init__(link)
        self.values: dict[str, float] = {}
        self.waiting: Ping | None = None
        self.rtt: float | None = None
        self._seq = 0

    def register(self, reg) -> None:
        reg.on_message("NAMED_VALUE_FLOAT", self.on_named_value)
        reg.on_message("PING", self.on_ping)

    @property
    def busy(self) -> bool:
        return self.waiting is not None

    def ping(self, wall: float) -> None:
        self._seq += 1
        self.waiting = Ping(self._seq, wall)
        self._send(self.waiting)

    def _send(self, p: Ping) -> None:
        self.link.mav.ping_send(int(p.sent * 1e6), p.seq, self.link.sysid, self.link.compid)

    def on_named_value(self, m, wall: float) -> None:
        self.values[m.name] = float(m.value)

    def on_ping(self, m, wall: float) -> None:
        p = self.waiting
        if p is not None and m.seq == p.seq and m.target_system == self.link.mav.srcSystem:
            self.rtt, self.waiting = wall - p.sent, None

    def tick(self, wall: float) -> None:
        p = self.waiting
        if p is None or wall - p.sent < RESEND_S:
            return
        if p.tries >= MAX_TRIES:
            self.waiting = None
        else:
            p.sent, p.tries = wall, p.tries + 1
            self._send(p)

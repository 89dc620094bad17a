"""Commands: COMMAND_LONG resent on wall time until its COMMAND_ACK comes, or given up.

Every ack's result is kept by command id (`acks`), whatever asked for it. A command in flight is
matched by its own command id, except SET_MESSAGE_INTERVAL: several may be in flight at once (one per
stream asked for) and their acks do not say which message they answer, so an ack clears the oldest.
"""
from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import NamedTuple

from quadswarm.dialect import mavlink

from .client import LinkClient

NO_ACK = -1           # Command.result of a command given up on after max_tries


class Awaits(enum.Enum):
    """Which COMMAND_ACK answers a command in flight."""
    ITS_ACK = enum.auto()         # the ack of its own command id
    INTERVAL_ACK = enum.auto()    # any SET_MESSAGE_INTERVAL ack, oldest request first


class PendingKey(NamedTuple):
    """A command in flight: what answers it, and its command id (ITS_ACK) or message id (INTERVAL_ACK)."""
    awaits: Awaits
    number: int


@dataclass(slots=True, eq=False)
class Command:
    """A COMMAND_LONG in flight: `cmd` with its 7 params, resent every `interval` wall s until acked or
    sent `max_tries` times. `sent`: wall s of the last send; `result`: MAV_RESULT once acked, NO_ACK once
    given up on, None while in flight."""

    cmd: int
    params: list
    interval: float
    max_tries: int
    sent: float = 0.0
    tries: int = 0
    result: int | None = None


class CommandClient(LinkClient):
    """`pending` ({PendingKey: Command}) the commands in flight; `acks` ({command id: MAV_RESULT}) the last
    ack heard for each."""

    def __init__(self, link):
        super().__init__(link)
        self.pending: dict[PendingKey, Command] = {}
        self.acks: dict[int, int] = {}

    def register(self, reg) -> None:
        reg.on_message("COMMAND_ACK", self.on_ack)

    @property
    def busy(self) -> bool:
        return bool(self.pending)

    # ---- sending -----------------------------------------------------------------
    def command(self, cmd: int, *params, interval: float = 0.5, max_tries: int = 10) -> Command:
        """Send COMMAND_LONG `cmd` (params padded to 7 with zeros), resent every `interval` wall s until
        acked or sent `max_tries` times; a new one replaces the same command in flight."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.acks.pop(cmd, None)
        return self._start(PendingKey(Awaits.ITS_ACK, cmd), Command(cmd, p, interval, max_tries))

    def set_mode(self, mode: int) -> Command:
        """DO_SET_MODE to custom mode `mode` (ArduCopter's numbers)."""
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def arm(self, arm: bool = True) -> Command:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1 if arm else 0)

    def takeoff(self, alt_m: float) -> Command:
        """NAV_TAKEOFF to alt_m m above ground."""
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, alt_m, max_tries=5)

    def set_message_interval(self, msgid: int, hz: float) -> Command:
        """SET_MESSAGE_INTERVAL: stream message `msgid` at `hz` (<= 0: stop it)."""
        us = -1 if hz <= 0 else 1e6 / hz
        c = Command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [float(msgid), float(us), 0, 0, 0, 0, 0], 0.5, 10)
        return self._start(PendingKey(Awaits.INTERVAL_ACK, msgid), c)

    def request_message(self, msgid: int) -> None:
        """REQUEST_MESSAGE: one copy of message `msgid` now (sent once; the message itself is the answer)."""
        self.link.mav.command_long_send(self.link.sysid, self.link.compid, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                        float(msgid), 0, 0, 0, 0, 0, 0)

    def _start(self, key: PendingKey, c: Command) -> Command:
        self.pending[key] = c
        self._send(c, time.monotonic())
        return c

    def _send(self, c: Command, wall: float) -> None:
        c.sent = wall
        c.tries += 1
        self.link.mav.command_long_send(self.link.sysid, self.link.compid, c.cmd, min(c.tries - 1, 255), *c.params)

    # ---- receiving ---------------------------------------------------------------
    def on_ack(self, m, wall: float) -> None:
        self.acks[m.command] = m.result
        if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            waiting = [k for k in self.pending if k.awaits is Awaits.INTERVAL_ACK]
            if waiting:
                self.pending.pop(min(waiting, key=lambda k: self.pending[k].sent)).result = m.result
        else:
            c = self.pending.pop(PendingKey(Awaits.ITS_ACK, m.command), None)
            if c is not None:
                c.result = m.result

    def tick(self, wall: float) -> None:
        for key, c in list(self.pending.items()):
            if wall - c.sent >= c.interval:
                if c.tries >= c.max_tries:
                    c.result = NO_ACK
                    del self.pending[key]
                else:
                    self._send(c, wall)

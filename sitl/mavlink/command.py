"""COMMAND_LONG / COMMAND_INT: one COMMAND_ACK for every command addressed to us.

The services register the commands they handle (`Registry.on_command`); this one decodes the
message into a `Command`, calls the handler, and acknowledges with the handler's `Outcome`
(Result numbers are MAV_RESULT's); a refusal's reason follows the ACK as a STATUSTEXT. A
command nobody registered is UNSUPPORTED. Every float a handler uses is checked (finite, in
range) by `Command.number` / `Command.integer` before it is turned into an int or acted on: a
bad value is DENIED, never an exception.
"""
from __future__ import annotations

import math

from quadswarm.dialect import mavlink as M

from ..autopilot import Outcome, Result, Severity
from .link_service import LinkService


class BadParam(Exception):
    pass


class Command:
    """A command with COMMAND_LONG's shape; COMMAND_INT's x/y become degrees (global frames)."""
    __slots__ = ("command", "p", "frame", "is_int", "src", "srccomp")

    def __init__(self, msg):
        self.command = msg.command
        self.src, self.srccomp = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.get_type() == "COMMAND_INT":
            self.is_int = True
            self.frame = msg.frame
            self.p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        else:
            self.is_int = False
            self.frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
            self.p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)

    def number(self, i: int, lo=-math.inf, hi=math.inf, what="param") -> float:
        """Param i (0-based) as a finite float within [lo, hi], else BadParam."""
        x = self.p[i]
        if not isinstance(x, (int, float)) or not math.isfinite(x) or not lo <= x <= hi:
            raise BadParam(f"{what} out of range")
        return float(x)

    def integer(self, i: int, lo: int, hi: int, what="param") -> int:
        v = self.number(i, lo, hi, what)
        if v != math.floor(v):
            raise BadParam(f"{what} not an integer")
        return int(v)


def send_ack(host, command: int, outcome: Outcome, src: int, srccomp: int) -> None:
    """The COMMAND_ACK, then the reason for a refusal."""
    host.mav.command_ack_send(command, int(outcome.result), 0, 0, src, srccomp)
    if outcome.result is not Result.ACCEPTED and outcome.reason:
        host.statustext(Severity.WARNING, outcome.reason)


class CommandService(LinkService):
    def register(self, reg) -> None:
        self.commands = reg.commands
        reg.on_message("COMMAND_LONG", self.on_command)
        reg.on_message("COMMAND_INT", self.on_command)

    def on_command(self, msg) -> None:
        c = Command(msg)
        handler = self.commands.get(c.command)
        if handler is None:
            outcome = Outcome.unsupported()
        else:
            try:
                outcome = handler(c)
            except BadParam as e:
                outcome = Outcome.denied(f"Command {c.command} refused: {e}")
        send_ack(self.host, c.command, outcome, c.src, c.srccomp)

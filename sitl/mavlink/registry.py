"""Who handles which MAVLink message and which command: each service registers its own.

A service's `register(reg)` calls

    reg.on_message("PARAM_SET", self.on_param_set)                 # addressed to us (the default)
    reg.on_message("HEARTBEAT", self.on_heartbeat, to=To.ANYONE)
    reg.on_command(M.MAV_CMD_NAV_TAKEOFF, self.takeoff)            # COMMAND_LONG / COMMAND_INT

and the agent hands every received message to `dispatch`. The "is it addressed to me" check is
made here, once, by the registration's `To`; a handler only ever sees messages meant for it.
A handler that raises is contained here: the vehicle says so in a STATUSTEXT and flies on.
Command handlers take a `command.Command` and return an `Outcome`; the command service sends
the COMMAND_ACK.
"""
from __future__ import annotations

import enum
from collections.abc import Callable

COMPID = 1      # the autopilot component (MAV_COMP_ID_AUTOPILOT1)


class To(enum.Enum):
    """Which messages count as addressed to this vehicle."""
    ANYONE = enum.auto()       # no addressing (HEARTBEAT, TIMESYNC, PING: their own rules)
    SYSTEM = enum.auto()       # target_system ours or 0 (broadcast); any component
    COMPONENT = enum.auto()    # target_system ours or 0, and target_component ours or 0
    ME = enum.auto()           # target_system exactly ours (no broadcast), target_component ours or 0


def addressed(to: To, sysid: int, msg) -> bool:
    if to is To.ANYONE:
        return True
    ts = msg.target_system
    if ts != sysid and (to is To.ME or ts != 0):
        return False
    if to is To.SYSTEM:
        return True
    tc = getattr(msg, "target_component", None)
    return tc is None or tc == 0 or tc == COMPID


class Registry:
    def __init__(self, sysid: int, on_error: Callable[[str], None]):
        self.sysid = sysid
        self.on_error = on_error                # told "<MSG> handling failed: <exception>"
        self._handlers: dict[str, list[tuple[To, Callable]]] = {}
        self.commands: dict[int, Callable] = {}

    def on_message(self, msg_type: str, handler: Callable, to: To = To.COMPONENT) -> None:
        self._handlers.setdefault(msg_type, []).append((to, handler))

    def on_command(self, command: int, handler: Callable) -> None:
        if command in self.commands:
            raise ValueError(f"command {command} registered twice")
        self.commands[command] = handler

    def dispatch(self, msg) -> bool:
        """Run the handlers this message is for; True if any ran."""
        entries = self._handlers.get(msg.get_type())
        if entries is None:
            return False
        ran = False
        for to, handler in entries:
            if addressed(to, self.sysid, msg):
                ran = True
                try:
                    handler(msg)
                except Exception as e:   # a malformed but CRC-valid message must never kill the vehicle
                    self.on_error(f"{msg.get_type()} handling failed: {type(e).__name__}")
        return ran

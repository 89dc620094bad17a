"""The PARAM protocol over the autopilot's parameter table.

PARAM_REQUEST_LIST sends every parameter (index = position in the table, count = table
size); PARAM_REQUEST_READ answers by name or index; PARAM_SET validates (finite, in range,
writable), applies, saves to ``--params FILE`` if one was given, and echoes PARAM_VALUE to
every link -- the unchanged value if refused, with a STATUSTEXT saying why. Values are
sent as floats with the integer types cast (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST).
"""
from __future__ import annotations

import math

from quadswarm.dialect import mavlink as M

TYPE_OF = {"f": M.MAV_PARAM_TYPE_REAL32, "i": M.MAV_PARAM_TYPE_INT32}


class ParamService:
    def __init__(self, agent):
        self.a = agent
        self.p = agent.params
        self._pending: list[int] = []      # indices still to send for a list request

    def send_value(self, name: str) -> None:
        p = self.p
        if name.startswith("STAT_"):
            self.a.refresh_stats()
        self.a.mav.param_value_send(name.encode(), p.values[name], TYPE_OF[p.defs[name].kind],
                                    len(p.names), p.index[name])

    def for_me(self, msg) -> bool:
        return msg.target_system in (0, self.a.sysid) and msg.target_component in (0, 1)

    def handle(self, msg) -> None:
        t = msg.get_type()
        if not self.for_me(msg):
            return
        if t == "PARAM_REQUEST_LIST":
            self._pending = list(range(len(self.p.names)))
        elif t == "PARAM_REQUEST_READ":
            idx = msg.param_index
            if idx >= 0:
                if idx < len(self.p.names):
                    self.send_value(self.p.names[idx])
            else:
                name = _name(msg.param_id)
                if name in self.p:
                    self.send_value(name)
        elif t == "PARAM_SET":
            self._set(_name(msg.param_id), msg.param_value)

    def _set(self, name: str, value: float) -> None:
        a = self.a
        if name not in self.p:
            a.statustext(M.MAV_SEVERITY_WARNING, f"PARAM_SET: unknown {name}")
            return
        if not math.isfinite(value):
            ok, why = False, f"{name}: value not finite"
        else:
            ok, why = self.p.set(name, value)
        if ok:
            a.on_param_changed(name)
        else:
            a.statustext(M.MAV_SEVERITY_WARNING, f"PARAM_SET refused: {why}")
        self.send_value(name)

    def tick(self, budget: int = 64) -> None:
        """Send part of a pending PARAM_REQUEST_LIST (spread over wake-ups to bound a wake's work)."""
        if not self._pending:
            return
        now, self._pending = self._pending[:budget], self._pending[budget:]
        for i in now:
            self.send_value(self.p.names[i])


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()

"""The PARAM protocol over the autopilot's parameter table.

PARAM_REQUEST_LIST sends every parameter (index = position in the table, count = table
size); PARAM_REQUEST_READ answers by name or index; PARAM_SET validates (finite, in range,
writable), applies, saves to ``--params FILE`` if one was given, and echoes PARAM_VALUE to
every link -- the unchanged value if refused, with a STATUSTEXT saying why. Values are
sent as floats with the integer types cast (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST).
"""
from __future__ import annotations

from quadswarm.dialect import mavlink as M

from ..autopilot import Severity
from .link_service import LinkService

TYPE_OF = {"f": M.MAV_PARAM_TYPE_REAL32, "i": M.MAV_PARAM_TYPE_INT32}
LIST_BUDGET = 64       # PARAM_VALUEs per wake-up while answering a list request (bounds a wake's work)


class ParamService(LinkService):
    def __init__(self, host):
        super().__init__(host)
        self.p = host.params
        self._pending: list[int] = []      # indices still to send for a list request

    def register(self, reg) -> None:
        reg.on_message("PARAM_REQUEST_LIST", self.on_request_list)
        reg.on_message("PARAM_REQUEST_READ", self.on_request_read)
        reg.on_message("PARAM_SET", self.on_set)

    def send_value(self, name: str) -> None:
        p = self.p
        if name.startswith("STAT_"):
            st = self.host.state
            p.force("STAT_BADPKT", st.bad_packets)
            p.force("STAT_SIGN_BAD", st.sign_refused)
            p.force("STAT_SIGN_RPL", st.sign_replays)
            p.force("STAT_RUNTIME", int(st.t))
            p.force("STAT_ZN_NBRS", st.zn_neighbours)
            p.force("STAT_ZN_RX", st.zn_heard)
            p.force("STAT_ZN_BAD", st.zn_dropped)
        self.host.mav.param_value_send(name.encode(), p.values[name], TYPE_OF[p.defs[name].kind],
                                       len(p.names), p.index[name])

    def on_request_list(self, msg) -> None:
        self._pending = list(range(len(self.p.names)))

    def on_request_read(self, msg) -> None:
        idx = msg.param_index
        if idx >= 0:
            if idx < len(self.p.names):
                self.send_value(self.p.names[idx])
        else:
            name = _name(msg.param_id)
            if name in self.p:
                self.send_value(name)

    def on_set(self, msg) -> None:
        name, value = _name(msg.param_id), msg.param_value
        if name not in self.p:
            self.host.statustext(Severity.WARNING, f"PARAM_SET: unknown {name}")
            return
        done = self.host.set_param(name, value)
        if not done.ok:
            self.host.statustext(Severity.WARNING, f"PARAM_SET refused: {done.reason}")
        self.send_value(name)

    def tick(self) -> None:
        if not self._pending:
            return
        now, self._pending = self._pending[:LIST_BUDGET], self._pending[LIST_BUDGET:]
        for i in now:
            self.send_value(self.p.names[i])


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()

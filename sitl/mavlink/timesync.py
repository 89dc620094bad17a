"""TIMESYNC and PING, answered on sim time (a ground station's clock offset and link latency)."""
from __future__ import annotations

from .link_service import LinkService
from .registry import To


class TimesyncService(LinkService):
    def register(self, reg) -> None:
        reg.on_message("TIMESYNC", self.on_timesync, to=To.ANYONE)
        reg.on_message("PING", self.on_ping, to=To.ANYONE)

    def on_timesync(self, msg) -> None:
        if msg.tc1 == 0:                     # a request (tc1 = 0); a reply to someone else's is not ours
            self.host.mav.timesync_send(int(self.host.state.t * 1e9), msg.ts1)

    def on_ping(self, msg) -> None:
        if msg.target_system == 0 and msg.target_component == 0:    # a request; a response names its target
            self.host.mav.ping_send(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())

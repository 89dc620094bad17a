"""What the autopilot says on its own ("Arming motors", "Mode RTL", failsafes), out as STATUSTEXT."""
from __future__ import annotations

from .link_service import LinkService


class StatusTextService(LinkService):
    def tick(self) -> None:
        for severity, text in self.host.autopilot.pop_messages():
            self.host.statustext(severity, text)

    settle = tick

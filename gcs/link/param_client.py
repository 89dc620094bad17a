"""Parameters: PARAM_REQUEST_READ by name, resent on wall time until the PARAM_VALUE comes, or given up.

Every PARAM_VALUE heard is kept by name (`values`), asked for or not (gcs.fence asks for some).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

from .client import LinkClient

RESEND_S, MAX_TRIES = 1.0, 10     # an unanswered PARAM_REQUEST_READ is resent after this many wall s, this often


@dataclass(slots=True)
class ParamRequest:
    """A parameter asked for and not yet heard: when it was last asked (wall s) and how many times."""

    asked: float = -math.inf
    tries: int = 0


class ParamClient(LinkClient):
    """`values` ({name: value}) the parameters heard; `wanted` ({name: ParamRequest}) those still awaited."""

    def __init__(self, link):
        super().__init__(link)
        self.values: dict[str, float] = {}
        self.wanted: dict[str, ParamRequest] = {}

    def register(self, reg) -> None:
        reg.on_message("PARAM_VALUE", self.on_value)

    @property
    def busy(self) -> bool:
        return bool(self.wanted)

    def request(self, names) -> None:
        """Ask for each of `names`; the answers land in `values`."""
        for name in names:
            self.wanted[name] = ParamRequest()
        self.tick(time.monotonic())

    def on_value(self, m, wall: float) -> None:
        self.values[m.param_id] = float(m.param_value)

    def tick(self, wall: float) -> None:
        link = self.link
        for name, want in list(self.wanted.items()):
            if name in self.values or want.tries >= MAX_TRIES:
                del self.wanted[name]
            elif wall - want.asked >= RESEND_S:
                link.mav.param_request_read_send(link.sysid, link.compid, name.encode(), -1)
                want.asked, want.tries = wall, want.tries + 1

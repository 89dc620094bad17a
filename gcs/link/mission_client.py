"""The mission protocol, ground side: upload a mission, and follow the progress the vehicle reports.

An upload sends MISSION_COUNT, answers each MISSION_REQUEST(_INT) with its item, and ends with the
vehicle's MISSION_ACK (accepted or not); MISSION_COUNT is resent while the vehicle asks for nothing.
MISSION_CURRENT and MISSION_ITEM_REACHED say where a flown mission stands.
"""
from __future__ import annotations

import enum
import time

from quadswarm.dialect import mavlink

from .client import LinkClient

RESEND_S = 1.0     # wall s without a request after which MISSION_COUNT is sent again


class MissionState(enum.StrEnum):
    """Where an upload stands."""
    UPLOADING = "uploading"
    DONE = "done"             # the vehicle accepted it
    FAILED = "failed"         # the vehicle refused it (`result` says why)


class MissionClient(LinkClient):
    """items : the MISSION_ITEM_INT messages of the last upload (seq 0..n-1)
    state : None before any upload, else a MissionState;  result : the MISSION_ACK's MAV_MISSION_RESULT
    sent : wall s the upload last sent something;  current, reached : the vehicle's MISSION_CURRENT and
    MISSION_ITEM_REACHED seq (-1 before one)"""

    def __init__(self, link):
        super().__init__(link)
        self.items: list = []
        self.state: MissionState | None = None
        self.result = None
        self.sent = 0.0
        self.current = -1
        self.reached = -1

    def register(self, reg) -> None:
        reg.on_message("MISSION_REQUEST_INT", self.on_request)
        reg.on_message("MISSION_REQUEST", self.on_request)
        reg.on_message("MISSION_ACK", self.on_ack)
        reg.on_message("MISSION_CURRENT", self.on_current)
        reg.on_message("MISSION_ITEM_REACHED", self.on_reached)

    @property
    def busy(self) -> bool:
        return self.state is MissionState.UPLOADING

    def upload(self, items: list) -> None:
        """Start uploading `items` (MAVLink_mission_item_int_message, seq 0..n-1); `state` follows it."""
        self.items = items
        self.state = MissionState.UPLOADING
        self.result = None
        self._send_count(time.monotonic())

    def _send_count(self, wall: float) -> None:
        self.sent = wall
        self.link.mav.mission_count_send(self.link.sysid, self.link.compid, len(self.items), 0)

    def on_request(self, m, wall: float) -> None:
        if self.state is MissionState.UPLOADING and 0 <= m.seq < len(self.items):
            self.sent = wall
            self.link.mav.send(self.items[m.seq])

    def on_ack(self, m, wall: float) -> None:
        if self.state is MissionState.UPLOADING:
            self.result = m.type
            self.state = MissionState.DONE if m.type == mavlink.MAV_MISSION_ACCEPTED else MissionState.FAILED

    def on_current(self, m, wall: float) -> None:
        self.current = m.seq

    def on_reached(self, m, wall: float) -> None:
        self.reached = m.seq

    def tick(self, wall: float) -> None:
        if self.state is MissionState.UPLOADING and wall - self.sent > RESEND_S:
            self._send_count(wall)

"""The mission protocol: upload (MISSION_COUNT -> MISSION_REQUEST_INT / MISSION_ITEM_INT -> MISSION_ACK),
download (MISSION_REQUEST_LIST -> MISSION_COUNT -> items), clear, set-current, MISSION_START 300 and
DO_SET_MISSION_CURRENT 224; and the autopilot's progress as MISSION_CURRENT and MISSION_ITEM_REACHED.

ArduPilot conventions: item 0 is home (execution starts at 1; a download answers item 0 with the
current home); an empty mission answers MISSION_COUNT 0. Fence and rally lists are empty: their
downloads answer count 0 and their non-empty uploads are refused (MAV_MISSION_UNSUPPORTED).

As ground stations upload them: a float field may be NaN and MISSION_ITEM_INT's x/y INT32_MAX to
mean "optional, use the default" (NaN yaw: keep the heading; NaN or INT32_MAX position: here), and
fields a command leaves empty carry anything; `autopilot/mission_items.py: COMMAND_FIELDS` says which is
which per command. An upload with an item the autopilot can not fly (command or frame unsupported,
a required field NaN, a value infinite or out of range) is refused as a whole: the MISSION_ACK names
the field (MAV_MISSION_INVALID_PARAM1..7) and a STATUSTEXT says "Mission refused: item N <field>
<why> (<meaning>)", e.g. "item 1 z NaN (altitude)"; the previous mission stays. A download gives the items back as uploaded (NaN,
and INT32_MAX for a NaN x/y in MISSION_ITEM_INT).

Retransmission of a lost MISSION_REQUEST runs on wall time (it is about the network, not the
flight): re-request after 0.5 s, give up after 10 tries.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from quadswarm.dialect import mavlink as M

from ..autopilot import AUTO, Outcome, Severity
from ..autopilot.mission_items import ItemProblem, MissionItem, Progress, check_mission_item
from . import telemetry as T
from .command import Command
from .link_service import LinkService

MAX_ITEMS = 720
RETRY_S = 0.5
MAX_RETRIES = 10
LOCAL_SCALE = 1e4      # MISSION_ITEM_INT x/y in a local frame: metres * 1e4
INT32_MAX = 2**31 - 1  # MISSION_ITEM_INT x/y: "not given" (the item's field is NaN)
INVALID_PARAM = {1: M.MAV_MISSION_INVALID_PARAM1, 2: M.MAV_MISSION_INVALID_PARAM2, 3: M.MAV_MISSION_INVALID_PARAM3,
                 4: M.MAV_MISSION_INVALID_PARAM4, 5: M.MAV_MISSION_INVALID_PARAM5_X,
                 6: M.MAV_MISSION_INVALID_PARAM6_Y, 7: M.MAV_MISSION_INVALID_PARAM7}
MISSION = M.MAV_MISSION_TYPE_MISSION
ITEM_RESULT = {ItemProblem.UNSUPPORTED_COMMAND: M.MAV_MISSION_UNSUPPORTED,
               ItemProblem.UNSUPPORTED_FRAME: M.MAV_MISSION_UNSUPPORTED_FRAME,
               ItemProblem.INVALID: M.MAV_MISSION_INVALID}


def item_from_msg(msg, is_int: bool) -> MissionItem:
    x, y = msg.x, msg.y
    if is_int:
        scale = LOCAL_SCALE if msg.frame in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU,
                                             M.MAV_FRAME_LOCAL_OFFSET_NED) else 1e7
        x = math.nan if x == INT32_MAX else x / scale
        y = math.nan if y == INT32_MAX else y / scale
    return MissionItem(msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.param3,
                       msg.param4, float(x), float(y), float(msg.z), msg.autocontinue)


@dataclass
class Upload:
    """An upload in progress, from one peer."""
    count: int
    peer: tuple[int, int]
    items: list = field(default_factory=list)
    last: float = field(default_factory=time.monotonic)     # wall time of the last request
    tries: int = 0


class MissionService(LinkService):
    def __init__(self, host):
        super().__init__(host)
        self._up: Upload | None = None

    def register(self, reg) -> None:
        for name, handler in (("MISSION_COUNT", self.on_count),
                              ("MISSION_ITEM_INT", self.on_item), ("MISSION_ITEM", self.on_item),
                              ("MISSION_REQUEST_LIST", self.on_request_list),
                              ("MISSION_REQUEST_INT", self.on_request), ("MISSION_REQUEST", self.on_request),
                              ("MISSION_CLEAR_ALL", self.on_clear_all),
                              ("MISSION_SET_CURRENT", self.on_set_current)):
            reg.on_message(name, handler)
        reg.on_command(M.MAV_CMD_MISSION_START, self.mission_start)
        reg.on_command(M.MAV_CMD_DO_SET_MISSION_CURRENT, self.set_current)

    def _ack(self, peer, result: int, mtype: int) -> None:
        self.host.mav.mission_ack_send(peer[0], peer[1], result, mtype)

    # -- upload
    def on_count(self, msg) -> None:
        mtype, peer = _mtype(msg), _peer(msg)
        if mtype != MISSION:
            self._ack(peer, M.MAV_MISSION_ACCEPTED if msg.count == 0 else M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if msg.count == 0:
            self._up = None
            self.host.autopilot.set_mission([])
            self._ack(peer, M.MAV_MISSION_ACCEPTED, mtype)
            return
        if msg.count > MAX_ITEMS:
            self.host.statustext(Severity.WARNING, f"Mission refused: more than {MAX_ITEMS} items")
            self._ack(peer, M.MAV_MISSION_NO_SPACE, mtype)
            return
        self._up = Upload(msg.count, peer)
        self._request(0)

    def on_item(self, msg) -> None:
        up = self._up
        if up is None or _mtype(msg) != MISSION or _peer(msg) != up.peer:
            return
        expected = len(up.items)
        if msg.seq != expected:
            self._request(expected)
            return
        item = item_from_msg(msg, msg.get_type() == "MISSION_ITEM_INT")
        refusal = check_mission_item(item) if item.seq > 0 else None
        if refusal is not None:
            self._up = None
            self.host.statustext(Severity.WARNING, f"Mission refused: item {item.seq} {refusal.reason}")
            result = INVALID_PARAM.get(refusal.param) if refusal.problem is ItemProblem.INVALID else None
            self._ack(up.peer, result or ITEM_RESULT[refusal.problem], MISSION)
            return
        up.items.append(item)
        up.last, up.tries = time.monotonic(), 0
        if len(up.items) < up.count:
            self._request(len(up.items))
        else:
            self._up = None
            done = self.host.autopilot.set_mission(up.items)
            if not done.ok:          # the autopilot's own checks (the fence); the previous mission stays
                self.host.statustext(Severity.WARNING, done.reason)
                self._ack(up.peer, M.MAV_MISSION_DENIED, MISSION)
                return
            self._ack(up.peer, M.MAV_MISSION_ACCEPTED, MISSION)
            self.host.statustext(Severity.INFO, f"Mission: {len(up.items)} items received")

    def _request(self, seq: int) -> None:
        peer = self._up.peer
        self.host.mav.mission_request_int_send(peer[0], peer[1], seq, MISSION)

    # -- download, clear, current
    def on_request_list(self, msg) -> None:
        peer = _peer(msg)
        n = self.host.state.mission_count if _mtype(msg) == MISSION else 0
        self.host.mav.mission_count_send(peer[0], peer[1], n, _mtype(msg))

    def on_request(self, msg) -> None:
        peer = _peer(msg)
        if _mtype(msg) != MISSION:
            self._ack(peer, M.MAV_MISSION_INVALID_SEQUENCE, _mtype(msg))
            return
        self._send_item(msg.seq, peer, as_int=msg.get_type() == "MISSION_REQUEST_INT")

    def _send_item(self, seq: int, peer, as_int: bool) -> None:
        st, mav = self.host.state, self.host.mav
        items = self.host.autopilot.mission_items()
        if not 0 <= seq < len(items):
            self._ack(peer, M.MAV_MISSION_INVALID_SEQUENCE, MISSION)
            return
        it = items[seq]
        frame, x, y, z = it.frame, it.x, it.y, it.z
        if seq == 0:        # ArduPilot: item 0 is always the current home
            frame, x, y, z = M.MAV_FRAME_GLOBAL, st.home_lat, st.home_lon, st.home_alt_amsl
        current = 1 if seq == st.mission_seq else 0
        if as_int:
            scale = LOCAL_SCALE if frame == M.MAV_FRAME_LOCAL_NED else 1e7
            xi = INT32_MAX if not math.isfinite(x) else int(round(x * scale))
            yi = INT32_MAX if not math.isfinite(y) else int(round(y * scale))
            mav.mission_item_int_send(peer[0], peer[1], seq, frame, it.command, current, it.autocontinue,
                                      it.param1, it.param2, it.param3, it.param4, xi, yi, z, MISSION)
        else:
            mav.mission_item_send(peer[0], peer[1], seq, frame, it.command, current, it.autocontinue,
                                  it.param1, it.param2, it.param3, it.param4, x, y, z, MISSION)

    def on_clear_all(self, msg) -> None:
        if _mtype(msg) == MISSION:
            self.host.autopilot.set_mission([])
        self._ack(_peer(msg), M.MAV_MISSION_ACCEPTED, _mtype(msg))

    def on_set_current(self, msg) -> None:
        done = self.host.autopilot.set_mission_current(msg.seq)
        if not done.ok:
            self.host.statustext(Severity.WARNING, done.reason)
        self.host.defer(self.send_current)

    def send_current(self) -> None:
        T.mission_current(self.host.mav, self.host.state)

    # -- commands
    def mission_start(self, c: Command) -> Outcome:
        first = c.p[0]
        if math.isfinite(first) and first >= 1:
            done = self.host.autopilot.set_mission_current(int(c.number(0, 1, 65535, "first item")))
            if not done.ok:
                return done
        return self.host.autopilot.set_mode(AUTO)

    def set_current(self, c: Command) -> Outcome:
        done = self.host.autopilot.set_mission_current(c.integer(0, 0, 65535, "mission item"))
        if done.ok:
            self.host.defer(self.send_current)
        return done

    # -- progress and retries
    def tick(self) -> None:
        mav = self.host.mav
        for kind, seq in self.host.autopilot.pop_mission_events():
            if kind is Progress.REACHED:
                mav.mission_item_reached_send(seq)
            else:
                self.send_current()
        up = self._up
        if up is not None and time.monotonic() - up.last > RETRY_S:
            up.tries += 1
            up.last = time.monotonic()
            if up.tries > MAX_RETRIES:
                self._up = None
                self.host.statustext(Severity.WARNING, "Mission upload timed out")
                self._ack(up.peer, M.MAV_MISSION_OPERATION_CANCELLED, MISSION)
            else:
                self._request(len(up.items))


def _peer(msg) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _mtype(msg) -> int:
    return getattr(msg, "mission_type", MISSION)     # a MAVLink 1 frame has none: the mission

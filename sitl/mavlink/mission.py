"""The mission protocol: upload (MISSION_COUNT -> MISSION_REQUEST_INT / MISSION_ITEM_INT -> MISSION_ACK),
download (MISSION_REQUEST_LIST -> MISSION_COUNT -> items), clear, set-current; and the
autopilot's progress as MISSION_CURRENT and MISSION_ITEM_REACHED.

ArduPilot conventions: item 0 is home (execution starts at 1; a download answers item 0
with the current home); an empty mission answers MISSION_COUNT 0. Fence and rally lists
are empty: their downloads answer count 0 and their non-empty uploads are refused
(MAV_MISSION_UNSUPPORTED). An upload whose items the autopilot can not fly (command or
frame unsupported, values not finite or out of range) is refused as a whole with the
MISSION_ACK error and a STATUSTEXT; the previous mission stays.

Retransmission of a lost MISSION_REQUEST runs on wall time (it is about the network, not
the flight): re-request after 0.5 s, give up after 10 tries.
"""
from __future__ import annotations

import time

from .. import autopilot as ap_mod
from quadswarm.dialect import mavlink as M

MAX_ITEMS = 720
RETRY_S = 0.5
MAX_RETRIES = 10
LOCAL_SCALE = 1e4      # MISSION_ITEM_INT x/y in a local frame: metres * 1e4


def _item_from_msg(msg, is_int: bool) -> ap_mod.MissionItem:
    x, y = msg.x, msg.y
    if is_int:
        if msg.frame in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU, M.MAV_FRAME_LOCAL_OFFSET_NED):
            x, y = x / LOCAL_SCALE, y / LOCAL_SCALE
        else:
            x, y = x / 1e7, y / 1e7
    return ap_mod.MissionItem(msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.param3,
                              msg.param4, float(x), float(y), float(msg.z), msg.autocontinue)


class MissionService:
    def __init__(self, agent):
        self.a = agent
        self._up = None         # upload in progress: dict(count, items, peer, last, tries, int)

    def for_me(self, msg) -> bool:
        return msg.target_system in (0, self.a.sysid) and msg.target_component in (0, 1)

    def handle(self, msg) -> None:
        if not self.for_me(msg):
            return
        t = msg.get_type()
        a = self.a
        mtype = getattr(msg, "mission_type", 0)
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "MISSION_COUNT":
            if mtype != M.MAV_MISSION_TYPE_MISSION:
                res = M.MAV_MISSION_ACCEPTED if msg.count == 0 else M.MAV_MISSION_UNSUPPORTED
                a.mav.mission_ack_send(peer[0], peer[1], res, mtype)
                return
            if msg.count == 0:
                self._up = None
                a.ap.set_mission([])
                a.mav.mission_ack_send(peer[0], peer[1], M.MAV_MISSION_ACCEPTED, mtype)
                return
            if msg.count > MAX_ITEMS:
                a.statustext(M.MAV_SEVERITY_WARNING, f"Mission refused: more than {MAX_ITEMS} items")
                a.mav.mission_ack_send(peer[0], peer[1], M.MAV_MISSION_NO_SPACE, mtype)
                return
            self._up = dict(count=msg.count, items=[], peer=peer, last=time.monotonic(), tries=0)
            self._request(0)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self._up
            if up is None or mtype != M.MAV_MISSION_TYPE_MISSION or peer != up["peer"]:
                return
            expected = len(up["items"])
            if msg.seq != expected:
                self._request(expected)
                return
            item = _item_from_msg(msg, t == "MISSION_ITEM_INT")
            why = ap_mod.check_mission_item(item) if item.seq > 0 else ""
            if why:
                self._up = None
                code = M.MAV_MISSION_UNSUPPORTED if "unsupported command" in why else (
                    M.MAV_MISSION_UNSUPPORTED_FRAME if "frame" in why else M.MAV_MISSION_INVALID)
                a.statustext(M.MAV_SEVERITY_WARNING, f"Mission refused: item {item.seq} {why}")
                a.mav.mission_ack_send(peer[0], peer[1], code, mtype)
                return
            up["items"].append(item)
            up["last"], up["tries"] = time.monotonic(), 0
            if len(up["items"]) < up["count"]:
                self._request(len(up["items"]))
            else:
                self._up = None
                a.ap.set_mission(up["items"])
                a.mav.mission_ack_send(peer[0], peer[1], M.MAV_MISSION_ACCEPTED, mtype)
                a.statustext(M.MAV_SEVERITY_INFO, f"Mission: {len(up['items'])} items received")
        elif t == "MISSION_REQUEST_LIST":
            n = len(a.ap.mission) if mtype == M.MAV_MISSION_TYPE_MISSION else 0
            a.mav.mission_count_send(peer[0], peer[1], n, mtype)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mtype != M.MAV_MISSION_TYPE_MISSION:
                a.mav.mission_ack_send(peer[0], peer[1], M.MAV_MISSION_INVALID_SEQUENCE, mtype)
                return
            self._send_item(msg.seq, peer, as_int=t == "MISSION_REQUEST_INT")
        elif t == "MISSION_CLEAR_ALL":
            if mtype == M.MAV_MISSION_TYPE_MISSION:
                a.ap.set_mission([])
            a.mav.mission_ack_send(peer[0], peer[1], M.MAV_MISSION_ACCEPTED, mtype)
        elif t == "MISSION_SET_CURRENT":
            ok, _ = a.ap.set_mission_current(msg.seq)
            self.send_current()

    def _request(self, seq: int) -> None:
        up = self._up
        self.a.mav.mission_request_int_send(up["peer"][0], up["peer"][1], seq, M.MAV_MISSION_TYPE_MISSION)

    def _send_item(self, seq: int, peer, as_int: bool) -> None:
        a = self.a
        items = a.ap.mission
        if not 0 <= seq < len(items):
            a.mav.mission_ack_send(peer[0], peer[1], M.MAV_MISSION_INVALID_SEQUENCE, 0)
            return
        it = items[seq]
        frame, x, y, z = it.frame, it.x, it.y, it.z
        if seq == 0:        # ArduPilot: item 0 is always the current home
            lat, lon, alt = a.ned_to_global(*a.ap.home)
            frame, x, y, z = M.MAV_FRAME_GLOBAL, lat, lon, alt
        current = 1 if seq == a.ap.mission_current else 0
        if as_int:
            if frame == M.MAV_FRAME_LOCAL_NED:
                xi, yi = int(round(x * LOCAL_SCALE)), int(round(y * LOCAL_SCALE))
            else:
                xi, yi = int(round(x * 1e7)), int(round(y * 1e7))
            a.mav.mission_item_int_send(peer[0], peer[1], seq, frame, it.command, current, it.autocontinue,
                                        it.param1, it.param2, it.param3, it.param4, xi, yi, z, 0)
        else:
            a.mav.mission_item_send(peer[0], peer[1], seq, frame, it.command, current, it.autocontinue,
                                    it.param1, it.param2, it.param3, it.param4, x, y, z, 0)

    def send_current(self) -> None:
        self.a.telemetry.mission_current()

    def tick(self) -> None:
        """Forward the autopilot's mission events; retransmit a lost request."""
        a = self.a
        ev = a.ap.events
        if ev:
            for kind, seq in ev:
                if kind == "reached":
                    a.mav.mission_item_reached_send(seq)
                else:
                    self.send_current()
            ev.clear()
        up = self._up
        if up is not None and time.monotonic() - up["last"] > RETRY_S:
            up["tries"] += 1
            up["last"] = time.monotonic()
            if up["tries"] > MAX_RETRIES:
                self._up = None
                a.statustext(M.MAV_SEVERITY_WARNING, "Mission upload timed out")
                a.mav.mission_ack_send(up["peer"][0], up["peer"][1], M.MAV_MISSION_OPERATION_CANCELLED, 0)
            else:
                self._request(len(up["items"]))

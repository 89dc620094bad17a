"""The leader plan when the leader flies its own mission (--mission FILE) in AUTO.

At the start the file is uploaded to the leader over the MAVLink mission protocol (a QGC WPL
file as it is, or an 'N E D [HOLD]' file as one NAV_WAYPOINT per line, item 0 being home as
ArduPilot expects) and the leader is switched to AUTO. From then on the plan is what the
leader is measured doing: the anchor is its measured position and velocity, and its progress
(MISSION_CURRENT) marks the waypoints the tables are read at. The mission is done when the
last item is reached (or AUTO is left) and the leader is at rest; the run ends a dwell later.
"""
from __future__ import annotations

import math
import time

import numpy as np

from quadswarm.dialect import COPTER_MODES, mavlink
from quadswarm.geodesy import Geodetic

from .link.mission_client import MissionState
from .observer import Observer
from .path import read_path_file
from .plan import PlanSample, TableWaypoints

UPLOAD_TIMEOUT_S = 10.0      # wall
AT_REST_MPS = 0.05


def _item_ned(link, origin, frame, lat, lon, alt):
    """A global mission item's position in the swarm frame (None if its frame is not global)."""
    if origin is None:
        return None
    if frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
        amsl = alt
    elif frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        home = link.home.alt if link.home is not None else (link.origin.alt if link.origin else origin.alt)
        amsl = home + alt
    else:
        return None
    return np.array(link.geodesy.to_ned(Geodetic(lat, lon, amsl), origin))


def mission_items(path: str, link, origin, default_hold: float):
    """(MISSION_ITEM_INT messages for `link`, [(seq, swarm NED m (3,) or None)] of its waypoints)."""
    with open(path, encoding="utf-8") as fh:
        first = fh.readline()
    items, waypoints = [], []
    mk = link.mav.mission_item_int_encode
    if first.startswith("QGC WPL"):
        from pymavlink import mavwp
        loader = mavwp.MAVWPLoader()
        loader.load(path)
        for i in range(loader.count()):
            w = loader.wp(i)
            items.append(mk(link.sysid, link.compid, i, w.frame, w.command, int(i == 0), w.autocontinue,
                            w.param1, w.param2, w.param3, w.param4, int(w.x * 1e7), int(w.y * 1e7), w.z, 0))
            if w.command == mavlink.MAV_CMD_NAV_WAYPOINT and i > 0:
                waypoints.append((i, _item_ned(link, origin, w.frame, w.x, w.y, w.z)))
        return items, waypoints
    wps, dwell = read_path_file(path)
    home = link.geodesy.to_geodetic(link.pos_ned * np.array([1, 1, 0]), origin) if origin else None
    items.append(mk(link.sysid, link.compid, 0, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                    0, 0, 0, 0, int(home.lat * 1e7) if home else 0, int(home.lon * 1e7) if home else 0,
                    home.alt if home else 0, 0))
    for i, (p, dw) in enumerate(zip(wps, dwell), 1):
        g = link.geodesy.to_geodetic(p, origin)
        hold = default_hold if dw is None else dw
        items.append(mk(link.sysid, link.compid, i, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_WAYPOINT,
                        0, 1, hold, 0, 0, 0, int(round(g.lat * 1e7)), int(round(g.lon * 1e7)), g.alt, 0))
        waypoints.append((i, p))
    return items, waypoints


def check_mission_file(path: str):
    """Check a mission file before flying: a QGC WPL file is read at upload, an 'N E D [HOLD]' file now."""
    try:
        with open(path, encoding="utf-8") as fh:
            first = fh.readline()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read mission file {path}: {exc}") from None
    if not first.startswith("QGC WPL"):
        read_path_file(path)


class MissionPlan(Observer):
    """The leader's own mission, uploaded at sim time t0 (s); an observer of every tick (its progress)."""

    steer_leader = False
    name = "mission"

    def __init__(self, cfg, t0: float, hub, link, log=print):
        self.cfg, self.t0 = cfg, t0
        origin = hub.swarm_origin or link.origin
        items, self.waypoints = mission_items(cfg.mission, link, origin, cfg.dwell[0])
        up = link.mission
        up.upload(items)
        t_end = time.monotonic() + UPLOAD_TIMEOUT_S
        while up.state is MissionState.UPLOADING and time.monotonic() < t_end:
            hub.poll(0.02)
        if up.state is not MissionState.DONE:
            raise RuntimeError(f"mission upload to vehicle {link.sysid} failed ({up.state}, {up.result})")
        log(f"mission: {len(items)} items uploaded to vehicle {link.sysid}")
        link.commands.set_mode(COPTER_MODES["AUTO"])
        log(f"vehicle {link.sysid}: AUTO")
        self.link = link
        self.depart: list = []       # (seq, s after t0) the leader left each waypoint
        self.current = -1
        self.done_t = None

    def describe(self) -> str:
        return "leader mission in AUTO"

    def sample(self, t: float, fleet) -> PlanSample:
        """The leader as `fleet` shows it (the plan of a mission is not known to the service)."""
        lead = fleet.leader_pos_ned
        known = fleet.leader in fleet
        i = fleet.row(fleet.leader) if known else None
        vel = fleet.vel_ned[i].copy() if known else np.zeros(3)
        pos = lead.copy() if lead is not None else np.zeros(3)
        if lead is None:
            vel = np.zeros(3)
        return PlanSample(pos, vel, np.zeros(3), pos, float(fleet.yaw[i]) if lead is not None else 0.0, 0.0,
                          self.current if self.current >= 0 else -1, -1,
                          known and float(np.linalg.norm(fleet.vel_ned[i])) < AT_REST_MPS, False)

    def tick(self, t: float, fleet, svc):
        """Follow MISSION_CURRENT: when the leader leaves a waypoint, and when the mission is done."""
        progress = self.link.mission
        cur = progress.current
        if cur != self.current:
            if self.current >= 1:
                self.depart.append((self.current, t - self.t0))
            self.current = cur
        n_items = len(progress.items)
        i = fleet.row(fleet.leader) if fleet.leader in fleet else None
        still = i is not None and float(np.linalg.norm(fleet.vel_ned[i])) < AT_REST_MPS
        finished = progress.reached >= n_items - 1 or self.link.custom_mode != COPTER_MODES["AUTO"]
        if self.done_t is None and finished and t - self.t0 > 2.0 and still:
            self.done_t = t

    def end_time(self) -> float:
        return math.inf if self.done_t is None else self.done_t + self.cfg.dwell[0]

    def table_waypoints(self, record) -> TableWaypoints:
        """The last window before the leader left each waypoint (or the end of the run)."""
        deps = list(self.depart)
        if record.ticks and self.current >= 1 and all(s != self.current for s, _ in deps):
            deps.append((self.current, record.ticks[-1].t))
        pts = []
        for seq, _ in deps:
            p = next((p for i, p in self.waypoints if i == seq), None)
            pts.append(record.ticks[-1].pos[0] if p is None else p)
        seqs = [s for s, _ in deps]
        return TableWaypoints(pts, [td for _, td in deps], seqs, seqs)

    def first_dwell_end(self, record) -> float:
        return record.times()[-1]

    def later_dwells(self) -> list:
        return []

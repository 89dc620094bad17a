"""`quadswarm gcs`: the formation service.

Connects to N vehicles over MAVLink (gcs.link), learns each from its heartbeat, places
every vehicle in one swarm NED frame (the leader's LOCAL_NED origin unless --swarm-origin;
each vehicle's origin from GPS_GLOBAL_ORIGIN, else HOME_POSITION, else GLOBAL_POSITION_INT
minus LOCAL_POSITION_NED; gcs.frames), brings each up the ArduCopter way (healthy position,
GUIDED, arm, TAKEOFF to its --takeoff-alt), then flies the leader along a path (or lets it
fly its own uploaded mission in AUTO) while streaming SET_POSITION_TARGET_LOCAL_NED
(position + velocity feed-forward + yaw, type_mask 2496, converted into each vehicle's own
LOCAL_NED) to every follower: the formation target of the geometric method (thesis ch. 6,
eq 6.2) or the potential field (ch. 5), corrected by collision avoidance (eqs 6.5-6.8,
formation.avoid, against the other followers and the leader).

Timing: everything runs on SIM time, read from the leader's time_boot_ms (gcs.link.SimClock),
so a swarm at --speedup 10 flies as at real time. Each vehicle gets a setpoint as soon as a
new position of it arrives (so the setpoint is computed from a fresh position) and at least
every 1.5/rate s; the run is recorded at --rate; the GCS heartbeat goes out at 1 Hz sim.

Anchor: followers' targets are computed around the leader's PLANNED position and motion
(--anchor plan, default): leader and followers receive the same trajectory shifted by
their offsets, with the planned velocity as feed-forward, so the shape holds while the
leader moves. --anchor measured uses the leader's measured position as the thesis does
(eq 5.5), with the planned velocity fed forward. If the measured leader strays more than
--anchor-slack m from its plan, the anchor follows it by the excess. With --mission the
plan is unknown: the anchor is the leader's measured position and velocity.

Potential field (--pf-feedback reference, default): the field is a path generator; each
follower has a reference point that moves at v_leader + F, F evaluated on the references
(formation.potential_velocity, 10 ms Euler substeps), and the vehicle tracks it. With
--pf-feedback measured the field acts on measured positions (formation.potential_step).
Ring shapes (circle/polygon) use the thesis's ring potential; other shapes the slot potential.

Approach (geometric): a follower given a new slot (at the start, on a reassignment, a late
joiner) does not get a step command: its target glides from where it is onto the moving slot
along a jerk-limited profile (approach_speed/accel/jerk), then is eq 6.2 exactly; autopilots
ring less after a smooth command than after a step. --approach step is the literal eq 6.2.

Trim: autopilots hold a point with small steady offsets that differ between vehicles; while
the formation is at rest each follower slowly integrates its error relative to the leader's
(--trim-gain, bounded by --trim-limit), which removes them from R_i and d_ij.

Membership: slots are assigned by minimum total distance (formation.assign_slots) at the
start and whenever the follower set changes (a late joiner is brought up and gets a slot;
a vehicle silent for 3.5 s leaves; one that comes back already flying rejoins, no takeoff).
At the end (path done, mission done + a dwell, --duration, or Ctrl-C) it prints tables
6.1/6.2 (R_i, d_ij at each leader waypoint), each follower's settle time into
--settle-band of its slot, the convergence time, and writes --record; the vehicles then
hold their last setpoint (or --on-exit land|rtl|brake).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from quadswarm import formation as fm
from quadswarm.dialect import COPTER_MODES, mavlink
from quadswarm.geodesy import Geodetic

from . import tables
from .link import Hub
from .path import Path, SCurve, parse_waypoints, read_path_file
from .record import Record, Tick

# bring-up phases
NEW, WAIT_POS, GUIDED, ARMING, TAKEOFF, READY, LOST = "new", "wait-pos", "guided", "arming", "takeoff", "ready", "lost"


@dataclass
class Config:
    count: int = 0
    base_port: int = 14560
    host: str = "127.0.0.1"
    urls: list = field(default_factory=list)
    expect: int = 0                  # vehicles to wait for before the formation starts (0: count/urls)
    leader: int | None = None        # sysid; None = lowest
    method: str = "geometric"
    shape: str = "circle"
    size: float = 1.5
    offsets_file: str | None = None
    roll: float = 0.0                # rad
    pitch: float = 0.0
    yaw: float = 0.0
    heading_locked: bool = False
    wedge_angle: float = math.radians(30)
    k_att: float = 5.0
    k_rep: float = 30.0
    k_damp: float = 0.2
    pf_mode: str = "2d"
    pf_max_speed: float = 2.0
    pf_feedback: str = "reference"   # "reference": field on the generated paths; "measured": on positions
    d_safe: float = 1.0
    k_avoid: float = 1.0
    rate: float = 20.0
    waypoints: np.ndarray | None = None
    dwell: list = field(default_factory=lambda: [5.0])
    max_speed: float = 0.5
    max_accel: float = 0.5
    max_jerk: float | None = 1.0
    path_yaw: object = 0.0           # rad or "follow"
    max_yaw_rate: float = math.radians(30)
    mission: str | None = None
    anchor: str = "plan"
    approach: str = "smooth"         # geometric: glide onto a new slot (smooth) or step to it (step)
    approach_speed: float = 1.0      # m/s, m/s^2, m/s^3: the glide's limits
    approach_accel: float = 2.0
    approach_jerk: float = 10.0
    trim_gain: float = 0.5           # 1/s, GCS-side integral on the steady position error (0: off)
    trim_limit: float = 0.05         # m
    trim_window: float = 0.1         # m: integrate only relative errors this small ...
    trim_rel_speed: float = 0.02     # m/s: ... changing this slowly (a bias, not a transient)
    anchor_slack: float = 0.5
    takeoff_alt: dict | float = 2.0  # m, or {sysid: m}
    record: str | None = None
    duration: float | None = None    # sim s after the formation starts (None: path length / mission end)
    start_timeout: float = 20.0      # wall s to wait for the expected vehicles
    speedup_hint: float = 1.0
    swarm_origin: Geodetic | None = None
    shared_frame: bool = False
    settle_band: float = 0.05
    converge_band: float = 0.01      # m: convergence time = all followers' shape errors within this
    table_window: float = 1.0
    quiet: bool = False
    max_wall: float | None = None    # give up after this many wall seconds
    pass_gap: float = 0.005          # wall s between loop wake-ups (and formation passes), at most
    on_exit: str = "hold"            # hold (GUIDED, last setpoint) | land | rtl | brake


@dataclass
class Result:
    record: Record
    rows: list
    settle: dict
    settle_shape: dict
    convergence: float
    path: Path | None
    t_start_sim: float
    followers: tuple
    slots: dict
    setpoint_ages: list
    wall_elapsed: float
    events: list
    leg_settle: list = field(default_factory=list)   # per later waypoint: {sysid: s after arrival}


class _Member:
    """Service-side state of one vehicle."""

    def __init__(self, v):
        self.v = v
        self.phase = NEW
        self.t_phase = time.monotonic()
        self.takeoff_d = None
        self.sp_pos = np.full(3, np.nan)
        self.sp_vel = np.zeros(3)
        self.sp_yaw = 0.0
        self.sp_sim = -math.inf
        self.ground_d = None
        self.trim = np.zeros(3)
        self.trim_t = None


class FormationService:
    def __init__(self, cfg: Config, out=None):
        self.cfg = cfg
        self.out = out if out is not None else sys.stdout
        self.hub = Hub(cfg.speedup_hint)
        self.hub.on_new_vehicle = self._on_new_vehicle
        if cfg.swarm_origin is not None or cfg.shared_frame:
            self.hub.set_swarm_origin(cfg.swarm_origin, cfg.shared_frame)
        if cfg.urls:
            for u in cfg.urls:
                self.hub.add_url(u)
        if cfg.count:
            self.hub.add_ports(cfg.host, range(cfg.base_port, cfg.base_port + cfg.count))
        self.members: dict[int, _Member] = {}
        self.followers: tuple = ()
        self.slot_of: dict[int, int] = {}
        self.shape: fm.ShapeSpec | None = None
        self.pparams: fm.PotentialParams | None = None
        self.started = False
        self.t0 = 0.0
        self.path: Path | None = None
        self.record = Record()
        self.events: list = []
        self.ages: list = []
        self._next_rec = 0.0
        self._last_compute_wall = 0.0
        self._first_seen_wall = None
        self._stop = False
        self._mission_depart: list = []
        self._mission_wps: list = []
        self._mission_last_cur = -1
        self._mission_done_t = None
        self._wall0 = time.monotonic()
        self._wp_offset = 0
        self._pf_ref: dict = {}
        self._approach: dict = {}
        self._pf_t = None

    # ---- logging -----------------------------------------------------------------
    def log(self, text: str):
        self.events.append(text)
        if not self.cfg.quiet:
            print(text, file=self.out, flush=True)

    # ---- vehicles ----------------------------------------------------------------
    def _on_new_vehicle(self, v):
        if self._first_seen_wall is None:
            self._first_seen_wall = time.monotonic()
        self.members[v.sysid] = _Member(v)
        self.log(f"vehicle {v.sysid}: heartbeat from {v.writer.addr[0]}:{v.writer.addr[1]}")
        r = self.cfg.rate
        v.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, r)
        v.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, max(5.0, r / 2))
        v.set_message_interval(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2.0)
        v.set_message_interval(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 1.0)
        v.set_message_interval(mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1.0)
        v.request_message(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        v.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        if self.cfg.mission:
            v.set_message_interval(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 5.0)

    @property
    def leader_id(self):
        if self.cfg.leader is not None:
            return self.cfg.leader
        return min(self.members) if self.members else None

    def _leader_known(self, wall):
        """The leader is settled once named, or all expected vehicles (or 3 s of heartbeats) are in."""
        if self.cfg.leader is not None:
            return self.cfg.leader in self.members
        exp = self._expected()
        return (exp and len(self.members) >= exp) or wall - (self._first_seen_wall or wall) > 3.0

    def _takeoff_alt(self, sysid):
        ta = self.cfg.takeoff_alt
        if isinstance(ta, dict):
            return float(ta.get(sysid, ta.get(0, 2.0)))
        return float(ta)

    def _bringup(self, m: _Member, wall: float):
        v = m.v
        if m.phase == LOST:
            if v.alive(wall):
                self.log(f"vehicle {v.sysid}: back")
                m.phase = NEW
            return
        if m.phase != NEW and not v.alive(wall):
            self.log(f"vehicle {v.sysid}: lost (no heartbeat for 3.5 s)")
            m.phase = LOST
            return
        if m.phase == NEW:
            # the swarm frame is the leader's LOCAL_NED origin unless given
            if self.hub.swarm_origin is None and not self.hub.shared_frame and self._leader_known(wall):
                lid = self.leader_id
                lv = self.members.get(lid).v if lid in self.members else None
                if lv is not None and lv.origin is not None:
                    self.hub.set_swarm_origin(lv.origin)
                    self.log(f"swarm frame: origin of vehicle {lid} ({lv.origin.lat:.7f}, {lv.origin.lon:.7f}, "
                             f"{lv.origin.alt:.2f} m) from {lv.origin_source}")
                elif wall - (self._first_seen_wall or wall) > 5.0 and all(
                        mm.v.origin is None for mm in self.members.values()):
                    self.hub.set_swarm_origin(None, shared=True)
                    self.log("swarm frame: no vehicle reports an origin; assuming one shared LOCAL_NED")
            if v.pos_ned is not None and v.prearm_ok():
                m.phase, m.t_phase = WAIT_POS, wall
        if m.phase == WAIT_POS:
            ground = m.ground_d if m.ground_d is not None else 0.0
            if v.armed and v.pos_ned is not None and v.pos_ned[2] < ground - 0.3:
                # already flying (a restarted service, a vehicle back after a link loss): GUIDED, no takeoff
                if v.custom_mode == COPTER_MODES["GUIDED"]:
                    m.phase, m.t_phase = READY, wall
                    self.log(f"vehicle {v.sysid}: already flying in GUIDED")
                elif wall - m.t_phase > 1.0 or v.acks.get(mavlink.MAV_CMD_DO_SET_MODE) is None:
                    v.set_mode(COPTER_MODES["GUIDED"])
                    m.t_phase = wall
                return
            m.ground_d = float(v.pos_ned[2]) if not v.armed else m.ground_d
            v.set_mode(COPTER_MODES["GUIDED"])
            m.phase, m.t_phase = GUIDED, wall
        elif m.phase == GUIDED:
            res = v.acks.get(mavlink.MAV_CMD_DO_SET_MODE)
            if v.custom_mode == COPTER_MODES["GUIDED"] or res == 0:
                if v.armed:
                    m.phase, m.t_phase = ARMING, wall
                else:
                    v.arm(True)
                    m.phase, m.t_phase = ARMING, wall
            elif res not in (None, 0) or wall - m.t_phase > 3.0:
                v.set_mode(COPTER_MODES["GUIDED"])
                m.t_phase = wall
        elif m.phase == ARMING:
            res = v.acks.get(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
            if v.armed or res == 0:
                alt = self._takeoff_alt(v.sysid)
                if m.ground_d is None:
                    m.ground_d = float(v.pos_ned[2])
                m.takeoff_d = m.ground_d - alt
                v.takeoff(alt)
                m.phase, m.t_phase = TAKEOFF, wall
                self.log(f"vehicle {v.sysid}: GUIDED, armed, takeoff to {alt:g} m")
            elif res not in (None, 0) or wall - m.t_phase > 3.0:
                v.arm(True)
                m.t_phase = wall
        elif m.phase == TAKEOFF:
            res = v.acks.get(mavlink.MAV_CMD_NAV_TAKEOFF)
            if res not in (None, 0) and wall - m.t_phase > 1.0:
                self.log(f"vehicle {v.sysid}: takeoff refused ({res}); retrying")
                m.phase = WAIT_POS
                return
            if (v.pos_ned is not None and abs(v.pos_ned[2] - m.takeoff_d) < 0.05
                    and np.linalg.norm(v.vel_ned) < 0.1):
                m.phase, m.t_phase = READY, wall
                self.log(f"vehicle {v.sysid}: ready at {np.round(v.pos_ned, 3).tolist()} (sim {self.now():.2f} s)")

    def now(self) -> float:
        return self.hub.clock.now()

    # ---- formation setup ---------------------------------------------------------
    def _expected(self):
        if self.cfg.expect:
            return self.cfg.expect
        n_out = sum(1 for u in self.cfg.urls if u.lower().startswith("udpout"))
        return (self.cfg.count or 0) + n_out

    def _make_shape(self, n):
        c = self.cfg
        if c.offsets_file:
            off = fm.offsets_from_file(c.offsets_file)
            if off.shape[0] < n:
                raise ValueError(f"offsets file has {off.shape[0]} slots for {n} followers")
            off = off[:n]
        else:
            kw = {"angle_rad": c.wedge_angle} if c.shape in ("wedge", "v") else {}
            off = fm.make_shape(c.shape, n, c.size, **kw)
        return fm.ShapeSpec(off, c.roll, c.pitch, c.yaw, c.heading_locked)

    def _ring(self):
        return self.cfg.shape in ("circle", "polygon") and not self.cfg.offsets_file

    def _configure(self, followers, reason):
        """(Re)build the shape for these followers and assign slots by minimum total distance."""
        c = self.cfg
        self.followers = tuple(sorted(followers))
        n = len(self.followers)
        if n == 0:
            self.shape = None
            self.slot_of = {}
            return
        self.shape = self._make_shape(n)
        anchor, _, yaw, _ = self._anchor(self.now())
        slots = self.shape.targets(anchor, yaw)
        pos = np.array([self.members[s].v.pos_ned for s in self.followers])
        a = fm.assign_slots(pos, slots)
        self.slot_of = {s: int(a[i]) for i, s in enumerate(self.followers)}
        if c.method == "geometric" and c.approach == "smooth":
            # each follower's target starts where the follower is and glides onto its slot along a
            # jerk-limited profile (the leader path's limits) instead of stepping there
            t_now = self.now()
            self._approach = {}
            for i, s in enumerate(self.followers):
                e0 = pos[i] - slots[a[i]]
                L = float(np.linalg.norm(e0))
                if L > 1e-3:
                    self._approach[s] = (t_now, e0, L, SCurve(L, c.approach_speed, c.approach_accel,
                                                              c.approach_jerk))
        if c.method == "potential":
            off = self.shape.offsets_body
            if self._ring():
                radius = float(np.linalg.norm(off[0]))
                spacing = 2 * radius * math.sin(math.pi / n) if n >= 2 else 2 * radius
            else:
                dd = np.linalg.norm(off[:, None] - off[None], axis=2) + np.eye(n) * 1e9
                radius, spacing = 1.0, float(dd.min()) if n > 1 else 1.0
            self.pparams = fm.PotentialParams(c.k_att, c.k_rep, c.k_damp, radius, spacing, c.pf_max_speed,
                                              mode=c.pf_mode)
        self.log(f"formation: {n} followers {list(self.followers)} -> slots "
                 f"{[self.slot_of[s] for s in self.followers]} ({reason})")

    def _min_slot_spacing(self, n):
        if n < 2:
            return math.inf
        off = self._make_shape(n).offsets_body
        dd = np.linalg.norm(off[:, None] - off[None], axis=2) + np.eye(n) * 1e9
        return min(float(dd.min()), float(np.linalg.norm(off, axis=1).min()))

    def _start(self, wall):
        c = self.cfg
        lid = self.leader_id
        lv = self.members[lid].v
        self.t0 = self.now()
        self._next_rec = self.t0
        if c.mission:
            self._start_mission(lv)
        else:
            wps = c.waypoints if c.waypoints is not None else lv.pos_ned.reshape(1, 3).copy()
            dw = list(c.dwell)
            if len(dw) == 1:
                dw = dw * len(wps)
            self._wp_offset = 0
            if np.linalg.norm(wps[0] - lv.pos_ned) > 0.3:
                self._wp_offset = 1
                wps = np.vstack([lv.pos_ned, wps])
                dw = [0.0] + dw
                self.log(f"path: leader at {np.round(lv.pos_ned, 2).tolist()}, flying to the first waypoint")
            self.path = Path(wps, dw, c.max_speed, c.max_accel, c.max_jerk, c.path_yaw, yaw0=lv.yaw,
                             max_yaw_rate=c.max_yaw_rate, max_yaw_accel=2 * c.max_yaw_rate)
        fol = [s for s, m in self.members.items() if s != lid and m.phase == READY]
        self.started = True
        self._configure(fol, "start")
        self.log(f"formation started at sim {self.t0:.2f} s: leader {lid}, method {c.method}, shape {c.shape}"
                 + (f", path {self.path.duration:.1f} s" if self.path else ", leader mission in AUTO"))

    # ---- missions ----------------------------------------------------------------
    def _mission_items(self, lv):
        path = self.cfg.mission
        with open(path, encoding="utf-8") as fh:
            first = fh.readline()
        items = []
        mk = lv.mav.mission_item_int_encode
        if first.startswith("QGC WPL"):
            from pymavlink import mavwp
            loader = mavwp.MAVWPLoader()
            loader.load(path)
            for i in range(loader.count()):
                w = loader.wp(i)
                items.append(mk(lv.sysid, lv.compid, i, w.frame, w.command, int(i == 0), w.autocontinue,
                                w.param1, w.param2, w.param3, w.param4, int(w.x * 1e7), int(w.y * 1e7), w.z, 0))
                if w.command == mavlink.MAV_CMD_NAV_WAYPOINT and i > 0:
                    self._mission_wps.append((i, self._item_ned(lv, w.frame, w.x, w.y, w.z)))
        else:
            wps, dwell = read_path_file(path)
            org = self.hub.swarm_origin or lv.origin
            # item 0: home (ArduPilot convention), then one NAV_WAYPOINT per line (hold = dwell)
            home = lv.geodesy.to_geodetic(lv.pos_ned * np.array([1, 1, 0]), org) if org else None
            items.append(mk(lv.sysid, lv.compid, 0, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                            0, 0, 0, 0, int(home.lat * 1e7) if home else 0, int(home.lon * 1e7) if home else 0,
                            home.alt if home else 0, 0))
            for i, (p, dw) in enumerate(zip(wps, dwell), 1):
                g = lv.geodesy.to_geodetic(p, org)
                hold = self.cfg.dwell[0] if dw is None else dw
                items.append(mk(lv.sysid, lv.compid, i, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_WAYPOINT,
                                0, 1, hold, 0, 0, 0, int(round(g.lat * 1e7)), int(round(g.lon * 1e7)), g.alt, 0))
                self._mission_wps.append((i, p))
        return items

    def _item_ned(self, lv, frame, lat, lon, alt):
        """A global mission item's position in the swarm frame (None if its frame is not global)."""
        org = self.hub.swarm_origin or lv.origin
        if org is None:
            return None
        if frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            amsl = alt
        elif frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            home = lv.home.alt if lv.home is not None else (lv.origin.alt if lv.origin else org.alt)
            amsl = home + alt
        else:
            return None
        return np.array(lv.geodesy.to_ned(Geodetic(lat, lon, amsl), org))

    def _upload_mission(self, lv, wall):
        items = self._mission_items(lv)
        lv.upload_mission(items)
        t_end = wall + 10.0
        while lv.mission_state == "uploading" and time.monotonic() < t_end:
            self.hub.poll(0.02)
        if lv.mission_state != "done":
            raise RuntimeError(f"mission upload to vehicle {lv.sysid} failed ({lv.mission_state}, {lv.mission_result})")
        self.log(f"mission: {len(items)} items uploaded to vehicle {lv.sysid}")

    def _start_mission(self, lv):
        self._upload_mission(lv, time.monotonic())
        lv.set_mode(COPTER_MODES["AUTO"])
        self.log(f"vehicle {lv.sysid}: AUTO")

    # ---- the formation law ---------------------------------------------------------
    def _anchor(self, t):
        """Leader reference for the followers: (pos, vel, yaw, yaw_rate), swarm NED."""
        lid = self.leader_id
        lv = self.members[lid].v if lid in self.members else None
        if self.path is None:
            if lv is None or lv.pos_ned is None:
                return np.zeros(3), np.zeros(3), 0.0, 0.0
            return lv.pos_ned.copy(), lv.vel_ned.copy(), lv.yaw, 0.0
        s = self.path.sample(t - self.t0)
        p = s.pos_ned.copy()
        if lv is not None and lv.pos_ned is not None and lv.alive(time.monotonic()):
            dev = lv.pos_ned - p
            if self.cfg.anchor == "measured":
                p = lv.pos_ned.copy()
            else:
                dn = float(np.linalg.norm(dev))
                if dn > self.cfg.anchor_slack:
                    p = p + dev * (1 - self.cfg.anchor_slack / dn)
        return p, s.vel_ned, s.yaw, s.yaw_rate

    def _leader_setpoint(self, t):
        if self.path is None:
            return None
        s = self.path.sample(t - self.t0)
        return s.pos_ned, s.vel_ned, s.yaw

    def _targets(self, t):
        """(sysids, targets (n,3), ff (n,3), yaw, slots (n,3)) for the current followers."""
        c = self.cfg
        fol = [s for s in self.followers if self.members[s].v.pos_ned is not None]
        anchor, avel, ayaw, arate = self._anchor(t)
        if not fol or self.shape is None:
            return fol, np.zeros((0, 3)), np.zeros((0, 3)), ayaw, np.zeros((0, 3)), anchor
        pos = np.array([self.members[s].v.pos_ned for s in fol])
        vel = np.array([self.members[s].v.vel_ned for s in fol])
        all_slots = self.shape.targets(anchor, ayaw)
        slots = all_slots[[self.slot_of[s] for s in fol]]
        if c.method == "geometric":
            targets = slots.copy()
            ff = np.tile(avel, (len(fol), 1))
            if self.shape.heading_locked and arate:
                r = slots - anchor
                ff[:, 0] -= arate * r[:, 1]
                ff[:, 1] += arate * r[:, 0]
            for i, s in enumerate(fol):
                ap = self._approach.get(s)
                if ap is not None:
                    t0, e0, L, prof = ap
                    sc, vc, _ = prof(t - t0)
                    if sc >= L:
                        del self._approach[s]
                        continue
                    targets[i] += e0 * (1.0 - sc / L)
                    ff[i] -= e0 * (vc / L)
        elif c.pf_feedback == "measured":
            # the field on the measured positions, one cycle ahead (formation.potential_step)
            dt = 1.0 / c.rate
            ff = self._pf_velocity(pos, vel, anchor, avel, ayaw, slots)
            targets = pos + dt * ff
            if c.pf_mode == "2d":
                targets[:, 2] = anchor[2] if self._ring() else slots[:, 2]
        else:
            # the field as a path generator: each follower's reference moves under the field
            # evaluated on the references (virtual followers), the vehicle tracks its reference
            for i, s in enumerate(fol):
                if s not in self._pf_ref:
                    self._pf_ref[s] = [pos[i].copy(), vel[i].copy(), np.zeros(3)]
            P = np.array([self._pf_ref[s][0] for s in fol])
            V = np.array([self._pf_ref[s][1] for s in fol])
            dt = t - self._pf_t if self._pf_t is not None else 0.0
            if dt > 0 or self._pf_t is None:
                # Euler substeps of at most 10 ms keep the stiff repulsion stable at any call rate
                dt = min(dt, 0.2)
                nsub = max(1, int(math.ceil(dt / 0.01)))
                h = dt / nsub
                for j in range(nsub if dt > 0 else 1):
                    # the field sees the anchor where it was at this substep (constant-velocity back-step)
                    back = (dt - j * h) if dt > 0 else 0.0
                    ff = self._pf_velocity(P, V, anchor - avel * back, avel, ayaw, slots - avel * back)
                    if dt > 0:
                        P = P + h * ff
                        V = ff
                for i, s in enumerate(fol):
                    self._pf_ref[s] = [P[i], ff[i], ff[i]]
                self._pf_t = t
            else:
                ff = np.array([self._pf_ref[s][2] for s in fol])
            targets = P.copy()
        lid = self.leader_id
        lv = self.members[lid].v if lid in self.members else None
        others = lv.pos_ned.reshape(1, 3) if lv is not None and lv.pos_ned is not None else None
        targets = fm.avoid(targets, pos, c.d_safe, c.k_avoid, others)
        return fol, targets, ff, ayaw, slots, anchor

    def _pf_velocity(self, P, V, anchor, avel, ayaw, slots):
        c = self.cfg
        if not self._ring():
            return fm.slot_potential_velocity(P, V, slots, avel, self.pparams)
        if c.pf_mode == "3d_yaw":
            return fm.potential_velocity(P, V, anchor, avel, self.pparams, np.full(len(P), ayaw), ayaw)
        return fm.potential_velocity(P, V, anchor, avel, self.pparams)

    def _stationary(self, t):
        """Is the leader's reference at rest (dwelling, not turning)?"""
        if self.path is not None:
            smp = self.path.sample(t - self.t0)
            return smp.leg < 0 and smp.yaw_rate == 0.0
        lv = self.members[self.leader_id].v if self.leader_id in self.members else None
        return lv is not None and float(np.linalg.norm(lv.vel_ned)) < 0.05

    def _trim(self, m, target, t, stationary, lead_err):
        """Slow GCS-side integral of a follower's steady error relative to the leader's (while at rest).

        Autopilots hold a position with a small steady offset that differs between vehicles
        (integrator bias, altitude-dependent trim), which shows directly in R_i and d_ij.
        While the formation is at rest, each follower integrates, at --trim-gain (1/s), its
        own error minus the leader's (target - position, both), bounded to --trim-limit m,
        and adds it to its target; only while that difference is under trim_window and its
        rate (the follower's velocity relative to the leader's) under trim_rel_speed. Errors the vehicles share (they fly the same trajectory
        shifted by their offsets, so their transients match) cancel in that difference, so
        the trim removes only what distorts the shape; the leader itself is never trimmed.
        """
        k = self.cfg.trim_gain
        if k <= 0 or m.v.pos_ned is None or lead_err is None:
            return target
        dt = t - m.trim_t if m.trim_t is not None else 0.0
        m.trim_t = t
        rel = (target - m.v.pos_ned) - lead_err[0]
        rel_speed = float(np.linalg.norm(m.v.vel_ned - lead_err[1]))
        if (stationary and 0 < dt < 0.5 and float(np.linalg.norm(rel)) < self.cfg.trim_window
                and rel_speed < self.cfg.trim_rel_speed):
            m.trim = np.clip(m.trim + k * dt * rel, -self.cfg.trim_limit, self.cfg.trim_limit)
        return target + m.trim

    def _compute_and_send(self, t, wall, force=False):
        fol, targets, ff, yaw, slots, anchor = self._targets(t)
        wall = time.monotonic()      # ages are measured when the setpoints go out
        stale = 1.5 / self.cfg.rate
        still = self._stationary(t)
        lid = self.leader_id
        lm = self.members.get(lid)
        lead_err = None
        if lm is not None and lm.v.pos_ned is not None:
            # with a mission the anchor IS the measured leader, so the follower's own error is relative
            plan = self.path.sample(t - self.t0).pos_ned if self.path is not None else lm.v.pos_ned
            lead_err = (plan - lm.v.pos_ned, lm.v.vel_ned)
        for i, s in enumerate(fol):
            m = self.members[s]
            v = m.v
            m.sp_vel, m.sp_yaw = ff[i], yaw
            if v.fresh or force or t - m.sp_sim > stale:
                if v.fresh:
                    self.ages.append(wall - v.pos_wall)
                m.sp_pos = self._trim(m, targets[i], t, still, lead_err)
                v.setpoint(m.sp_pos, ff[i], yaw)
                m.sp_sim = t
        lid = self.leader_id
        if lid in self.members and self.path is not None:
            m = self.members[lid]
            if m.phase == READY:
                p, vv, y = self._leader_setpoint(t)
                m.sp_vel, m.sp_yaw = vv, y
                if m.v.fresh or force or t - m.sp_sim > stale:
                    m.sp_pos = p
                    m.v.setpoint(m.sp_pos, vv, y)
                    m.sp_sim = t
        self._last_compute_wall = wall
        return fol, slots, anchor

    # ---- metrics -----------------------------------------------------------------
    def _record_tick(self, t):
        lid = self.leader_id
        if lid not in self.members or self.members[lid].v.pos_ned is None:
            return
        fol = [s for s in self.followers if self.members[s].v.pos_ned is not None]
        sysids = (lid,) + tuple(fol)
        # every vehicle's latest sample was taken at its own moment (streams are not in phase):
        # bring each to the tick time along its velocity, so R_i and d_ij compare simultaneous
        # positions (at 0.5 m/s a 50 ms skew would read as 2.5 cm)
        wall = time.monotonic()
        clk = self.hub.clock
        now = clk.now(wall)
        pos = np.empty((len(sysids), 3))
        for i, s in enumerate(sysids):
            v = self.members[s].v
            dt = (t - now) + (wall - v.pos_wall) * clk.rate
            pos[i] = v.pos_ned + v.vel_ned * min(max(dt, -0.2), 0.2)
        sp = np.array([self.members[s].sp_pos for s in sysids])
        lp = pos[0]
        fp = pos[1:]
        R = np.linalg.norm(fp - lp, axis=1) if len(fol) else np.zeros(0)
        d = fm.pair_distances(fp) if len(fol) else np.zeros((0, 0))
        err = np.full(len(fol), np.nan)
        shape_err = np.full(len(fol), np.nan)
        if self.shape is not None and fol:
            anchor = self.path.sample(t - self.t0).pos_ned if self.path is not None else lp
            ayaw = self.path.sample(t - self.t0).yaw if self.path is not None else self.members[lid].v.yaw
            slots = self.shape.targets(anchor, ayaw)[[self.slot_of[s] for s in fol]]
            # shape error: leader distance and nearest-neighbour distance against the shape's own values
            off = slots - anchor
            Rn = np.linalg.norm(off, axis=1)
            if len(fol) > 1:
                dn = fm.pair_distances(slots)
                np.fill_diagonal(dn, np.inf)
                dd = d + np.diag(np.full(len(fol), np.inf))
                nn = np.abs(dd.min(axis=1) - dn.min(axis=1))
            else:
                nn = np.zeros(len(fol))
            shape_err = np.maximum(np.abs(R - Rn), nn)
            if self.cfg.method == "geometric":
                err = np.linalg.norm(fp - slots, axis=1)
            else:
                err = shape_err
        wp = leg = -1
        if self.path is not None:
            s = self.path.sample(t - self.t0)
            wp, leg = s.waypoint, s.leg
        elif self._mission_last_cur >= 0:
            wp = self._mission_last_cur
        self.record.add(Tick(t - self.t0, wp, leg, lid, sysids, pos, sp, tuple(fol), err, shape_err, R, d))

    # ---- membership ----------------------------------------------------------------
    def _membership(self):
        lid = self.leader_id
        want = tuple(sorted(s for s, m in self.members.items() if s != lid and m.phase == READY))
        if want != self.followers:
            joined = set(want) - set(self.followers)
            left = set(self.followers) - set(want)
            why = ", ".join(filter(None, [f"joined {sorted(joined)}" if joined else "",
                                          f"left {sorted(left)}" if left else ""]))
            self._configure(want, why)

    def _mission_progress(self, t):
        lv = self.members[self.leader_id].v
        cur = lv.mission_current
        if cur != self._mission_last_cur:
            if self._mission_last_cur >= 1:
                self._mission_depart.append((self._mission_last_cur, t - self.t0))
            self._mission_last_cur = cur
        n_items = len(lv.mission_items)
        # done: the last item reached (or AUTO left) and the leader at rest; the run ends a dwell later
        if self._mission_done_t is None and (lv.mission_reached >= n_items - 1 or lv.custom_mode != COPTER_MODES["AUTO"]) \
                and t - self.t0 > 2.0 and float(np.linalg.norm(lv.vel_ned)) < 0.05:
            self._mission_done_t = t

    # ---- main loop -----------------------------------------------------------------
    def run(self) -> Result:
        c = self.cfg
        wall_start = time.monotonic()
        try:
            self._loop(wall_start)
        except KeyboardInterrupt:
            self.log("interrupted")
        return self._finish(time.monotonic() - wall_start)

    def _loop(self, wall_start):
        c = self.cfg
        period = 1.0 / c.rate
        last_iter = 0.0
        while not self._stop:
            # wake at most every pass_gap: datagrams that arrive meanwhile are handled in one batch
            # (a wake-up costs more than a message; 100 agents send ~5000 a second, out of phase)
            wall = time.monotonic()
            gap = min(c.pass_gap, 0.25 / (c.rate * max(self.hub.clock.rate, 1e-3)))   # <= a quarter period, sim
            if wall - last_iter < gap:
                time.sleep(gap - (wall - last_iter))
                wall = time.monotonic()
            last_iter = wall
            if c.max_wall is not None and wall - wall_start > c.max_wall:
                self.log(f"stopping: {c.max_wall:g} s wall limit")
                break
            timeout = 0.05
            if self.started:
                timeout = min(timeout, max(0.0, self.hub.clock.wall_at(self._next_rec, wall) - wall))
            self.hub.poll(timeout)
            wall = time.monotonic()
            for m in list(self.members.values()):
                if m.phase != READY or not m.v.alive(wall):
                    self._bringup(m, wall)
            t = self.now()
            if not self.started:
                lid = self.leader_id
                ready = [s for s, m in self.members.items() if m.phase == READY]
                exp = self._expected()
                waited = wall - (self._first_seen_wall or wall)
                if lid in ready and len(ready) >= 2 and (
                        (exp and len(ready) >= exp) or (waited > c.start_timeout) or (not exp and waited > 3.0)):
                    self._start(wall)
                    self._compute_and_send(self.now(), time.monotonic(), force=True)
                elif not self.members and wall - wall_start > c.start_timeout + 10:
                    self.log("no vehicle answered")
                    break
                continue
            self._membership()
            if c.mission:
                self._mission_progress(t)
            fresh = any(self.members[s].v.fresh for s in self.followers) or (
                self.leader_id in self.members and self.members[self.leader_id].v.fresh)
            if fresh and wall - self._last_compute_wall >= gap:
                self._compute_and_send(t, wall)
            elif t - max((self.members[s].sp_sim for s in self.followers), default=t) > 1.5 * period:
                self._compute_and_send(t, wall)
            while t >= self._next_rec:
                self._record_tick(self._next_rec if t - self._next_rec < period else t)
                self._next_rec += period
                if t - self._next_rec > 5 * period:     # fell behind (a pause): do not replay
                    self._next_rec = t
            if self._done(t):
                break

    def _end_time(self):
        c = self.cfg
        if c.duration is not None:
            return self.t0 + c.duration if c.duration > 0 else math.inf
        if self.path is not None:
            return self.t0 + self.path.duration
        if self._mission_done_t is not None:
            return self._mission_done_t + c.dwell[0]
        return math.inf

    def _done(self, t):
        return t >= self._end_time()

    def _finish(self, wall_elapsed) -> Result:
        c = self.cfg
        rows, settle, settle_shape, conv, leg_settle = [], {}, {}, math.nan, []
        if self.started and self.record.ticks:
            if self.path is not None:
                k0 = self._wp_offset
                rows = [r for r in tables.waypoint_rows(self.record, self.path.waypoints, self.path.depart,
                                                         c.table_window) if r["wp"] >= k0]
                for r in rows:
                    r["wp"] -= k0
                t_from, t_to = 0.0, self.path.depart[k0]
            else:
                rows = self._mission_rows()
                t_from, t_to = 0.0, self.record.times()[-1]
            settle = tables.settle_times(self.record, t_from, t_to, c.settle_band, "err")
            settle_shape = tables.settle_times(self.record, t_from, t_to, c.converge_band, "shape_err")
            vals = list(settle_shape.values())
            conv = max(vals) if vals and all(math.isfinite(v) for v in vals) else math.nan
            leg_settle = []
            if self.path is not None:
                # after each leg: time from the leader's planned arrival until every follower's shape
                # error (R_i and nearest d_ij against the shape) is back within the convergence band
                for k in range(self._wp_offset + 1, len(self.path.depart)):
                    st = tables.settle_times(self.record, self.path.arrive[k], self.path.depart[k],
                                             c.converge_band, "shape_err")
                    leg_settle.append(st)
            if not c.quiet:
                print(tables.format_tables(rows, f" ({c.method})"), file=self.out)
                print(tables.format_settle(settle, c.settle_band,
                                           "settle time to the slot" if c.method == "geometric"
                                           else "settle time to the shape"), file=self.out)
                print(f"convergence (every R_i and nearest d_ij within {c.converge_band * 100:g} cm of the shape): "
                      + ("never" if not math.isfinite(conv) else f"{conv:.2f} s"), file=self.out)
                for k, st in enumerate(leg_settle, 1):
                    print(f"  after leg {k}: " + tables.format_settle(st, c.converge_band, "shape back"),
                          file=self.out)
            if c.record:
                self.record.write_csv(c.record)
                self.log(f"recorded {len(self.record.ticks)} ticks to {c.record}")
        if self.ages and not c.quiet:
            a = np.array(self.ages) * 1000
            print(f"setpoints: {len(a)} from fresh positions, position age p50 {np.percentile(a, 50):.2f} ms, "
                  f"p99 {np.percentile(a, 99):.2f} ms (wall)", file=self.out)
        if c.on_exit != "hold":
            mode = {"land": "LAND", "rtl": "RTL", "brake": "BRAKE"}[c.on_exit]
            for m in self.members.values():
                if m.phase == READY:
                    m.v.set_mode(COPTER_MODES[mode])
            t_end = time.monotonic() + 2.0
            while time.monotonic() < t_end and any(m.v.pending for m in self.members.values()):
                self.hub.poll(0.02)
            self.log(f"on exit: {mode} sent to {sum(m.phase == READY for m in self.members.values())} vehicles")
        self.hub.close()
        return Result(self.record, rows, settle, settle_shape, conv, self.path, self.t0, self.followers,
                      dict(self.slot_of), self.ages, wall_elapsed, self.events, leg_settle)

    def _mission_rows(self):
        """Table rows at each mission waypoint: the last window before the leader left it (or the end)."""
        deps = list(self._mission_depart)
        if self.record.ticks and self._mission_last_cur >= 1 and all(s != self._mission_last_cur for s, _ in deps):
            deps.append((self._mission_last_cur, self.record.ticks[-1].t))
        seqs, pts, tds = [], [], []
        for seq, td in deps:
            p = next((p for i, p in self._mission_wps if i == seq), None)
            if p is None:
                p = self.record.ticks[-1].pos[0]
            seqs.append(seq)
            pts.append(p)
            tds.append(td)
        rows = tables.waypoint_rows(self.record, pts, tds, self.cfg.table_window, wp_ids=seqs)
        for r in rows:
            r["wp"] = seqs[r["wp"]]
        return rows


# ---- command line ---------------------------------------------------------------------
def _floats(text, n=None, name="value"):
    vals = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    if n is not None and len(vals) != n:
        raise ValueError(f"{name} needs {n} comma-separated numbers, got {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{name} must be finite, got {text!r}")
    return vals


def build_parser(prog="quadswarm gcs"):
    from quadswarm.cli import Parser
    p = Parser(prog=prog, description="Fly N MAVLink vehicles in leader-follower formation.")
    g = p.add_argument_group("vehicles")
    g.add_argument("--count", type=int, default=0, help="vehicles on base-port .. base-port+count-1")
    g.add_argument("--base-port", type=int, default=14560)
    g.add_argument("--host", default="127.0.0.1")
    g.add_argument("--url", action="append", default=[], help="udpout:HOST:PORT or udpin:HOST:PORT (repeatable)")
    g.add_argument("--expect", type=int, default=0, help="vehicles to wait for before starting (default: all)")
    g.add_argument("--leader", type=int, default=None, help="leader sysid (default: the lowest)")
    g.add_argument("--start-timeout", type=float, default=20.0,
                   help="wall s to wait for all vehicles before starting with those ready")
    g.add_argument("--swarm-origin", default=None, help="LAT,LON,ALT of the swarm frame (default: the leader's origin)")
    g.add_argument("--shared-frame", action="store_true", help="treat every vehicle's LOCAL_NED as the swarm frame")
    g.add_argument("--takeoff-alt", default="2", help="m above ground; one value or SYSID:ALT,... (0: default)")
    g.add_argument("--speedup-hint", type=float, default=1.0, help="expected sim speedup until it is measured")
    f = p.add_argument_group("formation")
    f.add_argument("--method", choices=["geometric", "potential"], default="geometric")
    f.add_argument("--shape", choices=list(fm.SHAPE_KINDS), default="circle")
    f.add_argument("--size", type=float, default=1.5, help="circle radius / polygon side / spacing, m")
    f.add_argument("--offsets", default=None, help="file of body offsets 'x y z' per line (overrides --shape)")
    f.add_argument("--roll", type=float, default=0.0, help="shape roll theta_x, degrees")
    f.add_argument("--pitch", type=float, default=0.0, help="shape pitch theta_y, degrees")
    f.add_argument("--yaw", type=float, default=0.0, help="shape yaw theta_z, degrees")
    f.add_argument("--heading-locked", action="store_true", help="turn the shape with the leader's heading")
    f.add_argument("--wedge-angle", type=float, default=30.0, help="V half-angle, degrees")
    f.add_argument("--k-att", type=float, default=5.0, help="potential: attraction gain, 1/s")
    f.add_argument("--k-rep", type=float, default=30.0, help="potential: repulsion gain (gradient form), 1/s")
    f.add_argument("--k-damp", type=float, default=0.2, help="potential: relative-velocity damping, [0,1)")
    f.add_argument("--pf-mode", choices=list(fm.MODES), default="2d", help="potential: 2d (common altitude) or 3d")
    f.add_argument("--pf-feedback", choices=["reference", "measured"], default="reference",
                   help="potential: evaluate the field on the generated reference paths or on measured positions")
    f.add_argument("--pf-max-speed", type=float, default=2.0, help="potential: speed bound, m/s")
    f.add_argument("--d-safe", type=float, default=1.0, help="collision avoidance distance, m")
    f.add_argument("--k-avoid", type=float, default=1.0, help="avoidance gain, m per m of intrusion")
    f.add_argument("--rate", type=float, default=20.0, help="setpoint rate, Hz (sim time)")
    f.add_argument("--anchor", choices=["plan", "measured"], default="plan")
    f.add_argument("--approach", choices=["smooth", "step"], default="smooth",
                   help="geometric: a follower glides onto a newly assigned slot along a jerk-limited "
                        "profile (smooth), or its target steps there (step, the thesis's literal eq 6.2)")
    f.add_argument("--anchor-slack", type=float, default=0.5,
                   help="m the measured leader may stray from its plan before the anchor follows it")
    f.add_argument("--trim-gain", type=float, default=0.5,
                   help="1/s, integral on each vehicle's steady position error while at rest (0: off)")
    f.add_argument("--trim-limit", type=float, default=0.05, help="m, bound of that trim")
    q = p.add_argument_group("leader")
    q.add_argument("--path", default=None, help="waypoints N,E,D;N,E,D;... (NED m; D<0 above ground)")
    q.add_argument("--path-file", default=None, help="file of 'N E D [DWELL]' lines")
    q.add_argument("--dwell", type=float, default=5.0, help="s at each waypoint")
    q.add_argument("--max-speed", type=float, default=0.5, help="leader path speed limit, m/s")
    q.add_argument("--max-accel", type=float, default=0.5, help="m/s^2")
    q.add_argument("--max-jerk", type=float, default=1.0, help="m/s^3 (0: trapezoidal profile)")
    q.add_argument("--path-yaw", default="0", help="leader heading: degrees, or 'follow' (along each leg)")
    q.add_argument("--max-yaw-rate", type=float, default=30.0, help="leader heading rate limit, deg/s")
    q.add_argument("--mission", default=None, help="upload this mission (QGC WPL or 'N E D [HOLD]' lines) and fly it in AUTO")
    o = p.add_argument_group("run")
    o.add_argument("--duration", type=float, default=None, help="sim s after the start (default: the path; 0: forever)")
    o.add_argument("--record", default=None, help="CSV of the run")
    o.add_argument("--settle-band", type=float, default=0.05, help="settle band around the slot, m")
    o.add_argument("--converge-band", type=float, default=0.01, help="convergence band on R_i and d_ij, m")
    o.add_argument("--max-wall", type=float, default=None, help="stop after this many wall seconds")
    o.add_argument("--on-exit", choices=["hold", "land", "rtl", "brake"], default="hold",
                   help="what the vehicles do when the service ends (hold: keep the last setpoint in GUIDED)")
    o.add_argument("--quiet", action="store_true")
    return p


def config_from_args(a) -> Config:
    """Validate parsed flags into a Config; raises ValueError with a one-line reason."""
    if a.count < 0 or a.count > 250:
        raise ValueError("--count must be in 0..250")
    if not a.count and not a.url:
        raise ValueError("give --count N or at least one --url")
    from .link import parse_url
    for u in a.url:
        parse_url(u)
    if not 0 < a.base_port < 65536 or a.base_port + max(a.count, 1) - 1 > 65535:
        raise ValueError("--base-port out of range")
    for name in ("size", "rate", "d_safe", "max_speed", "max_accel", "k_att", "pf_max_speed", "settle_band",
                 "converge_band", "max_yaw_rate"):
        v = getattr(a, name)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {v:g}")
    if a.rate > 200:
        raise ValueError("--rate above 200 Hz is not supported")
    if not (math.isfinite(a.trim_gain) and 0 <= a.trim_gain <= 5 and math.isfinite(a.trim_limit) and a.trim_limit >= 0):
        raise ValueError("--trim-gain must be in 0..5 and --trim-limit >= 0")
    for name in ("roll", "pitch", "yaw", "wedge_angle", "k_rep", "k_avoid", "max_jerk", "dwell"):
        v = getattr(a, name)
        if not math.isfinite(v):
            raise ValueError(f"--{name.replace('_', '-')} must be finite")
    if a.k_rep < 0 or a.k_avoid < 0 or a.dwell < 0 or a.max_jerk < 0:
        raise ValueError("gains, --dwell and --max-jerk must be >= 0")
    if not 0 <= a.k_damp < 1:
        raise ValueError("--k-damp must be in [0, 1)")
    if a.path and a.path_file:
        raise ValueError("give --path or --path-file, not both")
    if a.mission and (a.path or a.path_file):
        raise ValueError("--mission replaces --path: give one")
    waypoints, dwell = None, [a.dwell]
    if a.path:
        waypoints = parse_waypoints(a.path)
    elif a.path_file:
        waypoints, dws = read_path_file(a.path_file)
        dwell = [a.dwell if d is None else d for d in dws]
    if a.mission:
        read_path_file(a.mission) if not open(a.mission, encoding="utf-8").readline().startswith("QGC WPL") else None
    if a.path_yaw.strip().lower() == "follow":
        path_yaw = "follow"
    else:
        path_yaw = math.radians(_floats(a.path_yaw, 1, "--path-yaw")[0])
    ta: dict | float
    if ":" in a.takeoff_alt:
        ta = {}
        for part in a.takeoff_alt.split(","):
            k, _, v = part.partition(":")
            ta[int(k)] = float(v)
        if not all(math.isfinite(v) and 0.3 <= v <= 100 for v in ta.values()):
            raise ValueError("--takeoff-alt values must be 0.3..100 m")
    else:
        ta = _floats(a.takeoff_alt, 1, "--takeoff-alt")[0]
        if not 0.3 <= ta <= 100:
            raise ValueError("--takeoff-alt must be 0.3..100 m")
    cfg = Config(count=a.count, base_port=a.base_port, host=a.host, urls=list(a.url), expect=a.expect,
                 leader=a.leader, method=a.method, shape=a.shape, size=a.size, offsets_file=a.offsets,
                 roll=math.radians(a.roll), pitch=math.radians(a.pitch), yaw=math.radians(a.yaw),
                 heading_locked=a.heading_locked, wedge_angle=math.radians(a.wedge_angle), k_att=a.k_att,
                 k_rep=a.k_rep, k_damp=a.k_damp, pf_mode=a.pf_mode, pf_max_speed=a.pf_max_speed, pf_feedback=a.pf_feedback, d_safe=a.d_safe,
                 k_avoid=a.k_avoid, rate=a.rate, waypoints=waypoints, dwell=dwell, max_speed=a.max_speed,
                 max_accel=a.max_accel, max_jerk=a.max_jerk or None, path_yaw=path_yaw, max_yaw_rate=math.radians(a.max_yaw_rate), mission=a.mission,
                 anchor=a.anchor, approach=a.approach, anchor_slack=a.anchor_slack, trim_gain=a.trim_gain, trim_limit=a.trim_limit, takeoff_alt=ta, record=a.record,
                 duration=a.duration, start_timeout=a.start_timeout, speedup_hint=a.speedup_hint,
                 swarm_origin=Geodetic.parse(a.swarm_origin) if a.swarm_origin else None,
                 shared_frame=a.shared_frame, settle_band=a.settle_band, converge_band=a.converge_band, max_wall=a.max_wall, quiet=a.quiet, on_exit=a.on_exit)
    check_shape(cfg)
    return cfg


def check_shape(cfg: Config, n_followers: int | None = None):
    """Raise ValueError if the shape cannot be flown (bad parameters, d_safe above the slot spacing)."""
    n = n_followers
    if n is None:
        total = cfg.expect or (cfg.count + sum(1 for u in cfg.urls if u.lower().startswith("udpout")))
        n = max(1, total - 1)
    if cfg.shape in ("polygon",) and n < 2 and not cfg.offsets_file:
        n = 2
    kw = {"angle_rad": cfg.wedge_angle} if cfg.shape in ("wedge", "v") else {}
    if cfg.offsets_file:
        off = fm.offsets_from_file(cfg.offsets_file)
        if total_needed := (n if n > off.shape[0] else 0):
            raise ValueError(f"offsets file has {off.shape[0]} slots for {total_needed} followers")
        off = off[:n]
    else:
        off = fm.make_shape(cfg.shape, n, cfg.size, **kw)
    fm.ShapeSpec(off, cfg.roll, cfg.pitch, cfg.yaw, cfg.heading_locked)
    dists = list(np.linalg.norm(off, axis=1))
    if n > 1:
        dd = np.linalg.norm(off[:, None] - off[None], axis=2)
        dists += list(dd[np.triu_indices(n, 1)])
    dmin = min(dists)
    if dmin < 1e-6:
        raise ValueError("impossible shape: two slots coincide (or a slot is on the leader)")
    if cfg.d_safe > dmin + 1e-9:
        raise ValueError(f"impossible shape: --d-safe {cfg.d_safe:g} m exceeds the closest slot spacing "
                         f"{dmin:.3f} m, so avoidance would keep the formation from forming")


def main(argv=None) -> int:
    from quadswarm.cli import usage_error
    p = build_parser()
    try:
        a = p.parse_args(argv)
    except SystemExit as exc:          # --help (0) or a flag error already printed (2)
        return int(exc.code or 0)
    try:
        cfg = config_from_args(a)
    except (ValueError, OSError) as exc:
        return usage_error(p.prog, str(exc))
    svc = FormationService(cfg)
    res = svc.run()
    return 0 if res.record.ticks else 1


if __name__ == "__main__":
    sys.exit(main())

"""Bring-up: each vehicle from its first heartbeat to READY for the formation, the ArduCopter way.

    new -> (healthy position) wait-pos -> GUIDED -> arming -> TAKEOFF -> ready
    any -> lost (silent for --link-timeout s of sim time, gcs.fleet) -> back: new again, its
           streams asked for again (a restarted vehicle starts with its defaults) and a position
           heard since it came back awaited (the last one before the loss is stale)
    wait-pos, already flying (armed, above its ground): GUIDED and ready, no takeoff (a vehicle
           in BRAKE or LOITER after its GCS failsafe, under a restarted service, is switched back)
    ready, heard disarmed (restarted faster than --link-timeout, crashed) -> new again, as one back
           from a loss (not while the swarm lands); one landed in LAND, RTL or AUTO (on purpose) -> landed:
           out of the formation, left alone until lost and back

A vehicle takes off only with its column clear: while a READY vehicle flies within
--takeoff-clearance m of it horizontally, it waits on the ground, not yet armed (ArduCopter disarms
a vehicle left armed on the ground), and says so once. A vehicle climbing
under one that flies across its column meets it from below, where neither the service's repulsion
(it pushes the one above upward) nor a spring sideways (it gives way where the slot lies beyond the
column) keeps them apart: a late joiner climbing under a follower sweeping over it came within
0.32-0.46 m in two runs of five.

A vehicle is READY once it hovers at its --takeoff-alt (within 5 cm, below 10 cm/s). The
swarm frame is fixed here too, before anyone flies: the leader's LOCAL_NED origin unless
--swarm-origin or --shared-frame says otherwise. Retries and timeouts run on WALL time:
they wait for acks, which come back at once whatever the swarm's speedup.
"""
from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass

import numpy as np

from quadswarm.dialect import COPTER_MODE_NAMES, COPTER_MODES, mavlink
from quadswarm.geodesy import Geodetic

from .fleet import DEFAULT_LINK_TIMEOUT_S


class Phase(enum.StrEnum):
    """Where a vehicle's bring-up stands (the module docstring draws the machine)."""
    NEW = "new"
    WAIT_POS = "wait-pos"
    GUIDED = "guided"
    ARMING = "arming"
    TAKEOFF = "takeoff"
    READY = "ready"
    LOST = "lost"
    LANDED = "landed"


GUIDED_MODE = COPTER_MODES["GUIDED"]
# a vehicle disarmed in one of these modes was landed on purpose: not brought up again
ORDERED_LANDING_MODES = frozenset(COPTER_MODES[m] for m in ("LAND", "RTL", "AUTO"))
# a vehicle this far above the ground it was first seen on is flying already
FLYING_ABOVE_GROUND_M = 0.3
# without a named leader, the first heartbeats are waited for this long (wall s) to pick the lowest sysid
LEADER_SETTLE_S = 3.0
# vehicles that report a healthy local position this long (wall s) and no origin at all share one frame
NO_ORIGIN_S = 5.0
# sim s a take-off takes to reach the formation's height (2 m at ArduCopter's 2.5 m/s climb, with its
# acceleration, and margin): a vehicle heading for the column within it holds the take-off too
CLIMB_S = 3.0


def over_column(fleet, flying, ground_ned, clearance: float):
    """The sysid of a vehicle of `flying` (sysids) that is within `clearance` m (horizontally) of the column
    standing at ground_ned (swarm NED, m), or heading there within CLIMB_S at its velocity; None if
    there is none. `fleet`: a gcs.fleet.FleetSnapshot."""
    c = np.asarray(ground_ned[:2], float)
    for s in flying:
        if s not in fleet:
            continue
        i = fleet.row(s)
        if not (fleet.alive[i] and fleet.has_pos[i]):
            continue
        p, v = fleet.pos_ned[i][:2], fleet.vel_ned[i][:2]
        vv = float(v @ v)
        k = 0.0 if vv == 0.0 else min(CLIMB_S, max(0.0, float((c - p) @ v) / vv))
        if np.linalg.norm(p + k * v - c) < clearance:
            return s
    return None


@dataclass(frozen=True)
class BringupConfig:
    """takeoff_alt : m above ground, one value or {sysid: m} (key 0: the rest)
    leader : sysid of the leader (None: the lowest);  expect : vehicles to wait for (0: all addressed)
    start_timeout : wall s to wait for them before starting with those ready
    swarm_origin : the swarm frame's origin (None: the leader's);  shared_frame : every LOCAL_NED is it
    link_timeout : sim s of silence after which a vehicle is lost (gcs.fleet)
    takeoff_clearance : m, horizontal; a vehicle takes off only with no READY vehicle flying that near (0: off)"""

    takeoff_alt: object = 2.0
    leader: int | None = None
    expect: int = 0
    start_timeout: float = 20.0
    swarm_origin: Geodetic | None = None
    shared_frame: bool = False
    link_timeout: float = DEFAULT_LINK_TIMEOUT_S
    takeoff_clearance: float = 1.0

    def __post_init__(self):
        alts = self.takeoff_alt.values() if isinstance(self.takeoff_alt, dict) else [self.takeoff_alt]
        if not all(math.isfinite(a) and 0.3 <= a <= 100 for a in alts):
            raise ValueError("--takeoff-alt must be 0.3..100 m")
        if self.expect < 0 or not (math.isfinite(self.start_timeout) and self.start_timeout >= 0):
            raise ValueError("--expect and --start-timeout must be >= 0")
        if not (math.isfinite(self.link_timeout) and 0.1 <= self.link_timeout <= 60):
            raise ValueError(f"--link-timeout must be 0.1..60 s, got {self.link_timeout:g}")
        if not (math.isfinite(self.takeoff_clearance) and 0 <= self.takeoff_clearance <= 100):
            raise ValueError(f"--takeoff-clearance must be 0..100 m, got {self.takeoff_clearance:g}")

    def takeoff_alt_of(self, sysid: int) -> float:
        ta = self.takeoff_alt
        if isinstance(ta, dict):
            return float(ta.get(sysid, ta.get(0, 2.0)))
        return float(ta)


class _Vehicle:
    """Bring-up state of one vehicle: its phase (since wall time t_phase) and its ground and takeoff heights."""

    def __init__(self, link):
        self.link = link
        self.phase = Phase.NEW
        self.t_phase = time.monotonic()
        self.takeoff_d = None       # swarm NED z it takes off to, m
        self.ground_d = None        # swarm NED z it stood on, m
        self.t_back = -1.0          # wall time it was last heard again after a loss (positions before are stale)
        self.held_by = None         # sysid of the vehicle over its column while its take-off waits (said once)


class Bringup:
    """Every vehicle's bring-up; `add` is the hub's new-vehicle callback."""

    def __init__(self, cfg: BringupConfig, hub, expected: int, rate: float, mission: bool, log):
        self.cfg, self.hub, self.expected, self.rate, self.mission, self.log = cfg, hub, expected, rate, mission, log
        self.vehicles: dict[int, _Vehicle] = {}
        self.first_seen_wall = None
        self.first_healthy_wall = None    # the first local position that passed the pre-arm checks
        if cfg.swarm_origin is not None or cfg.shared_frame:
            hub.set_swarm_origin(cfg.swarm_origin, cfg.shared_frame)

    def add(self, link):
        """A new vehicle: ask for the streams the service needs, at the rates it needs them."""
        if self.first_seen_wall is None:
            self.first_seen_wall = time.monotonic()
        self.vehicles[link.sysid] = _Vehicle(link)
        self.log(f"vehicle {link.sysid}: heartbeat from {link.writer.addr[0]}:{link.writer.addr[1]}")
        self._request_streams(link)

    def _request_streams(self, link):
        c = link.commands
        c.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.rate)
        c.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, max(5.0, self.rate / 2))
        c.set_message_interval(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2.0)
        c.set_message_interval(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 1.0)
        c.set_message_interval(mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1.0)
        # the pre-arm state: ArduCopter streams nothing a GCS does not ask for, and arming waits on it
        c.set_message_interval(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0)
        c.request_message(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        c.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        if self.mission:
            c.set_message_interval(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 5.0)

    def ready(self) -> list:
        return [s for s, b in self.vehicles.items() if b.phase is Phase.READY]

    def phase_of(self, sysid: int) -> Phase | None:
        b = self.vehicles.get(sysid)
        return b.phase if b else None

    def waited(self, wall: float) -> float:
        """Wall s since the first heartbeat."""
        return wall - (self.first_seen_wall or wall)

    def leader_known(self, fleet, wall: float) -> bool:
        """The leader is settled once named and heard, or all expected vehicles (or 3 s of heartbeats) are in."""
        if self.cfg.leader is not None:
            return self.cfg.leader in self.vehicles
        n = self.expected
        return (n and len(self.vehicles) >= n) or self.waited(wall) > LEADER_SETTLE_S

    def ready_to_start(self, fleet, wall: float) -> bool:
        """Leader and one follower ready, and every expected vehicle (or the start timeout passed)."""
        ready, n, waited = self.ready(), self.expected, self.waited(wall)
        return fleet.leader in ready and len(ready) >= 2 and (
            (n and len(ready) >= n) or waited > self.cfg.start_timeout or (not n and waited > LEADER_SETTLE_S))

    def step(self, fleet, wall: float, rejoin: bool = True):
        """Advance every vehicle not yet ready (or no longer alive) by what the fleet shows; with `rejoin`
        (not while the swarm lands), a READY vehicle that reports itself disarmed is brought up again."""
        alive = dict(zip(fleet.sysids, fleet.alive.tolist()))
        if rejoin:
            self._disarmed_in_flight(fleet, alive, wall)
        self._fix_swarm_frame(fleet, wall)
        if (fleet.leader is not None and self.hub.clock_sysid != fleet.leader and alive.get(fleet.leader)
                and self.leader_known(fleet, wall)):
            self.hub.follow_clock(fleet.leader)
        for s, b in list(self.vehicles.items()):
            if b.phase is not Phase.READY or not alive.get(s, False):
                self._advance(b, fleet, wall, alive.get(s, False))

    def _disarmed_in_flight(self, fleet, alive, wall):
        """A READY vehicle heard disarmed has left the air without falling silent: restarted within
        --link-timeout (a supervisor's restart takes about a second), landed or crashed. It starts its
        bring-up again, as one back from a loss does (streams asked for again: a restarted vehicle has its
        defaults), instead of being sent setpoints it ignores on the ground while it holds a slot. One that
        landed in LAND, RTL or AUTO was landed on purpose (an operator, a mission's end): a follower leaves
        the formation and stays down (LANDED) until it is lost and back, as a restarted vehicle is; the
        leader stays as it was (its landing ends the run: a mission's end, --on-leader-loss land)."""
        for s, b in self.vehicles.items():
            if b.phase is not Phase.READY or not alive.get(s):
                continue
            i = fleet.row(s)
            if fleet.armed[i]:
                continue
            mode = int(fleet.mode[i])
            if mode in ORDERED_LANDING_MODES:
                if s == fleet.leader:            # a mission's end, or the swarm's lead landed: the run's to end
                    continue
                self.log(f"vehicle {s}: landed in {COPTER_MODE_NAMES[mode]} (sim {fleet.t:.2f} s): "
                         "out of the formation")
                b.phase = Phase.LANDED
                continue
            self.log(f"vehicle {s}: disarmed in flight (sim {fleet.t:.2f} s: restarted or crashed); brought up again")
            b.phase, b.t_back = Phase.NEW, wall
            self._request_streams(b.link)

    def _fix_swarm_frame(self, fleet, wall):
        hub = self.hub
        if hub.swarm_origin is not None or hub.shared_frame or not self.leader_known(fleet, wall):
            return
        lead = hub.vehicles.get(fleet.leader)
        if lead is not None and lead.origin is not None:
            hub.set_swarm_origin(lead.origin)
            o = lead.origin
            self.log(f"swarm frame: origin of vehicle {fleet.leader} ({o.lat:.7f}, {o.lon:.7f}, {o.alt:.2f} m) "
                     f"from {lead.origin_source}")
            return
        if self.first_healthy_wall is None:
            if any(b.link.pos_local is not None and b.link.telemetry.prearm_ok() for b in self.vehicles.values()):
                self.first_healthy_wall = wall
            return
        # an ArduCopter sends its origin only once its EKF has one (GPS lock, 20-40 s of sim time), and it
        # passes its pre-arm checks only after that: so the wait starts at the first healthy position
        if wall - self.first_healthy_wall > NO_ORIGIN_S and all(b.link.origin is None for b in self.vehicles.values()):
            hub.set_swarm_origin(None, shared=True)
            self.log("swarm frame: no vehicle reports an origin; assuming one shared LOCAL_NED")

    def _held(self, b: _Vehicle, fleet, pos) -> bool:
        """Must this vehicle (on the ground at pos, swarm NED m) wait (over_column, of the READY ones)? Says
        so once per blocking vehicle, and when it is clear."""
        clear = self.cfg.takeoff_clearance
        ready = [s for s, o in self.vehicles.items() if o is not b and o.phase is Phase.READY]
        near = over_column(fleet, ready, pos, clear) if clear > 0 else None
        if near is not None and near != b.held_by:
            self.log(f"vehicle {b.link.sysid}: take-off held: vehicle {near} flies within {clear:g} m of its column")
        elif near is None and b.held_by is not None:
            self.log(f"vehicle {b.link.sysid}: column clear, taking off")
        b.held_by = near
        return near is not None

    def _advance(self, b: _Vehicle, fleet, wall: float, alive: bool):
        v = b.link
        if b.phase is Phase.LOST:
            if alive:
                self.log(f"vehicle {v.sysid}: back (sim {fleet.t:.2f} s)")
                b.phase, b.t_back = Phase.NEW, wall
                self._request_streams(v)
            return
        if b.phase is not Phase.NEW and not alive:
            self.log(f"vehicle {v.sysid}: lost (sim {fleet.t:.2f} s, silent for over {self.cfg.link_timeout:g} s)")
            b.phase = Phase.LOST
            return
        if b.phase is Phase.LANDED:
            return
        i = fleet.row(v.sysid) if v.sysid in fleet else None
        pos = fleet.pos_ned[i] if i is not None and fleet.has_pos[i] else None
        armed = bool(fleet.armed[i]) if i is not None else False
        if b.phase is Phase.NEW:
            if pos is not None and v.telemetry.prearm_ok() and v.pos_wall > b.t_back:
                b.phase, b.t_phase = Phase.WAIT_POS, wall
        if b.phase is Phase.WAIT_POS:
            ground = b.ground_d if b.ground_d is not None else 0.0
            if armed and pos[2] < ground - FLYING_ABOVE_GROUND_M:
                # already flying (a restarted service, a vehicle back after a link loss): GUIDED, no takeoff
                if fleet.mode[i] == GUIDED_MODE:
                    b.phase, b.t_phase = Phase.READY, wall
                    self.log(f"vehicle {v.sysid}: already flying in GUIDED")
                elif wall - b.t_phase > 1.0 or v.acks.get(mavlink.MAV_CMD_DO_SET_MODE) is None:
                    v.commands.set_mode(GUIDED_MODE)
                    b.t_phase = wall
                return
            b.ground_d = float(pos[2]) if not armed else b.ground_d
            if self._held(b, fleet, pos):
                return
            v.commands.set_mode(GUIDED_MODE)
            b.phase, b.t_phase = Phase.GUIDED, wall
        elif b.phase is Phase.GUIDED:
            res = v.acks.get(mavlink.MAV_CMD_DO_SET_MODE)
            if fleet.mode[i] == GUIDED_MODE or res == 0:
                if not armed:
                    v.commands.arm(True)
                b.phase, b.t_phase = Phase.ARMING, wall
            elif res not in (None, 0) or wall - b.t_phase > 3.0:
                v.commands.set_mode(GUIDED_MODE)
                b.t_phase = wall
        elif b.phase is Phase.ARMING:
            res = v.acks.get(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
            if armed or res == 0:
                alt = self.cfg.takeoff_alt_of(v.sysid)
                if b.ground_d is None:
                    b.ground_d = float(pos[2])
                b.takeoff_d = b.ground_d - alt
                v.commands.takeoff(alt)
                b.phase, b.t_phase = Phase.TAKEOFF, wall
                self.log(f"vehicle {v.sysid}: GUIDED, armed, takeoff to {alt:g} m")
            elif res not in (None, 0) or wall - b.t_phase > 3.0:
                v.commands.arm(True)
                b.t_phase = wall
        elif b.phase is Phase.TAKEOFF:
            res = v.acks.get(mavlink.MAV_CMD_NAV_TAKEOFF)
            if res not in (None, 0) and wall - b.t_phase > 1.0:
                self.log(f"vehicle {v.sysid}: takeoff refused ({res}); retrying")
                b.phase = Phase.WAIT_POS
                return
            if pos is not None and abs(pos[2] - b.takeoff_d) < 0.05 and np.linalg.norm(fleet.vel_ned[i]) < 0.1:
                b.phase, b.t_phase = Phase.READY, wall
                self.log(f"vehicle {v.sysid}: ready at {np.round(pos, 3).tolist()} (sim {fleet.t:.2f} s)")

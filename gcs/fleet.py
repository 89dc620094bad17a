"""The fleet view: what the links know, frozen once per pass of the service loop.

Every other stage reads vehicles only through a `FleetSnapshot`, so one pass works on one
consistent picture, and the laws never touch a socket or the wall clock. Liveness is
decided here, once, when the snapshot is taken: a vehicle is lost once it has been silent
(no heartbeat, no position) for --link-timeout seconds of SIM time, read on the swarm clock
when it was last heard and now (run on at its rate if every vehicle is silent), so a swarm at
--speedup 10 is judged as at real time (QGroundControl's 3.5 s of wall time would be 35 s of
flight there), and a clock that runs in bursts on a busy machine is no trouble; and only once
silent for LINK_TIMEOUT_MIN_WALL_S of wall time too, so a vehicle's process paused for a few
scheduler slices is not taken for dead. In lockstep (gcs.lockstep) the floor goes: there sim time
waits for a descheduled agent, so --link-timeout alone decides, at any speedup.
Silence is measured after the hub has drained its sockets: a service that itself stalled
reads the datagrams that queued meanwhile before it judges anyone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# sim s of silence after which a vehicle is lost (--link-timeout): twice the 1 Hz heartbeat's period,
# and 40 periods of the 20 Hz positions the service asks for
DEFAULT_LINK_TIMEOUT_S = 2.0
# ... and at least this much wall time: a loaded machine (the full test suite on 2 cores) leaves an agent
# process unscheduled for a few tenths of a second, which at --speedup 5 is seconds of sim time. Above
# --speedup 4 this bound, not --link-timeout, sets how soon a vehicle is found lost.
LINK_TIMEOUT_MIN_WALL_S = 0.5


class FleetIndex:
    """Row numbers of an ascending set of sysids, shared by every snapshot while the set is unchanged
    (row arrays of the sysid tuples asked for are kept, so a pass does not rebuild them)."""

    def __init__(self, sysids):
        self.sysids = tuple(sysids)
        self.row = {s: i for i, s in enumerate(self.sysids)}
        self._rows: dict = {}

    def rows(self, sysids) -> np.ndarray:
        key = tuple(sysids)
        r = self._rows.get(key)
        if r is None:
            r = np.fromiter((self.row[s] for s in key), dtype=np.intp, count=len(key))
            r.setflags(write=False)
            if len(self._rows) < 64:
                self._rows[key] = r
        return r


@dataclass(frozen=True, eq=False)
class FleetSnapshot:
    """Every known vehicle at one instant, rows in ascending sysid order (whatever order they were heard in,
    so sums over the fleet add in the same order in every run).

    Attributes
    ----------
    t : float
        Swarm sim time of the snapshot, s.
    leader : int or None
        The leader's sysid (the one named, else the lowest known); None while none is known.
    index : FleetIndex (a tuple of sysids is turned into one)
        The vehicles, `sysids` (n,), and their rows.
    has_pos : (n,) bool
        The vehicle reported a position and its frame is known.
    pos_ned, vel_ned : (n, 3) float
        Last position (m) and velocity (m/s), swarm NED frame; nan / 0 where not has_pos.
    yaw : (n,) float
        Heading, swarm frame, rad.
    mode : (n,) int
        HEARTBEAT custom_mode (ArduCopter numbering; -1 before the first heartbeat).
    armed, alive : (n,) bool
        Armed, and heard from within the link timeout (see the module docstring).
    fresh : (n,) bool
        A position arrived since the last setpoint went to this vehicle.
    t_pos : (n,) float
        Swarm sim time at which each last position was sampled, s (positions of different
        vehicles are sampled at different instants).
    """

    t: float
    leader: int | None
    index: FleetIndex
    has_pos: np.ndarray
    pos_ned: np.ndarray
    vel_ned: np.ndarray
    yaw: np.ndarray
    mode: np.ndarray
    armed: np.ndarray
    alive: np.ndarray
    fresh: np.ndarray
    t_pos: np.ndarray

    def __post_init__(self):
        # the snapshot owns its arrays: they are made read-only (not copied)
        for name in ("has_pos", "pos_ned", "vel_ned", "yaw", "mode", "armed", "alive", "fresh", "t_pos"):
            a = np.asarray(getattr(self, name))
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if not isinstance(self.index, FleetIndex):
            object.__setattr__(self, "index", FleetIndex(self.index))

    @property
    def sysids(self) -> tuple:
        return self.index.sysids

    def __contains__(self, sysid) -> bool:
        return sysid in self.index.row

    def row(self, sysid: int) -> int:
        """Row index of a vehicle (KeyError if unknown)."""
        return self.index.row[sysid]

    def rows(self, sysids) -> np.ndarray:
        """Row indices of several vehicles, int (m,) (KeyError if one is unknown)."""
        return self.index.rows(sysids)

    def with_pos(self, sysids) -> tuple:
        """Those of `sysids` that are known and have a position, in the same order."""
        sysids = tuple(sysids)
        row = self.index.row
        if all(s in row for s in sysids) and self.has_pos[self.index.rows(sysids)].all():
            return sysids
        return tuple(s for s in sysids if s in row and self.has_pos[row[s]])

    def pos_of(self, sysid: int) -> np.ndarray | None:
        """Position of one vehicle, swarm NED m (3,), or None if unknown or without a position."""
        i = self.index.row.get(sysid)
        return None if i is None or not self.has_pos[i] else self.pos_ned[i]

    @property
    def leader_pos_ned(self) -> np.ndarray | None:
        """The leader's position, swarm NED m (3,), or None."""
        return None if self.leader is None else self.pos_of(self.leader)


class FleetTable:
    """What the links know, one row per vehicle in the order they were first heard.

    Each VehicleLink writes its row as its messages arrive (gcs.vehicle_link), so a snapshot
    is a copy of a few arrays, whatever the number of vehicles. Columns as FleetSnapshot's,
    plus the wall times (monotonic s) of each vehicle's last heartbeat and position, its last position's
    time_boot (s, `pos_boot`) and the sim time (s, the swarm clock's reading) it was last heard at (`heard_t`).
    """

    def __init__(self, capacity: int = 16):
        self.n = 0
        self.sysids: list = []
        self._grow(capacity)

    def _grow(self, capacity):
        def column(shape, fill, dtype=float):
            a = np.full((capacity,) + shape, fill, dtype=dtype)
            old = getattr(self, name, None)
            if old is not None:
                a[:self.n] = old[:self.n]
            return a
        for name, shape, fill, dtype in (("has_pos", (), False, bool), ("pos_ned", (3,), np.nan, float),
                                         ("vel_ned", (3,), 0.0, float), ("yaw", (), 0.0, float),
                                         ("mode", (), -1, int), ("armed", (), False, bool),
                                         ("last_heartbeat", (), 0.0, float), ("fresh", (), False, bool),
                                         ("pos_wall", (), 0.0, float), ("pos_boot", (), 0.0, float),
                                         ("heard_t", (), 0.0, float)):
            setattr(self, name, column(shape, fill, dtype))
        self.capacity = capacity

    def add(self, sysid: int) -> int:
        """A new vehicle's row."""
        if self.n == self.capacity:
            self._grow(2 * self.capacity)
        self.sysids.append(sysid)
        self.n += 1
        return self.n - 1


class FleetView:
    """Takes snapshots of a hub's table; `leader` is the sysid named on the command line, if any
    (or promoted after a leader's loss, gcs.membership); `link_timeout` is in sim s."""

    def __init__(self, hub, leader: int | None = None, link_timeout: float = DEFAULT_LINK_TIMEOUT_S):
        self.hub = hub
        self.leader = leader
        self.link_timeout = link_timeout
        self._index = FleetIndex(())
        self._order = None          # table rows in sysid order (None: they already are)


    def snapshot(self, wall: float) -> FleetSnapshot:
        """The fleet at wall time `wall` (monotonic s): sim time, states and liveness."""
        tb, clock = self.hub.table, self.hub.clock
        t = clock.now(wall)
        n = tb.n
        if n != len(self._index.sysids):          # vehicles are added, never removed
            order = np.argsort(tb.sysids[:n], kind="stable")
            self._order = None if np.array_equal(order, np.arange(n)) else order
            self._index = FleetIndex(sorted(tb.sysids[:n]))
        order = self._order

        def col(a):
            return a[:n].copy() if order is None else a[order]
        sysids = self._index.sysids
        leader = self.leader if self.leader is not None else (min(sysids) if n else None)
        pos_wall = col(tb.pos_wall)
        t_pos = clock.sample_time(t, wall, pos_wall, col(tb.pos_boot))
        silent_wall = wall - np.maximum(col(tb.last_heartbeat), pos_wall)
        # on a stepped clock (gcs.lockstep) sim time itself waits for a descheduled agent: no wall floor
        floor = 0.0 if clock.stepped else LINK_TIMEOUT_MIN_WALL_S
        lost = (clock.running(wall) - col(tb.heard_t) >= self.link_timeout) & (silent_wall >= floor)
        return FleetSnapshot(t, leader, self._index, col(tb.has_pos), col(tb.pos_ned), col(tb.vel_ned), col(tb.yaw),
                             col(tb.mode), col(tb.armed), ~lost, col(tb.fresh), t_pos)

"""The fleet view: what the links know, frozen once per pass of the service loop.

Every other stage reads vehicles only through a `FleetSnapshot`, so one pass works on one
consistent picture, and the laws never touch a socket or the wall clock. Liveness is a
wall-clock matter of the link (a heartbeat within LINK_TIMEOUT_S wall seconds, as
QGroundControl judges it), so it is decided here, once, when the snapshot is taken.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# QGroundControl declares a link lost after 3.5 s without a heartbeat; so does the service
LINK_TIMEOUT_S = 3.5


@dataclass(frozen=True, eq=False)
class FleetSnapshot:
    """Every known vehicle at one instant, rows in ascending sysid order.

    Attributes
    ----------
    t : float
        Swarm sim time of the snapshot, s.
    leader : int or None
        The leader's sysid (the one named, else the lowest known); None while none is known.
    sysids : tuple of int, (n,)
    has_pos : (n,) bool
        The vehicle reported a position and its frame is known.
    pos_ned, vel_ned : (n, 3) float
        Last position (m) and velocity (m/s), swarm NED frame; nan / 0 where not has_pos.
    yaw : (n,) float
        Heading, swarm frame, rad.
    mode : (n,) int
        HEARTBEAT custom_mode (ArduCopter numbering; -1 before the first heartbeat).
    armed, alive : (n,) bool
        Armed, and heard from within LINK_TIMEOUT_S wall seconds.
    fresh : (n,) bool
        A position arrived since the last setpoint went to this vehicle.
    t_pos : (n,) float
        Swarm sim time at which each last position arrived, s (positions of different
        vehicles are sampled at different instants).
    """

    t: float
    leader: int | None
    sysids: tuple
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
        for name in ("has_pos", "pos_ned", "vel_ned", "yaw", "mode", "armed", "alive", "fresh", "t_pos"):
            a = np.array(getattr(self, name))      # a copy: nobody else can write to it either
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "sysids", tuple(self.sysids))
        object.__setattr__(self, "_row", {s: i for i, s in enumerate(self.sysids)})

    def __contains__(self, sysid) -> bool:
        return sysid in self._row

    def row(self, sysid: int) -> int:
        """Row index of a vehicle (KeyError if unknown)."""
        return self._row[sysid]

    def rows(self, sysids) -> np.ndarray:
        """Row indices of several vehicles, int (m,)."""
        return np.fromiter((self._row[s] for s in sysids), dtype=np.intp, count=len(sysids))

    def pos_of(self, sysid: int) -> np.ndarray | None:
        """Position of one vehicle, swarm NED m (3,), or None if unknown or without a position."""
        i = self._row.get(sysid)
        return None if i is None or not self.has_pos[i] else self.pos_ned[i]

    @property
    def leader_pos_ned(self) -> np.ndarray | None:
        """The leader's position, swarm NED m (3,), or None."""
        return None if self.leader is None else self.pos_of(self.leader)


class FleetView:
    """Takes snapshots of a hub's links; `leader` is the sysid named on the command line, if any."""

    def __init__(self, hub, leader: int | None = None):
        self.hub = hub
        self.leader = leader

    def snapshot(self, wall: float) -> FleetSnapshot:
        """The fleet at wall time `wall` (monotonic s): sim time, states and liveness."""
        links = self.hub.vehicles
        clock = self.hub.clock
        t = clock.now(wall)
        sysids = tuple(sorted(links))
        n = len(sysids)
        pos = np.full((n, 3), np.nan)
        vel = np.zeros((n, 3))
        has_pos = np.zeros(n, bool)
        yaw, t_pos = np.zeros(n), np.zeros(n)
        mode, armed, alive, fresh = np.zeros(n, int), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
        for i, s in enumerate(sysids):
            v = links[s]
            if v.pos_ned is not None:
                has_pos[i] = True
                pos[i] = v.pos_ned
                vel[i] = v.vel_ned
            yaw[i] = v.yaw
            mode[i] = v.custom_mode
            armed[i] = v.armed
            alive[i] = v.alive(wall, LINK_TIMEOUT_S)
            fresh[i] = v.fresh
            # the swarm clock's reading when the sample arrived: its age in sim seconds back from t
            t_pos[i] = t - (wall - v.pos_wall) * clock.rate
        leader = self.leader if self.leader is not None else (sysids[0] if sysids else None)
        return FleetSnapshot(t, leader, sysids, has_pos, pos, vel, yaw, mode, armed, alive, fresh, t_pos)

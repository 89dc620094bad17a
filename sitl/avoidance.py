"""On-board neighbour avoidance: what the autopilot adds to whatever target it flies.

Three terms, per neighbour j heard within the sensing range (positions in the swarm frame, NED, m):

1. Repulsion, thesis eqs 6.5-6.8 in gradient form (erratum 5: no factor 2): while r_ij < d, a
   velocity k_rep (d - r_ij) u_ij, u_ij the unit vector from j to i (d = AVD_DIST, k_rep = AVD_K_REP
   in 1/s). It pushes apart, never pulls, and vanishes continuously at r = d. As a velocity, not a
   shift of the target: a shift that shrinks as the vehicle backs off moves the target k_rep times
   faster than the vehicle, which the speed-limited pursuit overshoots (a limit cycle).
2. Braking, as ArduPilot's AC_Avoid limits velocity toward a fence: the closing speed toward j
   (own wanted velocity minus j's published one, along u_ij) is held to sqrt(2 a (r_ij - d)), the
   speed from which this vehicle alone stops, at deceleration a, before d. Repulsion alone reacts
   only inside d, too late for vehicles that close at metres per second. A neighbour is seen only
   within the sensing range D, so a closing speed v is stopped in time only if D >= d + v^2 / (2a).
3. Sidestep: the approach speed withheld by the braking term is turned, times `sidestep`, into
   a velocity to the right of the approach direction, while the goal lies beyond the neighbour
   (farther than it, and not within d of it). Two vehicles sent head-on at each other both step to their own right, i.e.
   apart, and pass: a consistent rule (as "keep right" for ORCA-style avoiders), so they neither
   stall face to face nor dither left and right. A goal the neighbour sits on is held at d, not
   circled.

The braking applies to the velocity the vehicle wants for its own goal; the repulsion is added
after it (braking the sum would let the pursuit cancel the repulsion short of d).

The neighbours come as arrays (`Neighbours`: sysids, positions, velocities, ranges, nearest first),
and the terms are plain loops compiled by numba (`sitl.jit`): a wake-up's avoidance costs about a
microsecond with one neighbour in range or two hundred, so a dense swarm costs what a sparse one
does. No I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .jit import jit

_EPS = 1e-9
MAX_NEIGHBOURS = 250


@dataclass(frozen=True)
class AvoidSettings:
    """dist: d (m); k_rep: 1/s, m/s of escape per m of intrusion; brake_accel: a (m/s^2);
    sidestep: share of the withheld approach speed flown sideways (0: none)."""

    dist: float = 1.0
    k_rep: float = 2.0
    brake_accel: float = 1.0
    sidestep: float = 1.0


class Neighbours:
    """The neighbours to keep clear of, nearest first: the first `n` rows of `sysid` (int), `pos_ned`
    (m, swarm frame, shape (capacity, 3)), `vel_ned` (m/s, same shape), `r` (range, m) and `age` (wall s
    since the datum was written; 0 where unknown). Filled in place by whoever reads the neighbours (the
    board query, a neighbour table), so a wake-up allocates nothing."""

    __slots__ = ("n", "sysid", "pos_ned", "vel_ned", "r", "age")

    def __init__(self, capacity: int = MAX_NEIGHBOURS):
        self.n = 0
        self.sysid = np.zeros(capacity, dtype=np.int64)
        self.pos_ned = np.zeros((capacity, 3))
        self.vel_ned = np.zeros((capacity, 3))
        self.r = np.zeros(capacity)
        self.age = np.zeros(capacity)

    @classmethod
    def of(cls, items) -> "Neighbours":
        """From a Neighbours (returned as it is) or a list of (sysid, pos_ned, vel_ned, range m)."""
        if isinstance(items, Neighbours):
            return items
        items = list(items)
        out = cls(max(1, len(items)))
        out.fill(items)
        return out

    def fill(self, items) -> None:
        """Take a list of (sysid, pos_ned, vel_ned, range m), nearest first."""
        self.n = len(items)
        for i, (sysid, pos, vel, r) in enumerate(items):
            self.sysid[i], self.pos_ned[i], self.vel_ned[i], self.r[i] = sysid, pos, vel, r

    def __len__(self) -> int:
        return self.n

    def as_list(self) -> list[tuple[int, tuple, tuple, float]]:
        n = self.n
        return [(int(self.sysid[i]), tuple(self.pos_ned[i].tolist()), tuple(self.vel_ned[i].tolist()),
                 float(self.r[i])) for i in range(n)]


@jit
def _unit_away(ox, oy, oz, px, py, pz, own_sysid, other_sysid):
    dx, dy, dz = ox - px, oy - py, oz - pz
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    if r < _EPS:
        # coincident: no direction, so split them along north by sysid (the same rule on both)
        return (1.0 if own_sysid < other_sysid else -1.0), 0.0, 0.0, 0.0
    return dx / r, dy / r, dz / r, r


@jit
def _repulsion(ox, oy, oz, own_sysid, ids, pos, n, dist, k_rep):
    rx = ry = rz = 0.0
    for i in range(n):
        ux, uy, uz, r = _unit_away(ox, oy, oz, pos[i, 0], pos[i, 1], pos[i, 2], own_sysid, ids[i])
        if r < dist:
            k = k_rep * (dist - r)
            rx += k * ux
            ry += k * uy
            rz += k * uz
    return rx, ry, rz


@jit
def _limit(ox, oy, oz, own_sysid, vx, vy, vz, ids, pos, vel, n, dist, brake_accel, sidestep, has_goal, gx, gy, gz):
    withheld = 0.0
    goal_dist = math.sqrt((gx - ox) ** 2 + (gy - oy) ** 2 + (gz - oz) ** 2) if has_goal else math.inf
    for i in range(n):
        px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
        ux, uy, uz, r = _unit_away(ox, oy, oz, px, py, pz, own_sysid, ids[i])
        closing = -((vx - vel[i, 0]) * ux + (vy - vel[i, 1]) * uy + (vz - vel[i, 2]) * uz)
        allowed = math.sqrt(2.0 * brake_accel * max(r - dist, 0.0))
        excess = closing - allowed
        if excess <= 0.0:
            continue
        withheld += excess
        vx += excess * ux
        vy += excess * uy
        vz += excess * uz
        # the approach direction is -u; its right in the north-east plane is (u_e, -u_n)
        h = math.hypot(ux, uy)
        if h > _EPS and sidestep > 0.0 and goal_dist > r and (
                not has_goal or math.sqrt((gx - px) ** 2 + (gy - py) ** 2 + (gz - pz) ** 2) > dist):
            k = sidestep * excess / h
            vx += k * uy
            vy -= k * ux
    return vx, vy, vz, withheld


def repulsion(own_pos_ned, own_sysid: int, neighbours, s: AvoidSettings):
    """Sum of eqs 6.5-6.8 on this vehicle: a velocity (NED, m/s).

    neighbours: a `Neighbours`, or a list of (sysid, pos_ned, vel_ned, range)."""
    nb = Neighbours.of(neighbours)
    return _repulsion(float(own_pos_ned[0]), float(own_pos_ned[1]), float(own_pos_ned[2]), own_sysid, nb.sysid,
                      nb.pos_ned, nb.n, float(s.dist), float(s.k_rep))


def limit_velocity(own_pos_ned, own_sysid: int, vel_ned, neighbours, s: AvoidSettings, goal_ned=None):
    """The wanted velocity (NED, m/s) with the braking limit and the sidestep applied.

    goal_ned: where the vehicle is going (None: far away); no sidestep around a neighbour that is
    at least as far as the goal, or within d of it (the goal is then out of reach: hold, not circle).

    The limit is on the closing speed relative to each neighbour (its published velocity), so
    vehicles that fly in formation, side by side at the same velocity, do not brake each other.
    Neighbours are taken in order, nearest first, each on the velocity the ones before it left.
    Returns (vel_ned, withheld): withheld is the total approach speed taken out (m/s), 0 when no
    neighbour constrains this vehicle."""
    nb = Neighbours.of(neighbours)
    g = (0.0, 0.0, 0.0) if goal_ned is None else goal_ned
    vx, vy, vz, withheld = _limit(float(own_pos_ned[0]), float(own_pos_ned[1]), float(own_pos_ned[2]), own_sysid,
                                  float(vel_ned[0]), float(vel_ned[1]), float(vel_ned[2]), nb.sysid, nb.pos_ned,
                                  nb.vel_ned, nb.n, float(s.dist), float(s.brake_accel), float(s.sidestep),
                                  goal_ned is not None, float(g[0]), float(g[1]), float(g[2]))
    return (vx, vy, vz), withheld


def compile_now() -> None:
    """Compile the terms (numba; from its disk cache after the first time) before a vehicle flies: the
    first compile takes about a second, which a vehicle meeting its first neighbour must not spend."""
    near = Neighbours(1)
    near.fill([(2, (0.5, 0.0, -1.0), (0.0, 0.0, 0.0), 0.5)])
    s = AvoidSettings()
    limit_velocity((0.0, 0.0, -1.0), 1, (1.0, 0.0, 0.0), near, s, (2.0, 0.0, -1.0))
    limit_velocity((0.0, 0.0, -1.0), 1, (1.0, 0.0, 0.0), near, s)
    repulsion((0.0, 0.0, -1.0), 1, near, s)

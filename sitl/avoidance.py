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

Pure functions of plain tuples: no numpy, no I/O, cheap enough for every wake-up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

_EPS = 1e-9


@dataclass(frozen=True)
class AvoidSettings:
    """dist: d (m); k_rep: 1/s, m/s of escape per m of intrusion; brake_accel: a (m/s^2);
    sidestep: share of the withheld approach speed flown sideways (0: none)."""

    dist: float = 1.0
    k_rep: float = 2.0
    brake_accel: float = 1.0
    sidestep: float = 1.0


def _unit_away(own, other, own_sysid: int, other_sysid: int):
    dx, dy, dz = own[0] - other[0], own[1] - other[1], own[2] - other[2]
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    if r < _EPS:
        # coincident: no direction, so split them along north by sysid (the same rule on both)
        return (1.0 if own_sysid < other_sysid else -1.0, 0.0, 0.0), 0.0
    return (dx / r, dy / r, dz / r), r


def repulsion(own_pos_ned, own_sysid, neighbours, s: AvoidSettings):
    """Sum of eqs 6.5-6.8 on this vehicle: a velocity (NED, m/s).

    neighbours: iterable of (sysid, pos_ned, vel_ned, range)."""
    ox = oy = oz = 0.0
    for sysid, pos, _vel, _r in neighbours:
        u, r = _unit_away(own_pos_ned, pos, own_sysid, sysid)
        if r < s.dist:
            k = s.k_rep * (s.dist - r)
            ox += k * u[0]
            oy += k * u[1]
            oz += k * u[2]
    return ox, oy, oz


def limit_velocity(own_pos_ned, own_sysid, vel_ned, neighbours, s: AvoidSettings, goal_ned=None):
    """The wanted velocity (NED, m/s) with the braking limit and the sidestep applied.

    goal_ned: where the vehicle is going (None: far away); no sidestep around a neighbour that is
    at least as far as the goal, or within d of it (the goal is then out of reach: hold, not circle).

    The limit is on the closing speed relative to each neighbour (its published velocity), so
    vehicles that fly in formation, side by side at the same velocity, do not brake each other.
    Returns (vel_ned, withheld): withheld is the total approach speed taken out (m/s), 0 when no
    neighbour constrains this vehicle."""
    vx, vy, vz = vel_ned
    withheld = 0.0
    goal_dist = math.inf if goal_ned is None else math.dist(goal_ned, own_pos_ned)
    for sysid, pos, vel, _r in neighbours:
        u, r = _unit_away(own_pos_ned, pos, own_sysid, sysid)
        closing = -((vx - vel[0]) * u[0] + (vy - vel[1]) * u[1] + (vz - vel[2]) * u[2])
        allowed = math.sqrt(2.0 * s.brake_accel * max(r - s.dist, 0.0))
        excess = closing - allowed
        if excess <= 0.0:
            continue
        withheld += excess
        vx += excess * u[0]
        vy += excess * u[1]
        vz += excess * u[2]
        # the approach direction is -u; its right in the north-east plane is (u_e, -u_n)
        h = math.hypot(u[0], u[1])
        if h > _EPS and s.sidestep > 0.0 and goal_dist > r and (goal_ned is None or math.dist(goal_ned, pos) > s.dist):
            k = s.sidestep * excess / h
            vx += k * u[1]
            vy -= k * u[0]
    return (vx, vy, vz), withheld

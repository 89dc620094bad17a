"""Collision avoidance as a correction of any method's targets: the thesis's repulsion, then a guard.

1. Repulsion (thesis eqs 6.5-6.8, formation.avoid): every pair closer than d_safe (followers,
   and each follower against every other vehicle, which repels but is not steered) pushes the
   targets apart by k_avoid metres per metre of intrusion, on the measured positions.
2. Guard, per pair of a follower i and a vehicle j near it (r their measured distance, u the unit
   vector from j to i; swarm NED, m). The repulsion alone is a spring: two followers whose slots
   coincide settle where it balances the pull of their targets (2/3 d_safe at k_avoid 1), and two
   whose glides meet head-on close faster than it reacts and pass through each other. So the pair
   may close at most at v_allow, the speed from which it still stops by d_safe when it starts
   braking `lag` s later at `brake_accel` a each (a n, n = 2 when both brake, 1 against a vehicle
   the service does not steer, which takes no share):  v lag + v^2 / (2 a n) = r - d_safe;
   inside d_safe, v_allow is negative, an escape of (d_safe - r) / lag.
   - the feed-forward closing velocity (of the targets; a vehicle not steered: as measured) is cut
     to v_allow, the followers sharing the cut, and the acceleration feed-forward toward each other
     is dropped;
   - the targets may lead their vehicles toward each other by at most v_allow LEAD_S (the motion is
     carried by the velocity; a target far ahead would add the autopilot's own pursuit to it);
   - the approach so withheld from a follower's target is turned, times `sidestep` (at most
     MAX_SIDESTEP d_safe), into a step to the right of its approach direction (north-east plane),
     while its slot lies beyond j (farther than j, and j not on it): two followers sent head-on both
     step to their own right and pass (the on-board avoidance's rule, sitl.avoidance) instead of
     stalling face to face.
   `lag` covers the telemetry and setpoint transit and the autopilot's turn from speeding up to
   braking: at ArduCopter's defaults (WPNAV_ACCEL 2 m/s^2, PSC_JERK_XY 5 m/s^3) its acceleration
   takes 0.8 s to go from +2 to -2 m/s^2. At rest, and in a formation that moves as one, nothing
   closes, so nothing is changed: the tables stay exact.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from quadswarm import formation as fm

from .law import LawInput, Targets

_EPS = 1e-9
# s: a guarded target leads its vehicle toward the other by the allowed closing speed times this (the
# motion itself is carried by the velocity feed-forward; a target far ahead would add its own pursuit)
LEAD_S = 0.1
# the sidestep is at most this share of d_safe (the autopilot pursues it at its own speed)
MAX_SIDESTEP = 0.5
# a vehicle this share of d_safe from a follower's slot sits on it: the follower holds, it does not circle
ON_GOAL = 0.5


@dataclass(frozen=True)
class AvoidConfig:
    """d_safe : m, the distance below which vehicles repel, and the guard keeps them apart;
    k_avoid : m of correction per m of intrusion (the thesis's repulsion);
    brake_accel : m/s^2 the guard counts on a vehicle to brake at;  lag : s from a measured position
    to the vehicle braking on the setpoint made from it (telemetry, setpoint, the autopilot's turn);
    sidestep : m of step to the right per m of approach withheld (0: none)."""

    d_safe: float = 1.0
    k_avoid: float = 1.0
    brake_accel: float = 1.0
    lag: float = 0.8
    sidestep: float = 1.0

    def __post_init__(self):
        if not (math.isfinite(self.d_safe) and self.d_safe > 0):
            raise ValueError(f"--d-safe must be > 0, got {self.d_safe:g}")
        if not (math.isfinite(self.k_avoid) and self.k_avoid >= 0):
            raise ValueError("--k-avoid must be finite and >= 0")
        if not (math.isfinite(self.brake_accel) and self.brake_accel > 0):
            raise ValueError(f"avoidance brake_accel must be > 0, got {self.brake_accel:g}")
        for name in ("lag", "sidestep"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"avoidance {name} must be finite and >= 0, got {v:g}")


class AvoidLaw:
    """Correction: the thesis's repulsion, then the guard of the module docstring."""

    def __init__(self, cfg: AvoidConfig):
        self.cfg = cfg

    def __call__(self, inp: LawInput, targets: Targets) -> Targets:
        c = self.cfg
        other_pos, other_vel = _others(inp)
        pos = fm.avoid(targets.pos_ned, inp.pos_ned, c.d_safe, c.k_avoid, other_pos if len(other_pos) else None)
        n = len(inp.followers)
        if n + len(other_pos) < 2:
            return targets.replace(pos_ned=pos)
        # rows 0..n-1 the followers, then the others (not steered: their motion is what they do now)
        meas = np.vstack([inp.pos_ned, other_pos])
        meas_vel = np.vstack([inp.vel_ned, other_vel])
        tgt = np.vstack([pos, other_pos + other_vel * LEAD_S])
        vel = np.vstack([targets.vel_ned, other_vel])
        acc = np.vstack([targets.acc_ned, np.zeros_like(other_vel)])
        # the farthest apart two vehicles can be and still be asked to close faster than the guard allows
        ask = np.linalg.norm(vel, axis=1) + np.linalg.norm(tgt - meas, axis=1) / LEAD_S
        fast = 2.0 * float(max(ask.max(), np.linalg.norm(meas_vel, axis=1).max()))
        reach = c.d_safe + fast * c.lag + fast ** 2 / (2.0 * c.brake_accel)
        slots = inp.slots_ned
        for a, b in cKDTree(meas).query_pairs(reach, output_type="ndarray"):
            if a < n or b < n:
                self._guard(a, b, n, meas, slots, tgt, vel, acc)
        return targets.replace(pos_ned=tgt[:n], vel_ned=vel[:n], acc_ned=acc[:n])

    def _guard(self, a, b, n, meas, slots, tgt, vel, acc):
        """The guard on one pair (rows a < b of the stacked arrays; rows >= n are not steered), in place."""
        c = self.cfg
        diff = meas[a] - meas[b]
        r = float(np.linalg.norm(diff))
        # coincident: no direction, so split them along north (lower row north)
        u = diff / r if r > _EPS else np.array([1.0, 0.0, 0.0])
        shares = [(i, 0.5 if j < n else 1.0, sign, j) for i, j, sign in ((a, b, 1.0), (b, a, -1.0)) if i < n]
        an = c.brake_accel * len(shares)
        room = r - c.d_safe
        # the closing speed from which the pair still stops by d_safe after the lag (inside: the escape speed)
        v_allow = an * (math.sqrt(c.lag ** 2 + 2.0 * room / an) - c.lag) if room > 0 else room / max(c.lag, LEAD_S)
        v_excess = -float(np.dot(vel[a] - vel[b], u)) - v_allow
        lead_excess = -float(np.dot((tgt[a] - meas[a]) - (tgt[b] - meas[b]), u)) - v_allow * LEAD_S
        if v_excess <= 0 and lead_excess <= 0:
            return
        for i, share, sign, j in shares:
            ui = sign * u                                           # from the other vehicle to i
            if v_excess > 0:
                vel[i] += share * v_excess * ui
            if np.dot(acc[i], ui) < 0:
                acc[i] -= np.dot(acc[i], ui) * ui
            if lead_excess <= 0:
                continue
            withheld = share * lead_excess
            tgt[i] += withheld * ui
            h = math.hypot(ui[0], ui[1])
            beyond = np.linalg.norm(slots[i] - meas[i]) > r and np.linalg.norm(slots[i] - meas[j]) > ON_GOAL * c.d_safe
            if c.sidestep > 0 and h > _EPS and beyond:
                # i approaches along -ui; the right of that in the north-east plane is (ui_e, -ui_n)
                step = min(c.sidestep * withheld, MAX_SIDESTEP * c.d_safe)
                tgt[i] += step * np.array([ui[1], -ui[0], 0.0]) / h

def _others(inp: LawInput):
    """Positions and velocities (m, m/s, swarm NED; (m, 3) each) of every live vehicle with a position that
    the law does not steer: the leader, and any outside the formation (taking off, joining)."""
    fleet = inp.fleet
    steered = set(inp.followers)
    rows = [fleet.row(s) for s in fleet.with_pos(fleet.sysids)
            if s not in steered and fleet.alive[fleet.row(s)]]
    return fleet.pos_ned[rows].reshape(-1, 3), fleet.vel_ned[rows].reshape(-1, 3)

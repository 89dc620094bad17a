"""Collision avoidance as a correction of any method's targets: a guard for head-on pairs, then the thesis's repulsion.

1. Guard, for each pair of followers sent head-on by a pinned slot (--slots): at the assignment,
   their slots lie the other way round along the line between them, by more than d_safe, and less
   than d_safe off that line, and one of them holds its slot by a pin. A minimum-distance
   assignment seldom does that to a pair (swapping their slots would shorten the paths), and where
   it does, it is in a crowd, where a pair's stop line and sidestep push into the others (measured:
   a 21-vehicle grid assembling came within 0.13-0.25 m with the guard on its head-on pairs, 0.32-
   0.47 m on the repulsion alone), so those pairs are left to the repulsion. Head-on, the
   repulsion, a spring, neither stops a pair in time nor lets it pass: their glides close at twice
   the glide speed and go through each other. So, per head-on pair (r their measured distance, u
   the unit vector from b to a; swarm NED, m):
   - braking: when the distance each needs to stop its share (half) of the closing speed c (as
     measured, or as the feed-forward asks, plus the closing acceleration asked for kept up through
     `lag`) at `brake_accel` reaches half the room r - d_safe, neither target may lead its vehicle
     toward the other, and nothing is fed forward toward the other: the autopilot brakes at once;
   - the stop line: neither target nearer the pair's midpoint than d_safe / 2;
   - sidestep: the approach so withheld from a target is turned, times `sidestep` (at most
     MAX_SIDESTEP d_safe), into a step to the right of its approach direction (north-east plane),
     while its slot lies beyond the other, nearly straight behind it (farther than it, less than
     d_safe / 2 off the line, and the other not on it): both step to their own right and pass (the
     on-board avoidance's rule, sitl.avoidance) instead of stalling face to face.
   - third vehicles: what the guard moves a target by never takes it nearer than d_safe to any other
     vehicle, and a vehicle of the pair closing on another too fast to stop in the room left brakes
     towards it as the pair does: swinging round each other, one of them swings towards whatever
     stands beside their line (measured: a swap 2 m from the leader came within 0.80 m of it; 1.28 m
     with this rule).
   `lag` covers the telemetry and setpoint transit and the autopilot's turn from speeding up to
   braking: at ArduCopter's defaults (WPNAV_ACCEL 2 m/s^2, PSC_JERK_XY 5 m/s^3) its acceleration
   takes 0.8 s to go from +2 to -2 m/s^2.
2. Repulsion (thesis eqs 6.5-6.8, formation.avoid), last, so that nothing undoes it: every pair
   closer than d_safe (followers, and each follower against every other live vehicle, which repels
   but is not steered: the leader, one taking off) pushes the targets apart by k_avoid metres per
   metre of intrusion, on the measured positions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadswarm import formation as fm

from .law import LawInput, Targets

_EPS = 1e-9
# the sidestep is at most this share of d_safe (the autopilot pursues it at its own speed)
MAX_SIDESTEP = 0.5
# a vehicle this share of d_safe from a follower's slot sits on it: the follower holds, it does not circle
ON_GOAL = 0.5


@dataclass(frozen=True)
class AvoidConfig:
    """d_safe : m, the distance below which vehicles repel, and that the guard keeps head-on pairs apart;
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
    """Correction: the guard of the module docstring on head-on pairs, then the thesis's repulsion."""

    def __init__(self, cfg: AvoidConfig):
        self.cfg = cfg
        self._formation = None
        self._head_on: list = []       # (sysid, sysid) pairs of the present assignment sent head-on by a pin
        self._side: dict = {}          # pair -> +1: both step to their right, -1: to their left

    def __call__(self, inp: LawInput, targets: Targets) -> Targets:
        c = self.cfg
        if inp.formation is not self._formation:
            self._formation, self._head_on = inp.formation, pinned_head_on_pairs(inp.formation, c.d_safe)
            self._side = {}
        pos, vel, acc = targets.pos_ned.copy(), targets.vel_ned.copy(), targets.acc_ned.copy()
        row = {s: i for i, s in enumerate(inp.followers)}
        others = _others(inp)
        for sa, sb in self._head_on:
            if sa in row and sb in row:
                self._guard((sa, sb), row[sa], row[sb], inp, others, pos, vel, acc)
        pos = fm.avoid(pos, inp.pos_ned, c.d_safe, c.k_avoid, others if len(others) else None)
        return targets.replace(pos_ned=pos, vel_ned=vel, acc_ned=acc)

    def _guard(self, pair, a, b, inp, others, tgt, vel, acc):
        """The guard on one head-on pair (sysids `pair`, follower rows a, b), in place; `others` (m, 3) m:
        the vehicles the service does not steer."""
        c = self.cfg
        meas, meas_vel, slots = inp.pos_ned, inp.vel_ned, inp.slots_ned
        third = np.vstack([np.delete(meas, [a, b], axis=0), others])
        unguarded = tgt[[a, b]].copy()
        diff = meas[a] - meas[b]
        r = float(np.linalg.norm(diff))
        # coincident: no direction, so split them along north (first row north)
        u = diff / r if r > _EPS else np.array([1.0, 0.0, 0.0])
        # each one's half of the closing speed, as measured or as asked for, and of the closing
        # acceleration asked for (a glide speeding them up goes on doing so through the lag)
        closing = 0.5 * max(0.0, -float(np.dot(meas_vel[a] - meas_vel[b], u)), -float(np.dot(vel[a] - vel[b], u)))
        after = closing + 0.5 * max(0.0, -float(np.dot(acc[a] - acc[b], u))) * c.lag
        stop = (closing + after) / 2.0 * c.lag + after ** 2 / (2.0 * c.brake_accel)
        braking = stop >= 0.5 * (r - c.d_safe)
        mid = (meas[a] + meas[b]) / 2.0
        for i, j, ui in ((a, b, u), (b, a, -u)):                 # ui: from the other vehicle to i
            line = max(0.0, c.d_safe / 2.0 - float(np.dot(tgt[i] - mid, ui)))
            tgt[i] += line * ui
            # braking: the target no nearer the other than the vehicle is now, so the autopilot brakes at once
            lead = max(0.0, -float(np.dot(tgt[i] - meas[i], ui))) if braking else 0.0
            tgt[i] += lead * ui
            if braking or line > 0:
                for ff in (vel, acc):                              # nothing fed forward toward the other
                    toward = float(np.dot(ff[i], ui))
                    if toward < 0:
                        ff[i] -= toward * ui
            withheld = line + lead
            h = math.hypot(ui[0], ui[1])
            to_slot = slots[i] - meas[i]
            beyond = np.linalg.norm(to_slot) > r and np.linalg.norm(slots[i] - meas[j]) > ON_GOAL * c.d_safe
            # a slot well off the line between them is reached around the other anyway: no sidestep
            # (it could step into a third vehicle); only a slot nearly straight behind the other needs it
            square = np.linalg.norm(to_slot - np.dot(to_slot, ui) * ui) < ON_GOAL * c.d_safe
            if withheld > 0 and c.sidestep > 0 and h > _EPS and beyond and square:
                side = self._side.get(pair) or self._side.setdefault(pair, _free_side(meas[a], meas[b], u, third,
                                                                                       MAX_SIDESTEP * c.d_safe))
                # i approaches along -ui; the right of that in the north-east plane is (ui_e, -ui_n)
                step = side * min(c.sidestep * withheld, MAX_SIDESTEP * c.d_safe)
                tgt[i] += step * np.array([ui[1], -ui[0], 0.0]) / h
        for i, before in zip((a, b), unguarded):
            self._kept_out(i, before, third, meas, meas_vel, tgt, vel, acc)

    def _kept_out(self, i, before, third, meas, meas_vel, tgt, vel, acc) -> None:
        """Row i's target, moved by the guard from `before` (3,) m, pushed back out to d_safe (or to where
        `before` stood, if nearer) from each of `third` (m, 3) m that it would come nearer, and braked as
        the pair brakes (nothing fed forward towards it, the target no nearer it than the vehicle) when the
        vehicle's speed towards it would not stop within the room left (module docstring, third vehicles);
        in place, like `_guard`."""
        c = self.cfg
        if not len(third):
            return
        keep = np.minimum(c.d_safe, np.linalg.norm(before - third, axis=1))
        # Python loops only over the few third vehicles beside the pair; the tests over all are vectorised
        for k in np.flatnonzero(np.linalg.norm(tgt[i] - third, axis=1) < keep):
            d = tgt[i] - third[k]
            r = float(np.linalg.norm(d))
            if r < keep[k]:
                tgt[i] = third[k] + (d / r if r > _EPS else (before - third[k]) / max(keep[k], _EPS)) * keep[k]
        away = meas[i] - third
        room = np.linalg.norm(away, axis=1)
        away = away / np.maximum(room, _EPS)[:, None]
        closing = np.maximum(0.0, np.maximum(-(away @ meas_vel[i]), -(away @ vel[i])))
        braking = (closing * c.lag + closing ** 2 / (2.0 * c.brake_accel) >= room - keep) & (room > _EPS)
        for k in np.flatnonzero(braking):
            u = away[k]
            tgt[i] += max(0.0, -float(np.dot(tgt[i] - meas[i], u))) * u
            for ff in (vel, acc):
                toward = float(np.dot(ff[i], u))
                if toward < 0:
                    ff[i] -= toward * u


def _free_side(pos_a, pos_b, u, third, step: float) -> int:
    """+1 if both followers (at pos_a, pos_b, m; u from b to a) stepping `step` m to their right leave more
    room to the nearest of `third` (m, 3) m (the other followers and the unsteered vehicles) than stepping
    left, else -1: the pair turns the same way either way, and the side, once chosen, is kept."""
    h = max(math.hypot(u[0], u[1]), _EPS)
    right_a = np.array([u[1], -u[0], 0.0]) / h             # a approaches along -u; b along +u, its right is -right_a
    if not len(third):
        return 1

    def room(side):
        moved = np.array([pos_a + side * step * right_a, pos_b - side * step * right_a])
        return float(np.min(np.linalg.norm(moved[:, None] - third[None], axis=2)))

    return 1 if room(1) >= room(-1) else -1


def head_on_pairs(formation, d_safe: float) -> list:
    """The (sysid, sysid) pairs of followers sent head-on: from where they were at the assignment, their
    slots lie the other way round along the line between them by more than d_safe (m), and less than
    d_safe off it. The guard watches those of them with a pinned follower (formation.pinned)."""
    f = formation
    if len(f.followers) < 2:
        return []
    d_slot = f.slots_assigned[:, None] - f.slots_assigned[None]
    d_pos = f.pos_assigned[:, None] - f.pos_assigned[None]
    r = np.linalg.norm(d_pos, axis=2)
    along = np.einsum("ijk,ijk->ij", d_slot, d_pos) / np.where(r > _EPS, r, np.inf)
    across = np.sqrt(np.maximum(np.sum(d_slot ** 2, axis=2) - along ** 2, 0.0))
    i, j = np.nonzero(np.triu((along < -d_safe) & (across < d_safe), 1))
    return [(f.followers[a], f.followers[b]) for a, b in zip(i, j)]


def pinned_head_on_pairs(formation, d_safe: float) -> list:
    """The head-on pairs (head_on_pairs) with at least one follower pinned to its slot."""
    return [p for p in head_on_pairs(formation, d_safe) if set(p) & formation.pinned]

def _others(inp: LawInput) -> np.ndarray:
    """Positions (m, swarm NED, (m, 3)) of every live vehicle with a position that the law does not
    steer: the leader, and any outside the formation (taking off, joining); they repel, unsteered."""
    fleet = inp.fleet
    steered = set(inp.followers)
    rows = [fleet.row(s) for s in fleet.with_pos(fleet.sysids) if s not in steered and fleet.alive[fleet.row(s)]]
    return fleet.pos_ned[rows].reshape(-1, 3)

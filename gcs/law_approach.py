"""Approach: a follower given a new slot glides onto it instead of being stepped there.

At the start, on a reassignment and for a late joiner, the target of each follower starts
where the follower was at the assignment and closes the gap to its moving slot along a
jerk-limited profile (gcs.path.SCurve); after that it is the slot exactly. Autopilots ring
less after a smooth command than after a step; --approach step is the thesis's literal eq 6.2.

All the glides of one assignment share one profile, the longest glide's: each follower has the
same share of its way left at every instant, so all arrive together, each on the straight line
from where it was to its slot (in the formation's frame). With the squared-distance assignment
(formation.assign_slots) such glides keep apart where the starts and the slots do (CAPT); glides
at each one's own pace (the short ones done first) crossed the others' paths.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from .choice import choice
from .law import LawInput, Targets
from .path import SCurve

# a follower closer than this to its slot is simply on it
ON_SLOT_M = 1e-3
# the lift over the leader: its peak over the height needed, and each ramp's width over the stretch of
# the line within the clearance (with these, 1.1 g(1 - u / 3) >= sqrt(1 - u^2) for |u| < 1: it clears)
LIFT_PEAK, LIFT_WIDTH = 1.1, 3.0
MAX_LIFT_PEAK = 2.0


class ApproachKind(enum.StrEnum):
    """--approach: how a follower reaches a newly assigned slot."""
    SMOOTH = "smooth"         # it glides there
    STEP = "step"             # its target steps there


@dataclass(frozen=True)
class ApproachConfig:
    """kind : an ApproachKind;  speed, accel, jerk : the glide's limits, m/s, m/s^2, m/s^3
    reassign_jerk : m/s^3, the jerk of the glides after a re-assignment (the start glides at `jerk`)
    clearance : m, a glide whose line passes nearer the leader than this is lifted over it (0: never);
        a run sets it to --d-safe (gcs.laws), the distance the avoidance keeps"""

    kind: ApproachKind = ApproachKind.SMOOTH
    speed: float = 1.0
    accel: float = 2.0
    jerk: float = 10.0
    # a re-assignment's glides (a vehicle lost or back): inside the autopilot's own jerk limit (ArduCopter's
    # PSC_JERK_XY, 5 m/s^3). A glide at 10 m/s^3, fed forward with its acceleration, is more than the
    # vehicle's shaped reference can follow: it overshot a 1.5 m glide by 0.46 m and swung 1.4 m back
    # (5.4 s to settle into 5 cm, measured on the agent); at 3 m/s^3 it settles as the glide ends (2.2 s),
    # 1 cm over, from 0.3 to 5 m. The start keeps `jerk`: its dwell budgets were measured with it.
    reassign_jerk: float = 3.0
    clearance: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "kind", choice(ApproachKind, self.kind, "--approach"))
        for name in ("speed", "accel", "jerk", "reassign_jerk"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"approach {name} must be > 0, got {v:g}")
        if not (math.isfinite(self.clearance) and self.clearance >= 0):
            raise ValueError(f"approach clearance must be >= 0 m, got {self.clearance:g}")


def lift_over(e0, lead, clearance):
    """The lift of a glide from offset `e0` to 0 (m, (3,), relative to its slot, NED) past a leader at
    `lead` (same frame): (height m, s_star, rise, fall), the peak's place and the ramps' widths in shares
    of the way; or None."""
    a, b = e0[:2], lead[:2]
    L2 = float(a @ a)
    if L2 <= 0.0:
        return None
    s_star = float((a - b) @ a) / L2            # p(s) = a (1 - s): nearest the leader at s_star
    if not 0.0 < s_star < 1.0:
        return None                             # nearest at an end: moving away, or a slot by the leader
    miss = float(np.linalg.norm(a * (1 - s_star) - b))
    if miss >= clearance:
        return None
    half_in = math.sqrt(clearance ** 2 - miss ** 2)      # m of the line on each side inside the clearance
    above = lead[2] - e0[2] * (1 - s_star)       # m the follower is already above the leader there
    need = half_in - max(above, 0.0)
    if need <= 0.0:
        return None
    w = LIFT_WIDTH * half_in / math.sqrt(L2)
    if s_star < w:
        return None     # it starts by the leader, passing it at once: a lift from there would be a jump up
    rise, fall = w, min(w, 1.0 - s_star)
    # a ramp cut short by the glide's end (a slot just past the leader) is steeper: a higher peak clears
    peak = max([LIFT_PEAK] + [_peak_for(ramp * math.sqrt(L2) / half_in) for ramp in (rise, fall)])
    return peak * need, s_star, rise, fall


def _under_ceiling(lift, z_line, z_ceiling):
    """The lift (lift_over's tuple) cut to peak no higher than z_ceiling (NED z, m) from a glide line at z_line
    there; None if the line is at the ceiling already. Cut short it clears the leader by less: the
    repulsion (gcs.law_avoid) keeps the rest, and a target beyond the fence would be refused."""
    room = z_line - z_ceiling
    if room <= 0.0:
        return None
    return (min(lift[0], room),) + tuple(lift[1:])


def _smootherstep(x):
    return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _peak_for(width):
    """The peak, over the height needed, with which a ramp `width` times the stretch inside the clearance
    clears it: max over u < 1 of sqrt(1 - u^2) / g(1 - u / width), at most MAX_LIFT_PEAK."""
    u = np.linspace(0.0, min(1.0, 0.98 * width), 64)
    g = _smootherstep(1.0 - u / width)
    return min(float(np.max(np.sqrt(1.0 - u * u) / g)), MAX_LIFT_PEAK)


def lift_profile(s, height, s_star, rise, fall):
    """The lift (m, up) at share s of the way, and its first and second derivatives in s: a smootherstep
    (6x^5 - 15x^4 + 10x^3: zero slope and curvature at both ends) up to the peak at s_star and one down."""
    w, sign = (rise, 1.0) if s < s_star else (fall, -1.0)
    x = 1.0 - abs(s - s_star) / w
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    g = _smootherstep(x)
    dg = 30.0 * x * x * (1.0 - x) ** 2
    ddg = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return height * g, sign * height * dg / w, height * ddg / (w * w)


class ApproachLaw:
    """Correction: targets glide from each follower's position at assignment onto its slot."""

    def __init__(self, cfg: ApproachConfig):
        self.cfg = cfg
        self._formation = None
        self._glides: dict = {}      # sysid -> (initial offset from the slot (3,) m, the profile's length m, profile)
        self._lifts: dict = {}       # sysid -> lift_over's (height, s_star, rise, fall) of a glide past the leader

    def _start(self, formation, inp):
        c = self.cfg
        jerk = c.jerk if self._formation is None else c.reassign_jerk
        self._formation = formation
        self._glides, self._lifts = {}, {}
        e0 = formation.pos_assigned - formation.slots_assigned
        lengths = np.linalg.norm(e0, axis=1)
        if not len(lengths) or lengths.max() <= ON_SLOT_M:
            return
        # one profile for all, the longest glide's: every follower has the same share of its offset left
        longest = float(lengths.max())
        prof = SCurve(longest, c.speed, c.accel, jerk)
        lead = inp.leader_pos_ned
        for s, off, slot, length in zip(formation.followers, e0, formation.slots_assigned, lengths):
            if length > ON_SLOT_M:
                self._glides[s] = (off, longest, prof)
                lift = None if lead is None or c.clearance <= 0 else lift_over(off, lead - slot, c.clearance)
                if lift is not None and s in inp.ceilings_ned:
                    lift = _under_ceiling(lift, slot[2] + off[2] * (1.0 - lift[1]), inp.ceilings_ned[s])
                if lift is not None:
                    self._lifts[s] = lift

    def __call__(self, inp: LawInput, targets: Targets) -> Targets:
        if inp.formation is not self._formation:
            self._start(inp.formation, inp)
        if not self._glides:
            return targets
        tau = inp.t - self._formation.t_assigned
        rows, e0, left, rate, rate2 = [], [], [], [], []   # per gliding follower: the share of e0 to go, its derivatives
        for i, s in enumerate(targets.sysids):
            glide = self._glides.get(s)
            if glide is None:
                continue
            offset, length, prof = glide
            sc, vc, ac = prof(tau)
            if sc >= length:
                del self._glides[s]
                self._lifts.pop(s, None)
                continue
            rows.append(i)
            e0.append(offset)
            left.append(1.0 - sc / length)
            rate.append(vc / length)
            rate2.append(ac / length)
        if not rows:
            return targets
        e0 = np.array(e0)
        pos, vel, acc = targets.pos_ned.copy(), targets.vel_ned.copy(), targets.acc_ned.copy()
        pos[rows] += e0 * np.array(left)[:, None]
        vel[rows] -= e0 * np.array(rate)[:, None]
        acc[rows] -= e0 * np.array(rate2)[:, None]
        for i, lf, r, r2 in zip(rows, left, rate, rate2):
            lift = self._lifts.get(targets.sysids[i])
            if lift is not None:                 # up is -z; the way's share s = 1 - left, ds/dt = r
                h, dh, ddh = lift_profile(1.0 - lf, *lift)
                pos[i, 2] -= h
                vel[i, 2] -= dh * r
                acc[i, 2] -= ddh * r * r + dh * r2
        return targets.replace(pos_ned=pos, vel_ned=vel, acc_ned=acc)

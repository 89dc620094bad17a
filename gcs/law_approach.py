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

import math
from dataclasses import dataclass

import numpy as np

from .law import LawInput, Targets
from .path import SCurve

# a follower closer than this to its slot is simply on it
ON_SLOT_M = 1e-3


@dataclass(frozen=True)
class ApproachConfig:
    """kind : "smooth" (glide) or "step";  speed, accel, jerk : the glide's limits, m/s, m/s^2, m/s^3
    reassign_jerk : m/s^3, the jerk of the glides after a re-assignment (the start glides at `jerk`)"""

    kind: str = "smooth"
    speed: float = 1.0
    accel: float = 2.0
    jerk: float = 10.0
    # a re-assignment's glides (a vehicle lost or back): inside the autopilot's own jerk limit (ArduCopter's
    # PSC_JERK_XY, 5 m/s^3). A glide at 10 m/s^3, fed forward with its acceleration, is more than the
    # vehicle's shaped reference can follow: it overshot a 1.5 m glide by 0.46 m and swung 1.4 m back
    # (5.4 s to settle into 5 cm, measured on the agent); at 3 m/s^3 it settles as the glide ends (2.2 s),
    # 1 cm over, from 0.3 to 5 m. The start keeps `jerk`: its dwell budgets were measured with it.
    reassign_jerk: float = 3.0

    def __post_init__(self):
        if self.kind not in ("smooth", "step"):
            raise ValueError(f"--approach must be smooth or step, got {self.kind!r}")
        for name in ("speed", "accel", "jerk", "reassign_jerk"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"approach {name} must be > 0, got {v:g}")


class ApproachLaw:
    """Correction: targets glide from each follower's position at assignment onto its slot."""

    def __init__(self, cfg: ApproachConfig):
        self.cfg = cfg
        self._formation = None
        self._glides: dict = {}      # sysid -> (initial offset from the slot (3,) m, the profile's length m, profile)

    def _start(self, formation):
        c = self.cfg
        jerk = c.jerk if self._formation is None else c.reassign_jerk
        self._formation = formation
        self._glides = {}
        e0 = formation.pos_assigned - formation.slots_assigned
        lengths = np.linalg.norm(e0, axis=1)
        if not len(lengths) or lengths.max() <= ON_SLOT_M:
            return
        # one profile for all, the longest glide's: every follower has the same share of its offset left
        longest = float(lengths.max())
        prof = SCurve(longest, c.speed, c.accel, jerk)
        for s, off, length in zip(formation.followers, e0, lengths):
            if length > ON_SLOT_M:
                self._glides[s] = (off, longest, prof)

    def __call__(self, inp: LawInput, targets: Targets) -> Targets:
        if inp.formation is not self._formation:
            self._start(inp.formation)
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
        return targets.replace(pos_ned=pos, vel_ned=vel, acc_ned=acc)

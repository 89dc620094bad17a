"""Trim: a slow ground-side integral that removes the vehicles' steady hold offsets from the shape.

Autopilots hold a point with small steady offsets that differ between vehicles (integrator
bias, altitude-dependent trim), and those show directly in R_i and d_ij. While the formation
is at rest, each follower integrates, at `gain` (1/s), its own error minus the leader's
(target - position, both), bounded to `limit` m, and adds it to its target. It integrates
only while that difference is under `window` and changing slower than `rel_speed` (a bias,
not a transient), once per new position of the follower. Errors the vehicles share (they
fly the same trajectory shifted by their offsets, so their transients match) cancel in the
difference, so the trim removes only what distorts the shape; the leader is never trimmed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .law import LawInput, Targets

# a gap this long between two positions (a pause, a lost link) is not integrated over
MAX_GAP_S = 0.5
_ZERO = np.zeros(3)


@dataclass(frozen=True)
class TrimConfig:
    """gain : 1/s (0: off);  limit : m;  window : m;  rel_speed : m/s (see the module docstring)."""

    gain: float = 0.5
    limit: float = 0.05
    window: float = 0.1
    rel_speed: float = 0.02

    def __post_init__(self):
        if not (math.isfinite(self.gain) and 0 <= self.gain <= 5 and math.isfinite(self.limit) and self.limit >= 0):
            raise ValueError("--trim-gain must be in 0..5 and --trim-limit >= 0")
        if not (self.window > 0 and self.rel_speed > 0):
            raise ValueError("trim window and rel_speed must be > 0")


class TrimLaw:
    """Correction: each follower's target plus its trim, swarm NED m."""

    def __init__(self, cfg: TrimConfig):
        self.cfg = cfg
        self._trim: dict = {}      # sysid -> trim (3,) m
        self._t: dict = {}         # sysid -> sim time of its last integration, s
        self._rows_of = None       # the trims as rows of the last targets' sysids (rebuilt when they change)
        self._rows = np.zeros((0, 3))

    def trim_of(self, sysid: int) -> np.ndarray:
        return self._trim.get(sysid, _ZERO)

    def __call__(self, inp: LawInput, targets: Targets) -> Targets:
        c, fleet, lead = self.cfg, inp.fleet, inp.leader_pos_ned
        if lead is None:
            return targets
        lead_err = inp.plan.pos_ned - lead
        lead_vel = fleet.vel_ned[fleet.row(fleet.leader)]
        sysids = targets.sysids
        if sysids != self._rows_of:
            self._rows_of, self._rows = sysids, np.array([self.trim_of(s) for s in sysids]).reshape(-1, 3)
        for i in np.flatnonzero(fleet.fresh[fleet.rows(sysids)]):
            s = sysids[i]
            dt = inp.t - self._t[s] if s in self._t else 0.0
            self._t[s] = inp.t
            rel = (targets.pos_ned[i] - inp.pos_ned[i]) - lead_err
            rel_speed = float(np.linalg.norm(inp.vel_ned[i] - lead_vel))
            if (inp.plan.at_rest and 0 < dt < MAX_GAP_S and float(np.linalg.norm(rel)) < c.window
                    and rel_speed < c.rel_speed):
                self._trim[s] = self._rows[i] = np.clip(self.trim_of(s) + c.gain * dt * rel, -c.limit, c.limit)
        return targets.replace(pos_ned=targets.pos_ned + self._rows)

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
        # per sysid: trim (3,) m and the sim time of its last integration (s), kept while it is away;
        # the current followers' are rows of arrays, rows as the last targets' sysids
        self._trim: dict = {}
        self._t: dict = {}
        self._sysids = ()
        self._rows, self._t_rows = np.zeros((0, 3)), np.zeros(0)

    def trim_of(self, sysid: int) -> np.ndarray:
        if sysid in self._sysids:
            return self._rows[self._sysids.index(sysid)].copy()
        return self._trim.get(sysid, np.zeros(3))

    def _rows_for(self, sysids):
        if sysids != self._sysids:
            for i, s in enumerate(self._sysids):
                self._trim[s], self._t[s] = self._rows[i].copy(), self._t_rows[i]
            self._sysids = sysids
            self._rows = np.array([self._trim.get(s, np.zeros(3)) for s in sysids]).reshape(-1, 3)
            self._t_rows = np.array([self._t.get(s, np.nan) for s in sysids], dtype=float)

    def __call__(self, inp: LawInput, targets: Targets) -> Targets:
        c, fleet, lead = self.cfg, inp.fleet, inp.leader_pos_ned
        if lead is None:
            return targets
        self._rows_for(targets.sysids)
        f = np.flatnonzero(fleet.fresh[fleet.rows(targets.sysids)])
        if f.size:
            t_last = self._t_rows[f]
            dt = np.where(np.isnan(t_last), 0.0, inp.t - t_last)
            self._t_rows[f] = inp.t
            rel = (targets.pos_ned[f] - inp.pos_ned[f]) - (inp.plan.pos_ned - lead)
            rel_speed = np.linalg.norm(inp.vel_ned[f] - fleet.vel_ned[fleet.row(fleet.leader)], axis=1)
            ok = (dt > 0) & (dt < MAX_GAP_S) & (np.linalg.norm(rel, axis=1) < c.window) & (rel_speed < c.rel_speed)
            if inp.plan.at_rest and ok.any():
                g = f[ok]
                self._rows[g] = np.clip(self._rows[g] + c.gain * dt[ok, None] * rel[ok], -c.limit, c.limit)
        return targets.replace(pos_ned=targets.pos_ned + self._rows)

"""Trim: a slow ground-side integral that removes each vehicle's steady hold offset, leader included.

Autopilots hold a point with small steady offsets that differ between vehicles: ArduCopter parks
about 2 cm off a GUIDED position setpoint (its EKF reports a steady velocity of a couple of cm/s
while the vehicle stands still, and its position loop, a pure P of PSC_POSXY_P = 1/s, balances
that velocity with a position error of velocity / P); other autopilots show integrator bias or
an altitude-dependent trim. Those offsets show directly in R_i and d_ij.

`HoldTrim` acts between the formation law and the setpoint output, on every vehicle the service
steers: each follower and, when the service flies the leader along a path, the leader too. Per
vehicle it integrates, at `gain` (1/s), an error, bounded to `limit` m per axis, and adds that trim
to the setpoint:
  - the leader: where the plan wants it minus where it reports itself. R_i is measured against the
    leader's MEASURED position, so an untrimmed leader's offset (the first version never trimmed it)
    stayed in every R_i unless each follower copied it. Its trim is added to every follower's
    setpoint as well: it moves the whole formation onto the plan, without bending the shape while it
    converges. It integrates at `leader_gain`, slower than the followers' `gain`, so that they keep
    the shape while it moves them all (measured on quadswarm's agents, whose own slow integrator
    leaves a few mm of tail after each leg: the leader trimmed alone at 0.5/s bent R_i by 1 mm, at
    0.5/s fed forward by 0.75 mm with the potential field, at 0.1/s fed forward by 0.06 mm);
  - a follower: its own error (slot minus position) minus the leader's, both measured at the same
    pass. What it shares with the leader (the same transient after a stop, the leader's offset while
    its own trim still converges) cancels in R_i and d_ij; what is its own is removed.
In steady hover every vehicle then sits, in the mean, exactly where it is sent. An autopilot with
its own slow position integrator (quadswarm's agents) keeps it; the two never fight over the shape,
since the followers' errors are relative.

It integrates only a hold, never a transient (a transient integrated would wind the trim up and
take many seconds to undo):
  - the plan is at rest (the leader dwelling, not turning),
  - the vehicle's own target has stayed within `still_tol` m of one point for `hold_off` s (a leg,
    a glide onto a new slot, an avoidance move or a converging potential-field reference restarts
    that clock),
  - its error is under `window` m and it moves slower than `still_speed` m/s horizontally (a follower:
    relative to the leader), judged by
    the velocity of its reported POSITIONS (a filter of time constant `vel_tau`), never by the
    velocity it reports: ArduCopter's EKF reports 1-3 cm/s while the vehicle hovers still (the very
    bias that makes the offset), so the first version's gate on that velocity let the trim integrate
    only now and then,
  - once per new position of the vehicle (a step counts at most MAX_STEP_S; after a gap over
    MAX_GAP_S, a lost link, it starts again). Trims are kept per sysid across legs
and absences (an offset is a property of the vehicle, so the next dwell starts trimmed).

Hold damping (`damping` s, --hold-damping, off by default): at rest, within `window`, each setpoint
also leads against the vehicle's horizontal velocity (from its positions, minus its target's), by
`damping` s of it. It damps a lightly damped hold: ArduCopter rings for ~10 s after a stop (about
0.12 Hz, damping ratio ~0.25) and wanders at that frequency in hover. Horizontal only: a vertical
velocity from positions carries the barometer's noise, and fed through the setpoint it shook
ArduCopter by +-10 cm (measured).

What the trim cannot remove is the hover's wander: ArduCopter's EKF position wanders by a few mm at
0.05-0.2 Hz, as fast as its own position loop (about 1 rad/s) responds; a faster trim would only
amplify it near the loop's crossover (measured: gain 2/s doubled the wander of gain 0.5/s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .law import Targets

# a gap this long between two positions (a lost link) is not integrated over; a shorter one counts at most MAX_STEP_S
MAX_GAP_S = 5.0
MAX_STEP_S = 0.25


@dataclass(frozen=True)
class TrimConfig:
    """gain, leader_gain : 1/s (gain 0: off);  limit : m per axis;  window : m;  hold_off : s;
    still_tol : m;  still_speed, still_target_speed : m/s;  damping : s;  vel_tau : s
    (see the module docstring)."""

    gain: float = 0.5
    leader_gain: float = 0.1
    limit: float = 0.05
    window: float = 0.1
    hold_off: float = 2.0
    still_tol: float = 0.005
    still_speed: float = 0.02
    still_target_speed: float = 0.001
    damping: float = 0.0
    vel_tau: float = 0.15

    def __post_init__(self):
        if not (math.isfinite(self.gain) and 0 <= self.gain <= 5 and math.isfinite(self.limit) and self.limit >= 0):
            raise ValueError("--trim-gain must be in 0..5 and --trim-limit >= 0")
        if not (math.isfinite(self.leader_gain) and 0 <= self.leader_gain <= 5):
            raise ValueError("--trim-leader-gain must be in 0..5")
        if not (math.isfinite(self.damping) and 0 <= self.damping <= 5):
            raise ValueError("--hold-damping must be in 0..5 s")
        if not (self.window > 0 and self.still_tol > 0 and math.isfinite(self.hold_off) and self.hold_off >= 0):
            raise ValueError("trim window and still_tol must be > 0, hold_off >= 0")


class HoldTrim:
    """Per steered vehicle, the trim (swarm NED m) added to its setpoint; `__call__` once per pass."""

    def __init__(self, cfg: TrimConfig):
        self.cfg = cfg
        self._row: dict = {}                     # sysid -> row of the arrays below (kept while away)
        self._trim = np.zeros((0, 3))            # m
        self._t = np.zeros(0)                    # sim s of the last position used (nan: none yet)
        self._still_at = np.zeros((0, 3))        # the point the target has stayed near, m
        self._still_since = np.zeros(0)          # since when, sim s
        self._last_pos = np.zeros((0, 3))        # the last position used, m
        self._vel = np.zeros((0, 3))             # velocity from the positions (not the EKF's), m/s

    def trim_of(self, sysid: int) -> np.ndarray:
        """The vehicle's own trim, swarm NED m (3,); zeros for one never trimmed (a follower's setpoint
        carries the steered leader's trim as well)."""
        r = self._row.get(sysid)
        return self._trim[r].copy() if r is not None else np.zeros(3)

    def _rows(self, sysids) -> np.ndarray:
        new = [s for s in sysids if s not in self._row]
        if new:
            n0 = len(self._t)
            for i, s in enumerate(new):
                self._row[s] = n0 + i
            k = len(new)
            self._trim = np.vstack([self._trim, np.zeros((k, 3))])
            self._t = np.concatenate([self._t, np.full(k, np.nan)])
            self._still_at = np.vstack([self._still_at, np.full((k, 3), np.nan)])
            self._still_since = np.concatenate([self._still_since, np.full(k, np.inf)])
            self._last_pos = np.vstack([self._last_pos, np.full((k, 3), np.nan)])
            self._vel = np.vstack([self._vel, np.zeros((k, 3))])
        return np.fromiter((self._row[s] for s in sysids), dtype=np.intp, count=len(sysids))

    def __call__(self, t: float, fleet, plan, targets: Targets):
        """(the followers' targets with their trims, the leader's trimmed setpoint or None when the
        service does not steer the leader); integrates where the module docstring says."""
        c = self.cfg
        lead = fleet.leader
        has_lead = lead in fleet and bool(fleet.has_pos[fleet.row(lead)])
        steer = plan.steer_leader and has_lead
        n = len(targets.sysids)
        if not n and not steer:
            return targets, (plan.pos_ned if plan.steer_leader else None)
        # the leader's row is kept even when it is not steered: the followers' errors are taken against it
        sysids = targets.sysids + ((lead,) if has_lead else ())
        want = np.vstack([targets.pos_ned, plan.pos_ned[None]]) if has_lead else targets.pos_ned
        k = self._rows(sysids)
        # the hold clock: restarted wherever the target left its point, or everywhere while the plan moves
        vel_want = np.vstack([targets.vel_ned, plan.vel_ned[None]]) if has_lead else targets.vel_ned
        moved = (~(np.linalg.norm(want - self._still_at[k], axis=1) <= c.still_tol) | (not plan.at_rest)
                 | (np.linalg.norm(vel_want, axis=1) > c.still_target_speed))
        self._still_at[k[moved]] = want[moved]
        self._still_since[k[moved]] = t
        fr = fleet.rows(sysids)
        pos = fleet.pos_ned[fr]
        f = np.flatnonzero(fleet.fresh[fr])
        if f.size:
            kf = k[f]
            dt = np.where(np.isnan(self._t[kf]), 0.0, t - self._t[kf])
            self._t[kf] = t
            step = (dt > 0) & (dt < MAX_GAP_S)
            vel = (pos[f] - self._last_pos[kf]) / np.where(step, dt, 1.0)[:, None]
            a = np.where(step, np.minimum(1.0, dt / c.vel_tau), 0.0)[:, None]
            self._vel[kf] = np.where(step[:, None], self._vel[kf] + a * (vel - self._vel[kf]), 0.0)
            self._last_pos[kf] = pos[f]
            # followers: their error against the leader's own (both measured now), so what they share with
            # the leader (a transient, the leader's offset not yet trimmed away) cancels in R_i; the leader:
            # its error against its plan, so in the end every vehicle sits where it is sent
            err = want - pos
            vel_h = self._vel[k, :2].copy()
            if has_lead:
                err[:n] -= err[n]
                vel_h[:n] -= vel_h[n]
            ok = (step & (t - self._still_since[kf] >= c.hold_off) & (np.linalg.norm(err[f], axis=1) < c.window)
                  & (np.linalg.norm(vel_h[f], axis=1) < c.still_speed) & ((f < n) | steer))
            if ok.any():
                g = kf[ok]
                h = np.minimum(dt[ok], MAX_STEP_S)[:, None]
                gain = np.where(f[ok] < n, c.gain, c.leader_gain)[:, None]
                self._trim[g] = np.clip(self._trim[g] + gain * h * err[f[ok]], -c.limit, c.limit)
        trims = self._trim[k].copy()
        if steer:
            # the leader's correction moves the whole formation: the followers get it too, at once, so
            # the shape does not bend while it converges (their own trims are relative to the leader)
            trims[:n] += trims[n]
        if c.damping > 0 and plan.at_rest:
            near = (np.linalg.norm(want - pos, axis=1) < c.window)[:, None]
            # horizontal only: a vertical velocity from positions carries the barometer's noise, and fed
            # through the setpoint it shook ArduCopter by +-10 cm (measured)
            trims[:, :2] -= np.where(near, c.damping * (self._vel[k, :2] - vel_want[:, :2]), 0.0)
        n = len(targets.sysids)
        lead_sp = (plan.pos_ned + trims[n]) if steer else (plan.pos_ned if plan.steer_leader else None)
        return targets.replace(pos_ned=targets.pos_ned + trims[:n]), lead_sp

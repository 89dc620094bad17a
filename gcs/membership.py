"""Membership: who follows, who leads, and what the swarm does when a vehicle is lost.

Once per pass after the start (gcs.service), on the frozen fleet snapshot:

- Followers are the READY vehicles (gcs.bringup) other than the leader. When that set changes
  (a vehicle lost: silent for --link-timeout s of sim time, gcs.fleet; one back and brought up
  again after a restart; a late joiner) the slots are assigned again, by minimum sum of squared distances
  (gcs.slots, Hungarian), and the approach law glides each follower onto its new slot. A flat
  ring (circle or polygon, no --roll/--pitch) is first turned in its plane by the angle that
  moves the followers least: the n-1 ring's slots do not sit where the n ring's did, and without
  the turn one survivor of a ring of 3 crosses 120 degrees of it, on a chord 0.75 m from the
  leader, inside --d-safe, where the avoidance law holds it off (18.6 s to re-form, measured).
- The leader lost: the plan is paused (gcs.plan.PathPlan.pause) and every follower holds where
  it was when the loss was noticed (a setpoint there, velocity 0). If the leader is ready again
  within --leader-timeout s of sim time, it leads on and the plan resumes. Otherwise
  --on-leader-loss says what happens:
    promote  the lowest remaining ready sysid leads; the plan resumes where it stood, so the new
             leader flies to the old one's planned point and on along the path, keeping the
             path's progress; the others are assigned the smaller shape around it;
    land     every vehicle is told to LAND, and the run ends once all have disarmed.
  With --mission the mission lives on the lost leader, so the swarm lands whatever the flag.

`events` keeps (kind, sim s, sysid) of every loss, promotion and landing, for tests and the report.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import numpy as np

from quadswarm import formation as fm
from quadswarm.dialect import COPTER_MODES

from .bringup import Phase
from .choice import choice
from .law import Targets
from .slots import Formation



class SwarmState(enum.StrEnum):
    """What the swarm does on a pass after the start."""
    FLY = "fly"               # the formation flies its plan
    HOLD = "hold"             # the leader is lost: the followers hold where they were
    LANDING = "landing"       # every vehicle was told to LAND; the run ends once all have disarmed


class LeaderLoss(enum.StrEnum):
    """--on-leader-loss: what the swarm does once the leader has been lost for --leader-timeout."""
    PROMOTE = "promote"
    LAND = "land"


class Event(enum.StrEnum):
    """The kinds of `Membership.events`."""
    LOST = "lost"
    JOINED = "joined"
    LEADER_LOST = "leader lost"
    LEADER_BACK = "leader back"
    PROMOTED = "promoted"
    LAND = "land"


LAND_MODE = COPTER_MODES["LAND"]
# the turns of a ring of m slots tried on a re-assignment: this many steps over its symmetry, 360/m degrees
RING_TURN_STEPS = 24


@dataclass(frozen=True)
class MembershipConfig:
    """leader_timeout : sim s the followers hold after the leader is lost before --on-leader-loss acts
    on_leader_loss : LeaderLoss.PROMOTE (the lowest remaining sysid leads on) or LAND (the swarm lands)"""

    leader_timeout: float = 3.0
    on_leader_loss: LeaderLoss = LeaderLoss.PROMOTE

    def __post_init__(self):
        if not (math.isfinite(self.leader_timeout) and 0 <= self.leader_timeout <= 600):
            raise ValueError(f"--leader-timeout must be 0..600 s, got {self.leader_timeout:g}")
        object.__setattr__(self, "on_leader_loss", choice(LeaderLoss, self.on_leader_loss, "--on-leader-loss"))


class Membership:
    """The followers' `formation`, the swarm's `state` (a SwarmState) and the leader's fate."""

    def __init__(self, cfg: MembershipConfig, shape, view, bringup, hub, log):
        self.cfg, self.shape, self.view, self.bringup, self.hub, self.log = cfg, shape, view, bringup, hub, log
        self.formation = Formation.assign(shape, (), 0.0, None, None)
        self.state = SwarmState.FLY
        self.t_lost = None          # sim s the leader's loss was noticed
        self._hold = None           # Targets the followers hold while the leader is lost
        self.events: list = []      # (Event, sim s, sysid)

    def assign(self, followers, fleet, sample, reason: str, turn: bool = True):
        """Slots for `followers`; `turn`: a flat ring may turn to move them least (not at the start,
        where the shape is placed as the flags say)."""
        shape = self._turned(followers, fleet, sample) if turn else self.shape
        self.formation = f = Formation.assign(shape, followers, fleet.t, fleet, sample)
        if f.followers:
            self.log(f"formation: {len(f.followers)} followers {list(f.followers)} -> slots "
                     f"{[f.slot_of[s] for s in f.followers]} ({reason}, sim {fleet.t:.2f} s)")

    def step(self, fleet, plan, sample) -> SwarmState:
        """One pass: membership changes and the leader's loss; the state the swarm is in now."""
        if self.state is SwarmState.LANDING:
            return SwarmState.LANDING
        lead = fleet.leader
        lead_ready = self.bringup.phase_of(lead) is Phase.READY
        if self.state is SwarmState.FLY and not lead_ready:
            self._leader_lost(fleet, plan)
        elif self.state is SwarmState.HOLD:
            if lead_ready:
                self.log(f"leader {lead} back at sim {fleet.t:.2f} s: the plan resumes")
                self.events.append((Event.LEADER_BACK, fleet.t, lead))
                self._resume(fleet, plan)
            elif fleet.t - self.t_lost >= self.cfg.leader_timeout:
                self._act(fleet, plan)
            return self.state
        self._update_followers(fleet, sample)
        return self.state

    def hold_targets(self) -> Targets:
        """The followers' setpoints while the leader is lost: where each was when it was noticed."""
        return self._hold

    def landed(self, fleet) -> bool:
        """LANDING and every vehicle still heard has disarmed."""
        return self.state is SwarmState.LANDING and not (fleet.armed & fleet.alive).any()

    # ---- inside -------------------------------------------------------------------
    def _turned(self, followers, fleet, sample):
        """The shape, a flat ring turned in its plane so the followers' total move to their slots is least."""
        s = self.shape
        fol = fleet.with_pos(followers)
        if not s.ring or s.roll or s.pitch or len(fol) != len(followers) or not fol:
            return s
        pos = fleet.pos_ned[fleet.rows(fol)]
        best, best_cost = s, math.inf
        for phi in np.arange(RING_TURN_STEPS) * (2 * math.pi / len(fol) / RING_TURN_STEPS):
            cand = replace(s, yaw=s.yaw + phi)
            slots = cand.spec(len(fol)).targets(sample.anchor_ned, sample.yaw)
            a = fm.assign_slots(pos, slots)
            cost = float(np.linalg.norm(pos - slots[a], axis=1).sum())
            if cost < best_cost - 1e-9:
                best, best_cost = cand, cost
        return best

    def _update_followers(self, fleet, sample):
        want = tuple(sorted(s for s in self.bringup.ready() if s != fleet.leader))
        have = self.formation.followers
        if want != have:
            joined, left = sorted(set(want) - set(have)), sorted(set(have) - set(want))
            why = ", ".join(filter(None, [f"joined {joined}" if joined else "", f"left {left}" if left else ""]))
            self.assign(want, fleet, sample, why)
            self.events += [(Event.LOST, fleet.t, s) for s in left] + [(Event.JOINED, fleet.t, s) for s in joined]

    def _leader_lost(self, fleet, plan):
        lead, t = fleet.leader, fleet.t
        self.state, self.t_lost = SwarmState.HOLD, t
        self.events.append((Event.LEADER_LOST, t, lead))
        if hasattr(plan, "pause"):
            plan.pause(t)
        fol = fleet.with_pos(sorted(s for s in self.bringup.ready() if s != lead))
        rows = fleet.rows(fol)
        z = np.zeros((len(fol), 3))
        self._hold = Targets(fol, fleet.pos_ned[rows].copy(), z, fleet.yaw[rows].copy(), z)
        action = self.cfg.on_leader_loss if hasattr(plan, "pause") else LeaderLoss.LAND
        self.log(f"leader {lead} lost at sim {t:.2f} s: {len(fol)} followers hold; {action} after "
                 f"{self.cfg.leader_timeout:g} s unless it is back")

    def _resume(self, fleet, plan):
        self.state = SwarmState.FLY
        if hasattr(plan, "resume"):
            plan.resume(fleet.t)

    def _act(self, fleet, plan):
        old, t = fleet.leader, fleet.t
        heirs = sorted(s for s in self.bringup.ready() if s != old)
        if self.cfg.on_leader_loss is LeaderLoss.PROMOTE and heirs and hasattr(plan, "resume"):
            new = heirs[0]
            self.view.leader = new
            self.hub.follow_clock(new)
            self.events.append((Event.PROMOTED, t, new))
            self.log(f"vehicle {new} promoted to leader at sim {t:.2f} s ({t - self.t_lost:.2f} s after leader "
                     f"{old} was lost); the plan resumes where it stood")
            self._resume(fleet, plan)
            return
        self.state = SwarmState.LANDING
        self.events.append((Event.LAND, t, old))
        self.log(f"leader {old} lost for {t - self.t_lost:.2f} s: landing the swarm")
        for s, alive in zip(fleet.sysids, fleet.alive):
            if alive and s in self.hub.vehicles:
                self.hub.vehicles[s].commands.set_mode(LAND_MODE)

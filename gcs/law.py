"""The formation law's one interface: a law maps one tick's input to the followers' targets.

Every method (geometric, potential field, ...) and every correction (approach, avoidance)
is a callable with this signature:

    law(inp: LawInput, targets: Targets | None) -> Targets

A *method* makes targets from the input and ignores `targets` (None for the first law of the
chain); a *correction* takes the targets so far and returns corrected ones. A chain
(gcs.laws) is [method, corrections...]. Laws never read sockets or the wall clock: they see
the fleet only as the tick's frozen snapshot, so each is testable on synthetic input
(tests/test_gcs_laws.py). After the chain, the hold trim (gcs.law_trim) corrects every
steered vehicle's setpoint, the leader's too. A law may keep state between ticks (an
integrator); it must then key it by follower sysid, since followers come and go.
gcs/law_template.py is the template.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True, eq=False)
class LawInput:
    """Everything a law may read at one tick.

    t : swarm sim time, s
    fleet : gcs.fleet.FleetSnapshot;  plan : gcs.plan.PlanSample;  formation : gcs.slots.Formation
    followers : the formation's followers that have a position, ascending, (n,)
    pos_ned, vel_ned : (n, 3) their measured positions (m) and velocities (m/s), swarm NED
    slots_ned : (n, 3) each one's slot around plan.anchor_ned, m (eq 6.2)
    leader_pos_ned : (3,) the leader's measured position, m, or None
    ceilings_ned : {sysid: z} the highest point (swarm NED z, m) a follower's target may take (its fence's
        ceiling, gcs.fence.Fences.ceilings); a follower not in it has none
    """

    t: float
    fleet: object
    plan: object
    formation: object
    followers: tuple
    pos_ned: np.ndarray
    vel_ned: np.ndarray
    slots_ned: np.ndarray
    leader_pos_ned: np.ndarray | None
    ceilings_ned: dict = field(default_factory=dict)

    @classmethod
    def build(cls, t, fleet, plan, formation, ceilings_ned=None) -> "LawInput":
        fol = fleet.with_pos(formation.followers)
        rows = fleet.rows(fol)
        slots = formation.slots_ned(fol, plan) if fol else np.zeros((0, 3))
        return cls(t, fleet, plan, formation, fol, fleet.pos_ned[rows], fleet.vel_ned[rows], slots,
                   fleet.leader_pos_ned, ceilings_ned or {})


@dataclass(frozen=True, eq=False)
class Targets:
    """Setpoints for the followers, swarm NED frame, rows as `sysids`.

    pos_ned : (n, 3) m;  vel_ned : (n, 3) m/s, velocity feed-forward;  yaw : (n,) rad
    acc_ned : (n, 3) m/s^2, acceleration feed-forward (None: zeros; the target's second derivative,
        so an autopilot that takes it, as ArduCopter does, tracks a moving target without lag)
    """

    sysids: tuple
    pos_ned: np.ndarray
    vel_ned: np.ndarray
    yaw: np.ndarray
    acc_ned: np.ndarray | None = None

    def __post_init__(self):
        if self.acc_ned is None:
            object.__setattr__(self, "acc_ned", np.zeros_like(self.vel_ned))

    def replace(self, **changes) -> "Targets":
        return replace(self, **changes)


def run_chain(chain, inp: LawInput) -> Targets:
    """The targets of a chain of laws: [method, corrections...]."""
    if not inp.followers:
        z = np.zeros((0, 3))
        return Targets((), z, z, np.zeros(0), z)
    targets = None
    for law in chain:
        targets = law(inp, targets)
    return targets

"""The geometric method (thesis ch. 6, eq 6.2): each follower's target is its slot.

The slot rides the anchor, so the feed-forward is the leader plan's velocity; a
heading-locked shape also turns with the leader, which adds the slot's rotation about the
anchor, yaw_rate x (slot - anchor), to each follower's feed-forward.
"""
from __future__ import annotations

import numpy as np

from .law import LawInput, Targets


class GeometricLaw:
    """Targets at the slots (eq 6.2), velocity feed-forward of the moving (and turning) shape."""

    def __call__(self, inp: LawInput, targets: Targets | None) -> Targets:
        plan = inp.plan
        n = len(inp.followers)
        vel = np.tile(plan.vel_ned, (n, 1))
        if inp.formation.shape.heading_locked and plan.yaw_rate:
            r = inp.slots_ned - plan.anchor_ned
            vel[:, 0] -= plan.yaw_rate * r[:, 1]
            vel[:, 1] += plan.yaw_rate * r[:, 0]
        return Targets(inp.followers, inp.slots_ned.copy(), vel, np.full(n, plan.yaw))

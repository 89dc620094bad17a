"""The geometric method (thesis ch. 6, eq 6.2): each follower's target is its slot.

The slot rides the anchor, so the feed-forward is the leader plan's velocity and acceleration;
a heading-locked shape also turns with the leader, which adds the slot's rotation about the
anchor: yaw_rate x r to the velocity and yaw_acc x r + yaw_rate x (yaw_rate x r) to the
acceleration, r = slot - anchor.
"""
from __future__ import annotations

import numpy as np

from .law import LawInput, Targets


class GeometricLaw:
    """Targets at the slots (eq 6.2), velocity and acceleration feed-forward of the moving (and turning) shape."""

    def __call__(self, inp: LawInput, targets: Targets | None) -> Targets:
        plan = inp.plan
        n = len(inp.followers)
        vel = np.tile(plan.vel_ned, (n, 1))
        acc = np.tile(plan.acc_ned, (n, 1))
        w, dw = plan.yaw_rate, plan.yaw_acc
        if inp.formation.shape.heading_locked and (w or dw):
            r = inp.slots_ned - plan.anchor_ned      # about NED z (down): z x r = (-r_e, r_n, 0)
            vel[:, 0] -= w * r[:, 1]
            vel[:, 1] += w * r[:, 0]
            acc[:, 0] += -dw * r[:, 1] - w * w * r[:, 0]
            acc[:, 1] += dw * r[:, 0] - w * w * r[:, 1]
        return Targets(inp.followers, inp.slots_ned.copy(), vel, np.full(n, plan.yaw), acc)

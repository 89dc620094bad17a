"""LAND (9): brake, then descend where the vehicle stopped; the touchdown disarms."""
from __future__ import annotations

from quadswarm.dialect import COPTER_MODES

from .base import Mode


class Land(Mode):
    number = COPTER_MODES["LAND"]
    name = "LAND"
    landing = True

    def enter(self) -> None:
        ap = self.ap
        core = ap.core
        if ap.flying:
            core.reset(ap.vehicle.pos_ned, ap.vehicle.vel_ned, ap.vehicle.acc_ned)
        core.hold_at(core.stopping_point(), core.ref_yaw)

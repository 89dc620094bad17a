"""RTL (6): climb to RTL_ALT, fly home at RTL_SPEED, hover RTL_LOIT_TIME, land; the touchdown disarms.

`ReturnHome` is the sequence itself, so AUTO's NAV_RETURN_TO_LAUNCH item flies the same one.
"""
from __future__ import annotations

import enum

from quadswarm.dialect import COPTER_MODES

from .base import Mode


class RtlPhase(enum.Enum):
    START = enum.auto()      # choose the climb target at the next wake-up (from where the reference stops)
    CLIMB = enum.auto()      # up (never down) to RTL_ALT above home
    RETURN = enum.auto()     # over home at that altitude
    LOITER = enum.auto()     # hover over home for RTL_LOIT_TIME
    LAND = enum.auto()       # the landing descent


class ReturnHome:
    def __init__(self, ap):
        self.ap = ap
        self.phase = RtlPhase.START
        self.loiter_since = 0.0

    @property
    def landing(self) -> bool:
        return self.phase is RtlPhase.LAND

    def update(self) -> None:
        """One phase change at most per wake-up."""
        ap = self.ap
        core, home, p = ap.core, ap.home_ned, ap.params
        phase = self.phase
        if phase is RtlPhase.START:
            if not ap.flying:
                self.phase = RtlPhase.LAND
                return
            rtl_alt = p["RTL_ALT"] / 100.0
            stop = core.stopping_point()
            z = min(stop[2], home[2] - rtl_alt) if rtl_alt > 0 else stop[2]
            z = max(z, home[2] - ap.fence.cap_return_alt(home[2] - z))    # never above the fence's ceiling
            core.hold_at([stop[0], stop[1], z])
            self.phase = RtlPhase.CLIMB
        elif phase is RtlPhase.CLIMB and core.reached(1.0, ap.vehicle.pos_ned):
            core.hold_at([home[0], home[1], core.target.pos_ned[2]])
            self.phase = RtlPhase.RETURN
        elif phase is RtlPhase.RETURN and core.reached(min(1.0, p["WPNAV_RADIUS"] / 100.0), ap.vehicle.pos_ned):
            self.phase = RtlPhase.LOITER
            self.loiter_since = ap.t
        elif phase is RtlPhase.LOITER and ap.t - self.loiter_since >= p["RTL_LOIT_TIME"] / 1000.0:
            self.phase = RtlPhase.LAND
            core.hold_at(core.stopping_point())


class Rtl(Mode):
    number = COPTER_MODES["RTL"]
    name = "RTL"

    def __init__(self, ap):
        super().__init__(ap)
        self.sequence = ReturnHome(ap)

    @property
    def landing(self) -> bool:
        return self.sequence.landing

    def update(self, dt: float) -> None:
        self.sequence.update()

    def speed_h(self) -> float:
        rtl_speed = self.ap.params["RTL_SPEED"]
        return rtl_speed / 100.0 if rtl_speed > 0 else super().speed_h()

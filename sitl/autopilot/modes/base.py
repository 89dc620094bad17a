"""What every flight mode is: the fixed interface the autopilot calls (`modes/template.py` starts a new one).

A mode object lives while its mode is in force: `Autopilot.set_mode` builds a fresh one, so
per-mode state (a phase, a timer) starts clean at every entry. A mode steers by setting the
target of the position-control core (`ap.core`: hold_at, stopping_point, reached, ...); it never
touches the reference or the vehicle's controller. The autopilot calls, on sim time:

    refuse_entry() -> str   before switching to it: "" to allow, else why not (a STATUSTEXT)
    enter()                 once, when it takes over
    update(dt)              each wake-up, before the core shapes the reference: phase changes
    post()                  each wake-up, after the physics step: arrivals, timers
    on_arm()                right after arming in this mode
    on_touchdown()          after a landing in this mode ended in a disarm

and reads `landing` (the target sinks at the landing speed, a touchdown disarms), `armable`,
`refuse_arming()` and `speed_h()`.
"""
from __future__ import annotations

from typing import ClassVar


class Mode:
    number: ClassVar[int]       # ArduCopter's custom_mode number (HEARTBEAT, SET_MODE)
    name: ClassVar[str]
    armable: ClassVar[bool] = False
    landing: bool = False       # a property where it depends on a phase

    def __init__(self, ap):
        self.ap = ap

    def refuse_entry(self) -> str:
        return ""

    def refuse_arming(self) -> str:
        return ""

    def enter(self) -> None:
        pass

    def update(self, dt: float) -> None:
        pass

    def post(self) -> None:
        pass

    def on_arm(self) -> None:
        pass

    def on_touchdown(self) -> None:
        pass

    def speed_h(self) -> float:
        """Horizontal speed limit, m/s."""
        return self.ap.params["WPNAV_SPEED"] / 100.0

    def descend(self) -> None:
        """The landing descent every landing phase shares (ArduCopter's land_run_vertical_control):
        the target sinks at LAND_SPEED_HIGH (or WPNAV_SPEED_DN) down to LAND_ALT_LOW, then LAND_SPEED."""
        ap = self.ap
        v, p = ap.vehicle, ap.params
        low = v.ground_z - p["LAND_ALT_LOW"] / 100.0
        if v.pos_ned[2] < low:
            speed = p["LAND_SPEED_HIGH"] or p["WPNAV_SPEED_DN"]
        else:
            speed = p["LAND_SPEED"]
        ap.core.descend(speed / 100.0, v.ground_z)


def hold_where_flying(ap) -> None:
    """Hold at the stopping point; in the air the brake starts from the vehicle's real motion, on the
    ground the target stays on the ground (LOITER and BRAKE enter so)."""
    core = ap.core
    if ap.flying:
        core.reset(ap.vehicle.pos_ned, ap.vehicle.vel_ned, ap.vehicle.acc_ned)
        core.hold_at(core.stopping_point(), core.ref_yaw)
    else:
        core.hold_at(core.ref_pos_ned, core.ref_yaw)
        ap.hold_ground()
